"""Load spectra by ASTM E1049-85 rainflow counting (seed section 2.2.1, Eqs. 13-14).

The reversals (turning points) are extracted vectorised with NumPy; the counting itself is
the ``rainflow`` package's ASTM E1049-85 section 5.4.4 implementation, fed with the
reversals only (a 100 Hz signal has far fewer turning points than samples). Cycles whose
range is below a fraction (2 %) of the signal's maximum absolute value are removed, as the
seed's rainflow filter does. Counts go into bins shared by model and measurement, with edges
taken from the *measured* signal, both by cycle range and by cycle mean level.

The seed's Fig. 7 reads as levels (FT1 55-95 kN against a mean force of 74-94 kN), so the
NRMSE of Eq. (13) and the AC of Eq. (14) are computed on the level (cycle-mean) spectrum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rainflow
from jaxtyping import Float

__all__ = [
    "Cycles",
    "SpectrumComparison",
    "accumulation_ratio",
    "compare_spectra",
    "count_cycles",
    "nrmse",
    "nrmse_bootstrap",
    "reversals",
]


def reversals(signal: Float[np.ndarray, " n"]) -> tuple[np.ndarray, np.ndarray]:
    """Turning points of ``signal`` (first and last samples included), vectorised.

    Plateaus are collapsed to their first sample, as ASTM E1049 does; NaN samples are not
    allowed (split the record into segments first). Returns (indices, values).
    """
    x = np.asarray(signal, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"reversals: expected a 1-D signal, got shape {x.shape}")
    if np.isnan(x).any():
        raise ValueError("reversals: the signal contains NaN; count each valid segment separately")
    if x.size < 2:
        return np.arange(x.size), x.copy()
    # drop repeated samples (plateaus) but remember where each run starts
    keep = np.concatenate(([True], np.diff(x) != 0.0))
    idx = np.flatnonzero(keep)
    y = x[idx]
    if y.size < 3:
        # the last sample always closes the sequence (ASTM: both ends are reversals)
        ends = np.array([0, x.size - 1])
        return ends, x[ends]
    d = np.diff(y)
    turning = np.flatnonzero(d[:-1] * d[1:] < 0) + 1
    sel = np.concatenate(([0], turning, [y.size - 1]))
    out_idx = idx[sel]
    out_idx[-1] = x.size - 1  # the end of the record, even inside a final plateau
    return out_idx, x[out_idx]


@dataclass(frozen=True)
class Cycles:
    """Rainflow cycles: range, mean level and count (0.5 for a half cycle)."""

    range: np.ndarray
    mean: np.ndarray
    count: np.ndarray

    @property
    def total(self) -> float:
        return float(self.count.sum())


def count_cycles(signal: Float[np.ndarray, " n"], min_range_fraction: float = 0.02) -> Cycles:
    """ASTM E1049-85 rainflow cycles of ``signal``, cycles under ``min_range_fraction`` of max |signal| removed."""
    _, rev = reversals(signal)
    if rev.size < 2:
        empty = np.zeros(0)
        return Cycles(empty, empty, empty)
    rows = np.array([(r, m, c) for r, m, c, _, _ in rainflow.extract_cycles(rev)], dtype=np.float64)
    if rows.size == 0:
        empty = np.zeros(0)
        return Cycles(empty, empty, empty)
    threshold = min_range_fraction * float(np.max(np.abs(signal)))
    keep = rows[:, 0] >= threshold
    return Cycles(rows[keep, 0], rows[keep, 1], rows[keep, 2])


def _histogram(values: np.ndarray, weights: np.ndarray, edges: np.ndarray) -> np.ndarray:
    # values outside the measured edges fall into the end bins: a model cycle above the measured
    # maximum must still count, not vanish
    i = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, edges.size - 2)
    return np.bincount(i, weights=weights, minlength=edges.size - 1)


def nrmse(n_mod: np.ndarray, n_meas: np.ndarray, norm: float | None = None) -> float:
    """Eq. (13): RMS of the count differences over the range of the measured counts."""
    n_mod, n_meas = np.asarray(n_mod, float), np.asarray(n_meas, float)
    span = float(n_meas.max() - n_meas.min()) if norm is None else norm
    if span <= 0:
        return float("nan")
    return float(np.sqrt(np.mean((n_mod - n_meas) ** 2)) / span)


def nrmse_bootstrap(
    n_mod: np.ndarray, n_meas: np.ndarray, n_boot: int = 1000, seed: int = 0, level: float = 0.95
) -> tuple[float, float]:
    """Bootstrap CI of Eq. (13): resample the paired bin counts, same normalisation (seed section 2.2.1)."""
    n_mod, n_meas = np.asarray(n_mod, float), np.asarray(n_meas, float)
    span = float(n_meas.max() - n_meas.min())
    if span <= 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, n_mod.size, size=(n_boot, n_mod.size))
    values = np.sqrt(np.mean((n_mod[pick] - n_meas[pick]) ** 2, axis=1)) / span
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(values, [a, 1.0 - a])
    return float(lo), float(hi)


def accumulation_ratio(n_mod: np.ndarray, n_meas: np.ndarray, levels: np.ndarray) -> float:
    """Eq. (14): accumulated force cycles of the model over the measured, on shared level bins."""
    den = float(np.sum(np.asarray(n_meas) * levels))
    return float(np.sum(np.asarray(n_mod) * levels) / den) if den != 0 else float("nan")


@dataclass(frozen=True)
class SpectrumComparison:
    """Model and measured load spectra on shared bins, and the seed's Eq. 13-14 indicators."""

    range_edges: np.ndarray
    range_counts_model: np.ndarray
    range_counts_measured: np.ndarray
    level_edges: np.ndarray
    level_counts_model: np.ndarray
    level_counts_measured: np.ndarray
    nrmse: float
    nrmse_ci: tuple[float, float]
    ac: float
    cycles_model: float
    cycles_measured: float
    cycles_per_min_model: float
    cycles_per_min_measured: float


def compare_spectra(
    model: Float[np.ndarray, " n"],
    measured: Float[np.ndarray, " n"],
    duration_s: float,
    n_bins: int = 64,
    min_range_fraction: float = 0.02,
    n_boot: int = 1000,
    seed: int = 0,
) -> SpectrumComparison:
    """Rainflow spectra of model and measurement on ``n_bins`` bins whose edges come from the measurement."""
    cyc_mod = count_cycles(model, min_range_fraction)
    cyc_meas = count_cycles(measured, min_range_fraction)
    meas = np.asarray(measured, float)
    range_edges = np.linspace(0.0, max(float(cyc_meas.range.max(initial=0.0)), 1e-12), n_bins + 1)
    level_edges = np.linspace(float(meas.min()), float(meas.max()) + 1e-12, n_bins + 1)
    r_mod = _histogram(cyc_mod.range, cyc_mod.count, range_edges)
    r_meas = _histogram(cyc_meas.range, cyc_meas.count, range_edges)
    l_mod = _histogram(cyc_mod.mean, cyc_mod.count, level_edges)
    l_meas = _histogram(cyc_meas.mean, cyc_meas.count, level_edges)
    centres = 0.5 * (level_edges[:-1] + level_edges[1:])
    minutes = duration_s / 60.0
    return SpectrumComparison(
        range_edges=range_edges,
        range_counts_model=r_mod,
        range_counts_measured=r_meas,
        level_edges=level_edges,
        level_counts_model=l_mod,
        level_counts_measured=l_meas,
        nrmse=nrmse(l_mod, l_meas),
        nrmse_ci=nrmse_bootstrap(l_mod, l_meas, n_boot=n_boot, seed=seed),
        ac=accumulation_ratio(l_mod, l_meas, centres),
        cycles_model=cyc_mod.total,
        cycles_measured=cyc_meas.total,
        cycles_per_min_model=cyc_mod.total / minutes if minutes > 0 else float("nan"),
        cycles_per_min_measured=cyc_meas.total / minutes if minutes > 0 else float("nan"),
    )
