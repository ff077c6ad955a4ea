"""``preprocess``: a whole decoded log to the model's 100 Hz inputs (seed section 2.1.2, Eqs. 1-4 and 7).

Offline (zero-phase): splines per run of samples, zero-order hold of discrete and held
signals, ``sosfiltfilt`` per finite run inside each segment. Causal: the
:class:`~jaxcvt.prep.causal.CausalPreprocessor` fed the whole log and pulled once.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from jaxcvt.config import Params
from jaxcvt.errors import ConfigError
from jaxcvt.prep.assemble import assemble, assemble_empty
from jaxcvt.prep.causal import CausalPreprocessor
from jaxcvt.prep.channels import ASSEMBLED, FILTERED, PREP_COLUMNS, PREP_UNITS, Flag, channels
from jaxcvt.prep.columns import Columns, to_frame
from jaxcvt.prep.filters import butterworth_sos, zero_phase
from jaxcvt.prep.gnss import GnssTrack
from jaxcvt.prep.report import PrepReport, RowTally
from jaxcvt.prep.resample import (
    clean_samples,
    grid_range,
    sample_runs,
    segment_starts,
    spline_resample,
    zero_order_hold,
)
from jaxcvt.prep.sources import DecodedLogLike, PinMode, channel_inputs, resolve_sources
from jaxcvt.states import STATE_CHOICES

__all__ = [
    "SPARSE_RATE_HZ",
    "STATE_CHOICES",
    "STATE_CODES",
    "gnss_warnings",
    "input_rate_hz",
    "preprocess",
    "preprocess_columns",
    "with_fs",
]

#: Below this engine-speed input rate (Hz) the signals are held, not low-passed again: a decoded export
#: at 1-2 Hz was already averaged or decimated by its logger, and a 1 Hz Butterworth of 1 Hz samples
#: would only smear (docs/prep.md, "Sparse input").
SPARSE_RATE_HZ = 2.5
# the J1939 codes a stated state is written as: 4WD high (1) / 2WD high (0); PTO engaged (1) / none (0)
STATE_CODES = {"transfer_case": {"on": 1.0, "off": 0.0}, "pto_state": {"on": 1.0, "off": 0.0}}


def input_rate_hz(t: np.ndarray) -> float:
    """Sample rate of a signal (1 / median interval of its distinct times), Hz; NaN with fewer than two."""
    d = np.diff(np.unique(np.asarray(t, dtype=np.float64)[np.isfinite(t)]))
    return 1.0 / float(np.median(d)) if d.size else math.nan


def _stated_states(
    inputs: dict[str, tuple[np.ndarray, np.ndarray]],
    sources: dict[str, tuple[int, int]],
    t_log: np.ndarray,
    stated: Mapping[str, str | None],
    rep_notes: list[str],
    warnings: list[str],
) -> None:
    """Write --four-wd / --pto into the inputs where the log has no such state (in place)."""
    flags = {"transfer_case": "--four-wd", "pto_state": "--pto"}
    for name, value in stated.items():
        if value is None:
            continue
        if value not in STATE_CHOICES:
            raise ConfigError(f"{flags[name]} must be one of {', '.join(STATE_CHOICES)}, got {value!r}")
        if name in sources:
            warnings.append(f"{flags[name]} {value} not used: the log sends SPN {sources[name][0]}")
            continue
        if value == "unknown" or t_log.size == 0:
            rep_notes.append(f"{name}: unknown ({flags[name]} unknown)")
            continue
        # one stated sample at every engine-speed sample: a discrete state is held only gap_max
        inputs[name] = (t_log.copy(), np.full(t_log.size, STATE_CODES[name][value]))
        sources[name] = (-2, -2)  # stated, not read: no SPN, no source address
        rep_notes.append(f"{name} from {flags[name]} {value} (the log has no such state)")


def with_fs(params: Params, fs: float | None) -> Params:
    """``params`` with ``prep.fs`` replaced (when given) and checked."""
    if fs is not None:
        params = dataclasses.replace(params, prep=dataclasses.replace(params.prep, fs=float(fs)))
    if not (params.prep.fs > 0 and math.isfinite(params.prep.fs)):
        raise ConfigError(f"sample rate fs = {params.prep.fs} must be a positive number of Hz")
    return params


def preprocess_columns(
    decoded: DecodedLogLike,
    params: Params,
    *,
    causal: bool = False,
    gnss: GnssTrack | None = None,
    fs: float | None = None,
    four_wd: str | None = None,
    pto: str | None = None,
) -> tuple[Columns, PrepReport]:
    """:func:`preprocess` as columns (the arrays of :data:`PREP_COLUMNS`)."""
    params = with_fs(params, fs)
    prep = params.prep
    choice = resolve_sources(decoded, params, gnss)
    inputs = channel_inputs(decoded, choice.sources, gnss)
    sources = dict(choice.sources)
    t_log = np.asarray(inputs["omega_ice"][0], dtype=np.float64)
    derived: list[str] = []
    warnings: list[str] = []
    if "T_ref" not in sources and t_log.size:
        # no EC1: the reference torque of the parameter file, said in every output (docs/prep.md)
        T_ref = params.engine_map.T_ref
        inputs["T_ref"] = (np.array([float(np.nanmin(t_log))]), np.array([T_ref]))
        sources["T_ref"] = (-2, -2)
        derived.append(f"T_ref = {T_ref:g} N m from the parameter file ([engine_map] T_ref): no EC1 (SPN 544)")
        warnings.append(
            f"no EC1 (SPN 544, engine reference torque) in the log: T_ref = {T_ref:g} N m taken from "
            f"{params.source} ([engine_map] T_ref); the engine torque (Eq. 1) is only as right as that value"
        )
    _stated_states(inputs, sources, t_log, {"transfer_case": four_wd, "pto_state": pto}, derived, warnings)
    if causal:
        cp = CausalPreprocessor(params, sources=sources, pin_mode=choice.pin_mode, gnss=gnss is not None)
        for name, (t, v) in inputs.items():
            # push each channel once under its own key (two channels never share a key)
            cp.push(sources[name][0], sources[name][1], t, v)
        v_core = np.asarray(inputs["omega_ice"][1], dtype=np.float64)
        fin = np.isfinite(v_core) & np.isfinite(t_log)
        until = float(t_log[fin].max()) if fin.any() else -math.inf
        rows = cp.pull_columns(until) if math.isfinite(until) else assemble_empty(params)
        rep = cp.report
    else:
        rep = PrepReport(causal=False, fs=prep.fs, cutoff=prep.cutoff, filter_order=prep.filter_order)
        rows = _zero_phase_log(inputs, choice.pin_mode, params, rep)
    choice.note(rep)
    rep.derived.extend(derived)
    rep.missing = [m for m in rep.missing if not any(m.startswith(f"{name} (") for name in sources)]
    if "T_ref" in sources and sources["T_ref"] == (-2, -2):
        rep.sources["T_ref"] = "parameter file [engine_map] T_ref"
    rep.warnings.extend(warnings)
    rep.warnings.extend(gnss_warnings(gnss, t_log))
    if not rep.filter:
        rep.filter = (
            f"Butterworth order {prep.filter_order} at {prep.cutoff:g} Hz, {'causal' if causal else 'zero-phase'}"
        )
    return rows, rep


def preprocess(
    decoded: DecodedLogLike,
    params: Params,
    *,
    causal: bool = False,
    gnss: GnssTrack | None = None,
    fs: float | None = None,
    four_wd: str | None = None,
    pto: str | None = None,
) -> tuple[pd.DataFrame, PrepReport]:
    """Preprocess a decoded log into the model's 100 Hz inputs (seed section 2.1.2, Eq. 1-4 and 7).

    Offline (``causal=False``): splines per run of samples, zero-phase Butterworth per segment.
    ``causal=True``: the :class:`CausalPreprocessor` fed the whole log and pulled once up to the
    last engine-speed sample. ``gnss``: a sidecar track for ``V_grd`` (overrides
    ``prep.v_grd_source``). ``fs``: overrides ``prep.fs``. ``four_wd``/``pto``: ``"on"``, ``"off"``
    or ``"unknown"`` where the log sends no transfer case (SPN 2796) / PTO state (SPN 3948); a
    log without EC1 takes the parameter file's reference torque (a warning in the report).
    Returns the frame (columns :data:`PREP_COLUMNS`, units :data:`PREP_UNITS`, also in
    ``df.attrs["units"]``) and a report.
    """
    rows, rep = preprocess_columns(decoded, params, causal=causal, gnss=gnss, fs=fs, four_wd=four_wd, pto=pto)
    return to_frame(rows, PREP_COLUMNS, PREP_UNITS), rep


def gnss_warnings(gnss: GnssTrack | None, t_log: np.ndarray) -> list[str]:
    """What the report says about a GNSS track: it misses the log's time span, lines were skipped."""
    if gnss is None or gnss.time.size == 0:
        return []
    out = []
    if t_log.size and (gnss.time.max() < t_log.min() or gnss.time.min() > t_log.max()):
        out.append(
            f"GNSS track {gnss.source} (t {gnss.time.min():.3f}..{gnss.time.max():.3f} s) does not overlap the log "
            f"(t {t_log.min():.3f}..{t_log.max():.3f} s): V_grd is NaN; check the clock offset (time_offset)"
        )
    if gnss.bad_lines:
        out.append(f"GNSS track {gnss.source}: {gnss.bad_lines} bad line(s) skipped")
    return out


def _zero_phase_log(
    inputs: Mapping[str, tuple[np.ndarray, np.ndarray]], mode: PinMode, params: Params, rep: PrepReport
) -> Columns:
    """Zero-phase path: splines per run, zero-order hold of discrete/held signals, sosfiltfilt per run."""
    prep = params.prep
    fs = prep.fs
    sos = butterworth_sos(prep.cutoff, fs, prep.filter_order)
    clean: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    kinds = {c.name: c.kind for c in channels(prep, True)}
    for name, (t, v) in inputs.items():
        tt, vv, n_nan, n_dup = clean_samples(t, v, drop_nan=kinds[name] != "discrete")
        clean[name] = (tt, vv)
        rep.input_samples[name] = int(np.asarray(t).size)
        rep.input_nan[name] = n_nan
        rep.input_duplicates[name] = n_dup
    t_core = clean["omega_ice"][0]
    rate = input_rate_hz(t_core)
    sparse = math.isfinite(rate) and rate < SPARSE_RATE_HZ
    gap = max(prep.gap_max, SPARSE_RATE_HZ / rate) if sparse else prep.gap_max
    rep.input_rate_hz, rep.gap_max_s = rate, gap
    if sparse:
        rep.filter = f"skipped (input {rate:.3g} Hz)"
        rep.warnings.append(
            f"input at {rate:.3g} Hz (below {SPARSE_RATE_HZ:g} Hz): signals held (zero-order), not low-passed again; "
            f"segment gaps {gap:g} s (max of prep.gap_max and {SPARSE_RATE_HZ:g}/R)"
        )
    parts = []
    for a, b in sample_runs(t_core, gap):
        k0, k1 = grid_range(t_core[a], t_core[b - 1], fs)
        if k1 > k0:
            parts.append(np.arange(k0, k1, dtype=np.int64))
    k = np.concatenate(parts) if parts else np.empty(0, dtype=np.int64)
    t = k / fs
    starts = segment_starts(k, None)
    seg = np.cumsum(starts) - 1
    ch: dict[str, np.ndarray] = {}
    for name in ASSEMBLED:
        if name not in clean:
            ch[name] = np.full(t.shape, np.nan)
            continue
        ts, vs = clean[name]
        kind = kinds[name]
        if kind == "continuous" and sparse:
            ch[name] = zero_order_hold(ts, vs, t, gap)
        elif kind == "continuous":
            ch[name] = spline_resample(ts, vs, t, gap, prep.interp_continuous)
        else:
            hold = math.inf if name == "T_ref" else (gap if kind == "discrete" else max(prep.slow_hold_max, gap))
            ch[name] = zero_order_hold(ts, vs, t, hold)
    flags = np.zeros(t.shape, dtype=np.int64)
    for name in FILTERED if not sparse else ():
        y, short, short_runs = zero_phase(sos, ch[name], starts)
        flags |= np.where(short, int(Flag.UNFILTERED), 0)
        rep.unfiltered_runs += len(short_runs)
        ch[name] = y
    pin_derived = np.full(t.shape, mode == "wheel")
    rows = assemble(t, seg, starts, ch, flags, pin_derived, params)
    tally = RowTally()
    tally.add(rows)
    tally.fill(rep)
    return rows
