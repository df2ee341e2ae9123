#!/usr/bin/env python3
"""The seed's two-link arm as an armrt plant in pure Python: the model of docs/model.md, one RK4 step per tick.

The physics is below, with G(θ) from the base class (Plant.gravity, the same model; safe mode brakes with it).
The armrt package (python/armrt, installed into .venv by scripts/setup-python.sh) does the rest: the options
(--m1 … --g, --scenario, --theta0, --rate, --mode, --torque-limit, …), the handshake, the clock, deadlines,
the fallback, safe mode, the tick reports.

    scripts/run.sh --plant ".venv/bin/python examples/python/arm_plant.py" --mode lockstep --scenario ii
"""

import math

import armrt


class Arm(armrt.Plant):
    """The seed's two-link arm, RK4 in pure Python."""

    def acceleration(self, theta, omega, tau):
        """θ̈ = M(θ)⁻¹ (τ − C(θ, θ̇) − G(θ)), the 2×2 system by Cramer's rule."""
        a = self.args
        k = a.m2 * a.l1 * a.l2
        d4 = a.m2 * a.l2 * a.l2
        d2 = d4 + k * math.cos(theta[1])
        d1 = (a.m1 + a.m2) * a.l1 * a.l1 + d4 + 2 * k * math.cos(theta[1])
        h = k * math.sin(theta[1])
        g1, g2 = self.gravity(theta)
        r1 = tau[0] + h * (2 * omega[0] * omega[1] + omega[1] * omega[1]) - g1
        r2 = tau[1] - h * omega[0] * omega[0] - g2
        det = d1 * d4 - d2 * d2
        return ((d4 * r1 - d2 * r2) / det, (d1 * r2 - d2 * r1) / det)

    def step(self, theta, omega, tau, dt):
        """Classic RK4 of x = (θ, θ̇) with τ held over the step."""

        def f(x):
            return (x[2], x[3], *self.acceleration(x[:2], x[2:], tau))

        def add(x, k, h):
            return tuple(xi + h * ki for xi, ki in zip(x, k))

        x = (*theta, *omega)
        k1 = f(x)
        k2 = f(add(x, k1, dt / 2))
        k3 = f(add(x, k2, dt / 2))
        k4 = f(add(x, k3, dt))
        x = tuple(xi + dt / 6 * (a + 2 * b + 2 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4))
        return x[:2], x[2:]


if __name__ == "__main__":
    Arm.main()
