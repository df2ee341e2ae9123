#!/usr/bin/env python3
"""Splits a cross-host run's round trip into its legs, from its MCAP log: out (state published on the plant's
host → taken by the controller), compute, back (torque published → arrived at the plant). Prints one JSON
object: each leg's count and p50/p90/p99/max in ns.

A leg subtracts one host's stamp from the other's, so this is only for hosts that share one CLOCK_MONOTONIC:
network namespaces on one machine made with ARMRT_SAME_CLOCK=1 scripts/two-hosts.sh (the benchmark). On two
real machines, or namespaces with their own clocks, the legs are meaningless and it refuses.

    .venv/bin/python scripts/across_legs.py runs/<run>.mcap
"""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

FLAG_TORQUE_ARRIVAL = 4
# A leg longer than this is two clocks, not a network.
PLAUSIBLE_NS = 1_000_000_000


def percentiles(values):
    values = sorted(values)
    if not values:
        return {"count": 0}
    at = lambda q: values[min(len(values) - 1, int(q * len(values)))]
    return {"count": len(values), "p50": at(0.5), "p90": at(0.9), "p99": at(0.99), "max": values[-1]}


def main(path):
    torques, ticks = {}, []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, m in reader.iter_decoded_messages(topics=["/armrt/torque", "/armrt/tick"]):
            if channel.topic == "/armrt/torque":
                torques[m.seq] = m
            else:
                ticks.append(m)
    legs = {"out": [], "compute": [], "back": []}
    for t in ticks:
        # Tick k reports the torque that answered state k−1, on the plant's clock when bit 2 is set.
        q = torques.get(t.seq - 1)
        if q is None or t.sense_to_actuate_ns < 0 or not t.flags & FLAG_TORQUE_ARRIVAL:
            continue
        out, compute = q.receive_ns - q.state_stamp_ns, q.stamp_ns - q.receive_ns
        back = t.sense_to_actuate_ns - out - compute
        if not all(0 <= leg < PLAUSIBLE_NS for leg in (out, compute, back)):
            print(f"across_legs.py: tick {t.seq}: legs {out}/{compute}/{back} ns: the hosts do not share a "
                  "clock (ARMRT_SAME_CLOCK=1 scripts/two-hosts.sh)", file=sys.stderr)
            return 1
        legs["out"].append(out)
        legs["compute"].append(compute)
        legs["back"].append(back)
    if not legs["out"]:
        print("across_legs.py: no tick judged on arrival (--torque-clock arrival) in this log", file=sys.stderr)
        return 1
    print(json.dumps({name: percentiles(v) for name, v in legs.items()}))
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
