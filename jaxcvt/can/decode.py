"""DBC-driven, vectorised J1939 decoding into SI signal series.

Frames are grouped by (message, source address) with numpy: one gather in a table indexed by
identifier bits 8-25 (EDP, DP, PF, PS; PDU1 PGNs fill all 256 destination slots, see
:mod:`jaxcvt.can.j1939`) classifies every frame as a DBC message, a TP frame or neither, and the
matching frames are ordered by (message, source) with one stable radix sort. Each group's
payloads become one ``uint64`` word per frame and every signal is a shift and a mask over the
whole group; no Python object per frame. Multi-packet messages (EC1 and any payload longer than
8 bytes) come from :class:`~jaxcvt.can.transport.TransportReassembler` and are decoded the same
way from their reassembled payloads.

Missing data are NaN, never numbers, and every NaN is counted per (SPN, source) and cause
(:class:`NanCounts`):

* J1939 not-available / error values (J1939-71): for a field of 8, 16, 24 or 32 bits the top
  byte decides: 0xFF not available, 0xFE error, 0xFB-0xFD reserved / parameter specific;
  a field of 2-7 bits is not available when all ones and an error when all ones minus one
  (unless the DBC's value table names that value as something other than an error).
  One exception: SPN 2978 (EEC3 byte 5) raw 0xFB means "parasitic losses are included in SPN
  514"; it is kept (as 126 %, :data:`PARASITIC_LOSSES_INCLUDED_PERCENT`).
* values outside the DBC's [minimum, maximum] (e.g. SPN 4154 raw 8-15);
* frames too short for the signal (DLC).

Units become SI here through :mod:`jaxcvt.units` (rpm -> rad/s, km/h -> m/s, l/h -> m^3/s,
degC -> K; percent stays percent; see :mod:`jaxcvt.can.dbc`).

Decoding is incremental: :class:`Decoder` keeps the transport-protocol state and the
accumulated samples between batches (``feed``), so a log can be decoded chunk by chunk and a
live bus batch by batch; :func:`decode_frames` and :func:`decode_log` wrap it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from jaxtyping import Float64, UInt8, UInt64

from jaxcvt.can.dbc import DecodePlan, MessagePlan, SignalPlan, load_plan
from jaxcvt.can.frames import FrameTable
from jaxcvt.can.j1939 import PGN_BITS, PGN_TP_CM, PGN_TP_DT
from jaxcvt.can.transport import TpLimits, TpMessage, TransportReassembler, TransportStats
from jaxcvt.errors import CanDecodeError

if TYPE_CHECKING:
    import pandas as pd

    from jaxcvt.config import Can, Params

__all__ = [
    "ENGINE_PGNS",
    "PARASITIC_LOSSES_INCLUDED_PERCENT",
    "TRANSMISSION_PGNS",
    "DecodeStats",
    "DecodedLog",
    "Decoder",
    "NanCounts",
    "SignalSeries",
    "decode_frames",
    "decode_log",
    "extract_raw",
]

#: SPN 2978 raw 0xFB ("losses included in SPN 514") decodes to 251 - 125 = 126 %.
PARASITIC_LOSSES_INCLUDED_PERCENT = 126.0
#: SPNs whose raw 0xFB (parameter specific) is a meaningful value, not missing data.
_KEEP_PARAMETER_SPECIFIC = frozenset({2978})
#: PGNs whose default source is ``[can] engine_source``: EEC1, EEC3, EC1, LFE1, ET1, fuel temperature.
ENGINE_PGNS = frozenset({61444, 65247, 65251, 65266, 65262, 64740})
#: PGNs whose default source is ``[can] transmission_source``: ETC1.
TRANSMISSION_PGNS = frozenset({61442})
_CODE_NONE = -1  # frame of no DBC message
_CODE_TP = -2  # TP.CM / TP.DT frame
# Relative slack of the DBC range check (scales such as 0.05 are not exact in binary).
_RANGE_SLACK = 1e-9


@dataclass(frozen=True)
class SignalSeries:
    """One SPN from one source, at its own timestamps, in SI units (NaN = not available or error)."""

    spn: int
    pgn: int
    source_address: int
    name: str
    unit: str
    time: Float64[np.ndarray, " n"]
    value: Float64[np.ndarray, " n"]

    def __len__(self) -> int:
        return int(self.time.shape[0])


@dataclass
class NanCounts:
    """Why samples of one signal are NaN."""

    not_available: int = 0
    error: int = 0
    reserved: int = 0  # 0xFB-0xFD: reserved or parameter-specific indications
    out_of_range: int = 0  # outside the DBC's [minimum, maximum]
    short: int = 0  # frame or payload too short for the signal

    @property
    def total(self) -> int:
        return self.not_available + self.error + self.reserved + self.out_of_range + self.short

    def add(self, other: NanCounts) -> None:
        self.not_available += other.not_available
        self.error += other.error
        self.reserved += other.reserved
        self.out_of_range += other.out_of_range
        self.short += other.short


@dataclass
class DecodeStats:
    """What the decoder saw: frames, messages per (PGN, source), TP sessions, NaN counts."""

    frames: int = 0
    frames_standard: int = 0  # 11-bit frames (J1939 uses 29-bit ids; not decoded)
    frames_error_or_remote: int = 0
    frames_decoded: int = 0  # single frames of a DBC message
    messages: dict[tuple[int, int], int] = field(default_factory=dict)  # (pgn, sa) -> messages decoded
    tp_messages: dict[tuple[int, int], int] = field(default_factory=dict)  # of those, via transport protocol
    frames_other: int = 0  # 29-bit frames of PGNs the DBC does not hold (and not TP)
    samples: dict[tuple[int, int], int] = field(default_factory=dict)  # (spn, sa) -> samples
    nan_counts: dict[tuple[int, int], NanCounts] = field(default_factory=dict)  # (spn, sa) -> causes
    nan_counts_unnamed: dict[tuple[str, int], NanCounts] = field(default_factory=dict)  # signals without SPN
    tp: TransportStats = field(default_factory=TransportStats)
    time_start: float = float("nan")
    time_end: float = float("nan")
    unsupported: tuple[str, ...] = ()
    unconverted_units: tuple[str, ...] = ()
    duplicate_spns: tuple[str, ...] = ()
    chosen_sources: dict[int, int] = field(default_factory=dict)  # spn -> sa picked by "busiest source"

    @property
    def nan_total(self) -> int:
        return sum(c.total for c in self.nan_counts.values())

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready counters (for Parquet metadata and reports)."""
        return {
            "frames": self.frames,
            "frames_standard": self.frames_standard,
            "frames_error_or_remote": self.frames_error_or_remote,
            "frames_decoded": self.frames_decoded,
            "frames_other": self.frames_other,
            "time_start": self.time_start,
            "time_end": self.time_end,
            "messages": {f"{pgn}/{sa}": n for (pgn, sa), n in sorted(self.messages.items())},
            "tp_messages": {f"{pgn}/{sa}": n for (pgn, sa), n in sorted(self.tp_messages.items())},
            "transport": self.tp.as_dict(),
            "samples": {f"{spn}/{sa}": n for (spn, sa), n in sorted(self.samples.items())},
            "nan_counts": {
                f"{spn}/{sa}": {**dataclasses.asdict(c), "total": c.total}
                for (spn, sa), c in sorted(self.nan_counts.items())
                if c.total
            },
            "chosen_sources": {str(k): v for k, v in self.chosen_sources.items()},
            "unsupported": list(self.unsupported),
            "unconverted_units": list(self.unconverted_units),
            "duplicate_spns": list(self.duplicate_spns),
        }


def extract_raw(
    data: UInt8[np.ndarray, "n width"], sig: SignalPlan, word: UInt64[np.ndarray, " n"] | None = None
) -> UInt64[np.ndarray, " n"]:
    """Raw unsigned bit field of ``sig`` for every row of ``data`` (any payload width, either byte order).

    ``word``: the rows' first 8 bytes as little-endian uint64 (a fast path for Intel signals
    inside the first 8 bytes). ``data`` must be at least ``sig.bytes_needed`` wide.
    """
    mask = np.uint64((1 << sig.length) - 1)
    k0, k1 = sig.byte_span
    if sig.little_endian:
        if word is not None and k1 < 8:
            return (word >> np.uint64(sig.start)) & mask
        acc = np.zeros(data.shape[0], dtype=np.uint64)
        for k in range(k0, k1 + 1):
            acc |= data[:, k].astype(np.uint64) << np.uint64(8 * (k - k0))
        return (acc >> np.uint64(sig.start - 8 * k0)) & mask
    # Motorola: start is the MSB (bit start % 8 of byte k0); bytes k0..k1 read as one big-endian number.
    acc = np.zeros(data.shape[0], dtype=np.uint64)
    for k in range(k0, k1 + 1):
        acc = (acc << np.uint64(8)) | data[:, k].astype(np.uint64)
    msb = (k1 - k0) * 8 + sig.start % 8
    return (acc >> np.uint64(msb - sig.length + 1)) & mask


def _physical(raw: UInt64[np.ndarray, " n"], sig: SignalPlan) -> Float64[np.ndarray, " n"]:
    if sig.signed:
        signed = raw.astype(np.int64)
        signed = np.where(signed >= (1 << (sig.length - 1)), signed - (1 << sig.length), signed)
        raw_f = signed.astype(np.float64)
    else:
        raw_f = raw.astype(np.float64)
    # The same float operations as cantools' conversion (raw * scale + offset), in place.
    if sig.scale != 1.0:
        raw_f *= sig.scale
    if sig.offset != 0.0:
        raw_f += sig.offset
    return raw_f


def _raw_limits(sig: SignalPlan) -> tuple[int, int]:
    """Raw values outside [lo, hi] are outside the DBC's [minimum, maximum] (unsigned signals)."""
    full = (1 << sig.length) - 1
    lo, hi = sig.minimum, sig.maximum
    if sig.signed or lo is None or hi is None or not lo < hi or sig.scale == 0:
        return 0, full
    slack = _RANGE_SLACK * max(abs(lo), abs(hi), abs(sig.scale))
    a, b = (lo - sig.offset) / sig.scale, (hi - sig.offset) / sig.scale
    a, b = min(a, b), max(a, b)
    # raw r is in range iff lo - slack <= r*scale + offset <= hi + slack
    tol = slack / abs(sig.scale)
    r_lo = max(0, int(np.ceil(a - tol)))
    r_hi = min(full, int(np.floor(b + tol)))
    return r_lo, r_hi


def _largest_unflagged_raw(sig: SignalPlan) -> int:
    """The largest raw value the J1939 rules leave valid (the range check is redundant above it)."""
    n = sig.length
    if sig.signed:
        return (1 << n) - 1
    if n >= 8 and n % 8 == 0:
        top = 0xFB if sig.spn in _KEEP_PARAMETER_SPECIFIC else 0xFA
        return ((top + 1) << (n - 8)) - 1
    if 2 <= n < 8:
        return (1 << n) - 3
    return (1 << n) - 1


def _decode_signal(
    data: UInt8[np.ndarray, "n width"],
    length: np.ndarray,
    sig: SignalPlan,
    word: UInt64[np.ndarray, " n"] | None,
    short: np.ndarray | None,
) -> tuple[Float64[np.ndarray, " n"], NanCounts]:
    """Values (SI, NaN where missing) and why they are missing; ``short``: rows too short (or None)."""
    raw = extract_raw(data, sig, word)
    counts = NanCounts()
    n = sig.length
    invalid: np.ndarray | None = None
    # J1939-71 not-available / error / reserved values (unsigned fields only)
    if not sig.signed and n >= 8 and n % 8 == 0:
        top = raw >> np.uint64(n - 8)
        lo_reserved = 0xFC if sig.spn in _KEEP_PARAMETER_SPECIFIC else 0xFB
        flagged = top >= np.uint64(lo_reserved)
        if flagged.any():
            if short is not None:
                flagged &= ~short
            t = top[flagged]
            counts.not_available = int(np.count_nonzero(t == 0xFF))
            counts.error = int(np.count_nonzero(t == 0xFE))
            counts.reserved = int(t.size) - counts.not_available - counts.error
            invalid = flagged
    elif not sig.signed and 2 <= n < 8:
        all_ones = (1 << n) - 1
        # A state field whose DBC names all-ones-minus-one as something else (SPN 899: 14 = "other")
        # follows the DBC, not the generic error rule.
        label = sig.choices.get(all_ones - 1)
        error_rule = label is None or "error" in label.lower()
        flagged = raw >= np.uint64(all_ones - 1) if error_rule else raw == np.uint64(all_ones)
        if flagged.any():
            if short is not None:
                flagged &= ~short
            counts.not_available = int(np.count_nonzero(raw[flagged] == np.uint64(all_ones)))
            counts.error = int(np.count_nonzero(flagged)) - counts.not_available
            invalid = flagged
    # outside the DBC's [minimum, maximum]
    r_lo, r_hi = _raw_limits(sig)
    if r_lo > 0 or r_hi < _largest_unflagged_raw(sig):
        outside = (raw < np.uint64(r_lo)) | (raw > np.uint64(r_hi))
        if sig.spn in _KEEP_PARAMETER_SPECIFIC and n == 8:
            outside &= raw != 0xFB  # the indication lies outside the physical range by design
        if invalid is not None:
            outside &= ~invalid
        if short is not None:
            outside &= ~short
        if outside.any():
            counts.out_of_range = int(np.count_nonzero(outside))
            invalid = outside if invalid is None else invalid | outside
    phys = _physical(raw, sig)
    lo, hi = sig.minimum, sig.maximum
    if sig.signed and lo is not None and hi is not None and lo < hi:  # signed: checked on physical values
        slack = _RANGE_SLACK * max(abs(lo), abs(hi), abs(sig.scale))
        outside = (phys < lo - slack) | (phys > hi + slack)
        if short is not None:
            outside &= ~short
        if outside.any():
            counts.out_of_range = int(np.count_nonzero(outside))
            invalid = outside if invalid is None else invalid | outside
    if short is not None:
        counts.short = int(np.count_nonzero(short))
        invalid = short if invalid is None else invalid | short
    value = np.asarray(sig.to_si(phys), dtype=np.float64)
    if invalid is not None:
        value[invalid] = np.nan
    return value, counts


#: SPNs whose value is refined by a fractional SPN of the same message (J1939-71): SPN 513, actual
#: engine percent torque in 1 % steps, plus SPN 4154, its fractional part in 0.125 % steps.
HIGH_RESOLUTION_PARTS: dict[int, int] = {513: 4154}


def _merge_high_resolution(signals: Any, decoded: list[tuple[np.ndarray, NanCounts]]) -> None:
    """Add each fractional part onto its coarse SPN where both are valid (in place).

    Where the fraction is not available the coarse value stands alone (1 % resolution), as a
    logger without SPN 4154 sends it.
    """
    by_spn = {sig.spn: j for j, sig in enumerate(signals) if sig.spn is not None}
    for coarse, fine in HIGH_RESOLUTION_PARTS.items():
        if coarse in by_spn and fine in by_spn:
            v = decoded[by_spn[coarse]][0]
            frac = decoded[by_spn[fine]][0]
            ok = np.isfinite(frac) & np.isfinite(v)
            v[ok] += frac[ok]


def _words(data: UInt8[np.ndarray, "n width"]) -> UInt64[np.ndarray, " n"] | None:
    """Each row's 8 bytes as one little-endian uint64 (None unless the payload is exactly 8 wide)."""
    if data.shape[1] != 8:
        return None
    return np.ascontiguousarray(data).view("<u8").reshape(-1)


@dataclass
class _Accumulator:
    msg: MessagePlan
    sig: SignalPlan
    source_address: int
    times: list[np.ndarray] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)
    nan: NanCounts = field(default_factory=NanCounts)
    n_samples: int = 0

    def series(self, time_cache: dict[int, tuple[np.ndarray, np.ndarray | None]]) -> SignalSeries:
        """Assemble the series; the signals of one (message, source) share one time array (``time_cache``)."""
        key = id(self.times[0]) if self.times else 0
        if key in time_cache:
            t, order = time_cache[key]
        else:
            t = self.times[0] if len(self.times) == 1 else np.concatenate(self.times) if self.times else np.zeros(0)
            order = None
            if t.size > 1 and np.any(np.diff(t) < 0):  # TP messages merged with single frames
                order = np.argsort(t, kind="stable")
                t = t[order]
            t.flags.writeable = False  # shared by the signals of one message and source
            time_cache[key] = (t, order)
        v = self.values[0] if len(self.values) == 1 else np.concatenate(self.values) if self.values else np.zeros(0)
        if order is not None:
            v = v[order]
        return SignalSeries(
            spn=self.sig.spn if self.sig.spn is not None else -1,
            pgn=self.msg.pgn,
            source_address=self.source_address,
            name=f"{self.msg.name}.{self.sig.name}",
            unit=self.sig.si_unit,
            time=t,
            value=v,
        )


class DecodedLog:
    """Decoded signals of a log: ``series[(spn, source_address)]``, ``unnamed[(name, sa)]``, ``stats``."""

    def __init__(
        self,
        series: dict[tuple[int, int], SignalSeries],
        stats: DecodeStats,
        plan: DecodePlan,
        can_config: Can | None = None,
        unnamed: dict[tuple[str, int], SignalSeries] | None = None,
    ) -> None:
        self.series = series
        self.stats = stats
        self.plan = plan
        self.can_config = can_config
        self.unnamed = unnamed or {}

    def sources(self, spn: int) -> list[int]:
        """Source addresses that sent ``spn``."""
        return sorted(sa for (s, sa) in self.series if s == spn)

    def default_source(self, spn: int) -> int:
        """The configured source of ``spn`` (``[can]``; -1: the busiest)."""
        cfg = self.can_config
        pgn = next((s.pgn for (k, _), s in self.series.items() if k == spn), None)
        if cfg is None:
            from jaxcvt.config import Can

            cfg = Can()
        if pgn in ENGINE_PGNS:
            return cfg.engine_source
        if pgn in TRANSMISSION_PGNS:
            return cfg.transmission_source
        return cfg.vehicle_source

    def get(self, spn: int, source_address: int | None = None) -> SignalSeries | None:
        """The series of ``spn`` from ``source_address`` (None: the configured source; -1: the busiest).

        "The busiest" is the source with the most valid (finite) samples; ties go to the lowest address.

        Returns None when that source did not send the SPN (``sources(spn)`` lists who did).
        """
        sa = self.default_source(spn) if source_address is None else source_address
        if sa == -1:
            candidates = [(int(np.isfinite(s.value).sum()), -k[1]) for k, s in self.series.items() if k[0] == spn]
            if not candidates:
                return None
            sa = -max(candidates)[1]
            self.stats.chosen_sources[spn] = sa
        return self.series.get((spn, sa))

    def gaps(self, spn: int, source_address: int | None = None, gap_max: float = 1.0) -> tuple[int, float]:
        """Number of intervals longer than ``gap_max`` s between samples of a series, and the longest."""
        s = self.get(spn, source_address)
        if s is None or len(s) < 2:
            return 0, 0.0
        dt = np.diff(s.time)
        return int((dt > gap_max).sum()), float(dt.max())

    def pto_share(self, source_address: int | None = None) -> float:
        """Share of valid SPN 3948 samples saying "at least one PTO engaged" (NaN without any)."""
        s = self.get(3948, source_address)
        if s is None:
            return float("nan")
        valid = np.isfinite(s.value)
        return float((s.value[valid] == 1).mean()) if valid.any() else float("nan")

    def summary(self, gap_max: float = 1.0) -> str:
        """Human-readable lines: frames, messages per PGN and source, TP sessions, NaN counts, gaps, PTO."""
        st = self.stats
        names = {m.pgn: m.name for m in self.plan.messages if m.is_extended}
        span = st.time_end - st.time_start if st.frames else 0.0
        lines = [
            f"decode: {st.frames} frames over {span:.1f} s ({st.frames_decoded} single frames of DBC messages, "
            f"{st.frames_standard} 11-bit, {st.frames_error_or_remote} error/remote); DBC {self.plan.source}"
        ]
        for (pgn, sa), n in sorted(st.messages.items()):
            tp = st.tp_messages.get((pgn, sa), 0)
            via = f" ({tp} by transport protocol)" if tp else ""
            lines.append(f"decode:   {names.get(pgn, '?'):<6} PGN {pgn:>6} SA {sa:>3}: {n} messages{via}")
        lines.append(f"decode: {st.frames_other} frames of PGNs the DBC does not hold")
        tp = st.tp
        lines.append(
            f"decode: transport: {tp.completed} completed (BAM {tp.completed_bam}, RTS/CTS {tp.completed_rts}), "
            f"{tp.aborted} aborted, {tp.timed_out} timed out, {tp.replaced} replaced, {tp.dropped_at_cap} dropped at "
            f"the cap, {tp.rejected_size} over 1785 bytes, {tp.invalid_cm} invalid TP.CM, {tp.dt_orphan} orphan and "
            f"{tp.dt_out_of_order} out-of-order TP.DT, {tp.open_at_end} open at the end"
        )
        for (spn, sa), c in sorted(st.nan_counts.items()):
            if c.total:
                lines.append(
                    f"decode:   NaN SPN {spn} SA {sa}: {c.total} of {st.samples.get((spn, sa), 0)} "
                    f"(not available {c.not_available}, error {c.error}, reserved {c.reserved}, "
                    f"out of range {c.out_of_range}, short frame {c.short})"
                )
        if not any(c.total for c in st.nan_counts.values()):
            lines.append("decode: no NaN values")
        for spn in (190, 513, 84, 183):
            n, longest = self.gaps(spn, None, gap_max)
            if self.get(spn) is not None:
                lines.append(
                    f"decode: gaps SPN {spn}: {n} longer than {gap_max:g} s (longest interval {longest:.3f} s)"
                )
        pto = self.pto_share()
        lines.append(
            "decode: PTO: no SPN 3948 in the log"
            if not np.isfinite(pto)
            else f"decode: PTO engaged in {100 * pto:.1f} % of SPN 3948 samples"
        )
        lines.extend(f"decode: not decoded: {u}" for u in st.unsupported)
        lines.extend(f"decode: unit kept as in the DBC: {u}" for u in st.unconverted_units)
        lines.extend(f"decode: duplicate {d}" for d in st.duplicate_spns)
        return "\n".join(lines)

    def to_long_frame(self) -> pd.DataFrame:
        """Long form of every SPN series: ``time`` (s), ``source_address``, ``pgn``, ``spn``, ``value`` (SI)."""
        import pandas as pd

        parts = [s for s in self.series.values() if len(s)]
        if not parts:
            return pd.DataFrame(
                {
                    "time": np.zeros(0),
                    "source_address": np.zeros(0, np.int16),
                    "pgn": np.zeros(0, np.int32),
                    "spn": np.zeros(0, np.int32),
                    "value": np.zeros(0),
                }
            )
        time = np.concatenate([s.time for s in parts])
        order = np.argsort(time, kind="stable")
        return pd.DataFrame(
            {
                "time": time[order],
                "source_address": np.concatenate([np.full(len(s), s.source_address, np.int16) for s in parts])[order],
                "pgn": np.concatenate([np.full(len(s), s.pgn, np.int32) for s in parts])[order],
                "spn": np.concatenate([np.full(len(s), s.spn, np.int32) for s in parts])[order],
                "value": np.concatenate([s.value for s in parts])[order],
            }
        )


class Decoder:
    """Incremental decoder: ``feed`` batches of frames in time order, then ``finish``."""

    def __init__(self, dbc: Any = None, can_config: Can | None = None, *, keep_series: bool = True) -> None:
        """``keep_series=False``: only count (for endless live streams, whose samples ``feed`` returns);
        ``finish`` then returns empty series with the full statistics."""
        self.plan = load_plan(dbc)
        self.keep_series = keep_series
        self.can_config = can_config
        limits = TpLimits()
        if can_config is not None:
            limits = TpLimits(max_sessions=can_config.tp_max_sessions, max_open_bytes=can_config.tp_max_open_bytes)
        tp_pgns = (PGN_TP_CM, PGN_TP_DT)
        ext = [m for m in self.plan.messages if m.is_extended and m.pgn not in tp_pgns]
        self._messages = ext
        # Index: identifier bits 8-25 (EDP, DP, PF, PS). PDU1 PGNs fill all 256 PS (destination) slots.
        self._lut = np.full(1 << PGN_BITS, _CODE_NONE, dtype=np.int32)
        for code, pgn in [(_CODE_TP, PGN_TP_CM), (_CODE_TP, PGN_TP_DT), *((i, m.pgn) for i, m in enumerate(ext))]:
            pdu1 = ((pgn >> 8) & 0xFF) < 240
            self._lut[pgn : pgn + 256 if pdu1 else pgn + 1] = code
        self._key_dtype = np.uint16 if len(ext) < 255 else np.int64
        unsupported = list(self.plan.unsupported)
        unsupported += [
            f"{m.name}: TP.CM/TP.DT are handled by the transport-protocol reassembler, not decoded as signals"
            for m in self.plan.messages
            if m.is_extended and m.pgn in tp_pgns
        ]
        unsupported += [
            f"{m.name}: 11-bit standard frame message (not decoded)" for m in self.plan.messages if not m.is_extended
        ]
        self.stats = DecodeStats(
            unsupported=tuple(unsupported),
            unconverted_units=self.plan.unconverted_units,
            duplicate_spns=self.plan.duplicate_spns,
        )
        self.tp = TransportReassembler(limits, pgn_filter=[m.pgn for m in ext])
        self.stats.tp = self.tp.stats
        self._acc: dict[tuple[int, int, int], _Accumulator] = {}
        self._finished = False

    # ---------------------------------------------------------------- batches

    def feed(
        self, frames: FrameTable, *, return_new: bool = True
    ) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]:
        """Decode one batch; returns this batch's new samples ``{(spn, sa): (time, value)}``.

        ``return_new=False`` skips assembling that dict (whole-log decoding only needs ``finish``).
        """
        if self._finished:
            raise CanDecodeError("Decoder.feed after finish(): start a new Decoder")
        n = len(frames)
        st = self.stats
        st.frames += n
        if n == 0:
            return {}
        if not np.isfinite(st.time_start):
            st.time_start = float(frames.timestamp[0])
        st.time_end = float(frames.timestamp[-1])
        ids = frames.arbitration_id
        # One gather classifies every frame: DBC message index, TP, or nothing (PDU1 PGNs are
        # entered for all 256 destination bytes, so no PDU1/PDU2 branch is needed here).
        idx18 = (ids >> 8) & np.uint32(0x3FFFF)
        code = self._lut[idx18]
        bad = ~frames.is_extended
        if frames.is_error.any() or frames.is_remote.any():
            flagged = frames.is_error | frames.is_remote
            st.frames_error_or_remote += int(np.count_nonzero(flagged))
            st.frames_standard += int(np.count_nonzero(bad & ~flagged))
            bad |= flagged
        else:
            st.frames_standard += int(np.count_nonzero(bad))
        n_bad = int(np.count_nonzero(bad))
        if n_bad:
            code[bad] = _CODE_NONE
        new: dict[tuple[int, int], tuple[list[np.ndarray], list[np.ndarray]]] | None = {} if return_new else None

        wanted = np.flatnonzero(code != _CODE_NONE)  # one pass over the batch; the rest on the few kept
        wanted_code = code[wanted]
        sel = wanted[wanted_code >= 0]
        tp_rows = wanted[wanted_code == _CODE_TP]
        if sel.size:
            key = (code[sel].astype(self._key_dtype) << 8) | (ids[sel] & 0xFF).astype(self._key_dtype)
            order = np.argsort(key, kind="stable")  # a radix sort for uint16 keys; keeps time order
            rows = sel[order]
            skey = key[order]
            cuts = np.flatnonzero(skey[1:] != skey[:-1]) + 1
            starts = np.concatenate(([0], cuts)).tolist()
            ends = np.concatenate((cuts, [rows.size])).tolist()
            st.frames_decoded += int(rows.size)
            # Gathering 8-byte rows as one uint64 each is far cheaper than 2-D fancy indexing.
            words = _words(frames.data)
            for a, b in zip(starts, ends, strict=True):
                k = int(skey[a])
                r = rows[a:b]
                data = words[r].view(np.uint8).reshape(-1, 8) if words is not None else frames.data[r]
                self._decode_group(k >> 8, k & 0xFF, frames.timestamp[r], data, frames.length[r], new)

        st.frames_other += n - n_bad - int(sel.size) - int(tp_rows.size)
        if tp_rows.size:
            data = frames.data[tp_rows, :8]
            if data.shape[1] < 8:
                data = np.pad(data, ((0, 0), (0, 8 - data.shape[1])))
            tp_msgs = self.tp.feed(frames.timestamp[tp_rows], ids[tp_rows], data, frames.length[tp_rows])
            if tp_msgs:
                self._decode_tp(tp_msgs, new)
        if new is None:
            return {}
        return {k: (np.concatenate(t), np.concatenate(v)) for k, (t, v) in new.items()}

    def _decode_group(
        self,
        m: int,
        sa: int,
        time: np.ndarray,
        data: np.ndarray,
        length: np.ndarray,
        new: dict[tuple[int, int], tuple[list[np.ndarray], list[np.ndarray]]] | None,
        *,
        tp: bool = False,
    ) -> None:
        msg = self._messages[m]
        st = self.stats
        mk = (msg.pgn, sa)
        st.messages[mk] = st.messages.get(mk, 0) + int(time.size)
        if tp:
            st.tp_messages[mk] = st.tp_messages.get(mk, 0) + int(time.size)
        need = max((s.bytes_needed for s in msg.signals), default=0)
        if data.shape[1] < need:
            data = np.pad(data, ((0, 0), (0, need - data.shape[1])))
        word = None
        if data.shape[1] >= 8:
            word = np.ascontiguousarray(data[:, :8]).view("<u8").reshape(-1)
        min_length = int(length.min())
        short_by_need: dict[int, np.ndarray | None] = {}
        decoded = []
        for sig in msg.signals:
            k = sig.bytes_needed
            if k not in short_by_need:
                short_by_need[k] = (length < k) if min_length < k else None
            decoded.append(_decode_signal(data, length, sig, word, short_by_need[k]))
        _merge_high_resolution(msg.signals, decoded)
        for j, sig in enumerate(msg.signals):
            value, counts = decoded[j]
            acc = self._acc.get((m, j, sa))
            if acc is None:
                acc = self._acc[(m, j, sa)] = _Accumulator(msg, sig, sa)
            if self.keep_series:
                acc.times.append(time)
                acc.values.append(value)
            acc.n_samples += int(time.size)
            acc.nan.add(counts)
            if new is not None and sig.spn is not None:
                slot = new.setdefault((sig.spn, sa), ([], []))
                slot[0].append(time)
                slot[1].append(value)

    def _decode_tp(
        self, msgs: list[TpMessage], new: dict[tuple[int, int], tuple[list[np.ndarray], list[np.ndarray]]] | None
    ) -> None:
        groups: dict[tuple[int, int], list[TpMessage]] = {}
        for msg in msgs:
            m = int(self._lut[msg.pgn]) if 0 <= msg.pgn < (1 << PGN_BITS) else _CODE_NONE
            if m >= 0:
                groups.setdefault((m, msg.source_address), []).append(msg)
        for (m, sa), group in groups.items():
            width = max(8, max(len(g.payload) for g in group))
            data = np.zeros((len(group), width), dtype=np.uint8)
            for i, g in enumerate(group):
                data[i, : len(g.payload)] = np.frombuffer(g.payload, dtype=np.uint8)
            time = np.array([g.time for g in group], dtype=np.float64)
            length = np.array([len(g.payload) for g in group], dtype=np.int64)
            self._decode_group(m, sa, time, data, length, new, tp=True)

    # ---------------------------------------------------------------- end

    def finish(self) -> DecodedLog:
        """End of the log: open TP sessions are counted; the series are assembled."""
        self._finished = True
        self.tp.finish()
        series: dict[tuple[int, int], SignalSeries] = {}
        unnamed: dict[tuple[str, int], SignalSeries] = {}
        time_cache: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
        for acc in self._acc.values():
            s = acc.series(time_cache)
            if acc.sig.spn is not None:
                series[(acc.sig.spn, acc.source_address)] = s
                self.stats.samples[(acc.sig.spn, acc.source_address)] = acc.n_samples
                self.stats.nan_counts[(acc.sig.spn, acc.source_address)] = acc.nan
            else:
                unnamed[(s.name, acc.source_address)] = s
                self.stats.nan_counts_unnamed[(s.name, acc.source_address)] = acc.nan
        series = dict(sorted(series.items()))
        return DecodedLog(series, self.stats, self.plan, self.can_config, unnamed)


def decode_frames(
    frames: FrameTable | Iterable[FrameTable], dbc: Any = None, can_config: Can | None = None
) -> DecodedLog:
    """Decode a frame table, or an iterable of tables (chunks of one log, in time order)."""
    decoder = Decoder(dbc, can_config)
    for chunk in [frames] if isinstance(frames, FrameTable) else frames:
        decoder.feed(chunk, return_new=False)
    return decoder.finish()


def decode_log(
    path: str | Path,
    *,
    dbc: Any = None,
    params: Params | None = None,
    skip_bad: bool = False,
    fmt: str | None = None,
    report: Any = None,
    chunk_frames: int = 1_000_000,
    progress: bool = False,
) -> DecodedLog:
    """Read a log in chunks (:func:`jaxcvt.can.readers.iter_log`) and decode it (``progress``: a tqdm bar)."""
    from tqdm import tqdm

    from jaxcvt.can.readers import iter_log

    can_config = params.can if params is not None else None
    decoder = Decoder(dbc, can_config)
    with tqdm(desc=f"decode {Path(path).name}", unit=" frames", unit_scale=True, disable=not progress) as bar:
        for chunk in iter_log(path, fmt=fmt, skip_bad=skip_bad, chunk_frames=chunk_frames, report=report):
            decoder.feed(chunk, return_new=False)
            bar.update(len(chunk))
    return decoder.finish()
