"""The command line of tripod-launch (`parse_args`).
"""
from __future__ import annotations

import argparse
import math

import yaml

from tripod_bringup.launch.planning import (
    DEFAULT_RT_PRIORITY,
    LOOP_NODES,
    NAMESPACE_ENV,
    NODES,
    RECORDER_PRIORITY_BELOW,
    START_CONFIGURATION_KEYS,
    default_config_dir,
    namespace_argument,
)
from tripod_bringup.launch.restarts import RESPAWN_LIMIT, RESPAWNABLE
from tripod_controller.laws import CONTROLLERS
from tripod_runtime.realtime import RT_PRIORITY_ENV, realtime_priority_from_env
from tripod_runtime.sources import GraphConfig
from tripod_runtime.version import add_version_argument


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
