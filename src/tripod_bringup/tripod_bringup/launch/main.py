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

import os
import sys

from tripod_bringup.launch.arguments import parse_args
from tripod_bringup.launch.in_process import run_in_process
from tripod_bringup.launch.param_files import check_parameter_files
from tripod_bringup.launch.planning import (
    EXIT_BAD_PARAMETERS,
    EXIT_FAILED,
    NAMESPACE_ENV,
    LaunchPlan,
    fresh_namespace,
    plan,
    run_namespace,
)
from tripod_bringup.launch.processes import run_processes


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
