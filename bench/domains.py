"""ROS domain ids of the benchmarks: 95..101, a range the test suite never uses.

tests/conftest.py gives every test a domain in 5..94 (held with lock files across sessions);
a benchmark that picked one of those could join a test's graph running beside it (a second
simulator, a second controller: both runs fail their isolation checks). Two benchmarks at
once still need distinct ``--domain-id`` values.
"""
from __future__ import annotations

import os

BENCH_DOMAINS = range(95, 102)


def bench_domain_id() -> int:
    """$ROS_DOMAIN_ID if it is set, else one of BENCH_DOMAINS from the pid."""
    env = os.environ.get("ROS_DOMAIN_ID", "")
    return int(env) if env.isdigit() else BENCH_DOMAINS[os.getpid() % len(BENCH_DOMAINS)]
