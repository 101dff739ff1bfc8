"""What every node shell shares: parameters into config dataclasses, counted throttled
rejections, the sim clock guard, the executor and the entry point (STYLE.md conventions 5, 7
and 12; DESIGN.md section 5).

The executor is rclpy's EventsExecutor for every node, in every process and in the tests
(issue 10: measured several times cheaper per message than the SingleThreadedExecutor, see
bench/pipeline.py). Its ``spin()`` does not return when a signal shuts the context down, and
``spin_until_future_complete`` without a timeout never returns: so it is only ever driven
with a timeout, in `spin_while`: by `spin_once` (one event, then the caller's condition), or,
where the condition can wait a few milliseconds (a node process's stop, a benchmark's end),
by ``spin_until_future_complete`` on a future nobody completes, for ``poll_s`` (every event
of that time handled without returning to Python: 5 to 10 % of a period's CPU, issue 10).
"""
from __future__ import annotations

import contextlib
import gc
import os
import signal
import sys
import threading
import time
from collections import Counter

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from tripod_common.errors import MessageError
from tripod_common.params import (
    LiveParameters,
    ParameterError,
    build_sections,
    defaults_as_parameters,
)
from tripod_common.stamps import ClockGuard
from tripod_msgs_py import topics
from tripod_msgs_py.sources import (
    UNKNOWN_NODE,
    SecondSimulator,
    SecondSource,
    node_fqn,
    second_sources,
)

WARN_THROTTLE_S = 2.0  # at most one warning per kind and node every 2 s
EXIT_SECOND_RUN = 3  # exit code of a simulator (and tripod-launch) meeting another run
DISCOVERY_POLL_S = 0.02  # the middleware's threads update the graph: poll it, no spin needed
NAMING_WAIT_S = 1.0  # an endpoint is discovered before the name of its node
# remap rule /clock:=clock: rclpy's absolute /clock into the node's namespace (topics docstring)
CLOCK_RULE = f"{topics.CLOCK}:={topics.CLOCK.lstrip('/')}"


def node_options(**kwargs) -> dict:
    """The Node keyword arguments of every node shell: ``kwargs`` (the caller's), under which
    `declare_config` can see every given parameter, and with `CLOCK_RULE` after the
    node's own arguments: rclpy's TimeSource then follows the clock of the node's namespace
    (issue 18), unless a rule of the user's for /clock comes first (rcl applies the first
    matching rule; `run` passes the process's ROS arguments as the node's own)."""
    cli_args = [*(kwargs.pop("cli_args", None) or []), "--ros-args", "-r", CLOCK_RULE]
    return {"automatically_declare_parameters_from_overrides": True, "cli_args": cli_args,
            **kwargs}


def contract_publisher(node: Node, topic: str):
    """The node's publisher of contract topic ``topic``: its message type, under the node's
    namespace (`topics.node_topic`), offering the contract's QoS with a writer's history
    (`qos.offered`)."""
    from tripod_msgs_py import qos
    return node.create_publisher(topics.topic_type(topic), topics.node_topic(topic),
                                 qos.offered(qos.TOPIC_QOS[topic]))


def declare_config(node: Node, sections: dict[str, type]) -> dict:
    """Build the node's config sections from the parameters it was started with, then declare
    the remaining defaults so that ``ros2 param list`` shows every parameter.

    The node must be created with `node_options()`. Raises ParameterError (unknown name,
    wrong type, broken rule).
    """
    built = build_sections(node.get_name(), sections, given_parameters(node))
    declare_defaults(node, defaults_as_parameters(sections))
    return built


def given_parameters(node: Node) -> dict:
    """{name: value} of every parameter the node has (flat, dotted names)."""
    return {name: p.value for name, p in node.get_parameters_by_prefix("").items()}


def declare_defaults(node: Node, defaults: dict) -> None:
    """Declare each parameter of ``defaults`` the node was not given, with its default."""
    for name, default in defaults.items():
        if not node.has_parameter(name):
            node.declare_parameter(name, default)


def accept_live_changes(node: Node, build, live, *, live_what: str) -> LiveParameters:
    """The node's `LiveParameters` over its parameters as they stand, answering every
    parameter change (``ros2 param set``, the SetParameters service, tripod-view's
    Foxglove parameters) with its verdict: refused with the reason (rclpy leaves the
    parameter as it was), or accepted, and built for the node to `LiveParameters.take` at
    its next period. Registered after the node declared its parameters (a declaration is
    no change)."""
    from rcl_interfaces.msg import SetParametersResult
    changes = LiveParameters(node.get_name(), given_parameters(node), build, live,
                             live_what=live_what)

    def on_set(parameters) -> SetParametersResult:
        reason = changes.propose({p.name: p.value for p in parameters})
        names = ", ".join(p.name for p in parameters)
        if reason:
            node.get_logger().warning(f"parameter change refused: {reason}",
                                      throttle_duration_sec=WARN_THROTTLE_S)
        else:
            node.get_logger().info(f"parameter {names} changed: in use from the next period",
                                   throttle_duration_sec=WARN_THROTTLE_S)
        return SetParametersResult(successful=not reason, reason=reason)

    node.add_on_set_parameters_callback(on_set)
    return changes


SPIN_TIMEOUT_S = 0.1  # every executor wait is bounded (the EventsExecutor's are not, otherwise)
NODE_POLL_S = 0.05   # a node process asks whether to stop this often (`run`)


def make_executor(context=None, *, message_info: bool = False):
    """The executor of every node and test: rclpy's EventsExecutor (module docstring).

    ``message_info``: for a node whose callbacks take the message info (the recorder reads
    the middleware's receive time from it), which the EventsExecutor of this rclpy cannot
    call ("null argument to internal routine"): a SingleThreadedExecutor. The recorder is off
    the control loop's path, so its executor costs the loop nothing."""
    if message_info:
        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


def spin_while(executor, keep_going, *, timeout_s: float = float("inf"),
               poll_s: float | None = None) -> bool:
    """Spin ``executor`` while ``keep_going()`` is true and its context is ok, at most
    ``timeout_s`` wall seconds; True if ``keep_going()`` turned false. ``keep_going`` is asked
    after every event, or, with ``poll_s``, every ``poll_s`` seconds (module docstring)."""
    deadline = time.monotonic() + timeout_s
    context = executor.context if hasattr(executor, "context") else None
    while keep_going():
        if context is not None and not context.ok():
            return False
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        if not poll_s:
            executor.spin_once(timeout_sec=min(SPIN_TIMEOUT_S, remaining))
        else:
            # a future of each chunk's own, never done: every call adds a done callback to
            # the future it is given, and one future kept for the whole spin grew by two
            # callbacks a chunk under the SingleThreadedExecutor (issue 25: the recorder grew
            # 7 kB/s in a soak)
            executor.spin_until_future_complete(Future(), timeout_sec=min(poll_s, remaining))
    return True


def steady_timer(node: Node, period_s: float, callback):
    """A timer on the steady (wall) clock: diagnostics keep coming while the simulation is
    paused and whatever the sim clock does (issue 11)."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


class Rejections:
    """Counts rejected inputs per reason and warns, throttled, naming topic and reason.

    The warning text is only formatted when the throttle lets a warning out: a flood of bad
    messages costs a counter increment each, not a formatted log line (issue 11)."""

    def __init__(self, node: Node):
        self._node = node
        self.counts: Counter[str] = Counter()
        self._next_warning_s = 0.0

    def reject(self, topic: str, exc: Exception) -> None:
        reason = exc.reason if isinstance(exc, MessageError) else type(exc).__name__
        key = f"{topic}:{reason}"
        self.counts[key] += 1
        now = time.monotonic()
        if now >= self._next_warning_s:
            self._next_warning_s = now + WARN_THROTTLE_S
            self._node.get_logger().warning(
                f"rejected a message on {topic} ({reason}): {exc} [{self.counts[key]} so "
                f"far, {self.total} in all]")

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_counters(self) -> dict[str, int]:
        return {f"rejected {k}": v for k, v in sorted(self.counts.items())}


class PublishCounts:
    """Messages published per topic by every publisher a node has made when this is built
    (its /rosout excepted), for /diagnostics (``published <topic>``, by the contract's name
    whatever the node's namespace, as a recording names it: bench/soak.py compares them). A
    count is one dict increment per message."""

    def __init__(self, node: Node):
        self.counts: Counter[str] = Counter()
        ns = node.get_namespace().rstrip("/")
        for pub in node.publishers:
            if pub.topic_name != "/rosout":
                name = pub.topic_name
                if ns and name.startswith(ns + "/"):
                    name = name[len(ns):]
                pub.publish = self._counted(pub.publish, name)

    def _counted(self, publish, topic: str):
        counts = self.counts

        def counted(msg) -> None:
            publish(msg)
            counts[topic] += 1
        return counted

    def as_counters(self) -> dict[str, int]:
        return {f"published {t}": n for t, n in sorted(self.counts.items())}


class MujocoReport:
    """MuJoCo's own warnings (tripod_description.mujoco_warnings: counted, never printed) for
    a node's /diagnostics, with a warning at most every WARN_THROTTLE_S when new ones came."""

    def __init__(self, node: Node):
        from tripod_description.mujoco_warnings import capture
        self._node = node
        self._warnings = capture()
        self._said = self._warnings.total
        self._next_warning_s = 0.0

    def counters(self) -> dict[str, int]:
        w, now = self._warnings, time.monotonic()
        if w.total > self._said and now >= self._next_warning_s:
            self._next_warning_s = now + WARN_THROTTLE_S
            self._node.get_logger().warning(
                f"MuJoCo warned {w.total - self._said} more times ({w.total} in all), last: "
                f"{w.last}")
            self._said = w.total
        return {"mujoco_warnings": w.total,
                **{f"mujoco_warnings {k}": v for k, v in sorted(w.counts.items())}}


def guard_sim_clock(node: Node, rejections: Rejections, *, max_jump_s: float,
                    on_clock=None, on_reset=None) -> ClockGuard:
    """Validate /clock before rclpy's TimeSource sees it (DESIGN.md section 8).

    With ``use_sim_time`` the TimeSource subscribes to /clock itself; a stamp with a negative
    ``sec`` or ``nanosec >= 1e9`` raises inside its callback and would end the node's spin,
    a clock from the far future would move the node's time there, and a valid clock from the
    past, published by anyone, would take the node's time back. Wrap that subscription's
    callback (and any other /clock subscription the node made before) so that every clock
    goes through one `ClockGuard`: what it refuses is counted (once) and never reaches the
    TimeSource. A clock going back is a reset only after the simulator announced a new run
    on /sim/run (subscribed here); then ``on_reset()`` runs, after the TimeSource took the
    clock. ``on_clock(t_s)`` runs after each clock taken (a node's watchdog). The wrapping is
    redone after every parameter change, so a /clock subscription that ``use_sim_time``
    switched on at run time is guarded too.
    """
    from sensor_msgs.msg import TimeReference

    from tripod_msgs_py import qos
    from tripod_msgs_py.conversions import clock_from_msg, run_start_from_msg
    from tripod_msgs_py.topics import CLOCK, SIM_RUN

    guard = ClockGuard(max_jump_s)

    def on_run(msg) -> None:
        try:
            guard.announce(run_start_from_msg(msg))
        except MessageError as exc:
            rejections.reject(SIM_RUN, exc)

    node.create_subscription(TimeReference, topics.node_topic(SIM_RUN), on_run, qos.RUN_QOS)

    def guarded(inner):
        def callback(msg) -> None:
            try:
                t_s = clock_from_msg(msg)
                reset = guard.take(t_s, time.monotonic())
            except MessageError as exc:
                return rejections.reject(CLOCK, exc)
            inner(msg)
            if reset and on_reset is not None:
                on_reset()
            if on_clock is not None:
                on_clock(t_s)
        callback.tripod_guarded = True
        return callback

    clock = node.resolve_topic_name(CLOCK)  # the TimeSource's: under the node's namespace

    def wrap(*_) -> None:
        for sub in node.subscriptions:
            if sub.topic_name == clock and not getattr(sub.callback, "tripod_guarded", False):
                sub.callback = guarded(sub.callback)

    wrap()
    node.add_post_set_parameters_callback(wrap)
    return guard


def publisher_names(node: Node, resolved: str) -> list[str]:
    """Fully qualified names of the nodes with a publisher on ``resolved`` (one per endpoint)."""
    return sorted(node_fqn(i.node_name, i.node_namespace)
                  for i in node.get_publishers_info_by_topic(resolved))


def observe_publishers(node: Node, inputs) -> dict[str, tuple[str, list[str]]]:
    """{contract topic: (name as ``node`` resolves it, `publisher_names`)} of ``inputs``."""
    resolved = {t: node.resolve_topic_name(topics.node_topic(t)) for t in inputs}
    return {t: (r, publisher_names(node, r)) for t, r in resolved.items()}


def wait_for_graph(look, timeout_s: float):
    """What ``look()`` (a query of the ROS graph) finds, as soon as it finds something, or its
    empty answer after ``timeout_s`` wall seconds of discovery (asked at least once)."""
    deadline = time.monotonic() + timeout_s
    while True:
        found = look()
        if found or time.monotonic() >= deadline:
            return found
        time.sleep(DISCOVERY_POLL_S)


def wait_for_publishers(node: Node, name: str, timeout_s: float) -> list[str]:
    """`publisher_names` of topic ``name`` (as ``node`` resolves it) as soon as there is one
    (named within NAMING_WAIT_S, if the graph names them by then), or [] after ``timeout_s``
    of discovery without any."""
    resolved = node.resolve_topic_name(name)
    names = wait_for_graph(lambda: publisher_names(node, resolved), timeout_s)
    if UNKNOWN_NODE in names:
        named = wait_for_graph(lambda: [n for n in [publisher_names(node, resolved)]
                                        if UNKNOWN_NODE not in n], NAMING_WAIT_S)
        names = named[0] if named else names
    return names


def refuse_second_simulator(node: Node, wait_s: float) -> None:
    """Raise `SecondSimulator` if another node publishes the clock ``node`` would publish,
    waiting up to ``wait_s`` for discovery. Called before the node creates any endpoint, so
    that a refused simulator never reaches the running one's nodes."""
    clock = node.resolve_topic_name(topics.node_topic(topics.CLOCK))
    names = wait_for_publishers(node, clock, wait_s)
    if names:
        raise SecondSimulator(clock, names)


class SourceCheck:
    """Each input of a node comes from one source (issue 18): `check` counts the publishers of
    every input on the graph; more than one is a second run in the namespace, counted
    (``source_conflicts``), named (``source_conflict``, the latest) and logged as an error
    (throttled). A node calls it with its /diagnostics; tripod-launch stops the run on it."""

    def __init__(self, node: Node, inputs):
        self._node = node
        self._inputs = tuple(inputs)
        self._counts = {t: 0 for t in self._inputs}
        self.conflicts = 0
        self.last = ""
        self.found: list[SecondSource] = []

    def check(self) -> list[SecondSource]:
        observed = observe_publishers(self._node, self._inputs)
        self._counts = {t: len(names) for t, (_, names) in observed.items()}
        self.found = second_sources(observed)
        if self.found:
            self.conflicts += 1
            self.last = "; ".join(str(f) for f in self.found)
            self._node.get_logger().error(f"{self.last}: two runs share this namespace",
                                          throttle_duration_sec=WARN_THROTTLE_S)
        return self.found

    def as_counters(self) -> dict[str, int | str]:
        return {**{f"publishers {t}": n for t, n in self._counts.items()},
                "source_conflicts": self.conflicts, "source_conflict": self.last}


def _ros_arguments(argv) -> list[str]:
    """The ROS part of a command line: everything from its first ``--ros-args`` on."""
    argv = list(argv)
    return argv[argv.index("--ros-args"):] if "--ros-args" in argv else []


_STOP = threading.Event()  # set by SIGINT or SIGTERM: `run` stops between two spins


def _stop(signum, frame) -> None:
    _STOP.set()


def _init(args) -> bool:
    """rclpy.init; False (with the reason on stderr) when rcl refuses the command line, for
    example a ``--params-file`` that does not exist or is not valid YAML.

    rclpy's own signal handlers would shut the context down at once, while a callback may
    still be publishing (it then fails on an invalid context, loudly); instead SIGINT and
    SIGTERM set a flag that `run` reads between two bounded spins, and it stops the node in
    order (an exception raised from the handler would surface inside whatever callback was
    running, and the EventsExecutor would report that callback as failed)."""
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as exc:
        text = str(exc).replace("failed to initialize rcl: ", "")
        print(f"[ERROR] cannot start: {text.split(', at ')[0]}", file=sys.stderr, flush=True)
        return False
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    return True


PARENT_ENV = "TRIPOD_LAUNCHER_PID"  # set by tripod-launch for the node processes it starts


def _stop_with_launcher() -> None:
    """Started by tripod-launch: ask the kernel for SIGTERM when the launcher dies (even by
    SIGKILL), so that no node outlives its run (Linux prctl PR_SET_PDEATHSIG); if the
    launcher is already gone, stop at once."""
    pid = os.environ.get(PARENT_ENV)
    if not pid or not sys.platform.startswith("linux"):
        return
    import ctypes
    PR_SET_PDEATHSIG = 1
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        return
    if str(os.getppid()) != pid:
        _STOP.set()


def freeze_start_up_objects() -> None:
    """Everything built so far (modules, the model, the nodes: about 125 000 objects) out of
    the garbage collector's reach: a full collection over them paused a node 30 to 60 ms,
    15 to 30 control periods, whenever it came (issue 10: the free run's late tail)."""
    gc.collect()
    gc.freeze()


RT_PRIORITY_ENV = "TRIPOD_RT_PRIORITY"  # SCHED_FIFO priority of a node process (0: none)


def realtime_priority_from_env(environ=None) -> int:
    """The priority $TRIPOD_RT_PRIORITY asks for (0 when unset or empty); ValueError, naming
    the variable, for anything but an integer in 0..max of SCHED_FIFO (99 on Linux)."""
    text = (os.environ if environ is None else environ).get(RT_PRIORITY_ENV, "").strip()
    if not text:
        return 0
    top = os.sched_get_priority_max(os.SCHED_FIFO) if hasattr(os, "SCHED_FIFO") else 0
    try:
        priority = int(text)
    except ValueError:
        priority = -1
    if not 0 <= priority <= top:
        raise ValueError(f"${RT_PRIORITY_ENV}={text!r}: expected an integer in 0..{top} "
                         "(a SCHED_FIFO priority; 0: normal scheduling)")
    return priority


def realtime_scheduling(priority: int) -> str:
    """Put every thread of this process (the executor's, the middleware's) under SCHED_FIFO
    at ``priority``; threads made later inherit it from their creator. Returns "" on
    success, else why not (no permission: needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of at
    least ``priority``; not Linux). Issue 10: on a 2-core machine the free run's late periods
    were the chain's threads waiting behind other processes (a thread at normal priority
    is preempted: the controller's callback took 2.5 times its CPU time at the 90th
    percentile); a real-time process of the loop runs when its message is there, as a
    ros2_control node's control thread does (its ``thread_priority``)."""
    if not (hasattr(os, "sched_setscheduler") and os.path.isdir("/proc/self/task")):
        return "real-time scheduling needs Linux"
    done = 0
    for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            done += 1
        except ProcessLookupError:  # a thread that ended meanwhile
            continue
        except PermissionError as exc:
            for t in os.listdir("/proc/self/task") if done else ():  # all or none
                with contextlib.suppress(OSError):
                    os.sched_setscheduler(int(t), os.SCHED_OTHER, os.sched_param(0))
            return f"not permitted ({exc.strerror}: needs root, CAP_SYS_NICE or RLIMIT_RTPRIO)"
    return ""


def _apply_realtime_priority(node) -> None:
    priority = realtime_priority_from_env()  # (checked before the node was built)
    if priority:
        why = realtime_scheduling(priority)
        if why:
            node.get_logger().warning(f"SCHED_FIFO priority {priority} asked for by "
                                      f"${RT_PRIORITY_ENV}: {why}; running at normal priority")
        else:
            node.get_logger().info(f"running under SCHED_FIFO priority {priority}")


def run(node_class, args=None) -> int:
    """Entry point of every node executable: init, build, spin until Ctrl-C or shutdown.

    Returns 0 on a clean stop, 2 when the node refused its parameters or rcl its command line
    (the message names the parameter or the file), 3 when the simulator refused to start beside
    another one (`EXIT_SECOND_RUN`), 1 when the node failed while running or set a
    non-zero ``exit_code`` (the simulator after a divergence).
    """
    try:
        realtime_priority_from_env()
    except ValueError as exc:
        print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
        return 2
    if not _init(args):
        return 2
    _stop_with_launcher()
    try:
        node = node_class(cli_args=_ros_arguments(sys.argv if args is None else args))
    except ParameterError as exc:
        print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    except SecondSimulator as exc:
        print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return EXIT_SECOND_RUN
    code = 0
    freeze_start_up_objects()
    executor = make_executor(message_info=getattr(node, "NEEDS_MESSAGE_INFO", False))
    executor.add_node(node)
    _apply_realtime_priority(node)  # every thread exists by now
    try:
        spin_while(executor, lambda: not _STOP.is_set() and not getattr(node, "exit_code", 0),
                   poll_s=NODE_POLL_S)
        drained = getattr(node, "drained", None)
        if drained is not None and _STOP.is_set() and node.context.ok():
            # asked to stop: a node that keeps what it receives (the recorder) first takes
            # what is still queued for it, bounded (its writers have stopped before it)
            spin_while(executor, lambda: not drained(), timeout_s=node.DRAIN_MAX_S,
                       poll_s=NODE_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # a failing node must exit non-zero, with the cause
        if node.context.ok():
            node.get_logger().fatal(f"{type(exc).__name__}: {exc}")
            code = 1
        # else: a signal shut the context down while the executor waited; a clean stop
    code = max(code, getattr(node, "exit_code", 0))
    executor.remove_node(node)
    node.destroy_node()
    rclpy.try_shutdown()
    return code
