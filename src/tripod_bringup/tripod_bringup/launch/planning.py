"""What a run of tripod-launch is (`plan`): its namespace, its nodes' ROS arguments and
environment, its pacing and real-time priorities, the run information it records, and the
parameter files it passes (`default_config_dir`).
"""
from __future__ import annotations

import argparse
import itertools
import os
import tempfile
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import yaml

from tripod_msgs_py import topics
from tripod_runtime.realtime import RT_PRIORITY_ENV
from tripod_scenario.scenario import ScenarioConfig, load_scenario

NODES = {  # node name -> module with main()
    "sim_node": "tripod_sim.sim_node",
    "estimator_node": "tripod_estimator.estimator_node",
    "controller_node": "tripod_controller.controller_node",
    "recorder_node": "tripod_bringup.recording.recorder_node",
}


LOOP_NODES = ("sim_node", "estimator_node", "controller_node")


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


RECORDER_WAIT_S = 15.0  # discovery takes 0.1 to 3.4 s here


NAMESPACE_ENV = "TRIPOD_NAMESPACE"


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


def recorder_priority(loop_priority: int, *, lock_step: bool = False) -> int:
    """The recorder's SCHED_FIFO priority beside a real-time loop: below it (the loop first),
    above every normal process. At normal priority it fell behind the real-time loop and lost
    13 % of a 1x free run's messages on this 2-core machine; here it lost none. Issue 24,
    free runs at 1x on 2 cores, same session: with the recorder at the loop's priority the
    loop was late in 36-40 % of its periods, above it 78 %, here 18-24 %, and no run here
    lost a message (one above it lost 293). What a loop that takes every cycle of a core
    costs the recorder is counted, or said (`recording.RecorderAccount`)."""
    if lock_step:  # no period can be late there: the recorder shares the loop's priority,
        # so that a real-time lock-step run never outruns it (issue 24: 5 below, under other
        # real-time work, it lost 290 messages of a demo run going at 1.7x)
        return loop_priority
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
    paced = opts.free_run and opts.real_time_factor > 0
    return unattended_priority(cpus) if paced else 0


def unattended_priority(cpus: int | None = None) -> int:
    """DEFAULT_RT_PRIORITY on two CPUs or more, 0 on one (`rt_priority`'s rule for a paced
    free run): the SCHED_FIFO priority `tripod-demo` gives its recorded lock-step runs. A
    lock-step chain passes one message at a time, so it is at most one core's worth of
    real-time work, and nothing but the recorder (real-time too) watches a demo run; at
    normal priority each of its three hops waited behind the recorder and every other
    process (issue 24: RTF 0.50-0.64 on this loaded 2-core machine, under SCHED_FIFO
    1.01-1.12). Not the launcher's default: a lock-step run that goes as fast as a core
    allows starves an observer at normal priority (a viewer, a test's probe: one saw 19 of
    1000 periods)."""
    if cpus is None:
        cpus = len(os.sched_getaffinity(0))
    return DEFAULT_RT_PRIORITY if cpus >= 2 else 0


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
        # recorder below them in a free run (`recorder_priority`)
        prio = rt_priority(opts)
        p.env[name] = {RT_PRIORITY_ENV: str(prio if name in LOOP_NODES else recorder_priority(
            prio, lock_step=not opts.free_run))}
    return p
