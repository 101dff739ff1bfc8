"""The simulator's host of tests/system/test_netns.py: run inside its network namespace, it starts
sim_node and recorder_node exactly as tripod-launch does (the recorder first, progress on
/clock, SIGINT at the end), but not the estimator and the controller: those run on the other
hosts. Arguments: tripod-launch's."""
import sys

import tripod_bringup.launch.arguments as arguments
import tripod_bringup.launch.planning as planning
import tripod_bringup.launch.processes as processes


def main(argv=None) -> int:
    opts = arguments.parse_args(argv)
    opts.namespace_chosen = False  # the root namespace of a host of its own: no other run
    p = planning.plan(opts)
    for name in ("estimator_node", "controller_node"):
        del p.args[name]
    return processes.run_processes(p, opts)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
