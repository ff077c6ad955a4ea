"""The zero-phase preprocessing in bounded memory: push decoded chunks, pull 100 Hz rows (docs/prep.md, "Streaming").

:class:`StreamingPreprocessor` gives the rows of the offline :func:`~jaxcvt.prep.preprocess`
(splines per run of samples, zero-order hold of discrete and held signals, ``sosfiltfilt`` per
finite run inside each segment) while holding only a window of the log. It works block by
block on the grid: the rows of a block are computed from the samples of the block widened by
an overlap on each side, exactly as the whole-log path computes them, and only the block's own
rows are kept. The overlap covers everything that looks at neighbours:

* the zero-phase filter: a pass over a window that starts or ends ``n`` samples from a row differs
  there from the pass over the whole run by the impulse response's tail beyond ``n``
  (:func:`~jaxcvt.prep.filters.impulse_tail_samples`, below 1e-9 of the signal's range);
* the cubic spline: a knot's influence decays by a factor of about 0.27 per knot, so
  :data:`SPLINE_KNOTS` knots of the slowest continuous signal leave less than 1e-9;
* segment and run boundaries: decided by neighbouring samples, which the window holds;
* the zero-order holds: the last sample before the window is kept, so a hold of any length
  (the reference torque is held for ever) is exact.

The choices the whole-log path makes from the whole log, the sources (the busiest one where
``[can]`` says -1), the pinion-speed mode and the input rate, are given to the constructor: a
streamed run makes them from a first pass over the log (:class:`StreamPlan`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jaxcvt.config import Params
from jaxcvt.errors import CanDecodeError, ConfigError
from jaxcvt.prep.assemble import assemble, assemble_empty
from jaxcvt.prep.channels import ASSEMBLED, FILTERED, GNSS_SOURCE, SPN_OMEGA_ICE, Channel, Flag, channels
from jaxcvt.prep.columns import Columns, concat_columns
from jaxcvt.prep.filters import butterworth_sos, impulse_tail_samples, pad_length, zero_phase
from jaxcvt.prep.gnss import GnssTrack
from jaxcvt.prep.offline import SPARSE_RATE_HZ, STATE_CHOICES, STATE_CODES
from jaxcvt.prep.report import PrepReport, RowTally
from jaxcvt.prep.resample import (
    clean_samples,
    grid_range,
    sample_runs,
    segment_starts,
    spline_resample,
    zero_order_hold,
)
from jaxcvt.prep.sources import PinMode, SourceCensus, resolve_sources

__all__ = [
    "BLOCK_S",
    "SPLINE_KNOTS",
    "RateCensus",
    "StreamCensus",
    "StreamPlan",
    "StreamingPreprocessor",
    "open_stream",
]

Key = tuple[int, int]

#: Grid seconds computed per block (the memory held is about this plus two overlaps of every channel).
BLOCK_S = 300.0
#: Knots of the slowest continuous signal inside each overlap (spline influence 0.27**24 < 1e-13).
SPLINE_KNOTS = 24
#: The slowest continuous broadcast the overlap is sized for, s (CCVS1 and LFE1 at 1 Hz in real logs).
SLOWEST_PERIOD_S = 1.0


@dataclass
class RateCensus:
    """Sample intervals of the engine-speed sources, counted chunk by chunk, for the input rate.

    The whole-log path takes 1 / the median interval of the distinct sample times; here the
    intervals are counted at a resolution of 1 us (a bounded histogram), so the median is the
    whole log's to within 1 us.
    """

    counts: dict[Key, dict[int, int]] = field(default_factory=dict)
    last: dict[Key, float] = field(default_factory=dict)

    def add(self, key: Key, t: np.ndarray) -> None:
        t = np.asarray(t, dtype=np.float64)
        t = np.unique(t[np.isfinite(t)])
        if t.size == 0:
            return
        prev = self.last.get(key)
        if prev is not None and t[0] > prev:
            t = np.concatenate([[prev], t])
        elif prev is not None:
            t = t[t > prev]
            t = np.concatenate([[prev], t])
        self.last[key] = float(t[-1])
        if t.size < 2:
            return
        us, n = np.unique(np.rint(np.diff(t) * 1e6).astype(np.int64), return_counts=True)
        hist = self.counts.setdefault(key, {})
        for u, c in zip(us.tolist(), n.tolist(), strict=True):
            hist[u] = hist.get(u, 0) + c

    def rate_hz(self, key: Key) -> float:
        """1 / the median interval of ``key`` (NaN with fewer than two samples)."""
        hist = self.counts.get(key)
        if not hist:
            return math.nan
        us = np.array(sorted(hist), dtype=np.int64)
        n = np.array([hist[u] for u in us.tolist()], dtype=np.int64)
        cum = np.cumsum(n)
        total = int(cum[-1])
        lo = us[int(np.searchsorted(cum, (total - 1) // 2 + 1))]  # the two middle values (np.median's rule)
        hi = us[int(np.searchsorted(cum, total // 2 + 1))]
        return 1.0 / (0.5 * (lo + hi) * 1e-6)


@dataclass
class StreamCensus:
    """A first pass over a log: finite samples per (SPN, source) and the engine speed's intervals.

    ``add`` the decoded chunks (``{(spn, sa): (time, value)}``), then ``name`` the keys from the
    decoder's signal names; what :func:`open_stream` chooses from.
    """

    sources: SourceCensus = field(default_factory=SourceCensus)
    rates: RateCensus = field(default_factory=RateCensus)

    def add(self, new: Mapping[Key, tuple[np.ndarray, np.ndarray]]) -> None:
        for key, (t, v) in new.items():
            self.sources.add(key, np.asarray(v, dtype=np.float64))
            if key[0] == SPN_OMEGA_ICE:
                fin = np.isfinite(np.asarray(v, dtype=np.float64))
                self.rates.add(key, np.asarray(t)[fin])

    def name(self, names: Mapping[Key, str]) -> None:
        """The signal name of each key (for the report's source lines)."""
        for key, name in names.items():
            if key in self.sources.finite and name:
                self.sources.names.setdefault(key, name)


@dataclass(frozen=True)
class StreamPlan:
    """What a streamed run decides before its first row: from a first pass over the log."""

    sources: dict[str, Key]
    pin_mode: PinMode
    input_rate_hz: float


@dataclass
class _Channel:
    """One channel's samples: the cleaned ones a later block can reach, and those not cleaned yet."""

    chan: Channel
    hold: float
    t: np.ndarray = field(default_factory=lambda: np.empty(0))
    v: np.ndarray = field(default_factory=lambda: np.empty(0))
    pend_t: list[np.ndarray] = field(default_factory=list)
    pend_v: list[np.ndarray] = field(default_factory=list)
    n_in: int = 0
    n_nan: int = 0
    n_dup: int = 0

    @property
    def drop_nan(self) -> bool:
        return self.chan.kind != "discrete"

    def merge(self) -> None:
        """Clean the pending samples into the kept ones (sorted, NaN dropped, last of equal times kept)."""
        if not self.pend_t:
            return
        t = np.concatenate([self.t, *self.pend_t])
        v = np.concatenate([self.v, *self.pend_v])
        self.pend_t, self.pend_v = [], []
        tt, vv, _, n_dup = clean_samples(t, v, drop_nan=False)
        self.n_dup += n_dup
        self.t, self.v = tt, vv

    def window(self, t_lo: float, t_hi: float) -> tuple[np.ndarray, np.ndarray]:
        """The samples in ``[t_lo, t_hi]``, with the one before for a hold (never for a spline)."""
        i0 = int(np.searchsorted(self.t, t_lo, side="left"))
        i1 = int(np.searchsorted(self.t, t_hi, side="right"))
        if self.chan.kind != "continuous" and i0 > 0:
            i0 -= 1
        return self.t[i0:i1], self.v[i0:i1]

    def trim(self, t_keep: float) -> None:
        """Forget the samples before ``t_keep`` (keeping the last one before it for a hold)."""
        i0 = int(np.searchsorted(self.t, t_keep, side="left"))
        if self.chan.kind != "continuous":
            i0 = max(0, i0 - 1)
        if i0:
            self.t, self.v = self.t[i0:], self.v[i0:]


class StreamingPreprocessor:
    """Zero-phase preprocessing of a stream in bounded memory; rows equal to :func:`~jaxcvt.prep.preprocess`'s.

    ``push`` samples (any order within a chunk; chunks in time order), ``pull_columns(until)`` the
    blocks complete once every sample up to ``until`` is in (a block needs an overlap of later
    samples, so rows come :attr:`overlap_s` after their time), ``finish_columns()`` the rest.
    ``plan``: the sources, the pinion-speed mode and the input rate (:class:`StreamPlan`).
    ``stated``: channel -> value of a state the log does not send (``--four-wd``, ``--pto``), written
    at every engine-speed sample as the whole-log path does; ``T_ref``: the reference torque to
    hold from the first engine-speed sample when the log has no EC1 (None: the log has one).
    A sample arriving after its block was emitted is counted in ``report.late_samples``.
    """

    def __init__(
        self,
        params: Params,
        plan: StreamPlan,
        *,
        gnss: bool = False,
        stated: Mapping[str, float] | None = None,
        T_ref: float | None = None,
        block_s: float = BLOCK_S,
    ) -> None:
        prep = params.prep
        self.params = params
        self.fs = float(prep.fs)
        if not (self.fs > 0 and math.isfinite(self.fs)):
            raise ConfigError(f"sample rate fs = {prep.fs} must be a positive number of Hz")
        self.plan = plan
        rate = plan.input_rate_hz
        self.sparse = math.isfinite(rate) and rate < SPARSE_RATE_HZ
        self.gap = max(prep.gap_max, SPARSE_RATE_HZ / rate) if self.sparse else prep.gap_max
        self.sos = butterworth_sos(prep.cutoff, self.fs, prep.filter_order)
        self.padlen = pad_length(self.sos)
        tail = impulse_tail_samples(self.sos, 1e-9)
        spline_s = SPLINE_KNOTS * max(SLOWEST_PERIOD_S, self.gap)
        #: seconds of samples on each side of a block: filter tail + spline knots + a run's gap
        self.overlap_s = (tail + self.padlen) / self.fs + spline_s + self.gap
        self.block_k = max(1, round(block_s * self.fs))
        self.stated = dict(stated or {})
        self.T_ref = T_ref
        self._ch: dict[str, _Channel] = {}
        self._route: dict[Key, list[_Channel]] = {}
        for ch in channels(prep, gnss):
            if ch.name in self.stated or (ch.name == "T_ref" and T_ref is not None):
                key: Key | None = (-2, -2)
            else:
                key = plan.sources.get(ch.name)
            if ch.kind in ("continuous", "discrete"):
                hold = self.gap
            else:
                hold = math.inf if ch.name == "T_ref" else max(prep.slow_hold_max, self.gap)
            state = _Channel(ch, hold)
            self._ch[ch.name] = state
            if key is not None and key != (-2, -2):
                self._route.setdefault(key, []).append(state)
        self._next_k: int | None = None  # the first grid index not emitted yet
        self._last_k: int | None = None  # the last emitted row's grid index
        self._seg = -1
        self._until = -math.inf
        self._late_before = -math.inf  # a sample before this time arrived after its block was emitted
        self._keep_from = -math.inf  # samples before this time are forgotten
        self._core_end = -math.inf
        self._late = 0
        self._tally = RowTally()
        self.report = PrepReport(causal=False, fs=self.fs, cutoff=prep.cutoff, filter_order=prep.filter_order)
        self.report.input_rate_hz, self.report.gap_max_s = rate, self.gap
        if self.sparse:
            self.report.filter = f"skipped (input {rate:.3g} Hz)"
            self.report.warnings.append(
                f"input at {rate:.3g} Hz (below {SPARSE_RATE_HZ:g} Hz): signals held (zero-order), not low-passed "
                f"again; segment gaps {self.gap:g} s (max of prep.gap_max and {SPARSE_RATE_HZ:g}/R)"
            )

    # ------------------------------------------------------------------ push

    def push(self, spn: int, source_address: int, time: Any, value: Any) -> None:
        """Add samples (scalars or equal-length arrays, SI units) of one SPN from one source."""
        targets = self._route.get((int(spn), int(source_address)))
        if not targets:
            return
        t = np.atleast_1d(np.asarray(time, dtype=np.float64)).ravel()
        v = np.atleast_1d(np.asarray(value, dtype=np.float64)).ravel()
        if v.size == 1 and t.size != 1:
            v = np.full(t.shape, v[0])
        if t.shape != v.shape:
            raise CanDecodeError(
                f"push(spn={spn}, source_address={source_address}): {t.size} times but {v.size} values"
            )
        for st in targets:
            self._add(st, t, v)
            if st.chan.name == "omega_ice":
                self._stated_at(t)

    def push_gnss(self, time: Any, speed: Any) -> None:
        """Add GNSS speed-over-ground samples (s on the log's clock, m/s)."""
        self.push(GNSS_SOURCE[0], GNSS_SOURCE[1], time, speed)

    def _add(self, st: _Channel, t: np.ndarray, v: np.ndarray) -> None:
        st.n_in += t.size
        keep = np.isfinite(t)
        if st.drop_nan:
            keep &= np.isfinite(v)
        st.n_nan += int(np.count_nonzero(np.isfinite(t) & ~keep)) if st.drop_nan else 0
        if not keep.all():
            t, v = t[keep], v[keep]
        late = t < self._late_before
        if late.any():
            self._late += int(np.count_nonzero(late))
            usable = t >= self._keep_from
            t, v = t[usable], v[usable]
        if t.size:
            st.pend_t.append(t)
            st.pend_v.append(v)
            if st.chan.name == "omega_ice":
                self._core_end = max(self._core_end, float(t.max()))

    def _stated_at(self, t_core: np.ndarray) -> None:
        """The stated states at every engine-speed sample; the parameter file's T_ref at the first one."""
        for name, value in self.stated.items():
            self._add(self._ch[name], t_core, np.full(t_core.shape, float(value)))
        if self.T_ref is not None and self._ch["T_ref"].n_in == 0:
            fin = t_core[np.isfinite(t_core)]
            if fin.size:
                self._add(self._ch["T_ref"], np.array([float(fin.min())]), np.array([float(self.T_ref)]))

    # ------------------------------------------------------------------ pull

    def pull_columns(self, until_time: float) -> Columns:
        """The rows of every whole block whose overlap lies at or before ``until_time`` (all pushed by then)."""
        until = float(until_time)
        if until < self._until:
            raise CanDecodeError(f"pull({until}) goes back before the previous pull({self._until}); time must advance")
        self._until = until
        return self._emit(math.floor((until - self.overlap_s) * self.fs), whole_blocks=True)

    def finish_columns(self) -> Columns:
        """End of the stream: every row not emitted yet."""
        if not math.isfinite(self._core_end):
            self._fill_report()
            return assemble_empty(self.params)
        return self._emit(grid_range(self._core_end, self._core_end, self.fs)[1] + 1, whole_blocks=False)

    def _emit(self, k_stop: int, *, whole_blocks: bool) -> Columns:
        """Emit the blocks of rows with grid index below ``k_stop`` (``whole_blocks``: only full ones)."""
        for st in self._ch.values():
            st.merge()
        core = self._ch["omega_ice"]
        parts: list[Columns] = []
        while True:
            if self._next_k is None:
                if core.t.size == 0:
                    break
                self._next_k = math.floor(float(core.t[0]) * self.fs)
            k0 = self._next_k
            if k0 >= k_stop or (whole_blocks and k_stop - k0 < self.block_k):
                break
            k1 = min(k0 + self.block_k, k_stop)
            parts.append(self._block(k0, k1))
            self._next_k = k1
            # a sample before the block's far edge came too late to be in it; one before the next
            # block's window can no longer be used at all
            self._late_before = k1 / self.fs + self.overlap_s
            self._keep_from = k1 / self.fs - self.overlap_s
            for st in self._ch.values():
                st.trim(self._keep_from)
        self._fill_report()
        rows = concat_columns([p for p in parts if p["time"].size])
        return rows if rows else assemble_empty(self.params)

    def _block(self, k0: int, k1: int) -> Columns:
        """The rows of grid indices ``[k0, k1)``, computed over the block widened by the overlap."""
        prep = self.params.prep
        t_lo, t_hi = k0 / self.fs - self.overlap_s, k1 / self.fs + self.overlap_s
        win = {name: st.window(t_lo, t_hi) for name, st in self._ch.items()}
        t_core = win["omega_ice"][0]
        parts = []
        for a, b in sample_runs(t_core, self.gap):
            g0, g1 = grid_range(t_core[a], t_core[b - 1], self.fs)
            if g1 > g0:
                parts.append(np.arange(g0, g1, dtype=np.int64))
        k = np.concatenate(parts) if parts else np.empty(0, dtype=np.int64)
        t = k / self.fs
        starts_win = segment_starts(k, None)
        ch: dict[str, np.ndarray] = {}
        for name in ASSEMBLED:
            st = self._ch[name]
            ts, vs = win[name]
            kind = st.chan.kind
            if ts.size == 0:
                ch[name] = np.full(t.shape, np.nan)
            elif kind == "continuous" and self.sparse:
                ch[name] = zero_order_hold(ts, vs, t, self.gap)
            elif kind == "continuous":
                ch[name] = spline_resample(ts, vs, t, self.gap, prep.interp_continuous)
            else:
                ch[name] = zero_order_hold(ts, vs, t, st.hold)
        flags = np.zeros(t.shape, dtype=np.int64)
        own = (k >= k0) & (k < k1)
        for name in FILTERED if not self.sparse else ():
            y, short, short_runs = zero_phase(self.sos, ch[name], starts_win)
            flags |= np.where(short, int(Flag.UNFILTERED), 0)
            self.report.unfiltered_runs += sum(1 for a, _ in short_runs if own[a])
            ch[name] = y
        if not own.all():
            k, t, flags = k[own], t[own], flags[own]
            ch = {name: x[own] for name, x in ch.items()}
        starts = segment_starts(k, self._last_k)
        seg = self._seg + np.cumsum(starts)
        if k.size:
            self._seg, self._last_k = int(seg[-1]), int(k[-1])
        pin_derived = np.full(t.shape, self.plan.pin_mode == "wheel")
        rows = assemble(t, seg, starts, ch, flags, pin_derived, self.params)
        self._tally.add(rows)
        return rows

    def _fill_report(self) -> None:
        rep = self.report
        self._tally.fill(rep)
        rep.late_samples = self._late
        for name, st in self._ch.items():
            if st.n_in:
                rep.input_samples[name] = st.n_in
                rep.input_nan[name] = st.n_nan
                rep.input_duplicates[name] = st.n_dup


def open_stream(
    census: StreamCensus,
    params: Params,
    *,
    gnss: GnssTrack | None = None,
    four_wd: str | None = None,
    pto: str | None = None,
    block_s: float = BLOCK_S,
) -> StreamingPreprocessor:
    """A :class:`StreamingPreprocessor` set up as :func:`~jaxcvt.prep.preprocess` sets up a whole log.

    ``census``: a first pass over the log (finite samples per (SPN, source), the engine speed's
    sample intervals). The sources and pinion-speed mode are chosen from them, the
    parameter file's reference torque stands in for a missing EC1, ``four_wd``/``pto`` state what the
    log does not send, and the report says all of it as the whole-log path's does.
    """
    choice = resolve_sources(census.sources, params, gnss)
    sources = dict(choice.sources)
    derived: list[str] = []
    warnings: list[str] = []
    T_ref = None
    if "T_ref" not in sources:
        T_ref = params.engine_map.T_ref
        derived.append(f"T_ref = {T_ref:g} N m from the parameter file ([engine_map] T_ref): no EC1 (SPN 544)")
        warnings.append(
            f"no EC1 (SPN 544, engine reference torque) in the log: T_ref = {T_ref:g} N m taken from "
            f"{params.source} ([engine_map] T_ref); the engine torque (Eq. 1) is only as right as that value"
        )
    stated: dict[str, float] = {}
    for name, value, flag in (("transfer_case", four_wd, "--four-wd"), ("pto_state", pto, "--pto")):
        if value is None:
            continue
        if value not in STATE_CHOICES:
            raise ConfigError(f"{flag} must be one of {', '.join(STATE_CHOICES)}, got {value!r}")
        if name in sources:
            warnings.append(f"{flag} {value} not used: the log sends SPN {sources[name][0]}")
        elif value == "unknown":
            derived.append(f"{name}: unknown ({flag} unknown)")
        else:
            stated[name] = STATE_CODES[name][value]
            derived.append(f"{name} from {flag} {value} (the log has no such state)")
    plan = StreamPlan(sources, choice.pin_mode, census.rates.rate_hz(sources["omega_ice"]))
    pre = StreamingPreprocessor(params, plan, gnss=gnss is not None, stated=stated, T_ref=T_ref, block_s=block_s)
    rep = pre.report
    choice.note(rep)
    rep.derived.extend(derived)
    stated_names = set(stated) | ({"T_ref"} if T_ref is not None else set())
    rep.missing = [m for m in rep.missing if not any(m.startswith(f"{n} (") for n in stated_names)]
    if T_ref is not None:
        rep.sources["T_ref"] = "parameter file [engine_map] T_ref"
    rep.warnings.extend(warnings)
    if gnss is not None:
        pre.push_gnss(gnss.time, gnss.speed)
    if not rep.filter:
        rep.filter = f"Butterworth order {params.prep.filter_order} at {params.prep.cutoff:g} Hz, zero-phase"
    return pre
