"""The armrt plant contract (docs/protocol.md, protocol version 2) for Python processes.

Written from docs/protocol.md alone, not from the Rust sources: the payload layouts, type names,
service names, QoS settings, the hello/start/stop handshake and the tick's clock. armrt.plant builds its
Plant base class on it; a process that needs other ports (a monitor, a hardware bridge) can use it alone
and gets ports that the Rust controller and supervisor accept.
"""

import ctypes
import ctypes.util
import errno
import math
import signal
import sys
import time

import iceoryx2 as iox2

PROTOCOL_VERSION = 2

# Roles, modes, commands, flags and outcomes (docs/protocol.md, "Payloads").
ROLE_PLANT = 1
ROLE_CONTROLLER = 2
MODE_REALTIME = 0
MODE_LOCKSTEP = 1
CONTROL_START = 1
CONTROL_STOP = 2
CONTROL_SETPOINT = 3
CONTROL_GAINS = 4
# To the plant: a new controller took the place of one that left; a lockstep plant publishes its newest state again.
CONTROL_RESUME = 5
FLAG_LAST = 1
FLAG_SAFE_MODE = 2
# Tick report only: torque_receive_ns is when the torque arrived, and the deadline was judged by it.
FLAG_TORQUE_ARRIVAL = 4
OUTCOME_INITIAL = 0
OUTCOME_ON_TIME = 1
OUTCOME_LATE = 2
OUTCOME_MISSING = 3
OUTCOME_PLANT_LATE = 4

# QoS every publish-subscribe service is opened with (docs/protocol.md, "Services"): the same as
# armrt::protocol::topic_qos, (max subscribers, subscriber max buffer size) per topic.
LOGGER_BUFFER = 4096
PEER_BUFFER = 16
# Every setpoint and gain change a controller can hold (64 each), plus Start and Stop.
MAX_SETPOINTS = 64
CONTROL_BUFFER = 2 * MAX_SETPOINTS + 8
# Lockstep: state k waits until the supervisor has logged tick k − this (half its queue).
LOCKSTEP_LOGGER_LEAD = LOGGER_BUFFER // 2
TOPIC_QOS = {
    "state": (3, LOGGER_BUFFER),
    "torque": (3, LOGGER_BUFFER),
    "tick": (2, LOGGER_BUFFER),
    "controller-stats": (2, LOGGER_BUFFER),
    "control": (3, CONTROL_BUFFER),
    "logged": (2, 1),
}
OTHER_TOPIC_QOS = (2, 64)
MAX_PUBLISHERS = 2
MAX_NODES = 8
MAX_BORROWED = 4
MAX_LOANED = 2

F64x2 = ctypes.c_double * 2
PEER_INFO_TEXT = 248


class StateSample(ctypes.Structure):
    """The plant's state x_k (88 bytes)."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("nominal_ns", ctypes.c_uint64),
        ("sim_time", ctypes.c_double),
        ("theta", F64x2),
        ("omega", F64x2),
        ("tau_applied", F64x2),
        ("flags", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "armrt.StateSample.v1"


class TorqueSample(ctypes.Structure):
    """The controller's answer to one state (96 bytes)."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("state_stamp_ns", ctypes.c_uint64),
        ("receive_ns", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("tau", F64x2),
        ("v", F64x2),
        ("theta_d", F64x2),
        ("count", ctypes.c_uint64),
        ("states_skipped", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name():
        return "armrt.TorqueSample.v1"


class TickReport(ctypes.Structure):
    """The plant's timing report of tick k (80 bytes)."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("nominal_ns", ctypes.c_uint64),
        ("wake_ns", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("torque_stamp_ns", ctypes.c_uint64),
        ("prev_state_stamp_ns", ctypes.c_uint64),
        ("tau_applied", F64x2),
        ("outcome", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("torque_receive_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name():
        return "armrt.TickReport.v2"


class ControlCommand(ctypes.Structure):
    """Supervisor to peers (72 bytes)."""

    _fields_ = [
        ("kind", ctypes.c_uint32),
        ("start_delay_us", ctypes.c_uint32),
        ("ticks", ctypes.c_uint64),
        ("theta_d", F64x2),
        ("apply_at_seq", ctypes.c_uint64),
        ("start_at_ns", ctypes.c_uint64),
        ("gains", ctypes.c_double * 3),
    ]

    @staticmethod
    def type_name():
        return "armrt.Control.v2"


class LoggerProgress(ctypes.Structure):
    """Supervisor to plant, lockstep only: ticks 0 … n−1 are in the log (8 bytes)."""

    _fields_ = [("ticks_logged", ctypes.c_uint64)]

    @staticmethod
    def type_name():
        return "armrt.LoggerProgress.v1"


class Hello(ctypes.Structure):
    """Peer to supervisor, repeated until Start (32 bytes)."""

    _fields_ = [
        ("role", ctypes.c_uint32),
        ("protocol_version", ctypes.c_uint32),
        ("pid", ctypes.c_uint32),
        ("mode", ctypes.c_uint32),
        ("period_ns", ctypes.c_uint64),
        ("deadline_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name():
        return "armrt.Hello.v1"


class PeerInfo(ctypes.Structure):
    """Peer to supervisor with each hello: one line saying what this peer is, and (plant) the arm's
    (l1, l2, m1, m2) for the 3D view (296 bytes)."""

    _fields_ = [
        ("role", ctypes.c_uint32),
        ("len", ctypes.c_uint32),
        ("capabilities", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("arm", ctypes.c_double * 4),
        ("text", ctypes.c_uint8 * PEER_INFO_TEXT),
    ]

    @staticmethod
    def type_name():
        return "armrt.PeerInfo.v2"

    @classmethod
    def describe(cls, role, text, arm=None):
        data = text.encode("utf-8")[:PEER_INFO_TEXT]
        while data:
            try:
                data.decode("utf-8")
                break
            except UnicodeDecodeError:
                data = data[:-1]
        info = cls(role=role, len=len(data))
        if arm is not None:
            info.arm = (ctypes.c_double * 4)(*arm)
        ctypes.memmove(info.text, data, len(data))
        return info


# Every error class of the iceoryx2 bindings, so a caller can turn any of them into one line.
IceoryxError = tuple(
    cls for cls in vars(iox2).values() if isinstance(cls, type) and issubclass(cls, Exception)
)


class ContractError(Exception):
    """The process cannot take part in the run; the message says why (exit status in .code)."""

    def __init__(self, message, code=3):
        super().__init__(message)
        self.code = code


def service_name(run, topic):
    return f"armrt/{run}/{topic}"


def _describe_type(cls):
    name = cls.type_name() if hasattr(cls, "type_name") else cls.__name__
    return f"{name!r} ({ctypes.sizeof(cls)} bytes, alignment {ctypes.alignment(cls)})"


def node(role, run):
    """The process's iceoryx2 node, named armrt-<role>-<run> (the supervisor watches it by that name)."""
    iox2.set_log_level(iox2.LogLevel.Error)
    return (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(f"armrt-{role}-{run}"))
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )


def open_topic(node_, run, topic, payload):
    """Opens (or creates) a publish-subscribe service with the protocol's QoS and payload type."""
    name = service_name(run, topic)
    max_subscribers, max_buffer = TOPIC_QOS.get(topic, OTHER_TOPIC_QOS)
    try:
        return (
            node_.service_builder(iox2.ServiceName.new(name))
            .publish_subscribe(payload)
            .enable_safe_overflow(True)
            .history_size(0)
            .subscriber_max_buffer_size(max_buffer)
            .subscriber_max_borrowed_samples(MAX_BORROWED)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(max_subscribers)
            .max_nodes(MAX_NODES)
            .open_or_create()
        )
    except iox2.PublishSubscribeOpenOrCreateError as e:
        detail = str(e) or repr(e)
        if "IncompatibleTypes" in detail:
            raise ContractError(
                f"iceoryx2 refused service {name!r}: it exists with another payload type than this "
                f"process's {payload.__name__} = {_describe_type(payload)} (IncompatibleTypes). "
                f"docs/protocol.md gives the type name, size and alignment of every payload of protocol "
                f"version {PROTOCOL_VERSION}; the existing service was created by a peer that uses them"
            ) from e
        raise ContractError(f"cannot open service {name!r}: {detail}", code=5) from e


def publisher(node_, run, topic, payload):
    return open_topic(node_, run, topic, payload).publisher_builder().max_loaned_samples(MAX_LOANED).create()


def subscriber(node_, run, topic, payload, buffer=16):
    return open_topic(node_, run, topic, payload).subscriber_builder().buffer_size(buffer).create()


def _open_event(node_, run, topic):
    name = service_name(run, topic)
    try:
        return (
            node_.service_builder(iox2.ServiceName.new(name))
            .event()
            .max_notifiers(4)
            .max_listeners(4)
            .max_nodes(MAX_NODES)
            .open_or_create()
        )
    except iox2.EventOpenOrCreateError as e:
        raise ContractError(f"cannot open event service {name!r}: {e!r}", code=5) from e


def notifier(node_, run, topic):
    return _open_event(node_, run, topic).notifier_builder().create()


def listener(node_, run, topic):
    return _open_event(node_, run, topic).listener_builder().create()


def receive_all(sub, payload):
    """Every queued sample of `sub`, copied out of shared memory (the loan is returned at once)."""
    out = []
    while True:
        sample = sub.receive()
        if sample is None:
            return out
        out.append(payload.from_buffer_copy(sample.payload().contents))
        sample.delete()


def monotonic_ns():
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1


# The longest single clock_nanosleep of sleep_until_ns with a stop flag: how late at worst a signal ends it.
_SLEEP_SLICE_NS = 50_000_000


def sleep_until_ns(t_ns, stop=None):
    """Absolute sleep on CLOCK_MONOTONIC (clock_nanosleep with TIMER_ABSTIME): no drift. With a StopFlag,
    SIGINT/SIGTERM end it early (a plant sleeping to a tick seconds ahead is not deaf to signals): the sleep
    is cut into absolute slices of at most 50 ms, the last one ending at t_ns, and looks at the flag between
    them (a signal may be delivered to another thread, or just before the call, and not interrupt it).
    Returns True if it slept until t_ns, False if the flag was raised first."""
    while True:
        if stop is not None and stop.raised:
            return False
        until = t_ns if stop is None else min(t_ns, monotonic_ns() + _SLEEP_SLICE_NS)
        ts = _Timespec(until // 1_000_000_000, until % 1_000_000_000)
        rc = _libc.clock_nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None)
        if rc != errno.EINTR and (until == t_ns or rc != 0):
            return True


class StopFlag:
    """SIGINT/SIGTERM only set a flag that the loops poll (docs/protocol.md, "Start and stop" 5)."""

    def __init__(self):
        self.raised = False
        signal.signal(signal.SIGINT, self._set)
        signal.signal(signal.SIGTERM, self._set)

    def _set(self, *_):
        self.raised = True


# How far ahead a Start may schedule tick 0: armrt's supervisor uses a few hundred ms.
MAX_START_LEAD_NS = 10_000_000_000
# The stamps' type, u64: the last tick's time must fit in it.
U64_MAX = 2**64 - 1
# How long a process waits for Stop after a SIGINT/SIGTERM ("Start and stop" 5).
SIGNAL_LINGER_S = 1.0


def check_start(ticks, start_at_ns, now_ns):
    """Refuses (ContractError, exit status 3) a Start the contract forbids, whoever sent it (docs/protocol.md,
    "Start and stop"): 0 ticks, or tick 0 more than 10 s ahead (a plant would sleep until then)."""
    if ticks == 0:
        raise ContractError("the supervisor's Start asks for 0 ticks")
    if start_at_ns > now_ns + MAX_START_LEAD_NS:
        raise ContractError(
            f"the supervisor's Start schedules tick 0 {(start_at_ns - now_ns) / 1e9:.1f} s ahead "
            f"(at most {MAX_START_LEAD_NS // 1_000_000_000} s)"
        )


def check_horizon(ticks, start_at_ns, period_ns):
    """Refuses (ContractError, exit status 3) a Start whose last tick's time t_0 + k·T (t_0 a period from now
    at the latest) would not fit in the u64 stamps of the payloads."""
    if (ticks + 1) * period_ns + max(start_at_ns, monotonic_ns()) > U64_MAX:
        raise ContractError(f"the supervisor's Start asks for {ticks} ticks: their times overflow the clock")


def await_start(ports, hello, info, stop, timeout_s):
    """Says hello (description first) every 20 ms until Start; returns (ticks, start_at_ns) or None."""
    began = time.monotonic()
    last_hello = None
    while True:
        if stop.raised:
            return None
        if last_hello is None or time.monotonic() - last_hello >= 0.020:
            ports.info.send_copy(info)
            ports.hello.send_copy(hello)
            last_hello = time.monotonic()
        for cmd in receive_all(ports.control, ControlCommand):
            if cmd.kind == CONTROL_START:
                now = monotonic_ns()
                start_at_ns = cmd.start_at_ns
                if start_at_ns == 0:
                    # A supervisor on another host: its clock means nothing here.
                    start_at_ns = now + cmd.start_delay_us * 1000
                check_start(cmd.ticks, start_at_ns, now)
                return cmd.ticks, start_at_ns
            if cmd.kind == CONTROL_STOP:
                return None
        if time.monotonic() - began > timeout_s:
            raise ContractError(
                f"no supervisor started the run within {timeout_s:.1f} s "
                "(is armrt-supervisor running with the same --run?)"
            )
        time.sleep(0.002)


def await_stop(control, timeout_s, stop=None):
    """Waits (bounded) for the supervisor's Stop so the logger can read the last samples. With a StopFlag, a
    SIGINT/SIGTERM during the wait shortens what is left of it to at most SIGNAL_LINGER_S."""
    end = time.monotonic() + timeout_s
    signalled = False
    while time.monotonic() < end:
        if any(cmd.kind == CONTROL_STOP for cmd in receive_all(control, ControlCommand)):
            return True
        if stop is not None and stop.raised and not signalled:
            signalled = True
            end = min(end, time.monotonic() + SIGNAL_LINGER_S)
        time.sleep(0.005)
    return False


def stop_requested(control, stop):
    """A signal or the supervisor's Stop ends the run between ticks."""
    if stop.raised:
        return True
    return any(cmd.kind == CONTROL_STOP for cmd in receive_all(control, ControlCommand))


def named_constants():
    """{name: value} of every role, mode, command kind (and CONTROL_BUFFER), flag and outcome above, for
    tests/protocol.rs to compare by name with src/protocol/mod.rs: a renamed or renumbered constant fails it."""
    prefixes = ("ROLE_", "MODE_", "CONTROL_", "FLAG_", "OUTCOME_")
    return {name: value for name, value in globals().items() if name.startswith(prefixes)}


def fail(process, error):
    """One line on stderr and the exit status; never a traceback for a contract or peer problem."""
    print(f"{process}: error: {error}", file=sys.stderr)
    sys.exit(getattr(error, "code", 3))


def is_finite_pair(values):
    return all(math.isfinite(v) for v in values)
