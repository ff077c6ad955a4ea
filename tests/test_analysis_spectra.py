"""Rainflow load spectra and validation statistics (seed Eqs. 8-14)."""

from __future__ import annotations

import numpy as np
import pytest
import rainflow
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxcvt.analysis.spectra import (
    accumulation_ratio,
    compare_spectra,
    count_cycles,
    nrmse,
    nrmse_bootstrap,
    reversals,
)
from jaxcvt.analysis.validation import bootstrap_median_iqr, error_stats, measured_drawbar_force


def test_astm_e1049_section_5_4_4_example():
    """-2, 1, -3, 5, -1, 3, -4, 4, -2: range 3: 0.5, 4: 1.5, 6: 0.5, 8: 1.0, 9: 0.5 cycles."""
    signal = np.array([-2, 1, -3, 5, -1, 3, -4, 4, -2], dtype=float)
    cycles = count_cycles(signal, min_range_fraction=0.0)
    by_range: dict[float, float] = {}
    for r, c in zip(cycles.range, cycles.count, strict=True):
        by_range[r] = by_range.get(r, 0.0) + c
    assert by_range == {3.0: 0.5, 4.0: 1.5, 6.0: 0.5, 8.0: 1.0, 9.0: 0.5}


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-50, 50), min_size=0, max_size=200))
def test_vectorised_reversals_match_the_library(values):
    x = np.asarray(values, dtype=float)
    _, ours = reversals(x)
    # the library needs two samples; fewer are their own reversals (ASTM: both ends are reversals)
    theirs = np.array([v for _, v in rainflow.reversals(x)], dtype=float) if x.size >= 2 else x
    assert np.array_equal(ours, theirs)
    # counting on our reversals equals the library counting the raw signal (no cycle in under two samples)
    lib = {float(r): float(c) for r, c in rainflow.count_cycles(x)} if x.size >= 2 else {}
    mine = count_cycles(x, min_range_fraction=0.0)
    agg: dict[float, float] = {}
    for r, c in zip(mine.range, mine.count, strict=True):
        agg[float(r)] = agg.get(float(r), 0.0) + float(c)
    assert agg == lib


def test_reversals_reject_nan():
    with pytest.raises(ValueError, match="NaN"):
        reversals(np.array([0.0, np.nan, 1.0]))


def test_small_cycles_removed():
    t = np.linspace(0, 600, 60001)
    big = 50e3 + 20e3 * np.sin(2 * np.pi * 0.02 * t)
    ripple = 300.0 * np.sin(2 * np.pi * 3.0 * t)  # 600 N range < 2 % of 70 kN, steeper than the slow wave
    assert count_cycles(big + ripple).total == pytest.approx(count_cycles(big).total, abs=1.0)
    assert count_cycles(big + ripple, min_range_fraction=0.0).total > 100


def test_identical_signals_compare_perfectly():
    rng = np.random.default_rng(1)
    f = 70e3 + np.cumsum(rng.normal(0, 300, 20000))
    cmp = compare_spectra(f, f.copy(), duration_s=200.0, n_boot=200)
    assert cmp.nrmse == 0.0
    assert cmp.ac == pytest.approx(1.0)
    assert cmp.nrmse_ci == (0.0, 0.0)
    assert cmp.cycles_per_min_model == cmp.cycles_per_min_measured > 0
    assert cmp.level_counts_model.shape == (64,)
    assert cmp.range_counts_measured.sum() == pytest.approx(cmp.cycles_measured)


def test_scaled_model_shows_in_ac_and_nrmse():
    rng = np.random.default_rng(2)
    f = 60e3 + np.cumsum(rng.normal(0, 300, 20000))
    cmp = compare_spectra(1.05 * f, f, duration_s=200.0, n_boot=200)
    assert 1.0 < cmp.ac < 1.2
    assert cmp.nrmse > 0.0
    lo, hi = cmp.nrmse_ci
    assert lo <= cmp.nrmse * 1.5 and hi >= lo


def test_eq13_eq14_by_hand():
    n_meas = np.array([0.0, 2.0, 4.0])
    n_mod = np.array([1.0, 2.0, 3.0])
    assert nrmse(n_mod, n_meas) == pytest.approx(np.sqrt(2.0 / 3.0) / 4.0)
    levels = np.array([10.0, 20.0, 30.0])
    assert accumulation_ratio(n_mod, n_meas, levels) == pytest.approx((10 + 40 + 90) / (40 + 120))
    lo, hi = nrmse_bootstrap(n_mod, n_meas, n_boot=500)
    assert 0.0 <= lo <= hi <= 1.0 / 4.0 + 1e-12


def test_eq8_front_axle_uses_both_front_wheels():
    fl, fr, rl, rr = (np.array([1.0, 1.0]), np.array([10.0, 10.0]), np.array([100.0, 100.0]), np.array([1e3, 1e3]))
    out = measured_drawbar_force(fl, fr, rl, rr, np.array([True, False]))
    assert out.tolist() == [1111.0, 1100.0]


def test_error_stats_and_bootstrap():
    rng = np.random.default_rng(3)
    meas = 50e3 + rng.normal(0, 5e3, 5000)
    model = meas + 500.0 + rng.normal(0, 1e3, 5000)
    s = error_stats(model, meas, dt=0.01, n_boot=300)
    assert s.med_N == pytest.approx(500.0, abs=80.0)
    assert s.iqr_N == pytest.approx(2 * 0.6745 * 1e3, rel=0.1)
    assert s.med_ci_N[0] < s.med_N < s.med_ci_N[1]
    assert s.iqr_ci_N[0] < s.iqr_N < s.iqr_ci_N[1]
    med_ci, iqr_ci = bootstrap_median_iqr(np.full(100, 3.0), n_boot=50)
    assert med_ci == (3.0, 3.0) and iqr_ci == (0.0, 0.0)
    nan_stats = error_stats(np.array([np.nan]), np.array([1.0]), dt=0.01)
    assert nan_stats.n == 0 and np.isnan(nan_stats.med_N)
