"""armrt for Python: write a plant for the armrt pipeline (docs/protocol.md) as a Plant subclass.

armrt.protocol is the contract itself (payloads, services and their QoS, the handshake, the clock);
armrt.plant is the tick loop every plant shares. examples/python/arm_plant.py is a complete plant.
"""

from armrt.plant import BadInput, Plant, main

__all__ = ["BadInput", "Plant", "main"]
__version__ = "0.1.0"
