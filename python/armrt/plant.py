"""A plant process in a few lines: subclass Plant, give it the physics, and hand it to main.

    import armrt

    class MyArm(armrt.Plant):
        def step(self, theta, omega, tau, dt):
            ...  # x_{k-1} -> x_k with tau held over dt seconds
            return theta, omega

    if __name__ == "__main__":
        MyArm.main()

The base class owns everything else docs/protocol.md asks of a plant, as armrt-plant does it
(src/node/plant.rs): the options scripts/run.sh hands a foreign plant, the ports and the hello/start
handshake, the realtime clock (absolute sleeps) and lockstep with the logger's flow control, the deadline
and outcome of every torque, the fallback, the watchdog's safe mode, the tick reports, the linger for Stop
and the exit statuses (2 bad input, 3 peer or contract failure, 5 transport).
"""

import argparse
import ctypes
import math
import os
import sys
import time

from armrt import protocol as ap

# The seed's scenarios: both start at rest from (π/2, −π/2) (docs/model.md).
SCENARIO_START = {"i": (math.pi / 2, -math.pi / 2), "ii": (math.pi / 2, -math.pi / 2)}


class BadInput(ap.ContractError):
    """An option value the plant cannot run with: one line on stderr, exit status 2, nothing started."""

    def __init__(self, message):
        super().__init__(message, code=2)


class Ports:
    """Every port of a plant (docs/protocol.md, "Start and stop" 1), opened before the handshake and kept
    alive for the whole run (a collected port closes)."""

    def __init__(self, node, run, lockstep):
        self.state = ap.publisher(node, run, "state", ap.StateSample)
        self.tick = ap.publisher(node, run, "tick", ap.TickReport)
        self.hello = ap.publisher(node, run, "hello", ap.Hello)
        self.info = ap.publisher(node, run, "info", ap.PeerInfo)
        self.torque = ap.subscriber(node, run, "torque", ap.TorqueSample)
        self.control = ap.subscriber(node, run, "control", ap.ControlCommand, buffer=ap.CONTROL_BUFFER)
        self.state_ready = ap.notifier(node, run, "state-ready")
        self.torque_ready = ap.listener(node, run, "torque-ready") if lockstep else None
        self.logged = ap.subscriber(node, run, "logged", ap.LoggerProgress, buffer=1)


class Faults:
    """Contract breaches for tests: nan:K (state K non-finite), repeat:K (state K sent twice), reorder:K (after
    state K, a stale copy numbered K−2), late-report:K (tick report K sent 100 ms after its state; within the
    contract), zero-stamp:K (state K stamped 0), stale-stamp:K (state K stamped before state K−1),
    future-stamp:K (state K stamped 10 s ahead), bad-outcome:K (tick report K with outcome 300)."""

    KINDS = ("nan", "repeat", "reorder", "late-report", "zero-stamp", "stale-stamp", "future-stamp", "bad-outcome")

    def __init__(self, specs):
        self.at = {}
        for spec in specs:
            kind, _, seq = spec.partition(":")
            if kind not in self.KINDS or not seq.isdigit():
                raise BadInput(f"--fault {spec!r}: expected KIND:K with KIND one of {', '.join(self.KINDS)}")
            self.at[int(seq)] = kind


def pair(text):
    """argparse type of θ1,θ2-like options: two finite numbers."""
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two comma-separated numbers like 0.5,-0.25, got {text!r}")
    if not (math.isfinite(a) and math.isfinite(b)):
        raise argparse.ArgumentTypeError(f"{text!r} is not a pair of finite numbers")
    return (a, b)


class _Parser(argparse.ArgumentParser):
    """argparse whose refusal is one line and exit status 2, not the usage text."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


class Plant:
    """An armrt plant: the state x_k = (θ, θ̇) of a two-joint arm, advanced once per tick.

    Override step (required), and as needed describe, initial_state, gravity or safe_torque, saturate,
    setup, and the class methods add_options and check_options for options of your own. self.args has
    every option (argparse names: args.rate, args.theta0, args.m1, ...), self.period_s the tick period."""

    #: Name in error messages; default: the script's file name without ".py".
    process = None

    # --- What a plant gives -------------------------------------------------------------------------------

    @classmethod
    def add_options(cls, parser):
        """Adds this plant's own options to the argparse parser."""

    @classmethod
    def check_options(cls, args):
        """Refuses option values this plant cannot run with: raise BadInput("--name value must ...")."""

    def setup(self):
        """Called once before the handshake, with self.args and self.period_s set: build the model here."""

    def initial_state(self):
        """x_0 = (θ, θ̇): by default --theta0 (or the scenario's start) and --dtheta0."""
        return self.args.theta0, self.args.dtheta0

    def step(self, theta, omega, tau, dt):
        """x_{k−1} → x_k: the state after dt seconds with the torque tau held; returns (theta, omega)."""
        raise NotImplementedError(f"{type(self).__name__}.step")

    def describe(self):
        """One line for the report and the log: what this plant is and how it runs."""
        a = self.args
        return (
            f"{self.process} ({a.rate:g} Hz, {a.mode}): "
            f"m1 {a.m1:g} kg, m2 {a.m2:g} kg, l1 {a.l1:g} m, l2 {a.l2:g} m, g {a.g:g}"
        )

    def arm(self):
        """(l1, l2, m1, m2) of the arm, for the supervisor's 3D view (URDF); None says nothing."""
        a = self.args
        return (a.l1, a.l2, a.m1, a.m2)

    def gravity(self, theta):
        """G(θ) = ∂U/∂θ of the seed's arm with --m1 --m2 --l1 --l2 --g (docs/model.md), for safe mode."""
        a = self.args
        g2 = -a.m2 * a.g * a.l2 * math.sin(theta[0] + theta[1])
        return (-(a.m1 + a.m2) * a.g * a.l1 * math.sin(theta[0]) + g2, g2)

    def safe_torque(self, theta, omega, damping):
        """Safe mode's brake, gravity compensated: τ = G(θ) − Kd θ̇, so the arm comes to rest."""
        g = self.gravity(theta)
        return (g[0] - damping * omega[0], g[1] - damping * omega[1])

    def saturate(self, tau):
        """The torque the actuators deliver: clipped to ±--torque-limit, if given."""
        limit = self.args.torque_limit
        if limit is None:
            return tau
        return (max(-limit[0], min(limit[0], tau[0])), max(-limit[1], min(limit[1], tau[1])))

    @classmethod
    def main(cls, argv=None):
        """Runs this plant as a process with the command line's options; exits with its status."""
        main(cls, argv)

    # --- What the base class does -------------------------------------------------------------------------

    def __init__(self, args):
        self.args = args
        self.process = type(self).process or _script_name()
        self.period_ns = args.period_ns
        self.period_s = args.period_ns / 1e9
        self.deadline_ns = args.deadline_ns
        self.faults = args.faults
        self.tau_applied = (0.0, 0.0)
        self.consecutive_misses = 0
        self.consecutive_on_time = 0
        self.safe = False
        self.last_state_stamp_ns = 0
        self.last_nominal_ns = 0
        self.on_arrival = args.torque_clock == "arrival"
        # The watchdog's second rule (realtime only): safe mode at a tick that woke more than this (ns) after
        # the wake of the last tick that took an answer, on time or late (or of tick 0); None: no such rule.
        self.torque_timeout_ns = args.torque_timeout_ns if args.mode == "realtime" else None
        self.last_answer_wake_ns = 0
        # Judged on arrival: the torque that answered the last state and when it came (plant's clock), if it
        # came while the plant waited for it.
        self.arrived = None
        self.last_state = None
        self.resume_asked = False
        self.setup()
        theta, omega = self.initial_state()
        self.theta = (float(theta[0]), float(theta[1]))
        self.omega = (float(omega[0]), float(omega[1]))

    def description(self):
        """describe(), and the actuators' limits, which the base class applies."""
        limit = self.args.torque_limit
        return self.describe() + ("" if limit is None else f"; torque limit ±{limit[0]:g},±{limit[1]:g} N·m")

    def run(self):
        """The handshake, the ticks and the wait for Stop (docs/protocol.md, "Start and stop"); 0 when done."""
        args = self.args
        lockstep = args.mode == "lockstep"
        stop = ap.StopFlag()
        self.node = ap.node("plant", args.run)
        self.ports = Ports(self.node, args.run, lockstep)
        hello = ap.Hello(
            role=ap.ROLE_PLANT,
            protocol_version=ap.PROTOCOL_VERSION,
            pid=os.getpid(),
            mode=ap.MODE_LOCKSTEP if lockstep else ap.MODE_REALTIME,
            period_ns=self.period_ns,
            deadline_ns=self.deadline_ns,
        )
        info = ap.PeerInfo.describe(ap.ROLE_PLANT, self.description(), self.arm())
        started = ap.await_start(self.ports, hello, info, stop, args.peer_timeout)
        if started is None:
            return 0
        ticks, start_at_ns = started
        ap.check_horizon(ticks, start_at_ns, self.period_ns)
        if lockstep:
            ended = self.run_lockstep(ticks, stop)
        else:
            if self.on_arrival:
                _fine_timer_slack()
            ended = self.run_realtime(ticks, start_at_ns, stop)
        if ended != "stopped":
            # Linger for Stop so the logger can read the last samples: long after a completed run, short after
            # a signal.
            ap.await_stop(self.ports.control, ap.SIGNAL_LINGER_S if stop.raised else 5.0, stop)
        return 0

    def stop_requested(self, stop):
        """Ends the run between ticks: "signal" (SIGINT/SIGTERM), "stopped" (the supervisor's Stop), or None."""
        if stop.raised:
            return "signal"
        kinds = [cmd.kind for cmd in ap.receive_all(self.ports.control, ap.ControlCommand)]
        if ap.CONTROL_STOP in kinds:
            return "stopped"
        # A new controller took the place of one that left (lockstep): state k again, for it.
        self.resume_asked = self.resume_asked or ap.CONTROL_RESUME in kinds
        return None

    def collect_answer(self, want, deadline_ns, wake_lateness_ns):
        """Drains the torque queue and keeps the finite answer to state `want` (docs: "The tick" 2). Returns
        (outcome, torque, when the plant took it)."""
        found = None
        for t in ap.receive_all(self.ports.torque, ap.TorqueSample):
            if t.seq == want and ap.is_finite_pair(t.tau):
                found = t
        received_ns = ap.monotonic_ns() if found is not None else 0
        arrived, self.arrived = self.arrived, None
        if arrived is not None and arrived[0].seq != want:
            arrived = None
        if self.on_arrival and deadline_ns is not None:
            # On its arrival, on this clock: on time if it came while the plant waited, late if only now.
            if arrived is not None:
                found, received_ns = arrived
                outcome = ap.OUTCOME_LATE if received_ns > deadline_ns else ap.OUTCOME_ON_TIME
            elif found is not None:
                outcome = ap.OUTCOME_LATE
            else:
                outcome = ap.OUTCOME_MISSING
        elif found is None:
            outcome = ap.OUTCOME_MISSING
        elif deadline_ns is not None and found.stamp_ns > deadline_ns:
            outcome = ap.OUTCOME_LATE
        else:
            outcome = ap.OUTCOME_ON_TIME
        if outcome in (ap.OUTCOME_LATE, ap.OUTCOME_MISSING) and deadline_ns is not None:
            # The OS's miss, not the pipeline's: the plant published state k−1 or woke for tick k more
            # than half the budget late.
            state_lateness = self.last_state_stamp_ns - self.last_nominal_ns
            if max(state_lateness, wake_lateness_ns) > self.deadline_ns // 2:
                outcome = ap.OUTCOME_PLANT_LATE
        return outcome, found, received_ns

    def await_torque(self, want, deadline_ns):
        """Judged on arrival: polls for the answer to state `want` until `deadline_ns` (this plant's clock) and
        returns (torque, when it was taken), or None. Polled every 50 µs: iceoryx2's timed wait from Python
        rounds to the kernel's tick, which would stamp an arrival milliseconds late."""
        while True:
            for t in ap.receive_all(self.ports.torque, ap.TorqueSample):
                if t.seq == want and ap.is_finite_pair(t.tau):
                    return t, ap.monotonic_ns()
            now = ap.monotonic_ns()
            if now >= deadline_ns:
                return None
            time.sleep(min(50_000, deadline_ns - now) / 1e9)

    def watch(self, outcome, answered, wake):
        """The watchdog over the controller (docs/protocol.md, "Safe mode"): its misses while the plant was on
        time count, the plant's own (PLANT_LATE) neither count nor reset; on-time answers end safe mode. And in
        realtime, whatever the ticks were labelled: a tick that wakes (`wake`) more than --torque-timeout after
        the last tick that took an answer (`answered`: this one did) is safe mode too, so a dead controller is
        caught however late the plant itself is."""
        if answered:
            self.last_answer_wake_ns = wake
        silent = self.torque_timeout_ns is not None and wake - self.last_answer_wake_ns > self.torque_timeout_ns
        if outcome in (ap.OUTCOME_LATE, ap.OUTCOME_MISSING):
            self.consecutive_misses += 1
            self.consecutive_on_time = 0
        elif outcome == ap.OUTCOME_ON_TIME:
            self.consecutive_misses = 0
            self.consecutive_on_time += 1
        if self.safe:
            if self.args.recover_after and self.consecutive_on_time >= self.args.recover_after:
                # Bumpless: this tick applies the controller's torque, computed from the current state.
                self.safe = False
                self.consecutive_misses = 0
        elif silent or (self.args.safe_after and self.consecutive_misses >= self.args.safe_after):
            self.safe = True
            self.consecutive_on_time = 0

    def advance(self, outcome, torque, wake):
        """x_{k−1} → x_k with the answered torque, the fallback, or the safe-mode brake."""
        self.watch(outcome, torque is not None, wake)
        if self.safe:
            commanded = self.safe_torque(self.theta, self.omega, self.args.safe_damping)
        elif outcome == ap.OUTCOME_ON_TIME:
            commanded = (torque.tau[0], torque.tau[1])
        elif self.args.fallback == "zero":
            commanded = (0.0, 0.0)
        else:
            commanded = self.tau_applied
        # The actuators saturate, whatever asked for the torque (the safe-mode brake too).
        tau = self.saturate(commanded)
        self.tau_applied = (float(tau[0]), float(tau[1]))
        theta, omega = self.step(self.theta, self.omega, self.tau_applied, self.period_s)
        self.theta = (float(theta[0]), float(theta[1]))
        self.omega = (float(omega[0]), float(omega[1]))

    def publish(self, k, nominal, wake, outcome, torque, last, received_ns=0):
        """State k, its state-ready event and tick report k (with the test faults, if any)."""
        flags = (ap.FLAG_LAST if last else 0) | (ap.FLAG_SAFE_MODE if self.safe else 0)
        theta = self.theta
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
            omega=self.omega,
            tau_applied=self.tau_applied,
            flags=flags,
        )
        self.ports.state.send_copy(state)
        self.last_state = state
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
            flags=flags | (ap.FLAG_TORQUE_ARRIVAL if self.on_arrival else 0),
            torque_receive_ns=received_ns,
        )
        self.ports.tick.send_copy(report)
        self.last_state_stamp_ns = stamp
        self.last_nominal_ns = nominal

    def run_realtime(self, ticks, start_at_ns, stop):
        """Tick k wakes at t_k = t_0 + k·T; the torque for state k−1 counts if published by t_{k−1} + D."""
        t0 = max(start_at_ns, ap.monotonic_ns() + self.period_ns)
        for k in range(ticks):
            nominal = t0 + k * self.period_ns
            if not ap.sleep_until_ns(nominal, stop):
                return "signal"
            wake = ap.monotonic_ns()
            if self.args.late_by_ns:
                # The --late-by-us fault: the whole tick, and so its state, this long after the wake-up.
                ap.sleep_until_ns(wake + self.args.late_by_ns)
            if k == 0:
                self.last_answer_wake_ns = wake
            outcome, torque, received_ns = ap.OUTCOME_INITIAL, None, 0
            if k > 0:
                deadline = self.last_nominal_ns + self.deadline_ns
                outcome, torque, received_ns = self.collect_answer(k - 1, deadline, max(0, wake - nominal))
                self.advance(outcome, torque, wake)
            self.publish(k, nominal, wake, outcome, torque, k + 1 == ticks, received_ns)
            ended = self.stop_requested(stop)
            if ended:
                return ended
            if self.on_arrival and k + 1 < ticks:
                self.arrived = self.await_torque(k, nominal + self.deadline_ns)
        return "completed"

    def await_logger(self, k, logged, stop):
        """Lockstep flow control (docs/protocol.md, "Lockstep"): state k waits until the supervisor has logged
        tick k − LOCKSTEP_LOGGER_LEAD, so a stalled logger slows the run down instead of losing samples.
        Returns (ticks logged, None), or (None, why the run ended)."""
        waited = time.monotonic()
        while True:
            for p in ap.receive_all(self.ports.logged, ap.LoggerProgress):
                # States 0 … k−1 are all there is to log: a larger count is no progress to trust.
                logged = max(logged, min(p.ticks_logged, k))
            if k < logged + ap.LOCKSTEP_LOGGER_LEAD:
                return logged, None
            ended = self.stop_requested(stop)
            if ended:
                return None, ended
            if time.monotonic() - waited > self.args.peer_timeout:
                raise ap.ContractError(
                    f"the supervisor logged no tick past {logged} within {self.args.peer_timeout:.1f} s"
                )
            time.sleep(0.0002)

    def run_lockstep(self, ticks, stop):
        """Publish state k, then wait for its torque: no clock, no misses, the same bits every run."""
        outcome, torque, received_ns = ap.OUTCOME_INITIAL, None, 0
        logged = 0
        for k in range(ticks):
            if k >= logged + ap.LOCKSTEP_LOGGER_LEAD:
                logged, ended = self.await_logger(k, logged, stop)
                if ended:
                    return ended
            wake = ap.monotonic_ns()
            if k > 0:
                self.advance(outcome, torque, wake)
            self.publish(k, 0, wake, outcome, torque, k + 1 == ticks, received_ns)
            if k + 1 == ticks:
                break
            waited = time.monotonic()
            while True:
                outcome, torque, received_ns = self.collect_answer(k, None, 0)
                if torque is not None:
                    break
                ended = self.stop_requested(stop)
                if ended:
                    return ended
                if self.resume_asked:
                    # Bit for bit and with its first stamp: the logger drops the repeat, the new controller
                    # answers it, within a whole --peer-timeout.
                    self.resume_asked = False
                    self.ports.state.send_copy(self.last_state)
                    self.ports.state_ready.notify()
                    waited = time.monotonic()
                if time.monotonic() - waited > self.args.peer_timeout:
                    raise ap.ContractError(
                        f"the controller did not answer state {k} within {self.args.peer_timeout:.1f} s"
                    )
                try:
                    self.ports.torque_ready.timed_wait(ap.iox2.Duration.from_millis(50))
                except ap.iox2.ListenerWaitError:
                    pass  # interrupted by a signal: the loop looks at the stop flag
        return "completed"


def _fine_timer_slack():
    """Polls end within a µs or so of their time, not up to the kernel's default 50 µs later (prctl(2)
    PR_SET_TIMERSLACK): the arrival stamps are then as fine as the 50 µs poll."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(29, 1, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _script_name():
    """The running script's name without ".py" ("plant" for python -c)."""
    name = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] not in ("", "-c") else "plant"
    return name[:-3] if name.endswith(".py") else name


def parse_args(plant_class, argv):
    """The options scripts/run.sh hands a foreign plant (and armrt-plant's physics options), the plant's own,
    checked: a refusal raises BadInput. Adds args.period_ns, args.deadline_ns and args.faults."""
    prog = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] not in ("", "-c") else "plant"
    doc = (plant_class.__doc__ or "An armrt plant.").strip().split("\n\n")[0]
    p = _Parser(
        prog=prog,
        description=f"{doc}\n\nThe plant contract of docs/protocol.md, over iceoryx2 (the armrt Python package).",
        epilog=f"Example:\n  {prog} --run demo --scenario ii --mode lockstep",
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
        "--torque-clock",
        choices=("controller", "arrival"),
        default="controller",
        help="realtime: judge each torque by the controller's stamp (one host), or by its arrival here, waiting "
        "for it until the deadline (a controller on another host, another clock: docs/timing.md)",
    )
    p.add_argument(
        "--safe-after", type=int, default=20, help="consecutive controller misses before safe mode (0: never)"
    )
    p.add_argument(
        "--recover-after", type=int, default=100, help="consecutive on-time torques that end safe mode (0: never)"
    )
    p.add_argument(
        "--torque-timeout",
        type=float,
        help="realtime: safe mode when no torque came for this long, however the ticks were labelled, s "
        "(default: as long as --safe-after ticks take; 0: never)",
    )
    p.add_argument("--safe-damping", type=float, default=5.0, help="safe-mode braking gain, N·m·s/rad")
    p.add_argument("--peer-timeout", type=float, default=10.0, help="wait for Start, and in lockstep for a torque, s")
    for name, default, unit in (("m1", 1.0, "kg"), ("m2", 1.0, "kg"), ("l1", 1.0, "m"), ("l2", 1.0, "m")):
        p.add_argument(f"--{name}", type=float, default=default, help=f"{unit}")
    p.add_argument("--g", type=float, default=9.81, help="gravity, m/s²")
    p.add_argument("--torque-limit", type=pair, help="actuator saturation |τ| ≤ L1,L2 in N·m (default: none)")
    plant_class.add_options(p)
    p.add_argument("--fault", action="append", default=[], help=f"test fault KIND:K, KIND one of {', '.join(Faults.KINDS)}")
    p.add_argument(
        "--late-by-us",
        type=float,
        default=0.0,
        help="test fault: publish every realtime state this many µs after waking",
    )
    args = p.parse_args(argv)
    for name in ("m1", "m2", "l1", "l2"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            raise BadInput(f"--{name} {value} must be greater than zero")
    if not (math.isfinite(args.g) and args.g >= 0):
        raise BadInput(f"--g {args.g} must be a finite number ≥ 0")
    if not (math.isfinite(args.rate) and 0.1 <= args.rate <= 1e6):
        raise BadInput(f"--rate {args.rate} Hz must be between 0.1 Hz and 1 MHz")
    if not (math.isfinite(args.peer_timeout) and 0 < args.peer_timeout <= 86400):
        raise BadInput(f"--peer-timeout {args.peer_timeout} s must be between 0 and 86400 s")
    for name in ("safe_after", "recover_after"):
        if getattr(args, name) < 0:
            raise BadInput(f"--{name.replace('_', '-')} {getattr(args, name)} must be ≥ 0 (0: never)")
    if not (math.isfinite(args.safe_damping) and args.safe_damping >= 0):
        raise BadInput(f"--safe-damping {args.safe_damping:g} N·m·s/rad must be a finite number ≥ 0")
    plant_class.check_options(args)
    if args.torque_limit is not None and not all(limit > 0 for limit in args.torque_limit):
        a, b = args.torque_limit
        raise BadInput(f"--torque-limit {a:g},{b:g} must be two positive numbers of N·m")
    if args.theta0 is None:
        args.theta0 = SCENARIO_START[args.scenario]
    args.faults = Faults(args.fault)
    args.period_ns = round(1e9 / args.rate)
    args.deadline_ns = args.period_ns if args.deadline_us is None else round(args.deadline_us * 1e3)
    if not 0 < args.deadline_ns <= args.period_ns:
        raise BadInput(f"--deadline-us {args.deadline_us} must be positive and at most one period")
    if args.torque_timeout is None:
        args.torque_timeout_ns = args.safe_after * args.period_ns or None
    elif math.isfinite(args.torque_timeout) and 0 <= args.torque_timeout <= 86400:
        args.torque_timeout_ns = round(args.torque_timeout * 1e9) or None
    else:
        raise BadInput(f"--torque-timeout {args.torque_timeout:g} s must be between 0 (never) and 86400 s")
    late_by_ns = args.late_by_us * 1e3
    if not (math.isfinite(late_by_ns) and late_by_ns >= 0 and round(late_by_ns) < args.period_ns):
        raise BadInput(
            f"--late-by-us {args.late_by_us:g} must be at least 0 and shorter than the period "
            f"({args.period_ns / 1e3:g} µs)"
        )
    args.late_by_ns = round(late_by_ns)
    return args


def main(plant_class, argv=None):
    """Runs `plant_class` (a Plant subclass) as a plant process and exits with its status: 0 done (also after
    SIGINT/SIGTERM), 2 bad input, 3 a peer or contract failure, 5 a shared-memory transport failure."""
    process = plant_class.process or _script_name()
    try:
        args = parse_args(plant_class, sys.argv[1:] if argv is None else argv)
        status = plant_class(args).run()
    except ap.ContractError as e:
        ap.fail(process, e)
    except ap.IceoryxError as e:
        ap.fail(process, ap.ContractError(f"iceoryx2: {type(e).__name__}: {e}", code=5))
    except KeyboardInterrupt:
        status = 0
    sys.exit(status)
