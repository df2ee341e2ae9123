#!/usr/bin/env python3
"""armrt plant on MuJoCo: the two-link arm simulated by an independent physics engine, in Python.

It shares no code with armrt-plant: the arm is an MJCF model (point masses at the link tips, massless
links, angles from the vertical, gravity along -y), MuJoCo integrates it (its RK4 integrator, one step
per tick, the torque held over the step), and it speaks the plant contract of docs/protocol.md through
the iceoryx2 Python bindings (armrt_protocol.py).

    scripts/run.sh --plant "scripts/plants/mujoco_plant.py"
    .venv/bin/python scripts/plants/mujoco_plant.py --run demo --mode lockstep --scenario ii
"""

import argparse
import math
import os
import sys
import time

import armrt_protocol as ap

PROCESS = "mujoco_plant"

# The seed's scenarios: both start at rest from (π/2, −π/2) (docs/model.md).
SCENARIO_START = {"i": (math.pi / 2, -math.pi / 2), "ii": (math.pi / 2, -math.pi / 2)}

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


class Arm:
    """MuJoCo's model and data of the arm; qpos = θ, qvel = θ̇, qfrc_applied = τ."""

    def __init__(self, args, period_s):
        import mujoco

        self.mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_string(
            mjcf(args.m1, args.m2 + args.payload, args.l1, args.l2, args.g, period_s, args.friction)
        )
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:] = args.theta0
        self.data.qvel[:] = args.dtheta0
        mujoco.mj_forward(self.model, self.data)

    def step(self, tau):
        self.data.qfrc_applied[:] = tau
        self.mujoco.mj_step(self.model, self.data)

    def theta(self):
        return (float(self.data.qpos[0]), float(self.data.qpos[1]))

    def omega(self):
        return (float(self.data.qvel[0]), float(self.data.qvel[1]))

    def safe_torque(self, damping):
        """Braking, gravity (and Coriolis) compensated: τ = bias(θ, θ̇) − Kd θ̇."""
        self.mujoco.mj_forward(self.model, self.data)
        bias = self.data.qfrc_bias
        w = self.omega()
        return (float(bias[0]) - damping * w[0], float(bias[1]) - damping * w[1])


class Ports:
    """Every port of a plant (docs/protocol.md, "Start and stop" 1), opened before the handshake."""

    def __init__(self, node, run, lockstep):
        self.state = ap.publisher(node, run, "state", ap.StateSample)
        self.tick = ap.publisher(node, run, "tick", ap.TickReport)
        self.hello = ap.publisher(node, run, "hello", ap.Hello)
        self.info = ap.publisher(node, run, "info", ap.PeerInfo)
        self.torque = ap.subscriber(node, run, "torque", ap.TorqueSample)
        self.control = ap.subscriber(node, run, "control", ap.ControlCommand)
        self.state_ready = ap.notifier(node, run, "state-ready")
        self.torque_ready = ap.listener(node, run, "torque-ready") if lockstep else None
        self.logged = ap.subscriber(node, run, "logged", ap.LoggerProgress, buffer=1)


class Faults:
    """Faults for tests: nan:K (state K non-finite), repeat:K (state K sent twice), reorder:K (after state K, a
    stale copy numbered K−2), late-report:K (tick report K sent 100 ms after its state; within the contract),
    zero-stamp:K (state K stamped 0), stale-stamp:K (state K stamped before state K−1), future-stamp:K (state K
    stamped 10 s ahead), bad-outcome:K (tick report K with outcome 300)."""

    KINDS = ("nan", "repeat", "reorder", "late-report", "zero-stamp", "stale-stamp", "future-stamp", "bad-outcome")

    def __init__(self, specs):
        self.at = {}
        for spec in specs:
            kind, _, seq = spec.partition(":")
            if kind not in self.KINDS or not seq.isdigit():
                raise ap.ContractError(f"--fault {spec!r}: expected KIND:K with KIND one of {', '.join(self.KINDS)}", code=2)
            self.at[int(seq)] = kind


class Plant:
    def __init__(self, args, arm, ports, period_ns, deadline_ns):
        self.args = args
        self.arm = arm
        self.ports = ports
        self.period_ns = period_ns
        self.period_s = period_ns / 1e9
        self.deadline_ns = deadline_ns
        self.tau_applied = (0.0, 0.0)
        self.consecutive_misses = 0
        self.consecutive_on_time = 0
        self.safe = False
        self.last_state_stamp_ns = 0
        self.last_nominal_ns = 0
        self.faults = args.faults

    def collect_answer(self, want, deadline_ns, wake_lateness_ns):
        """Drains the torque queue and keeps the finite answer to state `want` (docs: "The tick" 2)."""
        found = None
        for t in ap.receive_all(self.ports.torque, ap.TorqueSample):
            if t.seq == want and ap.is_finite_pair(t.tau):
                found = t
        if found is None:
            outcome = ap.OUTCOME_MISSING
        elif deadline_ns is not None and found.stamp_ns > deadline_ns:
            outcome = ap.OUTCOME_LATE
        else:
            outcome = ap.OUTCOME_ON_TIME
        if outcome in (ap.OUTCOME_LATE, ap.OUTCOME_MISSING) and deadline_ns is not None:
            state_lateness = self.last_state_stamp_ns - self.last_nominal_ns
            if max(state_lateness, wake_lateness_ns) > self.deadline_ns // 2:
                outcome = ap.OUTCOME_PLANT_LATE
        return outcome, found

    def watch(self, outcome):
        """The watchdog over the controller (docs/protocol.md, "Safe mode"): its misses while the plant was on
        time count, the plant's own (PLANT_LATE) neither count nor reset; on-time answers end safe mode."""
        if outcome in (ap.OUTCOME_LATE, ap.OUTCOME_MISSING):
            self.consecutive_misses += 1
            self.consecutive_on_time = 0
        elif outcome == ap.OUTCOME_ON_TIME:
            self.consecutive_misses = 0
            self.consecutive_on_time += 1
        if self.safe:
            if self.args.recover_after and self.consecutive_on_time >= self.args.recover_after:
                self.safe = False
                self.consecutive_misses = 0
        elif self.args.safe_after and self.consecutive_misses >= self.args.safe_after:
            self.safe = True
            self.consecutive_on_time = 0

    def advance(self, outcome, torque):
        """x_{k−1} → x_k with the answered torque, the fallback, or the safe-mode brake."""
        self.watch(outcome)
        if self.safe:
            self.tau_applied = self.arm.safe_torque(self.args.safe_damping)
        elif outcome == ap.OUTCOME_ON_TIME:
            self.tau_applied = (torque.tau[0], torque.tau[1])
        elif self.args.fallback == "zero":
            self.tau_applied = (0.0, 0.0)
        if self.args.torque_limit is not None:
            # The actuators saturate, whatever asked for the torque (the safe-mode brake too).
            self.tau_applied = tuple(
                max(-limit, min(limit, tau)) for tau, limit in zip(self.tau_applied, self.args.torque_limit)
            )
        self.arm.step(self.tau_applied)

    def publish(self, k, nominal, wake, outcome, torque, last):
        flags = (ap.FLAG_LAST if last else 0) | (ap.FLAG_SAFE_MODE if self.safe else 0)
        theta, omega = self.arm.theta(), self.arm.omega()
        fault = self.faults.at.get(k)
        if fault == "nan":
            theta = (math.nan, theta[1])
        stamp = ap.monotonic_ns()
        state_stamp = {
            "zero-stamp": 0,
            "stale-stamp": self.last_state_stamp_ns - 1,
            "future-stamp": stamp + 10_000_000_000,
        }.get(fault, stamp)
        state = ap.StateSample(
            seq=k,
            stamp_ns=state_stamp,
            nominal_ns=nominal,
            sim_time=k * self.period_s,
            theta=theta,
            omega=omega,
            tau_applied=self.tau_applied,
            flags=flags,
        )
        self.ports.state.send_copy(state)
        if fault == "repeat":
            self.ports.state.send_copy(state)
        elif fault == "reorder" and k >= 2:
            stale = ap.StateSample.from_buffer_copy(state)
            stale.seq = k - 2
            self.ports.state.send_copy(stale)
        self.ports.state_ready.notify()
        if fault == "late-report":
            time.sleep(0.1)
        report = ap.TickReport(
            seq=k,
            nominal_ns=nominal,
            wake_ns=wake,
            publish_ns=stamp,
            torque_stamp_ns=torque.stamp_ns if torque is not None else 0,
            prev_state_stamp_ns=self.last_state_stamp_ns if k > 0 else 0,
            tau_applied=self.tau_applied,
            outcome=300 if fault == "bad-outcome" else outcome,
            flags=flags,
        )
        self.ports.tick.send_copy(report)
        self.last_state_stamp_ns = stamp
        self.last_nominal_ns = nominal

    def run_realtime(self, ticks, start_at_ns, stop):
        t0 = max(start_at_ns, ap.monotonic_ns() + self.period_ns)
        for k in range(ticks):
            nominal = t0 + k * self.period_ns
            ap.sleep_until_ns(nominal)
            wake = ap.monotonic_ns()
            outcome, torque = ap.OUTCOME_INITIAL, None
            if k > 0:
                deadline = self.last_nominal_ns + self.deadline_ns
                outcome, torque = self.collect_answer(k - 1, deadline, max(0, wake - nominal))
                self.advance(outcome, torque)
            self.publish(k, nominal, wake, outcome, torque, k + 1 == ticks)
            if ap.stop_requested(self.ports.control, stop):
                return "stopped"
        return "completed"

    def await_logger(self, k, logged, stop):
        """Lockstep flow control (docs/protocol.md, "Lockstep"): state k waits until the supervisor has logged
        tick k − LOCKSTEP_LOGGER_LEAD, so a stalled logger slows the run down instead of losing samples."""
        waited = time.monotonic()
        while True:
            for p in ap.receive_all(self.ports.logged, ap.LoggerProgress):
                logged = max(logged, p.ticks_logged)
            if k < logged + ap.LOCKSTEP_LOGGER_LEAD:
                return logged
            if ap.stop_requested(self.ports.control, stop):
                return None
            if time.monotonic() - waited > self.args.peer_timeout:
                raise ap.ContractError(
                    f"the supervisor logged no tick past {logged} within {self.args.peer_timeout:.1f} s"
                )
            time.sleep(0.0002)

    def run_lockstep(self, ticks, stop):
        outcome, torque = ap.OUTCOME_INITIAL, None
        logged = 0
        for k in range(ticks):
            if k >= logged + ap.LOCKSTEP_LOGGER_LEAD:
                logged = self.await_logger(k, logged, stop)
                if logged is None:
                    return "stopped"
            wake = ap.monotonic_ns()
            if k > 0:
                self.advance(outcome, torque)
            self.publish(k, 0, wake, outcome, torque, k + 1 == ticks)
            if k + 1 == ticks:
                break
            waited = time.monotonic()
            while True:
                outcome, torque = self.collect_answer(k, None, 0)
                if torque is not None:
                    break
                if ap.stop_requested(self.ports.control, stop):
                    return "stopped"
                if time.monotonic() - waited > self.args.peer_timeout:
                    raise ap.ContractError(
                        f"the controller did not answer state {k} within {self.args.peer_timeout:.1f} s"
                    )
                try:
                    self.ports.torque_ready.timed_wait(ap.iox2.Duration.from_millis(50))
                except ap.iox2.ListenerWaitError:
                    pass  # interrupted by a signal: the loop looks at the stop flag
        return "completed"


def pair(text):
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two comma-separated numbers like 0.5,-0.25, got {text!r}")
    if not (math.isfinite(a) and math.isfinite(b)):
        raise argparse.ArgumentTypeError(f"{text!r} is not a pair of finite numbers")
    return (a, b)


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="mujoco_plant.py",
        description="armrt plant on MuJoCo (the plant contract of docs/protocol.md, over iceoryx2).",
        epilog="Example:\n  mujoco_plant.py --run demo --scenario ii --mode lockstep",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--run", required=True, help="run name (armrt/<run>/...)")
    p.add_argument("--scenario", default="i", choices=sorted(SCENARIO_START), help="seed scenario (initial state)")
    p.add_argument("--theta0", type=pair, help="initial joint angles θ1,θ2 in rad")
    p.add_argument("--dtheta0", type=pair, default=(0.0, 0.0), help="initial joint velocities in rad/s")
    p.add_argument("--theta-d", type=pair, help="accepted for symmetry with armrt-plant; the controller owns the reference")
    p.add_argument("--rate", type=float, default=1000.0, help="tick rate, Hz")
    p.add_argument("--deadline-us", type=float, help="torque deadline after its state, µs (default: one period)")
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    p.add_argument("--fallback", choices=("hold", "zero"), default="hold", help="torque after a deadline miss")
    p.add_argument(
        "--safe-after", type=int, default=20, help="consecutive controller misses before safe mode (0: never)"
    )
    p.add_argument(
        "--recover-after", type=int, default=100, help="consecutive on-time torques that end safe mode (0: never)"
    )
    p.add_argument("--safe-damping", type=float, default=5.0, help="safe-mode braking gain, N·m·s/rad")
    p.add_argument("--peer-timeout", type=float, default=10.0, help="wait for Start, and in lockstep for a torque, s")
    for name, default, unit in (("m1", 1.0, "kg"), ("m2", 1.0, "kg"), ("l1", 1.0, "m"), ("l2", 1.0, "m")):
        p.add_argument(f"--{name}", type=float, default=default, help=f"{unit}")
    p.add_argument("--g", type=float, default=9.81, help="gravity, m/s²")
    p.add_argument("--torque-limit", type=pair, help="actuator saturation |τ| ≤ L1,L2 in N·m (default: none)")
    p.add_argument("--payload", type=float, default=0.0, help="extra point mass at the tip of link 2, kg")
    p.add_argument("--friction", type=pair, default=(0.0, 0.0), help="viscous joint friction B1,B2 in N·m·s/rad")
    p.add_argument("--fault", action="append", default=[], help="test fault KIND:K (see Faults)")
    args = p.parse_args(argv)
    for name in ("m1", "m2", "l1", "l2"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            raise ap.ContractError(f"--{name} {value} must be greater than zero", code=2)
    if not (math.isfinite(args.g) and args.g >= 0):
        raise ap.ContractError(f"--g {args.g} must be a finite number ≥ 0", code=2)
    if not (math.isfinite(args.rate) and 0.1 <= args.rate <= 1e6):
        raise ap.ContractError(f"--rate {args.rate} Hz must be between 0.1 Hz and 1 MHz", code=2)
    if not (math.isfinite(args.peer_timeout) and 0 < args.peer_timeout <= 86400):
        raise ap.ContractError(f"--peer-timeout {args.peer_timeout} s must be between 0 and 86400 s", code=2)
    if not (math.isfinite(args.payload) and args.payload >= 0):
        raise ap.ContractError(f"--payload {args.payload:g} kg must be a finite number ≥ 0", code=2)
    if not all(b >= 0 for b in args.friction):
        a, b = args.friction
        raise ap.ContractError(f"--friction {a:g},{b:g} must be two numbers ≥ 0 (N·m·s/rad)", code=2)
    if args.torque_limit is not None and not all(limit > 0 for limit in args.torque_limit):
        a, b = args.torque_limit
        raise ap.ContractError(f"--torque-limit {a:g},{b:g} must be two positive numbers of N·m", code=2)
    if args.theta0 is None:
        args.theta0 = SCENARIO_START[args.scenario]
    args.faults = Faults(args.fault)
    return args


def main(argv):
    args = parse_args(argv)
    period_ns = round(1e9 / args.rate)
    deadline_ns = period_ns if args.deadline_us is None else round(args.deadline_us * 1e3)
    if not 0 < deadline_ns <= period_ns:
        raise ap.ContractError(f"--deadline-us {args.deadline_us} must be positive and at most one period", code=2)
    arm = Arm(args, period_ns / 1e9)
    stop = ap.StopFlag()
    node = ap.node("plant", args.run)
    ports = Ports(node, args.run, args.mode == "lockstep")
    hello = ap.Hello(
        role=ap.ROLE_PLANT,
        protocol_version=ap.PROTOCOL_VERSION,
        pid=os.getpid(),
        mode=ap.MODE_LOCKSTEP if args.mode == "lockstep" else ap.MODE_REALTIME,
        period_ns=period_ns,
        deadline_ns=deadline_ns,
    )
    info = ap.PeerInfo.describe(
        ap.ROLE_PLANT,
        f"mujoco_plant.py (MuJoCo {arm.mujoco.__version__}, RK4, {args.rate:g} Hz, {args.mode}): "
        f"m1 {args.m1:g} kg, m2 {args.m2:g} kg, l1 {args.l1:g} m, l2 {args.l2:g} m, g {args.g:g}"
        + ("" if args.payload == 0 else f" (payload {args.payload:g} kg)")
        + ("" if args.friction == (0.0, 0.0) else f"; friction {args.friction[0]:g},{args.friction[1]:g} N·m·s/rad")
        + ("" if args.torque_limit is None else f"; torque limit ±{args.torque_limit[0]:g},±{args.torque_limit[1]:g} N·m"),
    )
    started = ap.await_start(ports, hello, info, stop, args.peer_timeout)
    if started is None:
        return 0
    ticks, start_at_ns = started
    plant = Plant(args, arm, ports, period_ns, deadline_ns)
    if args.mode == "lockstep":
        ended = plant.run_lockstep(ticks, stop)
    else:
        ended = plant.run_realtime(ticks, start_at_ns, stop)
    if ended != "stopped":
        ap.await_stop(ports.control, 1.0 if stop.raised else 5.0)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except ap.ContractError as e:
        ap.fail(PROCESS, e)
    except ap.IceoryxError as e:
        ap.fail(PROCESS, ap.ContractError(f"iceoryx2: {type(e).__name__}: {e}", code=5))
    except KeyboardInterrupt:
        sys.exit(0)
