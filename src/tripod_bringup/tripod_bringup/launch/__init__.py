"""tripod-launch: a run of the stack, as node processes or in one process.

- `main`: the command line, planning, process control, the in-process run, the progress.
- `nodes`: the nodes of one run built in this process (tests, ``--in-process``).
- `rate_advice`, `rate_probe`: the real-time factor a machine sustains (``--probe-rate``).
"""
