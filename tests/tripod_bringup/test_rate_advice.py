"""What real-time factor to recommend, and how `--real-time-factor auto` probes for it
(tripod_bringup.launch.rate_advice, rate_probe; issue 24), without ROS: the probe's runner is
given."""
import math

import pytest

from tripod_bringup.launch.rate_advice import (
    FACTOR_LADDER,
    LATENCY_MARGIN,
    MIN_FACTOR,
    advise,
    next_probe,
)

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

PERIOD_S = 0.002


def test_a_run_that_keeps_its_factor_is_recommended_as_it_is():
    a = advise(1.0, 0.999, periods=1000, late_commands=3, latency_p99_ms=0.9,
               period_s=PERIOD_S)
    assert a.holds and a.recommended == 1.0 and a.late_share == pytest.approx(0.003)
    assert "recommended 1 " in a.line()


def test_a_late_run_is_recommended_the_fastest_factor_with_the_latency_margin():
    # measured here under load: 82 % late at 1x, p99 2.85 ms: 2 / (1.5 x 2.85) = 0.468 ->
    # the ladder's 0.35 (0.5 would leave only 1.40x over the latency)
    a = advise(1.0, 1.0, periods=1000, late_commands=822, latency_p99_ms=2.85,
               period_s=PERIOD_S)
    assert not a.holds and a.recommended == 0.35
    assert 1e3 * PERIOD_S / a.recommended >= LATENCY_MARGIN * 2.85
    assert 1e3 * PERIOD_S / 0.5 < LATENCY_MARGIN * 2.85  # the next faster one would not
    # that run's simulator kept only 0.29x: no faster than that either
    slow = advise(1.0, 0.29, periods=1000, late_commands=822, latency_p99_ms=2.85,
                  period_s=PERIOD_S)
    assert slow.recommended == 0.25 and "kept only 0.290x" in slow.reason


@pytest.mark.parametrize("late, p99_ms, sustained", [
    (0.02, 0.5, 1.0),    # too many late periods, whatever the latency says
    (0.0, 2.5, 1.0),     # the p99 latency beyond the period: late ones to come
    (0.0, 0.5, 0.80),    # the simulator itself fell behind (starved of CPU)
])
def test_a_run_that_does_not_hold_is_recommended_a_slower_factor(late, p99_ms, sustained):
    a = advise(1.0, sustained, periods=1000, late_commands=round(1000 * late),
               latency_p99_ms=p99_ms, period_s=PERIOD_S)
    assert not a.holds and 0 < a.recommended < 1.0 and a.recommended <= sustained


def test_probing_ends_and_not_even_the_slowest_factor_recommends_lock_step():
    a = advise(MIN_FACTOR, MIN_FACTOR, periods=100, late_commands=50, latency_p99_ms=100.0,
               period_s=PERIOD_S)
    assert a.recommended == 0 and next_probe(a) is None and "lock-step" in a.line()
    # every probe that fails is followed by a strictly slower one on the ladder
    factor, seen = 1.0, []
    while factor:
        seen.append(factor)
        factor = next_probe(advise(factor, factor, periods=1000, late_commands=500,
                                   latency_p99_ms=1e3 * PERIOD_S / factor, period_s=PERIOD_S))
    assert seen == sorted(seen, reverse=True) and set(seen) <= set(FACTOR_LADDER)


@pytest.mark.parametrize("kw, match", [
    (dict(asked=0.0), "must be > 0"),
    (dict(late_commands=2000), "late_commands"),
])
def test_bad_counts_are_refused(kw, match):
    args = dict(asked=1.0, sustained=1.0, periods=1000, late_commands=0, latency_p99_ms=1.0,
                period_s=PERIOD_S) | kw
    with pytest.raises(ValueError, match=match):
        advise(**args)


def test_auto_probes_down_to_the_first_factor_that_holds(tmp_path, capsys):
    from tripod_bringup.launch.arguments import parse_args
    from tripod_bringup.launch.rate_probe import probe_real_time_factor
    opts = parse_args(["--free-run", "--real-time-factor", "auto", "--record",
                       str(tmp_path / "run.mcap")])
    opts.real_time_factor, opts.namespace, opts.namespace_chosen = 1.0, "/r", True
    # a machine whose command latency is 1.6 ms at any factor, late where the period leaves
    # less than 1.5x over it: 1x (2 ms) is, and recommends 2 / 2.4 -> 0.75 (2.67 ms), which
    # holds
    asked = []

    def run_once(plan, probe, outcome):
        asked.append((probe.real_time_factor, probe.namespace, probe.record, probe.quiet))
        late = 0 if 1e3 * PERIOD_S / probe.real_time_factor >= 1.6 * 1.5 else 300
        outcome["advice"] = advise(probe.real_time_factor, probe.real_time_factor, 1000, late,
                                   1.6, PERIOD_S)
        return 0

    assert probe_real_time_factor(opts, run_once) == (0.75, 0)
    assert [a[0] for a in asked] == [1.0, 0.75]
    # each probe in a fresh namespace, quiet, recording to a scratch file (not the run's)
    assert all(ns != "/r" and q and rec and "run.mcap" not in rec for _, ns, rec, q in asked)
    assert "running at 0.75" in capsys.readouterr().out


def test_auto_is_for_free_runs_only():
    from tripod_bringup.launch.arguments import parse_args
    with pytest.raises(SystemExit) as e:
        parse_args(["--real-time-factor", "auto"])
    assert e.value.code == 2
    for bad in ("-1", "nan", "fast"):
        with pytest.raises(SystemExit):
            parse_args(["--free-run", "--real-time-factor", bad])
    assert parse_args(["--free-run", "--real-time-factor", "0.5"]).real_time_factor == 0.5
    assert math.isclose(parse_args([]).real_time_factor, 1.0)
