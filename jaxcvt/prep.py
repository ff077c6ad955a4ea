"""Preprocessing of decoded J1939 signals into the 100 Hz inputs of the model (seed section 2.1.2).

The steps, in this order (docs/prep.md has the details):

1. **Sources.** Each quantity comes from one (SPN, source address), chosen by ``[can]``:
   engine signals from ``engine_source``, ETC1 from ``transmission_source``, speeds, CM3 and
   PTODE from ``vehicle_source`` (``-1``: the source with most valid samples). ``V_th`` from CCVS1
   (SPN 84) or WBSD (1862); ``V_grd`` from GBSD (1859), VDS (517) or a GNSS sidecar
   (:func:`read_gnss_csv`, :func:`read_nmea`); ``omega_pin`` from ETC1 (191) or, where the log has
   no ETC1, derived from ``V_th`` through the rear axle ratio and rolling radius (flagged).
2. **Resampling** onto the absolute grid ``t_k = k / fs``. Segments are the stretches where the
   engine speed (SPN 190) has samples no further apart than ``gap_max``; a longer gap ends the
   segment and nothing is interpolated across it. Continuous signals: splines offline; zero-order
   hold of the past in causal mode. Discrete signals (transfer case, PTO): zero-order hold.
   Held signals: reference torque (hold the last value; NaN before the first one) and fuel
   temperature (hold for ``slow_hold_max``).
3. **Filtering** of the continuous signals (engine speed, percent torques, fuel rate, speeds) by
   a Butterworth low-pass of order ``filter_order`` at ``cutoff`` Hz: zero-phase
   (:func:`scipy.signal.sosfiltfilt`) per segment and finite run offline; causal
   (:func:`scipy.signal.sosfilt` with carried state) in streaming mode.
4. **Engine torque**, on the filtered signals: Eq. (1) gross torque, Eq. (2) gross power, Eq. (3)
   parasitic powers (seed Table 4, ``[parasitic]``), Eq. (4) net transmission input torque.
5. **Slip** Eq. (7), ``four_wd`` from SPN 2796, ``pto`` from SPN 3948 (PTO-active samples are
   flagged, counted and excluded by :func:`usable`), and the :class:`Flag` bit mask.

One causal implementation: ``preprocess(..., causal=True)`` pushes the whole log into a
:class:`CausalPreprocessor` and pulls once, so a live feed that pushes batch by batch gets the
same samples.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import enum
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
import pandas as pd
from jaxtyping import Bool, Float
from scipy import interpolate, signal

from jaxcvt import units
from jaxcvt.config import Params, PowerRegression, Prep
from jaxcvt.errors import CanDecodeError, ConfigError, LogFormatError

__all__ = [
    "EXCLUDE",
    "GNSS_SOURCE",
    "PREP_COLUMNS",
    "PREP_UNITS",
    "CausalPreprocessor",
    "Flag",
    "GnssTrack",
    "PrepReport",
    "gross_power",
    "gross_torque",
    "net_torque",
    "parasitic_power",
    "preprocess",
    "read_gnss",
    "read_gnss_csv",
    "read_nmea",
    "slip",
    "usable",
]

# --------------------------------------------------------------------------- vocabulary

#: Output columns, named as the simulator's truth file names them.
PREP_COLUMNS = (
    "time",
    "omega_ice",
    "T_ice",
    "T_ref",
    "omega_pin",
    "V_th",
    "V_grd",
    "slip",
    "four_wd",
    "pto",
    "fuel_rate",
    "theta_f",
    "segment",
    "flags",
)

#: Unit of each output column (written into the Parquet schema metadata by ``jaxcvt decode``).
PREP_UNITS: dict[str, str] = {
    "time": "s",
    "omega_ice": "rad/s",
    "T_ice": "N m",
    "T_ref": "N m",
    "omega_pin": "rad/s",
    "V_th": "m/s",
    "V_grd": "m/s",
    "slip": "-",
    "four_wd": "bool",
    "pto": "bool",
    "fuel_rate": "m^3/s",
    "theta_f": "K",
    "segment": "-",
    "flags": "bit mask, jaxcvt.prep.Flag",
}


class Flag(enum.IntFlag):
    """Bits of the ``flags`` column. A row may carry several."""

    SEGMENT_START = 1 << 0  #: first sample of a segment (log start or after a gap > gap_max)
    WARMUP = 1 << 1  #: causal mode: a filtered signal started less than one settling time ago
    UNFILTERED = 1 << 2  #: offline: a run too short for the zero-phase filter, left unfiltered
    T_REF_UNKNOWN = 1 << 3  #: no reference torque (SPN 544) received yet: T_ref, T_ice NaN
    ENGINE_STOPPED = 1 << 4  #: omega_ice below prep.omega_ice_min: T_ice NaN (Eq. 4 divides by it)
    TORQUE_MISSING = 1 << 5  #: percent torque (513) or friction torque (514) missing: T_ice NaN
    PTO_ACTIVE = 1 << 6  #: at least one PTO engaged (SPN 3948 = 1): excluded, as the seed does
    PTO_UNKNOWN = 1 << 7  #: PTO state missing, error or not available: pto is False here
    FOUR_WD_UNKNOWN = 1 << 8  #: transfer case (2796) missing, neutral excluded, error or n/a: four_wd False
    PIN_DERIVED = 1 << 9  #: omega_pin derived from V_th (axle ratio, rolling radius), no ETC1
    PIN_MISSING = 1 << 10  #: omega_pin NaN
    V_TH_MISSING = 1 << 11  #: V_th NaN
    V_GRD_MISSING = 1 << 12  #: V_grd NaN
    SLIP_UNDEFINED = 1 << 13  #: slip NaN: |V_th| below prep.V_th_min or a speed missing
    FUEL_MISSING = 1 << 14  #: fuel_rate NaN
    THETA_F_MISSING = 1 << 15  #: theta_f NaN


#: Rows carrying any of these bits are not usable for the estimate (see :func:`usable`).
EXCLUDE = Flag.PTO_ACTIVE | Flag.T_REF_UNKNOWN | Flag.ENGINE_STOPPED | Flag.TORQUE_MISSING | Flag.PIN_MISSING

#: The pseudo (SPN, source address) under which a GNSS sidecar's speed is pushed.
GNSS_SOURCE = (-1, -1)

# SPNs (j1939-signals.md)
_SPN_OMEGA_ICE = 190
_SPN_T_PCT = 513
_SPN_T_F_PCT = 514
_SPN_T_REF = 544
_SPN_FUEL_RATE = 183
_SPN_THETA_F_HR = 5540
_SPN_THETA_F = 174
_SPN_OMEGA_PIN = 191
_SPN_V_CCVS1 = 84
_SPN_V_WBSD = 1862
_SPN_V_GBSD = 1859
_SPN_V_VDS = 517
_SPN_TRANSFER_CASE = 2796
_SPN_PTO = 3948


Kind = Literal["continuous", "discrete", "held"]


@dataclass(frozen=True)
class _Channel:
    """One internal input channel: which SPN, whose source address, how it is resampled."""

    name: str
    spn: int
    role: Literal["engine", "transmission", "vehicle", "gnss"]
    kind: Kind


def _channels(prep: Prep, gnss: bool) -> list[_Channel]:
    """The input channels prep reads, with the V_th and V_grd sources that ``[prep]`` selects."""
    v_th_spn = _SPN_V_CCVS1 if prep.v_th_source == "ccvs1" else _SPN_V_WBSD
    chans = [
        _Channel("omega_ice", _SPN_OMEGA_ICE, "engine", "continuous"),
        _Channel("T_pct", _SPN_T_PCT, "engine", "continuous"),
        _Channel("T_f_pct", _SPN_T_F_PCT, "engine", "continuous"),
        _Channel("fuel_rate", _SPN_FUEL_RATE, "engine", "continuous"),
        _Channel("omega_pin", _SPN_OMEGA_PIN, "transmission", "continuous"),
        _Channel("V_th", v_th_spn, "vehicle", "continuous"),
        _Channel("T_ref", _SPN_T_REF, "engine", "held"),
        _Channel("theta_f_hr", _SPN_THETA_F_HR, "engine", "held"),
        _Channel("theta_f_lo", _SPN_THETA_F, "engine", "held"),
        _Channel("transfer_case", _SPN_TRANSFER_CASE, "vehicle", "discrete"),
        _Channel("pto_state", _SPN_PTO, "vehicle", "discrete"),
    ]
    if gnss or prep.v_grd_source == "gnss":
        chans.append(_Channel("V_grd", GNSS_SOURCE[0], "gnss", "continuous"))
    else:
        spn = _SPN_V_GBSD if prep.v_grd_source == "gbsd" else _SPN_V_VDS
        chans.append(_Channel("V_grd", spn, "vehicle", "continuous"))
    return chans


#: The internal channels :func:`_assemble` combines into the output columns.
_ASSEMBLED = (
    "omega_ice",
    "T_pct",
    "T_f_pct",
    "T_ref",
    "omega_pin",
    "V_th",
    "V_grd",
    "fuel_rate",
    "theta_f_hr",
    "theta_f_lo",
    "transfer_case",
    "pto_state",
)
_FILTERED = ("omega_ice", "T_pct", "T_f_pct", "fuel_rate", "omega_pin", "V_th", "V_grd")


# --------------------------------------------------------------------------- inputs


class SignalLike(Protocol):
    """What prep reads from one decoded signal (``jaxcvt.can.decode.SignalSeries``)."""

    spn: int
    source_address: int
    name: str
    time: Any
    value: Any


class DecodedLogLike(Protocol):
    """What prep reads from a decoded log (``jaxcvt.can.decode.DecodedLog``)."""

    series: Mapping[tuple[int, int], Any]


@dataclass(frozen=True)
class GnssTrack:
    """Speed over ground from a GNSS sidecar, on the CAN log's clock.

    ``time`` in s (already shifted by the ``time_offset`` given to the reader), ``speed`` in m/s
    (NaN where the file had no value), ``source`` names the file, ``bad_lines`` counts lines
    skipped with ``skip_bad=True``, ``void_fixes`` counts fixes the receiver marked invalid.
    """

    time: Float[np.ndarray, " n"]
    speed: Float[np.ndarray, " n"]
    source: str = "<gnss>"
    bad_lines: int = 0
    void_fixes: int = 0

    def shifted(self, offset: float) -> GnssTrack:
        """The same track with ``offset`` seconds added to every time (clock alignment)."""
        return dataclasses.replace(self, time=self.time + float(offset))


# --------------------------------------------------------------------------- physics (one point)


#: A scalar or an array of any shape (the physics below is written for one operating point).
Scalar = float | Float[np.ndarray, "..."]


def gross_torque(T_ref: Scalar, T_pct: Scalar, T_f_pct: Scalar) -> Scalar:
    """Gross engine torque, Eq. (1): ``T_g = T_ref (T_pct - T_f_pct) / 100`` (N m; percent in)."""
    return T_ref * units.from_unit(T_pct - T_f_pct, "percent")


def gross_power(T_g: Scalar, omega_ice: Scalar) -> Scalar:
    """Gross engine power, Eq. (2): ``P_g = T_g omega_ice`` (W)."""
    return T_g * omega_ice


def parasitic_power(omega_ice: Scalar, reg: PowerRegression) -> Scalar:
    """One parasitic absorption, Eq. (3): ``P = beta_0 + beta_1 (omega_ice - mu)/sigma`` (W, Table 4)."""
    return reg.beta_0 + reg.beta_1 * (omega_ice - reg.mu_omega) / reg.sigma_omega


def net_torque(P_g: Scalar, P_p: Scalar, P_l: Scalar, P_c: Scalar, omega_ice: Scalar) -> Scalar:
    """Net transmission input torque, Eq. (4): ``T_ice = (P_g - P_p - P_l - P_c) / omega_ice`` (N m).

    The caller masks ``omega_ice`` near zero (``prep.omega_ice_min``) to NaN; this is the bare formula.
    """
    return (P_g - P_p - P_l - P_c) / omega_ice


def slip(V_th: Scalar, V_grd: Scalar) -> Scalar:
    """Longitudinal slip, Eq. (7): ``s = (V_th - V_grd) / V_th`` (-); the caller masks ``V_th`` ~ 0."""
    return (V_th - V_grd) / V_th


# --------------------------------------------------------------------------- report


@dataclass
class PrepReport:
    """What preprocessing did: counts, sources, what was derived, what is missing."""

    causal: bool
    fs: float
    cutoff: float
    filter_order: int
    samples: int = 0
    segments: int = 0
    gaps: int = 0
    gap_time_s: float = 0.0
    duration_s: float = 0.0
    unfiltered_runs: int = 0
    late_samples: int = 0
    warmup_samples: int = 0
    pto_samples: int = 0
    pto_unknown_samples: int = 0
    usable_samples: int = 0
    nan_counts: dict[str, int] = field(default_factory=dict)
    flag_counts: dict[str, int] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    derived: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    input_samples: dict[str, int] = field(default_factory=dict)
    input_nan: dict[str, int] = field(default_factory=dict)
    input_duplicates: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def pto_share(self) -> float:
        """Share of output samples with a PTO engaged (NaN with no samples)."""
        return self.pto_samples / self.samples if self.samples else math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (for Parquet metadata and ``--json`` output)."""
        d = dataclasses.asdict(self)
        d["pto_share"] = self.pto_share
        return d

    def summary(self) -> str:
        """A few human-readable lines for the CLI."""
        mode = "causal" if self.causal else "zero-phase"
        lines = [
            f"prep: {self.samples} samples at {self.fs:g} Hz ({self.duration_s:.1f} s), {self.segments} segment(s), "
            f"{self.gaps} gap(s) totalling {self.gap_time_s:.1f} s; Butterworth order {self.filter_order} at "
            f"{self.cutoff:g} Hz, {mode}",
            f"prep: PTO engaged in {self.pto_samples} samples ({100 * self.pto_share:.1f} %)"
            if self.samples
            else "prep: no samples",
            f"prep: {self.usable_samples} usable samples (no excluding flag)",
            "prep: sources: " + "; ".join(f"{k} <- {v}" for k, v in self.sources.items()),
        ]
        if self.derived:
            lines.append("prep: derived: " + "; ".join(self.derived))
        if self.missing:
            lines.append("prep: missing (NaN + flag): " + ", ".join(self.missing))
        nan = {k: v for k, v in self.nan_counts.items() if v}
        if nan:
            lines.append("prep: NaN counts: " + ", ".join(f"{k} {v}" for k, v in nan.items()))
        if self.unfiltered_runs:
            lines.append(f"prep: {self.unfiltered_runs} run(s) too short for the zero-phase filter, left unfiltered")
        if self.late_samples:
            lines.append(f"prep: {self.late_samples} sample(s) arrived after their time was emitted (applied late)")
        lines.extend(f"prep: warning: {w}" for w in self.warnings)
        return "\n".join(lines)


class _Tally:
    """Accumulates report counts over the frames a run emits (one frame offline, many streamed)."""

    def __init__(self) -> None:
        self.samples = 0
        self.segments: set[int] = set()
        self.gaps = 0
        self.gap_time = 0.0
        self.nan = dict.fromkeys(PREP_COLUMNS, 0)
        self.flags = {f.name: 0 for f in Flag if f.name is not None}
        self.pto = 0
        self.pto_unknown = 0
        self.usable = 0
        self.last_time: float | None = None

    def add(self, df: pd.DataFrame) -> None:
        n = len(df)
        if n == 0:
            return
        self.samples += n
        self.segments.update(np.unique(df["segment"].to_numpy()).tolist())
        flags = df["flags"].to_numpy().astype(np.int64)
        starts = (flags & int(Flag.SEGMENT_START)) != 0
        t = df["time"].to_numpy()
        idx = np.nonzero(starts)[0]
        for i in idx:
            prev = t[i - 1] if i > 0 else self.last_time
            if prev is not None:
                self.gaps += 1
                self.gap_time += float(t[i] - prev)
        self.last_time = float(t[-1])
        for c in PREP_COLUMNS:
            col = df[c].to_numpy()
            if col.dtype.kind == "f":
                self.nan[c] += int(np.isnan(col).sum())
        for f in Flag:
            if f.name is not None:
                self.flags[f.name] += int(((flags & int(f)) != 0).sum())
        self.pto += int(df["pto"].to_numpy().sum())
        self.pto_unknown += int(((flags & int(Flag.PTO_UNKNOWN)) != 0).sum())
        self.usable += int(usable(df).sum())

    def fill(self, rep: PrepReport) -> None:
        rep.samples = self.samples
        rep.segments = len(self.segments)
        rep.gaps = self.gaps
        rep.gap_time_s = self.gap_time
        rep.duration_s = self.samples / rep.fs
        rep.nan_counts = dict(self.nan)
        rep.flag_counts = dict(self.flags)
        rep.pto_samples = self.pto
        rep.pto_unknown_samples = self.pto_unknown
        rep.usable_samples = self.usable
        rep.warmup_samples = self.flags["WARMUP"]


def usable(df: pd.DataFrame, *, strict: bool = False) -> Bool[np.ndarray, " n"]:
    """Rows fit for the estimate: none of the :data:`EXCLUDE` bits (PTO active, no T_ref, ...) set.

    ``strict`` also drops rows still in the causal filter's warm-up or left unfiltered.
    """
    mask = int(EXCLUDE) | (int(Flag.WARMUP | Flag.UNFILTERED) if strict else 0)
    return (df["flags"].to_numpy().astype(np.int64) & mask) == 0


# --------------------------------------------------------------------------- resampling helpers


def _clean(t: np.ndarray, v: np.ndarray, drop_nan: bool) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Sort by time (stable), drop NaN values if asked, keep the last of equal times.

    Returns times, values, the number of NaN values dropped, the number of duplicates dropped.
    """
    t = np.asarray(t, dtype=np.float64).ravel()
    v = np.asarray(v, dtype=np.float64).ravel()
    if t.shape != v.shape:
        raise CanDecodeError(f"signal has {t.size} times but {v.size} values; the decoder must give one each")
    n_nan = 0
    if drop_nan:
        keep = np.isfinite(v)
        n_nan = int((~keep).sum())
        t, v = t[keep], v[keep]
    keep_t = np.isfinite(t)
    t, v = t[keep_t], v[keep_t]
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    last_of_equal = np.ones(t.size, dtype=bool)
    if t.size > 1:
        last_of_equal[:-1] = t[1:] != t[:-1]
    n_dup = int((~last_of_equal).sum())
    return t[last_of_equal], v[last_of_equal], n_nan, n_dup


def _zoh(t_s: np.ndarray, v_s: np.ndarray, t_grid: np.ndarray, hold_max: float) -> np.ndarray:
    """Zero-order hold: the last sample at or before each grid time, NaN if older than ``hold_max``."""
    out = np.full(t_grid.shape, np.nan)
    if t_s.size == 0 or t_grid.size == 0:
        return out
    idx = np.searchsorted(t_s, t_grid, side="right") - 1
    ok = idx >= 0
    idx_ok = idx[ok]
    age = t_grid[ok] - t_s[idx_ok]
    vals = np.where(age <= hold_max, v_s[idx_ok], np.nan)
    out[ok] = vals
    return out


def _lin_past(t_s: np.ndarray, v_s: np.ndarray, t_grid: np.ndarray, lag: float, gap_max: float) -> np.ndarray:
    """Causal linear interpolation: the signal at ``t - lag`` from samples at or before ``t`` only.

    Between two samples no further apart than ``gap_max`` that have both arrived by ``t`` the value
    is interpolated at ``t - lag``; when the later one has not arrived yet, the last sample is held
    (zero-order hold, NaN once older than ``gap_max``); before the signal's first sample at
    ``t - lag``: NaN. Only samples with time <= t are read, so the output is causal; it lags the
    signal by ``lag`` where the samples come at least every ``lag`` seconds.
    """
    out = np.full(t_grid.shape, np.nan)
    if t_s.size == 0 or t_grid.size == 0:
        return out
    tq = t_grid - lag
    i = np.searchsorted(t_s, tq, side="right") - 1  # last sample at or before t - lag
    j = np.searchsorted(t_s, t_grid, side="right") - 1  # last sample arrived by t
    ok = i >= 0
    i_c = np.clip(i, 0, t_s.size - 1)
    nxt = np.clip(i_c + 1, 0, t_s.size - 1)
    bracket = ok & (j > i)  # the sample after t - lag has arrived by t
    span = t_s[nxt] - t_s[i_c]
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(span > 0, (tq - t_s[i_c]) / span, 0.0)
    interp = v_s[i_c] + w * (v_s[nxt] - v_s[i_c])
    held = v_s[i_c]
    out = np.where(bracket & (span <= gap_max), interp, np.nan)
    hold_ok = ok & ~bracket & (t_grid - t_s[i_c] <= gap_max)
    out = np.where(hold_ok, held, out)
    return out


def _runs(t_s: np.ndarray, gap_max: float) -> list[tuple[int, int]]:
    """Index ranges [i0, i1) of samples no further apart than ``gap_max``."""
    if t_s.size == 0:
        return []
    cut = np.nonzero(np.diff(t_s) > gap_max)[0] + 1
    bounds = np.concatenate([[0], cut, [t_s.size]])
    return [(int(a), int(b)) for a, b in itertools.pairwise(bounds)]


def _k_range(t0: float, t1: float, fs: float) -> tuple[int, int]:
    """Grid indices k (t = k/fs) with t0 <= k/fs <= t1, as [k0, k1)."""
    k0 = math.ceil(t0 * fs)
    while (k0 - 1) / fs >= t0:
        k0 -= 1
    while k0 / fs < t0:
        k0 += 1
    k1 = math.floor(t1 * fs)
    while (k1 + 1) / fs <= t1:
        k1 += 1
    while k1 / fs > t1:
        k1 -= 1
    return k0, k1 + 1


def _interp(t_s: np.ndarray, v_s: np.ndarray, t_grid: np.ndarray, gap_max: float, how: str) -> np.ndarray:
    """Offline interpolation of a continuous signal per run of samples; NaN outside the runs (no bridging)."""
    out = np.full(t_grid.shape, np.nan)
    for a, b in _runs(t_s, gap_max):
        lo = int(np.searchsorted(t_grid, t_s[a], side="left"))
        hi = int(np.searchsorted(t_grid, t_s[b - 1], side="right"))
        if hi <= lo:
            continue
        tt = t_s[a:b] - t_s[a]  # relative time: well-conditioned splines on epoch clocks
        vv = v_s[a:b]
        x = t_grid[lo:hi] - t_s[a]
        if b - a == 1:
            out[lo:hi] = vv[0]
        elif how == "linear" or b - a == 2:
            out[lo:hi] = np.interp(x, tt, vv)
        elif how == "pchip":
            out[lo:hi] = interpolate.PchipInterpolator(tt, vv)(x)
        else:
            out[lo:hi] = interpolate.CubicSpline(tt, vv)(x)
    return out


def _segment_starts(k: np.ndarray, last_k: int | None) -> np.ndarray:
    """A row starts a segment where its grid index does not follow the previous row's."""
    starts = np.ones(k.shape, dtype=bool)
    if k.size:
        starts[1:] = k[1:] != k[:-1] + 1
        starts[0] = last_k is None or k[0] != last_k + 1
    return starts


def _finite_runs(x: np.ndarray, starts: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges of finite values, also cut where a segment starts."""
    fin = np.isfinite(x)
    if not fin.any():
        return []
    # a run begins at a finite sample whose predecessor is non-finite, or at a segment start
    begin = fin & (starts | np.concatenate([[True], ~fin[:-1]]))
    end = fin & np.concatenate([starts[1:] | ~fin[1:], [True]])
    b_idx = np.nonzero(begin)[0]
    e_idx = np.nonzero(end)[0] + 1
    return [(int(a), int(b)) for a, b in zip(b_idx, e_idx, strict=True)]


def _butter(prep: Prep, fs: float) -> np.ndarray:
    """The Butterworth low-pass as second-order sections; the cutoff must lie below Nyquist."""
    if not prep.cutoff < fs / 2:
        raise ConfigError(
            f"prep.cutoff = {prep.cutoff} Hz is not below the Nyquist frequency {fs / 2} Hz of fs = {fs} Hz; "
            "lower the cutoff or raise fs"
        )
    return np.asarray(signal.butter(prep.filter_order, prep.cutoff, btype="low", fs=fs, output="sos"))


def _settling_samples(sos: np.ndarray, tol: float = 0.02) -> int:
    """Samples until the causal filter's step response stays within ``tol`` of its final value."""
    n = 1
    while True:
        n *= 2
        y = signal.sosfilt(sos, np.ones(n))
        if abs(y[-1] - 1.0) < tol / 10:
            bad = np.nonzero(np.abs(y - 1.0) > tol)[0]
            return int(bad[-1] + 1) if bad.size else 0


def _padlen(sos: np.ndarray) -> int:
    """sosfiltfilt's default pad length; a run must be longer than this."""
    n_sections = sos.shape[0]
    return 3 * (2 * n_sections + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum())))


# --------------------------------------------------------------------------- assembling outputs


def _assemble(
    t: np.ndarray,
    seg: np.ndarray,
    starts: np.ndarray,
    ch: Mapping[str, np.ndarray],
    flags: np.ndarray,
    pin_derived: np.ndarray,
    params: Params,
) -> pd.DataFrame:
    """Eq. (1)-(4), Eq. (7), discrete states and flags from resampled, filtered channels (both modes)."""
    prep, dl, par = params.prep, params.driveline, params.parasitic
    flags = flags.astype(np.int64) | np.where(starts, int(Flag.SEGMENT_START), 0)
    omega_ice = ch["omega_ice"]
    T_ref = ch["T_ref"]
    T_g = gross_torque(T_ref, ch["T_pct"], ch["T_f_pct"])  # Eq. (1)
    P_g = gross_power(T_g, omega_ice)  # Eq. (2)
    P_p = parasitic_power(omega_ice, par.precharge)  # Eq. (3)
    P_l = parasitic_power(omega_ice, par.lube)
    P_c = parasitic_power(omega_ice, par.cooling)
    stopped = ~(np.abs(omega_ice) >= prep.omega_ice_min)
    with np.errstate(divide="ignore", invalid="ignore"):
        T_ice = np.where(stopped, np.nan, net_torque(P_g, P_p, P_l, P_c, omega_ice))  # Eq. (4)
    flags |= np.where(~np.isfinite(T_ref), int(Flag.T_REF_UNKNOWN), 0)
    flags |= np.where(stopped & np.isfinite(omega_ice), int(Flag.ENGINE_STOPPED), 0)
    flags |= np.where(~(np.isfinite(ch["T_pct"]) & np.isfinite(ch["T_f_pct"])), int(Flag.TORQUE_MISSING), 0)

    V_th = ch["V_th"]
    V_grd = ch["V_grd"]
    # Rear wheel peripheral speed -> rear wheel speed -> pinion speed (seed section 2.1.4)
    omega_pin_wheel = V_th / dl.rolling_radius_rear * dl.rear_axle_ratio
    omega_pin = np.where(pin_derived, omega_pin_wheel, ch["omega_pin"])
    flags |= np.where(pin_derived, int(Flag.PIN_DERIVED), 0)
    flags |= np.where(~np.isfinite(omega_pin), int(Flag.PIN_MISSING), 0)
    flags |= np.where(~np.isfinite(V_th), int(Flag.V_TH_MISSING), 0)
    flags |= np.where(~np.isfinite(V_grd), int(Flag.V_GRD_MISSING), 0)
    moving = np.abs(V_th) >= prep.V_th_min
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(moving, slip(V_th, V_grd), np.nan)  # Eq. (7)
    flags |= np.where(~np.isfinite(s), int(Flag.SLIP_UNDEFINED), 0)

    tc = ch["transfer_case"]
    four_wd = (tc == 1) | (tc == 4)  # 4WD high / 4WD low
    tc_known = (tc == 0) | (tc == 3) | four_wd  # 2WD high / 2WD low / 4WD; neutral, error, n/a: unknown
    flags |= np.where(~tc_known, int(Flag.FOUR_WD_UNKNOWN), 0)
    ps = ch["pto_state"]
    pto = ps == 1
    flags |= np.where(pto, int(Flag.PTO_ACTIVE), 0)
    flags |= np.where(~((ps == 0) | pto), int(Flag.PTO_UNKNOWN), 0)

    fuel = ch["fuel_rate"]
    flags |= np.where(~np.isfinite(fuel), int(Flag.FUEL_MISSING), 0)
    theta_f = np.where(np.isfinite(ch["theta_f_hr"]), ch["theta_f_hr"], ch["theta_f_lo"])
    flags |= np.where(~np.isfinite(theta_f), int(Flag.THETA_F_MISSING), 0)

    df = pd.DataFrame(
        {
            "time": t,
            "omega_ice": omega_ice,
            "T_ice": T_ice,
            "T_ref": T_ref,
            "omega_pin": omega_pin,
            "V_th": V_th,
            "V_grd": V_grd,
            "slip": s,
            "four_wd": four_wd,
            "pto": pto,
            "fuel_rate": fuel,
            "theta_f": theta_f,
            "segment": seg.astype(np.int64),
            "flags": flags.astype(np.uint32),
        },
        columns=list(PREP_COLUMNS),
    )
    df.attrs["units"] = dict(PREP_UNITS)
    return df


# --------------------------------------------------------------------------- source selection


def _role_sa(params: Params, role: str) -> int:
    """The configured source address of a signal group (``[can]``; -1: the busiest source)."""
    can = params.can
    return {"engine": can.engine_source, "transmission": can.transmission_source, "vehicle": can.vehicle_source}[role]


def _pick(decoded: DecodedLogLike, spn: int, sa: int) -> tuple[int, int] | None:
    """The (spn, sa) key to use: the configured source, or with sa = -1 the busiest finite source."""
    keys = [k for k in decoded.series if k[0] == spn]
    if sa >= 0:
        return (spn, sa) if (spn, sa) in decoded.series else None
    if not keys:
        return None

    def finite_count(k: tuple[int, int]) -> int:
        return int(np.isfinite(np.asarray(decoded.series[k].value, dtype=np.float64)).sum())

    return max(sorted(keys), key=finite_count)


def _describe(key: tuple[int, int], s: Any) -> str:
    name = getattr(s, "name", "") or ""
    return f"SPN {key[0]} SA {key[1]}" + (f" ({name})" if name else "")


# --------------------------------------------------------------------------- the causal preprocessor


@dataclass
class _State:
    """One channel's streaming state."""

    chan: _Channel
    key: tuple[int, int] | None  # locked (spn, sa); None until the first sample with sa = -1
    hold: float
    lag: float = 0.0
    pend_t: list[np.ndarray] = field(default_factory=list)
    pend_v: list[np.ndarray] = field(default_factory=list)
    tail_t: np.ndarray = field(default_factory=lambda: np.empty(0))  # samples still needed by later rows
    tail_v: np.ndarray = field(default_factory=lambda: np.empty(0))
    first_t: float = math.inf
    zi: np.ndarray | None = None
    run_len: int = 0
    n_in: int = 0
    n_nan: int = 0


class CausalPreprocessor:
    """Streaming preprocessing with state: push decoded samples, pull 100 Hz rows.

    Contract: before ``pull(until)``, every sample with ``time <= until`` has been pushed. A sample
    pushed later than that is counted in ``report.late_samples`` and held from the next grid time
    on (it cannot change rows already emitted). Resampling is causal (zero-order hold of the past,
    never an interpolation over later samples); the Butterworth filter runs forward with its state
    carried across pulls (``sosfilt`` with ``zi``), restarted at a segment start or after a gap in
    a signal (initial state: steady state at the first value), and the first settling time of each
    restart is flagged ``WARMUP``.

    ``sources`` maps channel names (``omega_ice``, ``T_pct``, ``T_f_pct``, ``fuel_rate``,
    ``omega_pin``, ``V_th``, ``T_ref``, ``theta_f_hr``, ``theta_f_lo``, ``transfer_case``,
    ``pto_state``, ``V_grd``) to a fixed (spn, source address); the others follow
    ``[can]``, where a source address of -1 locks onto the first source seen. ``pin_mode`` "auto" uses ETC1
    for rows at or after its first sample and the wheel-derived speed before.
    """

    def __init__(
        self,
        params: Params,
        *,
        fs: float | None = None,
        sources: Mapping[str, tuple[int, int]] | None = None,
        pin_mode: Literal["auto", "etc1", "wheel"] | None = None,
        gnss: bool = False,
    ) -> None:
        self.params = params
        prep = params.prep
        self.fs = float(fs if fs is not None else prep.fs)
        if not (self.fs > 0 and math.isfinite(self.fs)):
            raise ConfigError(f"sample rate fs = {fs} must be a positive number of Hz")
        self.sos = _butter(prep, self.fs)
        self.n_warm = _settling_samples(self.sos)
        self.pin_mode = pin_mode or prep.omega_pin_source
        sources = dict(sources or {})
        self._states: dict[str, _State] = {}
        for ch in _channels(prep, gnss):
            if ch.name in sources:
                key: tuple[int, int] | None = tuple(sources[ch.name])  # type: ignore[assignment]
            elif ch.role == "gnss":
                key = GNSS_SOURCE
            else:
                sa = _role_sa(params, ch.role)
                key = (ch.spn, sa) if sa >= 0 else None
            hold = {"continuous": prep.gap_max, "discrete": prep.gap_max, "held": prep.slow_hold_max}[ch.kind]
            if ch.name == "T_ref":
                hold = math.inf  # a constant of the engine: held from its first arrival on
            lag = prep.causal_lag if ch.kind == "continuous" else 0.0
            self._states[ch.name] = _State(ch, key, hold, lag)
        self._next_k: int | None = None
        self._last_k: int | None = None
        self._until = -math.inf
        self._seg = -1
        self._tally = _Tally()
        self._late = 0
        self.report = PrepReport(causal=True, fs=self.fs, cutoff=prep.cutoff, filter_order=prep.filter_order)

    # ------------------------------------------------------------------ push

    def _targets(self, spn: int, sa: int) -> list[_State]:
        out = []
        for st in self._states.values():
            if st.key is None and st.chan.spn == spn and st.chan.role != "gnss":
                st.key = (spn, sa)  # sa = -1 in [prep]: lock onto the first source seen
            if st.key == (spn, sa):
                out.append(st)
        return out

    def push(self, spn: int, source_address: int, time: Any, value: Any) -> None:
        """Add samples (scalars or equal-length arrays, SI units) of one SPN from one source."""
        targets = self._targets(int(spn), int(source_address))
        if not targets:
            return
        t = np.atleast_1d(np.asarray(time, dtype=np.float64)).ravel()
        v = np.atleast_1d(np.asarray(value, dtype=np.float64)).ravel()
        if v.size == 1 and t.size != 1:
            v = np.full(t.shape, v[0])  # one value for every time
        if t.shape != v.shape:
            raise CanDecodeError(
                f"push(spn={spn}, source_address={source_address}): {t.size} times but {v.size} values"
            )
        for st in targets:
            tt, vv = t, v
            st.n_in += tt.size
            # a sample without a time, or a missing value of a continuous or held signal, is no sample
            keep = np.isfinite(tt) & (np.isfinite(vv) | (st.chan.kind == "discrete"))
            st.n_nan += int((~keep).sum())
            tt, vv = tt[keep], vv[keep]
            late = tt <= self._until
            if late.any():
                self._late += int(late.sum())
                tt = np.where(late, np.nextafter(self._until, math.inf), tt)
            if tt.size:
                st.pend_t.append(tt)
                st.pend_v.append(vv)

    def push_series(self, series: SignalLike) -> None:
        """Add a decoded :class:`SignalSeries` (``spn``, ``source_address``, ``time``, ``value``)."""
        self.push(series.spn, series.source_address, series.time, series.value)

    def push_gnss(self, time: Any, speed: Any) -> None:
        """Add GNSS speed-over-ground samples (s on the log's clock, m/s)."""
        self.push(GNSS_SOURCE[0], GNSS_SOURCE[1], time, speed)

    # ------------------------------------------------------------------ pull

    def _take(self, st: _State, until: float) -> tuple[np.ndarray, np.ndarray]:
        """The channel's samples usable now: the carried last one plus pending ones up to ``until``."""
        if st.pend_t:
            t = np.concatenate(st.pend_t)
            v = np.concatenate(st.pend_v)
            order = np.argsort(t, kind="stable")
            t, v = t[order], v[order]
            n_now = int(np.searchsorted(t, until, side="right"))
            st.pend_t = [t[n_now:]] if n_now < t.size else []
            st.pend_v = [v[n_now:]] if n_now < t.size else []
            t, v = t[:n_now], v[:n_now]
        else:
            t = v = np.empty(0)
        if t.size:
            st.first_t = min(st.first_t, float(t[0]))
        if st.tail_t.size:
            t = np.concatenate([st.tail_t, t])
            v = np.concatenate([st.tail_v, v])
        # keep what later rows can still reach: the last sample at or before until - lag, and all after it
        i0 = max(0, int(np.searchsorted(t, until - st.lag, side="right")) - 1)
        st.tail_t, st.tail_v = t[i0:], v[i0:]
        return t, v

    def _grid(self, t_core: np.ndarray, until: float) -> np.ndarray:
        """Candidate grid indices: within gap_max after each run of engine-speed samples, up to ``until``."""
        fs, gap = self.fs, self.params.prep.gap_max
        k_max = math.floor(until * fs)
        while k_max / fs > until:
            k_max -= 1
        while (k_max + 1) / fs <= until:
            k_max += 1
        parts = []
        for a, b in _runs(t_core, gap):
            k0, k1 = _k_range(t_core[a], t_core[b - 1] + gap, fs)
            if self._next_k is not None:
                k0 = max(k0, self._next_k)
            k1 = min(k1, k_max + 1)
            if k1 > k0:
                parts.append(np.arange(k0, k1, dtype=np.int64))
        self._next_k = max(self._next_k if self._next_k is not None else -(2**62), k_max + 1)
        return np.concatenate(parts) if parts else np.empty(0, dtype=np.int64)

    def pull(self, until_time: float) -> pd.DataFrame:
        """Emit the rows of every grid time ``k/fs <= until_time`` not emitted yet (inside segments)."""
        until = float(until_time)
        if until < self._until:
            raise CanDecodeError(f"pull({until}) goes back before the previous pull({self._until}); time must advance")
        samples = {name: self._take(st, until) for name, st in self._states.items()}
        self._until = until
        k = self._grid(samples["omega_ice"][0], until)
        t = k / self.fs
        ch = {name: self._resample(self._states[name], ts, vs, t) for name, (ts, vs) in samples.items()}
        inside = np.isfinite(ch["omega_ice"])
        k, t = k[inside], t[inside]
        ch = {name: x[inside] for name, x in ch.items()}
        starts = _segment_starts(k, self._last_k)
        seg = self._seg + np.cumsum(starts)
        if k.size:
            self._seg = int(seg[-1])
            self._last_k = int(k[-1])
        flags = np.zeros(k.shape, dtype=np.int64)
        # pinion speed source, per row (auto: ETC1 from its first sample on)
        if self.pin_mode == "etc1":
            pin_derived = np.zeros(k.shape, dtype=bool)
        elif self.pin_mode == "wheel":
            pin_derived = np.ones(k.shape, dtype=bool)
        else:
            pin_derived = t < self._states["omega_pin"].first_t
        for name in _FILTERED:
            if name == "omega_pin" and self.pin_mode == "wheel":
                continue
            x = ch[name]
            y, warm = self._filter(self._states[name], x, starts)
            ch[name] = y
            flags |= np.where(warm, int(Flag.WARMUP), 0)
        df = _assemble(t, seg, starts, ch, flags, pin_derived, self.params)
        self._tally.add(df)
        self._tally.fill(self.report)
        self.report.late_samples = self._late
        self.report.input_samples = {n: st.n_in for n, st in self._states.items()}
        self.report.input_nan = {n: st.n_nan for n, st in self._states.items()}
        for n, st in self._states.items():
            if st.n_in and st.key is not None and n not in self.report.sources:
                self.report.sources[n] = "GNSS sidecar" if st.key == GNSS_SOURCE else f"SPN {st.key[0]} SA {st.key[1]}"
        return df

    def _resample(self, st: _State, ts: np.ndarray, vs: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Causal resampling of one channel: zero-order hold, or linear interpolation of the past at t - lag."""
        if st.lag > 0:
            return _lin_past(ts, vs, t, st.lag, st.hold)
        return _zoh(ts, vs, t, st.hold)

    def _filter(self, st: _State, x: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Causal Butterworth with carried state over the finite runs of ``x``; also the warm-up mask."""
        y = np.full(x.shape, np.nan)
        warm = np.zeros(x.shape, dtype=bool)
        runs = _finite_runs(x, starts)
        carried = st.zi
        st.zi = None
        for a, b in runs:
            if a == 0 and carried is not None and not starts[0]:
                zi, done = carried, st.run_len
            else:
                zi, done = signal.sosfilt_zi(self.sos) * x[a], 0
            y[a:b], zf = signal.sosfilt(self.sos, x[a:b], zi=zi)
            n_w = max(0, min(b - a, self.n_warm - done))
            warm[a : a + n_w] = True
            if b == x.size:
                st.zi, st.run_len = zf, done + (b - a)
        if x.size == 0:
            st.zi = carried
        return y, warm


# --------------------------------------------------------------------------- offline entry point


def _resolve(
    decoded: DecodedLogLike, params: Params, gnss: GnssTrack | None
) -> tuple[dict[str, tuple[int, int]], Literal["etc1", "wheel"], PrepReport]:
    """Pick each channel's (spn, sa) in a decoded log; the pinion-speed mode; start the report."""
    prep = params.prep
    rep = PrepReport(causal=False, fs=prep.fs, cutoff=prep.cutoff, filter_order=prep.filter_order)
    sources: dict[str, tuple[int, int]] = {}
    use_gnss = gnss is not None or prep.v_grd_source == "gnss"
    if prep.v_grd_source == "gnss" and gnss is None:
        raise ConfigError(
            f"{params.source}: prep.v_grd_source = 'gnss' needs a GNSS sidecar (pass gnss=read_gnss_csv(...) or "
            "read_nmea(...), or --gnss FILE); or choose 'gbsd' or 'vds'"
        )
    for ch in _channels(prep, use_gnss):
        if ch.role == "gnss":
            assert gnss is not None
            sources[ch.name] = GNSS_SOURCE
            note = (
                "" if prep.v_grd_source == "gnss" else f" (given, overrides prep.v_grd_source = '{prep.v_grd_source}')"
            )
            rep.sources["V_grd"] = f"GNSS sidecar {gnss.source}{note}"
            continue
        key = _pick(decoded, ch.spn, _role_sa(params, ch.role))
        if key is None:
            seen = sorted(k[1] for k in decoded.series if k[0] == ch.spn)
            if ch.name == "omega_ice":
                raise CanDecodeError(
                    f"the log has no engine speed (SPN 190) from source address {params.can.engine_source}"
                    + (f"; sources sending it: {seen}: set can.engine_source" if seen else "; it has no EEC1 at all")
                )
            if ch.name == "omega_pin":
                continue  # handled with the pinion-speed mode below
            if ch.name in ("theta_f_hr", "theta_f_lo"):
                continue
            rep.missing.append(
                f"{ch.name} (SPN {ch.spn}" + (f", seen from SA {seen}" if seen else ", not in the log") + ")"
            )
            continue
        sources[ch.name] = key
        rep.sources[ch.name] = _describe(key, decoded.series[key])
    if "theta_f_hr" not in sources and "theta_f_lo" not in sources:
        rep.missing.append("theta_f (SPN 5540 and fallback SPN 174 not in the log)")
    elif "theta_f_hr" not in sources:
        rep.derived.append("theta_f from ET1 SPN 174 (fallback: no EFP SPN 5540)")
    has_etc1 = "omega_pin" in sources and bool(
        np.isfinite(np.asarray(decoded.series[sources["omega_pin"]].value, dtype=np.float64)).any()
    )
    mode: Literal["etc1", "wheel"]
    if prep.omega_pin_source == "etc1" or (prep.omega_pin_source == "auto" and has_etc1):
        mode = "etc1"
        if not has_etc1:
            rep.missing.append("omega_pin (SPN 191, ETC1, not in the log; prep.omega_pin_source = 'etc1')")
    else:
        mode = "wheel"
        why = "no ETC1 in the log" if not has_etc1 else "prep.omega_pin_source = 'wheel'"
        rep.derived.append(f"omega_pin = V_th / rolling_radius_rear * rear_axle_ratio ({why}; flagged PIN_DERIVED)")
        rep.sources["omega_pin"] = "derived from V_th"
    return sources, mode, rep


def _inputs(
    decoded: DecodedLogLike, sources: Mapping[str, tuple[int, int]], gnss: GnssTrack | None
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(time, value) of each selected channel."""
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, key in sources.items():
        if key == GNSS_SOURCE:
            assert gnss is not None
            out[name] = (np.asarray(gnss.time), np.asarray(gnss.speed))
        else:
            s = decoded.series[key]
            out[name] = (np.asarray(s.time), np.asarray(s.value))
    return out


def preprocess(
    decoded: DecodedLogLike,
    params: Params,
    *,
    causal: bool = False,
    gnss: GnssTrack | None = None,
    fs: float | None = None,
) -> tuple[pd.DataFrame, PrepReport]:
    """Preprocess a decoded log into the model's 100 Hz inputs (seed section 2.1.2, Eq. 1-4 and 7).

    Offline (``causal=False``): splines per run of samples, zero-phase Butterworth per segment.
    ``causal=True``: the :class:`CausalPreprocessor` fed the whole log and pulled once up to the
    last engine-speed sample. ``gnss``: a sidecar track for ``V_grd`` (overrides
    ``prep.v_grd_source``). ``fs``: overrides ``prep.fs``. Returns the frame (columns
    :data:`PREP_COLUMNS`, units :data:`PREP_UNITS`, also in ``df.attrs["units"]``) and a report.
    """
    prep = params.prep
    if fs is not None:
        params = dataclasses.replace(params, prep=dataclasses.replace(prep, fs=float(fs)))
        prep = params.prep
    if not (prep.fs > 0 and math.isfinite(prep.fs)):
        raise ConfigError(f"sample rate fs = {prep.fs} must be a positive number of Hz")
    sources, mode, rep = _resolve(decoded, params, gnss)
    inputs = _inputs(decoded, sources, gnss)
    if causal:
        cp = CausalPreprocessor(params, sources=sources, pin_mode=mode, gnss=gnss is not None)
        for name, (t, v) in inputs.items():
            # push each channel once under its own key (two channels never share a key)
            cp.push(sources[name][0], sources[name][1], t, v)
        t_core = np.asarray(inputs["omega_ice"][0], dtype=np.float64)
        v_core = np.asarray(inputs["omega_ice"][1], dtype=np.float64)
        fin = np.isfinite(v_core) & np.isfinite(t_core)
        until = float(t_core[fin].max()) if fin.any() else -math.inf
        df = cp.pull(until) if math.isfinite(until) else _assemble_empty(params)
        crep = cp.report
        crep.sources, crep.derived, crep.missing = rep.sources, rep.derived, rep.missing
        _warn_gnss(crep, gnss, inputs)
        return df, crep
    df = _offline(inputs, mode, params, rep)
    _warn_gnss(rep, gnss, inputs)
    return df, rep


def _assemble_empty(params: Params) -> pd.DataFrame:
    e = np.empty(0)
    ch = {n: e for n in _ASSEMBLED}
    return _assemble(e, np.empty(0, np.int64), np.empty(0, bool), ch, np.empty(0, np.int64), np.empty(0, bool), params)


def _warn_gnss(rep: PrepReport, gnss: GnssTrack | None, inputs: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> None:
    if gnss is None or gnss.time.size == 0:
        return
    t_log = np.asarray(inputs["omega_ice"][0], dtype=np.float64)
    if t_log.size and (gnss.time.max() < t_log.min() or gnss.time.min() > t_log.max()):
        rep.warnings.append(
            f"GNSS track {gnss.source} (t {gnss.time.min():.3f}..{gnss.time.max():.3f} s) does not overlap the log "
            f"(t {t_log.min():.3f}..{t_log.max():.3f} s): V_grd is NaN; check the clock offset (time_offset)"
        )
    if gnss.bad_lines:
        rep.warnings.append(f"GNSS track {gnss.source}: {gnss.bad_lines} bad line(s) skipped")


def _offline(
    inputs: Mapping[str, tuple[np.ndarray, np.ndarray]], mode: str, params: Params, rep: PrepReport
) -> pd.DataFrame:
    """Zero-phase path: splines per run, zero-order hold of discrete/held signals, sosfiltfilt per run."""
    prep = params.prep
    fs = prep.fs
    sos = _butter(prep, fs)
    padlen = _padlen(sos)
    clean: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    kinds = {c.name: c.kind for c in _channels(prep, True)}
    for name, (t, v) in inputs.items():
        tt, vv, n_nan, n_dup = _clean(t, v, drop_nan=kinds[name] != "discrete")
        clean[name] = (tt, vv)
        rep.input_samples[name] = int(np.asarray(t).size)
        rep.input_nan[name] = n_nan
        rep.input_duplicates[name] = n_dup
    t_core = clean["omega_ice"][0]
    parts = []
    for a, b in _runs(t_core, prep.gap_max):
        k0, k1 = _k_range(t_core[a], t_core[b - 1], fs)
        if k1 > k0:
            parts.append(np.arange(k0, k1, dtype=np.int64))
    k = np.concatenate(parts) if parts else np.empty(0, dtype=np.int64)
    t = k / fs
    starts = _segment_starts(k, None)
    seg = np.cumsum(starts) - 1
    ch: dict[str, np.ndarray] = {}
    for name in _ASSEMBLED:
        if name not in clean:
            ch[name] = np.full(t.shape, np.nan)
            continue
        ts, vs = clean[name]
        kind = kinds[name]
        if kind == "continuous":
            ch[name] = _interp(ts, vs, t, prep.gap_max, prep.interp_continuous)
        else:
            hold = math.inf if name == "T_ref" else (prep.gap_max if kind == "discrete" else prep.slow_hold_max)
            ch[name] = _zoh(ts, vs, t, hold)
    flags = np.zeros(t.shape, dtype=np.int64)
    for name in _FILTERED:
        x = ch[name]
        y = x.copy()
        for a, b in _finite_runs(x, starts):
            if b - a > padlen:
                y[a:b] = signal.sosfiltfilt(sos, x[a:b])
            else:
                flags[a:b] |= int(Flag.UNFILTERED)
                rep.unfiltered_runs += 1
        ch[name] = y
    pin_derived = np.full(t.shape, mode == "wheel")
    df = _assemble(t, seg, starts, ch, flags, pin_derived, params)
    tally = _Tally()
    tally.add(df)
    tally.fill(rep)
    return df


# --------------------------------------------------------------------------- GNSS sidecars


def _read_text(path: str | Path) -> tuple[str, str]:
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise LogFormatError(f"{p}: GNSS file not found") from None
    except OSError as exc:
        raise LogFormatError(f"{p}: cannot read the GNSS file: {exc}") from None
    if raw[:2] == b"\x1f\x8b":
        import gzip

        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise LogFormatError(f"{p}: corrupt gzip GNSS file: {exc}") from None
    try:
        return str(p), raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise LogFormatError(
            f"{p}: not a text file (byte {exc.start} is not UTF-8); expected CSV or NMEA text"
        ) from None


def _parse_time(text: str) -> float:
    """Seconds: a plain number, or an ISO 8601 timestamp (UTC unless it carries an offset)."""
    try:
        return float(text)
    except ValueError:
        pass
    ts = _dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    if ts.tzinfo is None:
        ts = ts.replace(tzinfo=_dt.UTC)
    return ts.timestamp()


def read_gnss_csv(path: str | Path, *, time_offset: float = 0.0, skip_bad: bool = False) -> GnssTrack:
    """Read a GNSS speed CSV: a header row with ``time`` (s, or ISO 8601 UTC) and ``speed_m_s`` or ``speed_kmh``.

    Other columns are ignored; separators ``,`` or ``;``. An empty speed is NaN. A bad number, a
    negative or non-finite speed, or a time that runs backwards raises :class:`LogFormatError`
    naming the line, unless ``skip_bad`` (then the line is counted in ``bad_lines`` and skipped).
    ``time_offset`` (s) is added to every time to put the track on the CAN log's clock.
    """
    src, text = _read_text(path)
    lines = text.splitlines()
    first = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")), None)
    if first is None:
        raise LogFormatError(f"{src}: empty GNSS CSV; expected a header with 'time' and 'speed_m_s' or 'speed_kmh'")
    dialect = ";" if lines[first].count(";") > lines[first].count(",") else ","
    try:
        header = [h.strip().lower() for h in next(csv.reader([lines[first]], delimiter=dialect))]
    except (csv.Error, StopIteration) as exc:
        raise LogFormatError(f"{src}: line {first + 1}: unreadable CSV header: {exc}") from None
    if "time" not in header:
        raise LogFormatError(f"{src}: line {first + 1}: header {header} has no 'time' column")
    if "speed_m_s" in header:
        i_v, unit = header.index("speed_m_s"), "m/s"
    elif "speed_kmh" in header:
        i_v, unit = header.index("speed_kmh"), "km/h"
    else:
        raise LogFormatError(f"{src}: line {first + 1}: header {header} has no 'speed_m_s' or 'speed_kmh' column")
    i_t = header.index("time")
    times: list[float] = []
    speeds: list[float] = []
    bad = 0
    for lineno, line in enumerate(lines[first + 1 :], start=first + 2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            try:
                row = next(csv.reader([line], delimiter=dialect))  # one record per line
            except csv.Error as exc:
                raise ValueError(f"unreadable CSV: {exc}") from None
            if len(row) != len(header):
                raise ValueError(f"{len(row)} fields, the header has {len(header)}")
            t = _parse_time(row[i_t].strip())
            if not math.isfinite(t):
                raise ValueError(f"time {row[i_t]!r} is not finite")
            vs = row[i_v].strip()
            v = units.from_unit(float(vs), unit) if vs else math.nan
            if vs and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"speed {vs!r} is not a finite speed >= 0")
            if times and t < times[-1]:
                raise ValueError(f"time {row[i_t]!r} runs backwards (previous line: {times[-1]!r})")
        except ValueError as exc:
            if skip_bad:
                bad += 1
                continue
            raise LogFormatError(f"{src}: line {lineno}: {exc}; fix the line or pass skip_bad (--skip-bad)") from None
        times.append(t)
        speeds.append(v)
    return GnssTrack(
        time=np.asarray(times, dtype=np.float64) + float(time_offset),
        speed=np.asarray(speeds, dtype=np.float64),
        source=src,
        bad_lines=bad,
    )


def read_gnss(path: str | Path, *, time_offset: float = 0.0, skip_bad: bool = False) -> GnssTrack:
    """Read a GNSS sidecar, NMEA 0183 if its first non-blank line starts with ``$``, else the speed CSV.

    The one entry point for a CLI option such as ``--gnss FILE [--gnss-offset S]``.
    """
    _, text = _read_text(path)
    first = next((ln.strip() for ln in text.splitlines() if ln.strip()), "")
    reader = read_nmea if first.startswith("$") else read_gnss_csv
    return reader(path, time_offset=time_offset, skip_bad=skip_bad)


def _nmea_checksum_ok(sentence: str) -> bool:
    body, star, cs = sentence[1:].partition("*")
    if not star:
        return True  # the checksum is optional in NMEA 0183
    calc = 0
    for ch in body:
        calc ^= ord(ch)
    try:
        return int(cs.strip()[:2], 16) == calc
    except ValueError:
        return False


def _nmea_field_float(fields: Sequence[str], i: int) -> float:
    s = fields[i].strip() if i < len(fields) else ""
    return float(s) if s else math.nan


def read_nmea(path: str | Path, *, time_offset: float = 0.0, skip_bad: bool = False) -> GnssTrack:
    """Read speed over ground from NMEA 0183 text: RMC (time, date, knots) and VTG (km/h).

    Times are UTC seconds since 1970 from RMC time and date; a VTG takes the time of the RMC
    before it (and its km/h value replaces that fix's knots). RMC fixes marked void (``V``) are
    counted in ``void_fixes`` and skipped; other sentences are ignored. A malformed RMC/VTG or a
    wrong checksum raises :class:`LogFormatError` naming the line, unless ``skip_bad``.
    """
    src, text = _read_text(path)
    times: list[float] = []
    speeds: list[float] = []
    bad = void = 0
    last_rmc_time: float | None = None
    n_sentences = 0
    for lineno, raw_line in enumerate(text.splitlines(), start=1):
        line = raw_line.strip()
        if not line:
            continue
        j = line.find("$")
        if j < 0:
            if skip_bad:
                bad += 1
                continue
            raise LogFormatError(f"{src}: line {lineno}: not an NMEA sentence (no '$'); pass skip_bad to skip it")
        line = line[j:]
        kind = line[3:6] if len(line) >= 6 else ""
        if kind not in ("RMC", "VTG"):
            n_sentences += 1
            continue
        n_sentences += 1
        try:
            if not _nmea_checksum_ok(line):
                raise ValueError("checksum mismatch")
            fields = line.partition("*")[0].split(",")
            if kind == "RMC":
                if len(fields) < 10:
                    raise ValueError(f"RMC with {len(fields)} fields, expected at least 10")
                hms, status, knots, dmy = fields[1].strip(), fields[2].strip(), fields[7], fields[9].strip()
                if status == "V":
                    void += 1
                    continue
                if len(hms) < 6 or len(dmy) != 6:
                    raise ValueError(f"RMC time {hms!r} / date {dmy!r} malformed (hhmmss.ss, ddmmyy)")
                day, month, yy = int(dmy[0:2]), int(dmy[2:4]), int(dmy[4:6])
                year = 2000 + yy if yy < 80 else 1900 + yy
                sec = float(hms[4:])
                stamp = _dt.datetime(year, month, day, int(hms[0:2]), int(hms[2:4]), tzinfo=_dt.UTC).timestamp()
                t = stamp + sec
                v = units.knot_to_m_s(float(knots)) if knots.strip() else math.nan
                if not (math.isnan(v) or (math.isfinite(v) and v >= 0)):
                    raise ValueError(f"RMC speed {knots!r} is not a speed >= 0")
                if times and t < times[-1]:
                    raise ValueError(f"RMC time runs backwards ({t:.3f} s after {times[-1]:.3f} s)")
                last_rmc_time = t
                times.append(t)
                speeds.append(v)
            else:
                # VTG: 1 course T, 3 course M, 5 speed knots N, 7 speed km/h K
                if len(fields) < 8:
                    raise ValueError(f"VTG with {len(fields)} fields, expected at least 8")
                kmh = _nmea_field_float(fields, 7)
                if math.isnan(kmh):
                    continue
                if not (math.isfinite(kmh) and kmh >= 0):
                    raise ValueError(f"VTG speed {fields[7]!r} is not a speed >= 0")
                if last_rmc_time is None:
                    void += 1  # no time known yet for this fix
                    continue
                if times and times[-1] == last_rmc_time:
                    speeds[-1] = units.kmh_to_m_s(kmh)
        except ValueError as exc:
            if skip_bad:
                bad += 1
                continue
            raise LogFormatError(f"{src}: line {lineno}: {kind}: {exc}; fix the line or pass skip_bad") from None
    if n_sentences == 0:
        raise LogFormatError(f"{src}: no NMEA sentences found; expected lines like '$GPRMC,...'")
    return GnssTrack(
        time=np.asarray(times, dtype=np.float64) + float(time_offset),
        speed=np.asarray(speeds, dtype=np.float64),
        source=src,
        bad_lines=bad,
        void_fixes=void,
    )
