"""The causal preprocessor: push decoded samples, pull 100 Hz rows (docs/prep.md, "Offline and causal").

What a live estimator sees: resampling reads only samples at or before each grid time
(zero-order hold, or linear interpolation of the past at ``t - causal_lag``), and the
Butterworth runs forward with its state carried from pull to pull. ``preprocess(...,
causal=True)`` pushes a whole log and pulls once; a stream pushes and pulls batch by batch
and gets the same rows.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import pandas as pd
from jaxtyping import Float

from jaxcvt.config import Params
from jaxcvt.errors import CanDecodeError, ConfigError
from jaxcvt.prep.assemble import assemble, assemble_empty
from jaxcvt.prep.channels import FILTERED, GNSS_SOURCE, PREP_COLUMNS, PREP_UNITS, Channel, Flag, channels
from jaxcvt.prep.columns import Columns, to_frame
from jaxcvt.prep.filters import CausalLowpass, butterworth_sos, settling_samples
from jaxcvt.prep.report import PrepReport, RowTally
from jaxcvt.prep.resample import grid_range, linear_past, sample_runs, segment_starts, zero_order_hold
from jaxcvt.prep.sources import SignalLike, role_source_address

__all__ = ["CausalPreprocessor"]

Key = tuple[int, int]


@dataclass
class _ChannelState:
    """One channel's streaming state."""

    chan: Channel
    key: Key | None  # locked (spn, sa); None until the first sample with sa = -1
    hold: float
    lag: float = 0.0
    pend_t: list[np.ndarray] = field(default_factory=list)
    pend_v: list[np.ndarray] = field(default_factory=list)
    tail_t: Float[np.ndarray, " m"] = field(default_factory=lambda: np.empty(0))  # samples later rows can reach
    tail_v: Float[np.ndarray, " m"] = field(default_factory=lambda: np.empty(0))
    first_t: float = math.inf
    lowpass: CausalLowpass | None = None
    n_in: int = 0
    n_nan: int = 0

    def take(self, until: float) -> tuple[np.ndarray, np.ndarray]:
        """The samples usable now: the carried ones plus pending ones up to ``until``."""
        if self.pend_t:
            t = np.concatenate(self.pend_t) if len(self.pend_t) > 1 else self.pend_t[0]
            v = np.concatenate(self.pend_v) if len(self.pend_v) > 1 else self.pend_v[0]
            if t.size > 1 and np.any(t[1:] < t[:-1]):
                order = np.argsort(t, kind="stable")
                t, v = t[order], v[order]
            n_now = int(np.searchsorted(t, until, side="right"))
            self.pend_t = [t[n_now:]] if n_now < t.size else []
            self.pend_v = [v[n_now:]] if n_now < t.size else []
            t, v = t[:n_now], v[:n_now]
        else:
            t = v = np.empty(0)
        if t.size:
            self.first_t = min(self.first_t, float(t[0]))
        if self.tail_t.size:
            t = np.concatenate([self.tail_t, t])
            v = np.concatenate([self.tail_v, v])
        # keep what later rows can still reach: the last sample at or before until - lag, and all after it
        i0 = max(0, int(np.searchsorted(t, until - self.lag, side="right")) - 1)
        self.tail_t, self.tail_v = t[i0:], v[i0:]
        return t, v

    def resample(self, ts: np.ndarray, vs: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Causal resampling: zero-order hold, or linear interpolation of the past at t - lag."""
        if self.lag > 0:
            return linear_past(ts, vs, t, self.lag, self.hold)
        return zero_order_hold(ts, vs, t, self.hold)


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
        self.sos = butterworth_sos(prep.cutoff, self.fs, prep.filter_order)
        self.n_warm = settling_samples(self.sos)
        self.pin_mode = pin_mode or prep.omega_pin_source
        fixed = dict(sources or {})
        self._states: dict[str, _ChannelState] = {}
        self._route: dict[Key, list[_ChannelState]] = {}
        self._unlocked: dict[int, list[_ChannelState]] = {}  # spn -> channels waiting for their first source
        for ch in channels(prep, gnss):
            key: Key | None
            if ch.name in fixed:
                key = (int(fixed[ch.name][0]), int(fixed[ch.name][1]))
            elif ch.role == "gnss":
                key = GNSS_SOURCE
            else:
                sa = role_source_address(params, ch.role)
                key = (ch.spn, sa) if sa >= 0 else None
            hold = prep.slow_hold_max if ch.kind == "held" else prep.gap_max
            if ch.name == "T_ref":
                hold = math.inf  # a constant of the engine: held from its first arrival on
            lag = prep.causal_lag if ch.kind == "continuous" else 0.0
            st = _ChannelState(ch, key, hold, lag)
            if ch.name in FILTERED:
                st.lowpass = CausalLowpass(self.sos, self.n_warm)
            self._states[ch.name] = st
            if key is None:
                self._unlocked.setdefault(ch.spn, []).append(st)
            else:
                self._route.setdefault(key, []).append(st)
        self._next_k: int | None = None
        self._last_k: int | None = None
        self._until = -math.inf
        self._seg = -1
        self._tally = RowTally()
        self._late = 0
        self._core_end = -math.inf  # newest finite engine-speed sample pushed
        self.report = PrepReport(causal=True, fs=self.fs, cutoff=prep.cutoff, filter_order=prep.filter_order)

    # ------------------------------------------------------------------ push

    def _targets(self, key: Key) -> list[_ChannelState]:
        waiting = self._unlocked.pop(key[0], None) if key[0] != GNSS_SOURCE[0] else None
        if waiting:
            for st in waiting:
                st.key = key  # sa = -1 in [can]: lock onto the first source seen
            self._route.setdefault(key, []).extend(waiting)
        return self._route.get(key, [])

    def push(self, spn: int, source_address: int, time: Any, value: Any) -> None:
        """Add samples (scalars or equal-length arrays, SI units) of one SPN from one source."""
        targets = self._targets((int(spn), int(source_address)))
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
            if not keep.all():
                st.n_nan += int((~keep).sum())
                tt, vv = tt[keep], vv[keep]
            late = tt <= self._until
            if late.any():
                self._late += int(late.sum())
                tt = np.where(late, np.nextafter(self._until, math.inf), tt)
            if tt.size:
                st.pend_t.append(tt)
                st.pend_v.append(vv)
                if st.chan.name == "omega_ice":
                    self._core_end = max(self._core_end, float(tt.max()))

    def push_series(self, series: SignalLike) -> None:
        """Add a decoded :class:`SignalSeries` (``spn``, ``source_address``, ``time``, ``value``)."""
        self.push(series.spn, series.source_address, series.time, series.value)

    def push_gnss(self, time: Any, speed: Any) -> None:
        """Add GNSS speed-over-ground samples (s on the log's clock, m/s)."""
        self.push(GNSS_SOURCE[0], GNSS_SOURCE[1], time, speed)

    # ------------------------------------------------------------------ pull

    def _grid(self, t_core: np.ndarray, until: float) -> np.ndarray:
        """Candidate grid indices: within gap_max after each run of engine-speed samples, up to ``until``."""
        fs, gap = self.fs, self.params.prep.gap_max
        k_max = math.floor(until * fs)
        while k_max / fs > until:
            k_max -= 1
        while (k_max + 1) / fs <= until:
            k_max += 1
        parts = []
        for a, b in sample_runs(t_core, gap):
            k0, k1 = grid_range(t_core[a], t_core[b - 1] + gap, fs)
            if self._next_k is not None:
                k0 = max(k0, self._next_k)
            k1 = min(k1, k_max + 1)
            if k1 > k0:
                parts.append(np.arange(k0, k1, dtype=np.int64))
        self._next_k = max(self._next_k if self._next_k is not None else -(2**62), k_max + 1)
        return np.concatenate(parts) if parts else np.empty(0, dtype=np.int64)

    def pull_columns(self, until_time: float) -> Columns:
        """Emit the rows of every grid time ``k/fs <= until_time`` not emitted yet (inside segments), as columns."""
        until = float(until_time)
        if until < self._until:
            raise CanDecodeError(f"pull({until}) goes back before the previous pull({self._until}); time must advance")
        samples = {name: st.take(until) for name, st in self._states.items()}
        self._until = until
        k = self._grid(samples["omega_ice"][0], until)
        t = k / self.fs
        ch = {name: self._states[name].resample(ts, vs, t) for name, (ts, vs) in samples.items()}
        inside = np.isfinite(ch["omega_ice"])
        if not inside.all():
            k, t = k[inside], t[inside]
            ch = {name: x[inside] for name, x in ch.items()}
        starts = segment_starts(k, self._last_k)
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
        for name in FILTERED:
            if name == "omega_pin" and self.pin_mode == "wheel":
                continue
            lowpass = self._states[name].lowpass
            assert lowpass is not None
            y, warm = lowpass.step(ch[name], starts)
            ch[name] = y
            flags |= np.where(warm, int(Flag.WARMUP), 0)
        rows = assemble(t, seg, starts, ch, flags, pin_derived, self.params)
        self._tally.add(rows)
        self._tally.fill(self.report)
        self.report.late_samples = self._late
        self.report.input_samples = {n: st.n_in for n, st in self._states.items()}
        self.report.input_nan = {n: st.n_nan for n, st in self._states.items()}
        for n, st in self._states.items():
            if st.n_in and st.key is not None and n not in self.report.sources:
                self.report.sources[n] = "GNSS sidecar" if st.key == GNSS_SOURCE else f"SPN {st.key[0]} SA {st.key[1]}"
        return rows

    def finish_columns(self) -> Columns:
        """End of the stream: the rows up to the newest engine-speed sample pushed (as the offline causal run)."""
        if not math.isfinite(self._core_end) or self._core_end < self._until:
            return assemble_empty(self.params)
        return self.pull_columns(self._core_end)

    def pull(self, until_time: float) -> pd.DataFrame:
        """:meth:`pull_columns` as a DataFrame (columns :data:`PREP_COLUMNS`, units in ``attrs``)."""
        return to_frame(self.pull_columns(until_time), PREP_COLUMNS, PREP_UNITS)
