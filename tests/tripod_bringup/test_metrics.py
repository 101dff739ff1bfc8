"""The chattering metric `torque_hf_power_nm2` (issue 27, item 4) on signals whose answer is
known: the power of a signal above a cutoff, Σ_j (1/T)∫ x_hp,j² dt.

- a sine of amplitude A above the cutoff has power A²/2, on a frequency bin or between two;
- a sine below the cutoff, with an offset and a trend (what a torque that only tracks the
  square looks like), has none;
- white noise of variance σ² sampled at f_s has σ²(1 − 2 f_c / f_s) above f_c;
- the columns add (the 12 joints), and the metric is what `compute_metrics` reports.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from tripod_loop.metrics import AnalysisConfig, high_frequency_power

pytestmark = pytest.mark.core

PERIOD_S = 0.002                     # the control period: f_s = 500 Hz
T = np.arange(3650) * PERIOD_S       # the paper scenario's 3650 periods
CUTOFF_HZ = AnalysisConfig().hf_cutoff_hz


def _sine(amplitude, freq_hz, phase=0.3):
    return amplitude * np.sin(2 * np.pi * freq_hz * T + phase)


@pytest.mark.parametrize("freq_hz", [80.0, 80.37, 140.11, 200.0])
def test_a_sine_above_the_cutoff_has_the_power_a_squared_over_two(freq_hz):
    # 0.5 %: a sine off the frequency grid spreads its power over neighbouring bins, all above
    # the cutoff here (the nearest is 30 Hz away, 200 bins of 0.137 Hz), and removing the
    # end-to-end line (at most 2A over the run) moves about A²/(π² f_c T) ~ 3e-4 A² of it
    assert high_frequency_power(T, _sine(2.0, freq_hz), CUTOFF_HZ) == \
        pytest.approx(2.0, rel=5e-3)


@pytest.mark.parametrize("freq_hz", [0.8, 4.0, 10.37, 30.0])
def test_a_sine_below_the_cutoff_with_an_offset_and_a_trend_has_none(freq_hz):
    x = 5.0 + 3.0 * T + _sine(2.0, freq_hz)
    # 1e-4 of A²/2: what leaks past the cutoff from the line removal and the off-grid sine;
    # chattering of interest is of the order of the torque's own power
    assert high_frequency_power(T, x, CUTOFF_HZ) < 1e-4 * 2.0


def test_white_noise_has_its_variance_times_the_share_of_the_band_above_the_cutoff():
    rng = np.random.default_rng(0)
    sigma = 0.5
    x = rng.normal(0.0, sigma, size=(T.size, 12))
    want = 12 * sigma ** 2 * (1 - 2 * CUTOFF_HZ / (1 / PERIOD_S))
    # each of the ~1460 bins above 50 Hz of each of 12 columns is a chi-square of 2 degrees
    # of freedom: relative standard deviation 1/sqrt(17500) = 0.8 %; 3 % is four of them
    assert high_frequency_power(T, x, CUTOFF_HZ) == pytest.approx(want, rel=0.03)


def test_columns_add_and_a_slow_signal_does_not_hide_a_fast_one():
    fast, slow = _sine(0.1, 120.0), 3.0 + _sine(4.0, 2.0)
    both = np.column_stack([fast + slow, slow, fast])
    # 0.5 %: as the sine test above
    assert high_frequency_power(T, both, CUTOFF_HZ) == pytest.approx(2 * 0.1 ** 2 / 2, rel=5e-3)


def test_irregular_stamps_are_held_on_a_uniform_grid():
    """Commands of a recording missing a few periods: held, as the drives hold a command, a
    slow torque stays free of high-frequency power (the holds are steps of its slow motion)."""
    keep = np.ones(T.size, bool)
    keep[[100, 101, 900, 2000]] = False
    x = _sine(2.0, 1.0)
    # a hold of one or two periods of a 1 Hz sine of amplitude 2 is a step of at most
    # 2·2π·0.004 = 0.05: its power above 50 Hz over the run is far below 1e-4
    assert high_frequency_power(T[keep], x[keep], CUTOFF_HZ) < 1e-4
    assert high_frequency_power(T[keep], _sine(2.0, 120.0)[keep], CUTOFF_HZ) == \
        pytest.approx(2.0, rel=0.02)  # 2 %: the held samples of the fast sine are wrong


def test_too_short_a_run_gives_nan_and_bad_input_raises():
    assert math.isnan(high_frequency_power(T[:3], np.zeros(3), CUTOFF_HZ))
    with pytest.raises(ValueError, match="cutoff_hz must be"):
        high_frequency_power(T, np.zeros(T.size), 0.0)
    with pytest.raises(ValueError, match=r"x must be \[n\] or \[n, m\]"):
        high_frequency_power(T, np.zeros(5), CUTOFF_HZ)
    with pytest.raises(ValueError, match="hf_cutoff_hz must be"):
        AnalysisConfig(hf_cutoff_hz=-1.0)
