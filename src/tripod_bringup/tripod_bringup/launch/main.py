"""`tripod-launch`: our stand-in for a ROS 2 launch file (there is no ros2 launch on PyPI).

Starts sim_node, estimator_node and controller_node (and recorder_node with ``--record``) as
separate processes with the parameter files installed with tripod_bringup (the repository's
``config/``; see `default_config_dir`), or all in one process with
``--in-process``; shows progress (sim time, real-time factor); stops every node cleanly at
``--duration`` sim seconds or on Ctrl-C, and exits non-zero if any node failed.

It never touches ROS_DOMAIN_ID or ROS_AUTOMATIC_DISCOVERY_RANGE: the nodes inherit yours.

A free run paced at a real-time factor runs the simulator, estimator and controller processes
under SCHED_FIFO (``--rt-priority``, default 10 there; $TRIPOD_RT_PRIORITY tells each node,
`tripod_runtime.realtime.realtime_scheduling`), as a ros2_control node runs its control thread: on a
machine shared with other work, a loop at normal priority waits behind it (issue 10); the
recorder runs below them (`recorder_priority`). Where that is not permitted each node says so
once and runs at normal priority.

Before it starts any process it checks every parameter file it will pass (issue 25): YAML
syntax, then each node's own rules, built by the node's config dataclasses and
`params.build_sections` as the node itself would; a file that breaks one stops it with one
line naming the file, the line or key and the rule (exit 2). With ``--respawn`` it restarts the
estimator or the controller when its process dies (counted, and said at the end); the
simulator and the recorder are never restarted: their end stops the run (exit 1, naming them).

Runs are isolated by namespace (issue 18): every node of a run gets ``-r __ns:=NS``, NS being
``--namespace``, else $TRIPOD_NAMESPACE, else a fresh one of the run's own (`run_namespace`),
so that two runs started at once on one machine never see each other. In a namespace that
was chosen (and so may be shared), it first looks for another run (a simulator's clock,
another launcher) for ``--discovery-wait`` seconds and refuses to start beside one; while
running, it stops the run as soon as a node reports a second source on /diagnostics (exit 3,
one line naming it).
"""
from __future__ import annotations

import argparse
import contextlib
import itertools
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from tripod_common.params import ParameterError, build_sections, read_params
from tripod_controller.laws import CONTROLLERS
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_runtime.graph import (
    EXIT_SECOND_RUN,
    observe_publishers,
    wait_for_graph,
    wait_for_publishers,
)
from tripod_runtime.parameters import node_options
from tripod_runtime.process import PARENT_ENV, freeze_start_up_objects
from tripod_runtime.realtime import RT_PRIORITY_ENV, realtime_priority_from_env
from tripod_runtime.sources import (
    UNKNOWN_NODE,
    GraphConfig,
    SecondSimulator,
    node_fqn,
    second_sources,
)
from tripod_runtime.spinning import make_executor, spin_while
from tripod_runtime.version import add_version_argument
from tripod_scenario.scenario import ScenarioConfig, load_scenario

NODES = {  # node name -> module with main()
    "sim_node": "tripod_sim.sim_node",
    "estimator_node": "tripod_estimator.estimator_node",
    "controller_node": "tripod_controller.controller_node",
    "recorder_node": "tripod_bringup.recording.recorder_node",
}
LOOP_NODES = ("sim_node", "estimator_node", "controller_node")
RESPAWNABLE = ("estimator_node", "controller_node")  # never the simulator or the recorder
RESPAWN_LIMIT = 10  # restarts of one node in a run; a node that keeps dying stops the run
# after a restart, the graph may show the killed process's endpoints beside the new ones until
# the middleware's lease on the dead participant runs out (Fast DDS: 20 s)
GHOST_S = 30.0
EXIT_FAILED, EXIT_BAD_PARAMETERS, EXIT_INTERRUPTED = 1, 2, 130
DEFAULT_RT_PRIORITY = 10  # above every normal process, below the kernel's threaded IRQs (50)
RECORDER_PRIORITY_BELOW = 5  # the recorder's SCHED_FIFO priority: the loop's less this
RUN_INFO_SCENARIO_KEYS = ("shock_start_s", "shock_end_s", "load_start_s", "square_side_m")
# the plant's world (issue 28), recorded off its defaults only: the pictures draw the ground
RUN_INFO_TERRAIN_KEYS = ("terrain_heights_m", "slope_deg", "slope_axis_deg", "foot_friction",
                         "payload_mass_kg", "payload_attach_s", "payload_release_s")
# the scenario keys every loop node's start configuration comes from (issue 28,
# `tripod_scenario.terrain.start_configuration`): a --set of one for one node is given to all
# three, so that the estimator and the controller start where the simulator puts the robot
START_CONFIGURATION_KEYS = tuple(f"scenario.{k}" for k in (
    "terrain_heights_m", "slope_deg", "slope_axis_deg"))
LOOP_NODES = ("sim_node", "estimator_node", "controller_node")
STOP_GRACE_S = 10.0     # after SIGTERM, wait this long before SIGKILL
PROGRESS_PERIOD_S = 1.0
IN_PROCESS_POLL_S = 0.01  # --in-process: the run's end and failures are checked this often
BAR_WIDTH = 30
RECORDER_WAIT_S = 15.0  # discovery takes 0.1 to 3.4 s here
NAMESPACE_ENV = "TRIPOD_NAMESPACE"
# what the launcher itself looks at when a run ends: one producer each (topics.PRODUCERS)
WATCHED = (topics.CLOCK, topics.JOINT_STATES, topics.ESTIMATOR_STATE,
           topics.CONTROLLER_EFFORT_COMMANDS)
_runs = itertools.count(1)  # fresh namespaces of this process: one per run


def namespace_argument(text: str) -> str:
    """A namespace given by the user: "run1" or "/run1" -> "/run1", "/" the root namespace;
    ValueError with rclpy's reason for a name ROS does not accept."""
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace
    ns = text if text.startswith("/") else "/" + text
    try:
        validate_namespace(ns)
    except InvalidNamespaceException as exc:
        raise ValueError(f"namespace {text!r}: {str(exc).splitlines()[0]}") from None
    return ns


def run_namespace(option: str | None, environ, fresh) -> tuple[str, bool]:
    """(namespace, chosen) of a run: ``--namespace`` if given, else $TRIPOD_NAMESPACE if set
    (chosen: another run may be there on purpose), else ``fresh()``, a namespace of the run's
    own (not chosen). ValueError for a name ROS does not accept."""
    if option is not None:
        return namespace_argument(option), True
    if environ.get(NAMESPACE_ENV):
        return namespace_argument(environ[NAMESPACE_ENV]), True
    return fresh(), False


def fresh_namespace() -> str:
    """/tripod_<pid>_<n>: unique among the runs on this machine while this process lives."""
    return f"/tripod_{os.getpid()}_{next(_runs)}"


def default_config_dir() -> Path:
    """The parameter files: $TRIPOD_CONFIG_DIR, else those installed with this very code, as
    package data of tripod_bringup (pip install, wheel, source checkout: the repository's
    ``config/`` links there), else in share/tripod_bringup/config (a colcon install, found
    through ament_index). ``--config-dir`` overrides all of them."""
    if os.environ.get("TRIPOD_CONFIG_DIR"):
        return Path(os.environ["TRIPOD_CONFIG_DIR"])
    # ROS takes params files by path, so only a directory on disk will do (not a zip)
    data = Path(str(resources.files("tripod_bringup") / "config"))
    if data.is_dir():
        return data
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory("tripod_bringup")) / "config"
        if share.is_dir():
            return share
    except (ImportError, LookupError, OSError):  # no ament index (AMENT_PREFIX_PATH unset)
        pass
    return data  # missing: check_config_dir names the file


def check_config_dir(cfg: Path, controllers, prog: str) -> None:
    """Exit with one line naming the first parameter file a run with ``controllers`` lacks."""
    for f in ("scenario.yaml", "noise.yaml", "estimator.yaml", *(f"{c}.yaml" for c in controllers)):
        if not (cfg / f).is_file():
            raise SystemExit(f"{prog}: parameter file {cfg / f} does not exist "
                             "(--config-dir or TRIPOD_CONFIG_DIR)")


def check_node_keys(path: Path, node: str, namespace: str | None) -> None:
    """ValueError when the params file ``path`` gives ``node`` its parameters under its bare
    name in a run with a namespace: rcl applies a ``NAME:`` section only in the root namespace,
    so they would be lost without a word (issue 18)."""
    if namespace in (None, "/"):
        return
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError):
        return  # the node names a missing or broken file itself
    for key in (node, f"/{node}"):
        if isinstance(doc, dict) and key in doc:
            raise ValueError(f"{path}: '{key}:' gives {node} its parameters in the root "
                             f"namespace only, and this run's is {namespace}: key them "
                             f"'/**/{node}:' (any namespace)")


@dataclass
class LaunchPlan:
    """Each node's ROS arguments (``--ros-args ...``) and the environment variables it gets
    besides the launcher's own, built from the command line; ``files`` the parameter files
    each is given, in order, the last of them the launcher's own (``own``)."""

    args: dict[str, list[str]] = field(default_factory=dict)
    env: dict[str, dict[str, str]] = field(default_factory=dict)
    files: dict[str, list[Path]] = field(default_factory=dict)
    own: dict[str, Path] = field(default_factory=dict)


def recorder_priority(loop_priority: int) -> int:
    """The recorder's SCHED_FIFO priority beside a real-time loop: below it (the loop first),
    above every normal process. At normal priority it fell behind the real-time loop and lost
    13 % of a 1x free run's messages on this 2-core machine; here it lost none. Issue 24,
    free runs at 1x on 2 cores, same session: with the recorder at the loop's priority the
    loop was late in 36-40 % of its periods, above it 78 %, here 18-24 %, and no run here
    lost a message (one above it lost 293). What a loop that takes every cycle of a core
    costs the recorder is counted, or said (`recording.RecorderAccount`)."""
    return max(1, loop_priority - RECORDER_PRIORITY_BELOW) if loop_priority else 0


def pacing(opts: argparse.Namespace) -> tuple[float, float] | None:
    """(real-time factor, control period s) of a paced free run, else None."""
    if not (opts.free_run and opts.real_time_factor > 0):
        return None
    return float(opts.real_time_factor), \
        load_scenario(Path(opts.config_dir) / "scenario.yaml").control_period_s


def rt_priority(opts: argparse.Namespace, cpus: int | None = None) -> int:
    """The SCHED_FIFO priority of the loop's three processes: ``--rt-priority``, or with
    "auto" DEFAULT_RT_PRIORITY in a paced free run (the run that must keep real time) on two
    CPUs or more, none in lock-step or as fast as possible (a process that never sleeps must
    not be real-time), and none on a single CPU (``cpus``: the launcher's affinity, e.g.
    ``taskset -c 0``): there three real-time processes of one priority starve each other and
    the recorder as soon as one falls behind (measured, 1x on one core: command latency p50
    2.3 s, the recorder stopped for 3.5 s), where the normal scheduler shares the core."""
    if opts.rt_priority != "auto":
        return int(opts.rt_priority)
    if cpus is None:
        cpus = len(os.sched_getaffinity(0))
    paced = opts.free_run and opts.real_time_factor > 0
    return DEFAULT_RT_PRIORITY if paced and cpus >= 2 else 0


def _run_info_value(v) -> str:
    """A scenario value as a run_info string: a number, or numbers joined by spaces."""
    return " ".join(repr(float(x)) for x in v) if isinstance(v, tuple) else repr(v)


def plan(opts: argparse.Namespace) -> LaunchPlan:
    """Each node gets the config files, then a file of the values this command line sets,
    under the node's own name: node-specific file entries override ``-p`` values (rcl's
    precedence), so the launcher's choices must come last as a file of their own."""
    cfg = Path(opts.config_dir)
    check_config_dir(cfg, [opts.controller], "tripod-launch")
    files = {"sim_node": ["scenario.yaml", "noise.yaml"],
             "estimator_node": ["scenario.yaml", "noise.yaml", "estimator.yaml"],
             "controller_node": ["scenario.yaml", f"{opts.controller}.yaml"]}
    overrides = {
        "sim_node": {"seed": opts.seed, "end_time_s": float(opts.duration),
                     "lock_step": not opts.free_run,
                     "real_time_factor": float(opts.real_time_factor),
                     # the launcher looked for another simulator before starting this one
                     # (`start_launcher_node`), or the namespace is the run's own
                     "graph.discovery_wait_s": 0.0},
        "estimator_node": {"use_sim_time": True, "enabled": not opts.no_ukf},
        "controller_node": {"use_sim_time": True},
    }
    if opts.record:
        sc = load_scenario(cfg / "scenario.yaml")
        # the simulator holds t = 0 until the recorder is matched: a recording from the start
        overrides["sim_node"]["start_wait_s"] = RECORDER_WAIT_S
        overrides["sim_node"]["start_wait_nodes"] = ["recorder_node"]  # (not a viewer's)
        files["recorder_node"] = []
        overrides["recorder_node"] = {"output": str(opts.record), "matched_first": [
            topics.JOINT_STATES, topics.ESTIMATOR_STATE, topics.CONTROLLER_EFFORT_COMMANDS,
            topics.CONTROLLER_REFERENCE], "run_info": [
            f"controller={opts.controller}", f"estimator={'off' if opts.no_ukf else 'ukf'}",
            f"seed={opts.seed}", f"duration_s={opts.duration}",
            f"scenario={cfg / 'scenario.yaml'}",
            f"lock_step={'false' if opts.free_run else 'true'}",
            *(f"{k}={getattr(sc, k)}" for k in RUN_INFO_SCENARIO_KEYS),
            *(f"{k}={_run_info_value(getattr(sc, k))}" for k in RUN_INFO_TERRAIN_KEYS
              if getattr(sc, k) != getattr(ScenarioConfig(), k))]}
    for name, values in opts.set.items():
        if name not in files:
            raise SystemExit(f"tripod-launch: --set {name}: that node is not started "
                             "(recorder_node runs with --record)")
        overrides[name].update(values)
    tmp = Path(tempfile.mkdtemp(prefix="tripod-launch-"))
    p = LaunchPlan()
    for name, node_files in files.items():
        own = tmp / f"{name}.yaml"
        # /**/NAME: rcl matches a bare NAME only in the root namespace
        own.write_text(yaml.safe_dump({f"/**/{name}": {"ros__parameters": overrides[name]}}))
        args = ["--ros-args"]
        if opts.namespace is not None:
            args += ["-r", f"__ns:={opts.namespace}"]
        p.files[name], p.own[name] = [*(cfg / f for f in node_files), own], own
        for f in p.files[name]:
            check_node_keys(f, name, opts.namespace)
            args += ["--params-file", str(f)]
        p.args[name] = args
        # the loop's processes real-time (`tripod_runtime.realtime.realtime_scheduling`), the
        # recorder below them (`recorder_priority`)
        prio = rt_priority(opts)
        p.env[name] = {RT_PRIORITY_ENV: str(prio if name in LOOP_NODES else
                                            recorder_priority(prio))}
    return p


# --- the parameter files, checked before any process starts (issue 25) -------------------------

class _ParamsLoader(yaml.SafeLoader):
    """YAML as rcl reads a parameter file: a number with an exponent and no point (1e-3) is a
    float there, where YAML 1.1 (PyYAML) would read a string."""


_ParamsLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def _check_controller(params: dict) -> None:
    """controller_node's own checks: its config, the scenario and the law's gains, split as
    the node splits them (tripod_controller.config.node_parameters)."""
    from tripod_controller.config import node_parameters
    node_parameters("controller_node", params)


def node_check(name: str):
    """The check a node makes of its parameters at start, as a function of the flat
    ``{name: value}`` dict: its config sections built by `build_sections` (the node's own
    SECTIONS), raising ParameterError."""
    if name == "controller_node":
        return _check_controller
    if name == "sim_node":
        from tripod_sim.sim_node import SECTIONS
    elif name == "estimator_node":
        from tripod_estimator.estimator_node import SECTIONS
    elif name == "recorder_node":
        from tripod_bringup.recording.recorder import RecorderConfig
        SECTIONS = {"": RecorderConfig}  # recorder_node's declare_config
    else:
        raise ValueError(f"no parameter check for {name}")
    return lambda params: build_sections(name, SECTIONS, params)


def _yaml_document(path: Path, where: str):
    """The parsed file and its composed node tree (for the lines of its keys); a
    ParameterError of one line for a file that is missing or not YAML."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterError(f"{where}: cannot read the parameter file ({exc.strerror})") from None
    try:
        return yaml.load(text, Loader=_ParamsLoader) or {}, yaml.compose(text, Loader=_ParamsLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        at = f":{mark.line + 1}:{mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        context, since = getattr(exc, "context", None), getattr(exc, "context_mark", None)
        if context and since is not None and since is not mark:
            context += f" from line {since.line + 1}"
        raise ParameterError(f"{where}{at}: not valid YAML: {problem}"
                             + (f" ({context})" if context else "")) from None


def _key_lines(node, prefix: str | None = None, out=None) -> dict[str, int]:
    """{dotted parameter name: line} of a composed params file: the keys under every
    ``ros__parameters``, flattened as `read_params` flattens them (``prefix`` None: above
    them)."""
    out = {} if out is None else out
    if not isinstance(node, yaml.MappingNode):
        return out
    for k, v in node.value:
        key = str(k.value)
        if prefix is None:
            _key_lines(v, "" if key == "ros__parameters" else None, out)
        else:
            name = f"{prefix}.{key}" if prefix else key
            out[name] = k.start_mark.line + 1
            _key_lines(v, name, out)
    return out


def _named_key(message: str, keys) -> str:
    """The one of ``keys`` (dotted names) the message names first (a rule names its
    parameter before any list of the known ones), each by the longest tail of its dotted
    name the message has (a nested section's rule names it within its section); "" if
    none."""
    best = None
    for key in keys:
        parts = key.split(".")
        for n in range(len(parts), 0, -1):  # its longest dotted tail the message names
            m = re.search(rf"(?<![\w.]){re.escape('.'.join(parts[-n:]))}(?![\w])", message)
            if m:
                score = (m.start(), -n, key)
                best = score if best is None or score < best else best
                break
    return best[2] if best else ""


def check_parameter_files(p: LaunchPlan) -> None:
    """Every file each node of ``p`` will get, checked as the node will check it (issue 25):
    YAML syntax, then the node's rules on what the files give it, merged as rcl merges them
    (the ``/**`` entries, then the node's own; a later file wins). Raises ParameterError of
    one line naming the file (``--set`` for the launcher's own values), the line or the key,
    and the rule."""
    parsed: dict[Path, tuple] = {}
    for name, files in p.files.items():
        per_file = []
        for path in files:
            where = f"tripod-launch's own values for {name} (its options and --set)" \
                if path == p.own[name] else str(path)
            if path not in parsed:
                parsed[path] = _yaml_document(path, where)
            doc, tree = parsed[path]
            try:
                per_file.append((where, read_params(doc, name), tree))
            except ParameterError as exc:
                raise ParameterError(f"{where}: {exc}") from None
        check, merged = node_check(name), {}
        for params in (f[1] for f in per_file):
            merged.update(params)
        try:
            check(merged)
            continue
        except ParameterError as exc:
            error = exc
        # the file that breaks it: the first after which the merged parameters fail
        merged = {}
        for where, params, tree in per_file:
            merged.update(params)
            try:
                check(merged)
            except ParameterError:
                break
        key = _named_key(str(error), list(params))
        line = _key_lines(tree).get(key) if key and tree is not None else None
        at = f":{line}" if line and not where.startswith("tripod-launch") else ""
        said = f" (key '{key}')" if key else ""
        raise ParameterError(f"{where}{at}{said}: {' '.join(str(error).split())}")


def launcher_node(namespace: str | None):
    """The launcher's own node, in the run's namespace (progress, graph checks)."""
    return rclpy.create_node("tripod_launch", **node_options(namespace=namespace or "/"))


def start_launcher_node(opts):
    """rclpy.init and the launcher's node, unless another run shows in a chosen namespace
    (`other_run`; a fresh namespace is empty): then (None, the conflict's exit code), after its
    line."""
    _init_interruptible()
    node = launcher_node(opts.namespace)
    other = other_run(node, opts.discovery_wait) if opts.namespace_chosen else ""
    if not other:
        return node, 0
    node.destroy_node()
    rclpy.try_shutdown()
    return None, conflict_exit(f"{other} (tripod-launch --namespace NAME, or stop that run)")


def other_run(node, wait_s: float) -> str:
    """Another run in the launcher's namespace, looked for ``wait_s`` wall seconds: a
    simulator that publishes its clock (said at once), or another launcher (said at the end:
    two launchers started at once both stay to see each other, and both refuse); ""."""
    clock = node.resolve_topic_name(topics.node_topic(topics.CLOCK))
    me = (node.get_name(), node.get_namespace())
    launchers = []

    def simulator() -> str:
        names = wait_for_publishers(node, clock, 0.0)
        if not names and sum(1 for n in node.get_node_names_and_namespaces() if n == me) > 1:
            launchers.append(me)
        return str(SecondSimulator(clock, names)) if names else ""

    found = wait_for_graph(simulator, wait_s)
    if found or not launchers:
        return found
    return (f"another tripod-launch is starting a run in {me[1]}: this one refuses to start; "
            "give each run a namespace of its own")


def conflict_exit(text: str) -> int:
    """The one line of a conflict between runs (issue 18); the launcher's exit code for it."""
    print(f"[tripod-launch] conflict: {text}", file=sys.stderr, flush=True)
    return EXIT_SECOND_RUN


def last_look(node, progress: Progress) -> None:
    """At the end of a run, the graph itself: a second run discovered after the nodes' last
    report (discovery slower than ``--discovery-wait``) still makes the run fail."""
    if not progress.stop_on_second_source:
        return
    found = [] if progress.conflict else \
        second_sources_but_ghosts(node, WATCHED, progress.restarts)
    if found:
        progress.conflict = "tripod-launch sees " + "; ".join(str(f) for f in found)


def second_sources_but_ghosts(node, inputs, restarts: "Restarts") -> list:
    """The second sources the launcher's own view of the graph shows on ``inputs``, but for
    the killed processes of nodes restarted within GHOST_S (--respawn): their endpoints stay
    on the graph, under the same node name, until the middleware's lease on the dead
    participant runs out (measured here: 20 s), beside the new process's (which the graph may
    know for a moment before its node's name: `UNKNOWN_NODE`)."""
    recent = restarts.recent(time.monotonic())
    ghosts = {node_fqn(n, node.get_namespace()) for n in recent} | {UNKNOWN_NODE}
    return [f for f in second_sources(observe_publishers(node, inputs))
            if not (recent and set(f.publishers) <= ghosts)]


def stopped_for(conflict: str) -> int:
    return conflict_exit(f"{conflict}; stopped the run (give each run a namespace of its own)")


class Restarts:
    """--respawn (issue 25): whether a node process that ended is started again, and the
    restarts counted per node. Only the nodes asked for (the estimator and the controller at
    most) are restarted, each at most ``limit`` times in a run; anything else that ends stops
    the run (`stop_reason`), the simulator and the recorder always."""

    def __init__(self, nodes=(), *, limit: int = RESPAWN_LIMIT):
        self.nodes = frozenset(nodes)
        self.limit = limit
        self.counts: Counter[str] = Counter()
        self.wall_s: dict[str, float] = {}  # each node's last restart (steady clock)

    def stop_reason(self, name: str, code: int, *, wall_s: float) -> str:
        """"" and counted: restart it; else why the run stops."""
        if name not in self.nodes:
            never = self.nodes and name not in RESPAWNABLE
            return f"{name} exited with {code}" + (
                " (the simulator and the recorder are never restarted)" if never else "")
        if self.counts[name] >= self.limit:
            return f"{name} exited with {code} after {self.limit} restarts"
        self.counts[name] += 1
        self.wall_s[name] = wall_s
        return ""

    def recent(self, wall_s: float) -> set[str]:
        """The nodes restarted within GHOST_S: the graph may still show their old process."""
        return {n for n, w in self.wall_s.items() if wall_s - w < GHOST_S}

    def summary(self) -> str:
        return "[tripod-launch] restarts: " + ", ".join(
            f"{n} {self.counts[n]}" for n in sorted(self.nodes))


class Progress:
    """Follows /clock; prints sim time and real-time factor about once a second, keeps the
    simulator's latest /diagnostics for the summary at the end, and the first second source
    any node reports (issue 18) in ``conflict``."""

    def __init__(self, node, duration_s: float, quiet: bool, *, stop_on_second_source=True,
                 restarts: Restarts | None = None, pacing: tuple[float, float] | None = None):
        self.stop_on_second_source = stop_on_second_source
        self.pacing = pacing  # a paced free run's (factor, control period s), for `advice`
        self._last_clock_wall = None
        self._node = node
        self.restarts = restarts or Restarts()
        self.reported = ""  # --second-source report: the first one, said once, run goes on
        self.t_s = 0.0
        self._duration, self._quiet = duration_s, quiet
        self._wall0 = None
        self._last_print = 0.0
        self.sim_diagnostics: dict = {}
        self.conflict = ""
        node.create_subscription(Clock, topics.node_topic(topics.CLOCK), self._on_clock,
                                 qos.CLOCK_QOS)
        node.create_subscription(DiagnosticArray, topics.node_topic(topics.DIAGNOSTICS),
                                 self._on_diagnostics, qos.DIAGNOSTICS_QOS)

    def _on_diagnostics(self, msg) -> None:
        statuses = conv.counters_from_msg(msg)
        sim = statuses.get("tripod_sim")
        if sim is not None:
            self.sim_diagnostics = sim
        for name, values in statuses.items():
            if not self.conflict and values.get("source_conflicts", 0) and self._confirmed():
                found = f"{name} reports {values.get('source_conflict', '')}"
                if self.stop_on_second_source:
                    self.conflict = found
                elif not self.reported:
                    self.reported = found
                    print(f"[tripod-launch] warning: {found} (--second-source report: the run "
                          "goes on)", file=sys.stderr, flush=True)

    def _confirmed(self) -> bool:
        """After a restart (--respawn) a node's report of a second source is checked against
        the launcher's own view of the graph, without the restarted nodes' killed processes
        (`second_sources_but_ghosts`): the nodes' counts of them stay in every later report.
        Without a restart, a report is taken as it comes."""
        if not self.restarts.counts:
            return True
        return bool(second_sources_but_ghosts(self._node, tuple(topics.PRODUCERS),
                                              self.restarts))

    def summary(self) -> str:
        """One line on the simulator's timing (issue 15: an overrun is said at the end)."""
        d = self.sim_diagnostics
        if not d:
            return ""
        periods = d.get("periods", 0)
        late = d.get("late_commands", 0)
        text = (f"[tripod-launch] simulator: {periods} periods, {late} late commands, "
                f"{d.get('lock_step_resends', 0)} re-sends, {d.get('lock_step_timeouts', 0)} "
                f"timeouts, latency p50 {d.get('latency_p50_ms', -1):.2f} ms")
        if d.get("command_timeouts", 0):  # issue 25: the drives' holds
            text += (f"; the drives held the stance {d['command_timeouts']} times "
                     f"({float(d.get('drive_hold_s', 0)):.3f} s) for want of a fresh command")
        if d.get("overrun") in (True, "true"):
            text += (f"; OVERRUN: {100 * float(d.get('late_share', 0)):.0f} % of the last "
                     f"periods stepped before their command arrived, real-time factor "
                     f"{d.get('real_time_factor', -1):.2f}")
        advice = self.advice()
        if advice is not None:  # issue 24: what the machine sustained, what to ask of it
            text += f"\n[tripod-launch] {advice.line()}"
        return text

    def _on_clock(self, msg) -> None:
        self.t_s = conv.clock_from_msg(msg)
        now = self._last_clock_wall = time.monotonic()
        if self._wall0 is None:
            self._wall0 = (now, self.t_s)
        if not self._quiet and now - self._last_print >= PROGRESS_PERIOD_S:
            self._last_print = now
            print(self.line(now), flush=True)

    def line(self, now: float | None = None) -> str:
        now = time.monotonic() if now is None else now
        rtf = 0.0
        if self._wall0 is not None and now > self._wall0[0]:
            rtf = (self.t_s - self._wall0[1]) / (now - self._wall0[0])
        frac = min(1.0, self.t_s / self._duration)
        bar = "#" * round(BAR_WIDTH * frac) + "." * (BAR_WIDTH - round(BAR_WIDTH * frac))
        return f"[tripod-launch] [{bar}] {100 * frac:3.0f} %  t = {self.t_s:6.2f} / " \
               f"{self._duration:.2f} s, real-time factor {rtf:.2f}"

    @property
    def done(self) -> bool:
        return self.t_s >= self._duration - 1e-9

    def sustained_real_time_factor(self) -> float:
        """Sim seconds per wall second between the first and the last /clock seen (NaN
        before two)."""
        if self._wall0 is None or self._last_clock_wall <= self._wall0[0]:
            return math.nan
        return (self.t_s - self._wall0[1]) / (self._last_clock_wall - self._wall0[0])

    def advice(self):
        """A paced free run's `rate_advice.RateAdvice` from the simulator's last counts (its
        periods after the start, issue 24), None for other runs or without its counts."""
        d = self.sim_diagnostics
        if self.pacing is None or "periods_after_start" not in d:
            return None
        from tripod_bringup.launch.rate_advice import advise
        after = int(d["periods_after_start"])
        periods, late = (after, int(d["late_after_start"])) if after else \
            (int(d.get("periods", 0)), min(int(d.get("late_commands", 0)),
                                           int(d.get("periods", 0))))
        factor, period_s = self.pacing
        # the simulator's own rate over its last window, else the launcher's view of /clock
        # (which counts the start's hold at t = 0 against it)
        sustained = float(d.get("real_time_factor", -1.0))
        if not sustained > 0:
            sustained = self.sustained_real_time_factor()
        return advise(factor, sustained, periods, late, float(d.get("latency_p99_ms", -1.0)),
                      period_s)


def _init_interruptible() -> None:
    """rclpy.init, with SIGINT and SIGTERM raising KeyboardInterrupt, which the run loops
    handle by stopping the nodes in order (rclpy's own handler shut the context down under
    the running spin: the spin in `finally` raised again and the nodes were left running;
    an inherited ignored SIGINT, as in a script's background job, is overridden too)."""
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)  # (its argv is ours)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.default_int_handler)


def run_processes(p: LaunchPlan, opts, outcome: dict | None = None) -> int:
    node, code = start_launcher_node(opts)
    if node is None:
        return code
    executor = make_executor()
    executor.add_node(node)
    procs = {}

    def start(name):
        cmd = [sys.executable, "-m", NODES[name], *p.args[name]]
        # the nodes stop when the launcher dies, even by SIGKILL (tripod_runtime.process.run
        # reads it)
        env = {**os.environ, PARENT_ENV: str(os.getpid()), **p.env[name]}
        procs[name] = subprocess.Popen(cmd, start_new_session=True, env=env)

    restarts = Restarts(opts.respawn)
    progress = Progress(node, opts.duration, opts.quiet,
                        stop_on_second_source=opts.second_source == "stop", restarts=restarts,
                        pacing=pacing(opts))
    failed = ""
    try:  # from the first process on: whatever stops the launcher stops them all
        if "recorder_node" in p.args:  # the recorder first, so that it sees the run from t = 0
            start("recorder_node")
            deadline = time.monotonic() + RECORDER_WAIT_S
            # its subscriptions are there (the truth's comes once the nodes' writers matched)
            truth = topics.node_topic(topics.JOINT_STATES)
            while node.count_subscribers(truth) < 1 and \
                    time.monotonic() < deadline and procs["recorder_node"].poll() is None:
                executor.spin_once(timeout_sec=0.05)
        for name in p.args:
            if name not in procs:
                start(name)
        while not progress.done:
            executor.spin_once(timeout_sec=0.1)
            if progress.conflict:
                break
            dead = {n: pr.returncode for n, pr in procs.items() if pr.poll() is not None}
            if dead.get("sim_node") == EXIT_SECOND_RUN:  # it said why, on stderr
                progress.conflict = (f"sim_node refused to start: another simulator already "
                                     f"publishes {node.resolve_topic_name(topics.CLOCK)}")
                break
            stops = [why for n, c in dead.items()
                     if (why := restarts.stop_reason(n, c, wall_s=time.monotonic()))]
            if stops:
                failed = ", ".join(stops)
                break
            for n, c in dead.items():  # --respawn: started again
                print(f"[tripod-launch] {n} exited with {c} at t = {progress.t_s:.3f} s: "
                      f"restarted ({restarts.counts[n]} so far)", file=sys.stderr, flush=True)
                start(n)
        if progress.done:
            last_look(node, progress)
    except KeyboardInterrupt:
        failed = "interrupted"
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not cut the stop
        # the simulator's /diagnostics after the end of the run, for the summary (it
        # publishes them every second of wall time); a run that failed keeps the last ones
        last_diagnostics, progress.sim_diagnostics = progress.sim_diagnostics, {}
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline and not progress.sim_diagnostics and not failed \
                and not progress.conflict:
            executor.spin_once(timeout_sec=0.05)
        progress.sim_diagnostics = progress.sim_diagnostics or last_diagnostics
        codes = stop(procs)
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
    if outcome is not None:
        outcome["advice"] = progress.advice()
    return report(codes, failed, progress, opts)


def stop(procs: dict) -> dict[str, int]:
    """SIGTERM the pipeline, then the recorder (so it records to the end), then SIGKILL any
    node that ignores SIGTERM for STOP_GRACE_S. A running node stops on SIGTERM as on SIGINT
    (tripod_runtime.process.run); one still importing its modules (a run stopped in its first
    seconds, issue 18, or a node restarted near the end) dies quietly of that SIGTERM instead of
    printing a KeyboardInterrupt traceback, and counts as stopped (0), as asked."""
    codes = {}
    groups = [[n for n in procs if n != "recorder_node"],
              [n for n in procs if n == "recorder_node"]]
    for group in groups:
        asked = set()
        for name in group:
            if procs[name].poll() is None:
                procs[name].send_signal(signal.SIGTERM)
                asked.add(name)
        deadline = time.monotonic() + STOP_GRACE_S
        for name in group:
            try:
                codes[name] = procs[name].wait(timeout=max(0.1, deadline - time.monotonic()))
                if name in asked and codes[name] == -signal.SIGTERM:
                    codes[name] = 0  # still starting (a restarted node): stopped as asked
            except subprocess.TimeoutExpired:
                procs[name].kill()
                codes[name] = procs[name].wait()
                print(f"[tripod-launch] {name} ignored SIGTERM for {STOP_GRACE_S:g} s: killed",
                      file=sys.stderr)
    return codes


def report(codes: dict[str, int], failed: str, progress: Progress, opts) -> int:
    if progress.conflict:  # one line: the other nodes' exit codes say nothing more
        return stopped_for(progress.conflict)
    bad = {n: c for n, c in codes.items() if c != 0}
    if not opts.quiet:
        print(progress.line(), flush=True)
        if progress.summary():
            print(progress.summary(), flush=True)
    print_recording_account(opts, progress)
    if progress.restarts.nodes:  # --respawn: said even with --quiet
        print(progress.restarts.summary(), flush=True)
    if failed and failed != "interrupted":
        print(f"[tripod-launch] stopped early: {failed}", file=sys.stderr)
    if bad:
        print("[tripod-launch] failed: " + ", ".join(f"{n} (exit {c})" for n, c in bad.items()),
              file=sys.stderr)
    return exit_code(bad, failed)


def exit_code(bad: dict[str, int], failed: str) -> int:
    """What the launcher promises (docs/running.md): 2 when a node refused its parameters (a node
    exits 2 for nothing else; the launcher's own check comes first and should have said it),
    1 when a node failed, 130 when interrupted, else 0; a conflict with another run (3) is
    decided before. ``bad``: the nodes' non-zero exit codes; ``failed``: why the run stopped
    early ("interrupted" for Ctrl-C or SIGTERM)."""
    if EXIT_BAD_PARAMETERS in bad.values():
        return EXIT_BAD_PARAMETERS
    if bad or (failed and failed != "interrupted"):
        return EXIT_FAILED
    return EXIT_INTERRUPTED if failed else 0


def print_recording_account(opts, progress) -> None:
    """With --record: the recorder's own account of the file it closed (issue 24), checked
    against the simulator's own counts of what it published (its last /diagnostics), one line
    on stdout, on stderr when messages are missing (even with --quiet)."""
    if not getattr(opts, "record", None):
        return
    from tripod_bringup.recording.mcap_file import RecordingError, read_recorder_account
    try:
        account = read_recorder_account(opts.record)
    except RecordingError as exc:
        print(f"[tripod-launch] recording: {exc}", file=sys.stderr, flush=True)
        return
    published = {k[len("published "):]: int(v) for k, v in progress.sim_diagnostics.items()
                 if k.startswith("published ") and str(v).isdigit()}
    unseen = account.unaccounted(published)
    line = f"[tripod-launch] recording {opts.record}: {account.summary()}" + (
        "; by the simulator's counts, never received after the last one recorded: "
        + ", ".join(f"{t} {n}" for t, n in sorted(unseen.items())) if unseen else "")
    if account.whole and not unseen:
        if not opts.quiet:
            print(line, flush=True)
    else:
        print(line, file=sys.stderr, flush=True)


def _spin_quietly(executor) -> None:
    """A side executor's thread: spin until shutdown, which ends it (no traceback)."""
    with contextlib.suppress(ExternalShutdownException):
        spin_while(executor, rclpy.ok)


def run_in_process(p: LaunchPlan, opts, outcome: dict | None = None) -> int:
    """All nodes in one process and one executor (lock-step runs are then bit-reproducible)."""
    from tripod_bringup.launch.nodes import build_nodes
    progress_node, code = start_launcher_node(opts)
    if progress_node is None:
        return code
    try:
        nodes = build_nodes(p.args)
    except Exception as exc:
        progress_node.destroy_node()
        rclpy.try_shutdown()
        if isinstance(exc, SecondSimulator):
            return conflict_exit(str(exc))
        print(f"[tripod-launch] {exc}", file=sys.stderr)
        return 2
    freeze_start_up_objects()
    executor = make_executor()
    # a node that needs message info (the recorder) gets an executor of its own, in a thread
    side = make_executor(message_info=True)
    for n in nodes.values():
        (side if getattr(n, "NEEDS_MESSAGE_INFO", False) else executor).add_node(n)
    side_thread = threading.Thread(target=_spin_quietly, args=(side,), daemon=True)
    side_thread.start()
    progress = Progress(progress_node, opts.duration, opts.quiet,
                        stop_on_second_source=opts.second_source == "stop", pacing=pacing(opts))
    executor.add_node(progress_node)
    code = 0
    def failed() -> bool:
        return any(getattr(n, "exit_code", 0) for n in nodes.values())

    try:  # the condition every 10 ms, the events in between without returning to Python
        spin_while(executor, lambda: not (progress.done or progress.conflict or failed()),
                   poll_s=IN_PROCESS_POLL_S)
        if not progress.done and not progress.conflict and failed():
            code = 1
        if progress.done:
            last_look(progress_node, progress)
    except KeyboardInterrupt:
        code = 130
    finally:
        for n in list(nodes.values())[::-1] + [progress_node]:
            (side if getattr(n, "NEEDS_MESSAGE_INFO", False) else executor).remove_node(n)
            n.destroy_node()
        rclpy.try_shutdown()
        side_thread.join(timeout=5.0)
    if outcome is not None:
        outcome["advice"] = progress.advice()
    if progress.conflict:
        return stopped_for(progress.conflict)
    if not opts.quiet:
        print(progress.line(), flush=True)
        if progress.summary():
            print(progress.summary(), flush=True)
    print_recording_account(opts, progress)
    return code


def real_time_factor_argument(text: str):
    if text == "auto":
        return text
    try:
        factor = float(text)
    except ValueError:
        factor = math.nan
    if not (math.isfinite(factor) and factor >= 0):
        raise argparse.ArgumentTypeError(f"expected a factor >= 0 or auto, got {text!r}")
    return factor


def _rt_priority_argument(text: str):
    if text == "auto":
        return text
    try:
        return str(realtime_priority_from_env({RT_PRIORITY_ENV: text}))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected auto or an integer in 0..99, got {text!r}")


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="tripod-launch", description=__doc__.splitlines()[0])
    add_version_argument(ap)
    ap.add_argument("--controller", choices=CONTROLLERS, default="dhsmc")
    ap.add_argument("--duration", type=float, default=7.3, help="sim seconds (default 7.3)")
    ap.add_argument("--in-process", action="store_true", help="all nodes in one process")
    ap.add_argument("--record", metavar="FILE.mcap", help="record the run with recorder_node")
    ap.add_argument("--no-ukf", action="store_true", help="estimator passes raw sensors through")
    ap.add_argument("--free-run", action="store_true", help="free run instead of lock-step")
    ap.add_argument("--real-time-factor", type=real_time_factor_argument, default=1.0,
                    metavar="F|auto",
                    help="free-run pacing (0: as fast as possible); auto: short probe runs "
                    "find the largest factor this machine holds (under 1 %% of the periods "
                    "late, with the recorder when recording) and the run goes at it")
    ap.add_argument("--rt-priority", default="auto", type=_rt_priority_argument,
                    metavar="N|auto",
                    help="SCHED_FIFO priority (1-99) of the simulator, estimator and controller "
                    f"processes (the recorder's {RECORDER_PRIORITY_BELOW} below), 0 for normal "
                    "scheduling; default auto: "
                    f"{DEFAULT_RT_PRIORITY} in a free run paced at a real-time factor > 0, else 0 "
                    "(needs root, CAP_SYS_NICE or an rtprio limit; otherwise each node says "
                    "so and runs at normal priority)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--config-dir", default=None,
                    help="directory of the parameter files (default: $TRIPOD_CONFIG_DIR, else "
                    "those installed with the package)")
    ap.add_argument("--namespace", metavar="NS", default=None,
                    help="ROS namespace of every node and topic of the run ('/': none); default "
                    f"${NAMESPACE_ENV} if set, else a fresh one of the run's own")
    ap.add_argument("--discovery-wait", type=float, metavar="S",
                    default=GraphConfig.discovery_wait_s,
                    help="in a chosen namespace, wall seconds to look for another simulator "
                    f"before starting (default {GraphConfig.discovery_wait_s:g})")
    ap.add_argument("--second-source", choices=("stop", "report"), default="stop",
                    help="what a second publisher of the run's clock, measurements, estimate or "
                         "commands does: stop the run (exit 3, default), or only report it "
                         "(the nodes still count it on /diagnostics; e.g. a deliberate fault "
                         "injection, as bench/faults.py does)")
    ap.add_argument("--respawn", nargs="*", metavar="NODE", default=None,
                    help="restart the estimator or the controller when its process dies (each "
                    f"at most {RESPAWN_LIMIT} times; the restarts are said at the end); with "
                    f"names, only those ({', '.join(RESPAWNABLE)}); the simulator and the "
                    "recorder are never restarted: their end stops the run (exit 1)")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    ap.add_argument("--set", nargs=2, action="append", default=[], metavar=("NODE", "NAME:=VALUE"),
                    help="set a parameter of one node, e.g. --set sim_node "
                    "lock_step_timeout_s:=2.0 "
                    "(the value is YAML; it overrides the parameter files; a scenario key "
                    "of the start configuration, scenario.terrain_heights_m, slope_deg or "
                    "slope_axis_deg, goes to all three loop nodes)")
    opts = ap.parse_args(argv)
    if not opts.duration > 0:
        ap.error(f"--duration must be > 0 sim seconds, got {opts.duration}")
    if opts.seed < 0:
        ap.error(f"--seed must be >= 0, got {opts.seed}")
    if opts.real_time_factor == "auto" and not opts.free_run:
        ap.error("--real-time-factor auto paces a free run: add --free-run (lock-step runs "
                 "as fast as the loop answers)")
    if not opts.discovery_wait >= 0:
        ap.error(f"--discovery-wait must be >= 0 wall seconds, got {opts.discovery_wait}")
    if opts.namespace is not None:  # `main` resolves the default (`run_namespace`)
        try:
            opts.namespace = namespace_argument(opts.namespace)
        except ValueError as exc:
            ap.error(f"--namespace: {exc}")
    sets: dict[str, dict] = {}
    for node, assignment in opts.set:
        if node not in NODES:
            ap.error(f"--set: unknown node {node!r}; nodes are {', '.join(NODES)}")
        name, sep, value = assignment.partition(":=")
        if not sep or not name:
            ap.error(f"--set {node}: expected NAME:=VALUE, got {assignment!r}")
        try:
            sets.setdefault(node, {})[name] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            ap.error(f"--set {node} {name}: the value is not YAML: {exc}")
    for node, values in list(sets.items()):  # the start configuration is the loop's, one
        for name in START_CONFIGURATION_KEYS:
            if node in LOOP_NODES and name in values:
                for other in LOOP_NODES:
                    if other != node and sets.get(other, {}).get(name, values[name]) != \
                            values[name]:
                        ap.error(f"--set {name}: {node} and {other} got different values "
                                 f"({values[name]!r}, {sets[other][name]!r}); the start "
                                 "configuration is one for the loop's nodes")
                    sets.setdefault(other, {})[name] = values[name]
    opts.set = sets
    if opts.respawn is not None:
        never = [n for n in opts.respawn if n not in RESPAWNABLE]
        if never:
            ap.error(f"--respawn: {', '.join(never)} cannot be restarted (only "
                     f"{', '.join(RESPAWNABLE)}: a new simulator or recorder would be a new run)")
        if opts.in_process:
            ap.error("--respawn needs separate processes (not --in-process)")
        opts.respawn = tuple(opts.respawn or RESPAWNABLE)
    else:
        opts.respawn = ()
    opts.config_dir = opts.config_dir or str(default_config_dir())
    return opts


def main(argv=None) -> int:
    opts = parse_args(argv)
    try:
        opts.namespace, opts.namespace_chosen = run_namespace(opts.namespace, os.environ,
                                                              fresh_namespace)
    except ValueError as exc:
        print(f"tripod-launch: ${NAMESPACE_ENV}: {exc}", file=sys.stderr)
        return 2
    if not opts.quiet:
        print(f"[tripod-launch] namespace {opts.namespace} (to join: tripod-view --ros-args -r "
              f"__ns:={opts.namespace})", flush=True)
    auto = opts.real_time_factor == "auto"
    try:
        if auto:  # the files checked once, before the first probe
            opts.real_time_factor = 1.0
        p = plan(opts)
        check_parameter_files(p)  # before any process: one line, exit 2
    except ValueError as exc:  # a malformed parameter file (ParameterError): no traceback
        print(f"tripod-launch: {exc}", file=sys.stderr)
        return EXIT_BAD_PARAMETERS
    if auto:
        from tripod_bringup.launch.rate_probe import probe_real_time_factor
        factor, code = probe_real_time_factor(opts, run_once)
        if code or not factor:
            return code or EXIT_FAILED
        opts.real_time_factor = factor
        p = plan(opts)
    return run_once(p, opts)


def run_once(p: LaunchPlan, opts, outcome: dict | None = None) -> int:
    """One run of plan ``p``, in one process or in the nodes' own; ``outcome`` (if given)
    gets its `rate_advice.RateAdvice` ("advice", paced free runs) and exit code."""
    code = run_in_process(p, opts, outcome) if opts.in_process else \
        run_processes(p, opts, outcome)
    if outcome is not None:
        outcome["code"] = code
    return code


if __name__ == "__main__":
    raise SystemExit(main())
