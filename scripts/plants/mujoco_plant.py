#!/usr/bin/env python3
"""armrt plant on MuJoCo: the two-link arm simulated by an independent physics engine, in Python.

It shares no code with armrt-plant: the arm is an MJCF model (point masses at the link tips, massless
links, angles from the vertical, gravity along -y), MuJoCo integrates it (its RK4 integrator, one step
per tick, the torque held over the step). The plant contract of docs/protocol.md (options, handshake,
clock, deadlines, fallback, safe mode, reports) is the armrt package's Plant base class (python/armrt).

    scripts/run.sh --plant scripts/plants/mujoco-plant
    .venv/bin/python scripts/plants/mujoco_plant.py --run demo --mode lockstep --scenario ii
"""

import math

import armrt
from armrt.plant import pair

# MuJoCo refuses a body without rotational inertia; this much (kg·m²) changes θ by ~1e-12 rad over 3 s.
POINT_INERTIA = 1e-12


def mjcf(m1, m2, l1, l2, g, dt, damping=(0.0, 0.0)):
    """The arm as MJCF. A hinge about −z turns the link vector (0, L) into (L sin θ, L cos θ): θ from
    the upward vertical, positive clockwise, as in the seed's x = L sin θ, y = L cos θ. Joint damping is
    MuJoCo's viscous friction τ = −b θ̇, evaluated in every RK4 stage."""
    i = POINT_INERTIA
    b1, b2 = damping
    return f"""
<mujoco model="armrt-two-link-arm">
  <option timestep="{dt!r}" integrator="RK4" gravity="0 {-g!r} 0">
    <flag contact="disable" frictionloss="disable" limit="disable"/>
  </option>
  <worldbody>
    <body name="link1">
      <joint name="theta1" type="hinge" axis="0 0 -1" damping="{b1!r}"/>
      <inertial pos="0 {l1!r} 0" mass="{m1!r}" diaginertia="{i} {i} {i}"/>
      <body name="link2" pos="0 {l1!r} 0">
        <joint name="theta2" type="hinge" axis="0 0 -1" damping="{b2!r}"/>
        <inertial pos="0 {l2!r} 0" mass="{m2!r}" diaginertia="{i} {i} {i}"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


class MujocoArm(armrt.Plant):
    """armrt plant on MuJoCo: the arm as an MJCF model, one MuJoCo RK4 step per tick (qpos = θ, qvel = θ̇,
    qfrc_applied = τ)."""

    process = "mujoco_plant"

    @classmethod
    def add_options(cls, parser):
        parser.add_argument("--payload", type=float, default=0.0, help="extra point mass at the tip of link 2, kg")
        parser.add_argument(
            "--friction", type=pair, default=(0.0, 0.0), help="viscous joint friction B1,B2 in N·m·s/rad"
        )

    @classmethod
    def check_options(cls, args):
        if not (math.isfinite(args.payload) and args.payload >= 0):
            raise armrt.BadInput(f"--payload {args.payload:g} kg must be a finite number ≥ 0")
        if not all(b >= 0 for b in args.friction):
            a, b = args.friction
            raise armrt.BadInput(f"--friction {a:g},{b:g} must be two numbers ≥ 0 (N·m·s/rad)")

    def setup(self):
        import mujoco

        a = self.args
        self.mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_string(
            mjcf(a.m1, a.m2 + a.payload, a.l1, a.l2, a.g, self.period_s, a.friction)
        )
        self.data = mujoco.MjData(self.model)

    def step(self, theta, omega, tau, dt):
        """One mj_step of the model's timestep, which is dt (the period)."""
        d = self.data
        d.qpos[:] = theta
        d.qvel[:] = omega
        d.qfrc_applied[:] = tau
        self.mujoco.mj_step(self.model, d)
        return (float(d.qpos[0]), float(d.qpos[1])), (float(d.qvel[0]), float(d.qvel[1]))

    def safe_torque(self, theta, omega, damping):
        """Braking, gravity (and Coriolis) compensated: τ = bias(θ, θ̇) − Kd θ̇."""
        d = self.data
        d.qpos[:] = theta
        d.qvel[:] = omega
        self.mujoco.mj_forward(self.model, d)
        bias = d.qfrc_bias
        return (float(bias[0]) - damping * omega[0], float(bias[1]) - damping * omega[1])

    def describe(self):
        a = self.args
        return (
            f"mujoco_plant.py (MuJoCo {self.mujoco.__version__}, RK4, {a.rate:g} Hz, {a.mode}): "
            f"m1 {a.m1:g} kg, m2 {a.m2:g} kg, l1 {a.l1:g} m, l2 {a.l2:g} m, g {a.g:g}"
            + ("" if a.payload == 0 else f" (payload {a.payload:g} kg)")
            + ("" if a.friction == (0.0, 0.0) else f"; friction {a.friction[0]:g},{a.friction[1]:g} N·m·s/rad")
        )


if __name__ == "__main__":
    MujocoArm.main()
