"""J1939-21 transport protocol: reassembly of multi-packet messages (BAM and RTS/CTS).

A message longer than 8 bytes (up to 1785) travels as a connection-management frame
TP.CM (PGN 60416, 0xEC00) followed by data frames TP.DT (PGN 60160, 0xEB00) of 7 bytes
each, sequence numbers 1..n, the last padded with 0xFF. Two kinds of session:

* BAM (broadcast announce, TP.CM control byte 0x20) to the global address 255: the
  sender paces the packets itself; a receiver gives up after T1 = 750 ms of silence.
* RTS/CTS (0x10 request to send, 0x11 clear to send, 0x13 end-of-message ack, 0xFF
  abort) between two addresses: the receiver grants windows of packets with CTS. The
  originator gives up after T3 = 1250 ms without a CTS, the receiver after T2 = 1250 ms
  without data after its CTS (and T1 = 750 ms between packets); after a "hold" CTS (0
  packets) the originator waits T4 = 1050 ms. Tr = 200 ms is the required response time:
  a later response is counted (``late_responses``) but not treated as a failure, because
  the endpoints themselves only give up at T2/T3.

This module watches a bus passively (a log), so it mirrors what a receiver would accept:
one session per (source, destination); a new TP.CM from the same source to the same
destination replaces the old session; an abort from either side ends it.

Bounded under flooding: at most ``max_sessions`` sessions and ``max_open_bytes``
announced bytes are open at once; a TP.CM beyond either cap is refused and counted
(``dropped_at_cap``), after expired sessions have been swept. Memory is therefore at
most ``max_open_bytes`` of payload plus per-session bookkeeping, and every TP frame costs
O(1) work: a sweep of expired sessions is O(open sessions), i.e. bounded by the cap, and runs
only once the log's time has passed the earliest deadline (and, unless a cap forces it, at most
once per ``SWEEP_INTERVAL_S`` of log time). The TP frames are selected from a batch with numpy
(vectorised); only they go through the Python loop. State persists between batches, so
a log can be fed chunk by chunk (and a live bus batch by batch).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, fields

import numpy as np
from jaxtyping import Float64, UInt8, UInt32

from jaxcvt.can.frames import FrameTable
from jaxcvt.can.j1939 import GLOBAL_ADDRESS, PGN_TP_CM, PGN_TP_DT

__all__ = [
    "MAX_TP_SIZE",
    "TpLimits",
    "TpMessage",
    "TransportReassembler",
    "TransportStats",
    "select_tp_frames",
]

#: J1939-21 largest transport-protocol message: 255 packets of 7 bytes.
MAX_TP_SIZE = 1785
#: Smallest TP message (anything up to 8 bytes fits one frame).
MIN_TP_SIZE = 9
#: How often (in log time) expired sessions are swept when no cap forces it.
SWEEP_INTERVAL_S = 0.1

_CM_RTS = 0x10
_CM_CTS = 0x11
_CM_EOMA = 0x13
_CM_BAM = 0x20
_CM_ABORT = 0xFF

_PF_CM = PGN_TP_CM >> 8  # 0xEC
_PF_DT = PGN_TP_DT >> 8  # 0xEB


@dataclass(frozen=True)
class TpLimits:
    """Timeouts of J1939-21 (seconds) and the caps that bound memory under flooding."""

    max_sessions: int = 64
    max_open_bytes: int = 64 * MAX_TP_SIZE
    max_size: int = MAX_TP_SIZE
    t1: float = 0.75
    t2: float = 1.25
    t3: float = 1.25
    t4: float = 1.05
    tr: float = 0.2

    def __post_init__(self) -> None:
        if self.max_sessions < 1 or self.max_open_bytes < MIN_TP_SIZE:
            raise ValueError("TpLimits: max_sessions must be >= 1 and max_open_bytes >= 9")
        if not MIN_TP_SIZE <= self.max_size <= MAX_TP_SIZE:
            raise ValueError(f"TpLimits: max_size must be within {MIN_TP_SIZE}..{MAX_TP_SIZE}")


@dataclass
class TransportStats:
    """Counters of everything the reassembler saw, accepted, refused or gave up on."""

    cm_frames: int = 0
    dt_frames: int = 0
    bam_started: int = 0
    rts_started: int = 0
    completed_bam: int = 0
    completed_rts: int = 0
    aborted: int = 0  # TP.CM abort from either side
    timed_out: int = 0  # T1/T2/T3/T4 expired
    replaced: int = 0  # a new TP.CM replaced an open session of the same (source, destination)
    dropped_at_cap: int = 0  # new sessions refused: max_sessions or max_open_bytes reached
    rejected_size: int = 0  # announced size above the J1939-21 limit (1785)
    invalid_cm: int = 0  # malformed TP.CM: size/packet count inconsistent, short frame, BAM not global ...
    dt_orphan: int = 0  # TP.DT with no open session
    dt_out_of_order: int = 0  # a packet missing: the session is given up
    dt_duplicate: int = 0  # repeated sequence number (ignored)
    dt_unexpected: int = 0  # RTS/CTS data outside a granted window (ignored)
    dt_bad_length: int = 0  # TP.DT frame shorter than 8 bytes (ignored)
    cts_orphan: int = 0  # CTS / end-of-message ack with no open session
    eom_acks: int = 0
    late_responses: int = 0  # CTS later than Tr after the RTS or the window's last packet
    open_at_end: int = 0  # sessions still open when the log ended
    max_open_sessions: int = 0
    max_open_bytes: int = 0

    @property
    def completed(self) -> int:
        return self.completed_bam + self.completed_rts

    def as_dict(self) -> dict[str, int]:
        d = {f.name: int(getattr(self, f.name)) for f in fields(self)}
        d["completed"] = self.completed
        return d


@dataclass(frozen=True)
class TpMessage:
    """One reassembled message: its PGN, addresses, the time of its last packet and its payload."""

    time: float
    pgn: int
    source_address: int
    destination_address: int
    payload: bytes


@dataclass(slots=True)
class _Session:
    is_bam: bool
    pgn: int
    size: int
    n_packets: int
    buf: bytearray
    deadline: float
    next_seq: int = 1
    window_end: int = 0  # RTS/CTS: last sequence number granted by the current CTS (0: none)
    waiting_cts_since: float = field(default=float("nan"))


def select_tp_frames(frames: FrameTable) -> np.ndarray:
    """Row indices of the TP.CM / TP.DT frames of a batch (vectorised pre-selection)."""
    pf = (frames.arbitration_id >> 16) & 0xFF
    usable = frames.is_extended & ~frames.is_error & ~frames.is_remote
    return np.flatnonzero(usable & ((pf == _PF_CM) | (pf == _PF_DT)))


class TransportReassembler:
    """Stateful TP reassembly; feed batches of frames in time order, collect completed messages.

    ``pgn_filter``: if given, completed messages of other PGNs are counted but their payload
    is not returned (nobody would decode it).
    """

    def __init__(self, limits: TpLimits | None = None, pgn_filter: Iterable[int] | None = None) -> None:
        self.limits = limits or TpLimits()
        self.pgn_filter = None if pgn_filter is None else frozenset(int(p) for p in pgn_filter)
        self.stats = TransportStats()
        self._sessions: dict[tuple[int, int], _Session] = {}
        self._open_bytes = 0
        self._last_sweep = -float("inf")
        # A lower bound of the open sessions' deadlines: nothing can expire before it, so a
        # sweep (O(open sessions)) runs only when the log's time has passed it.
        self._next_expiry = float("inf")

    # ------------------------------------------------------------------ public

    @property
    def open_sessions(self) -> int:
        return len(self._sessions)

    @property
    def open_bytes(self) -> int:
        return self._open_bytes

    def feed_frames(self, frames: FrameTable) -> list[TpMessage]:
        """Process the TP frames of one batch (other frames are skipped, vectorised)."""
        rows = select_tp_frames(frames)
        if rows.size == 0:
            return []
        data = frames.data[rows, :8]
        if data.shape[1] < 8:
            data = np.pad(data, ((0, 0), (0, 8 - data.shape[1])))
        return self.feed(frames.timestamp[rows], frames.arbitration_id[rows], data, frames.length[rows])

    def feed(
        self,
        timestamp: Float64[np.ndarray, " n"],
        arbitration_id: UInt32[np.ndarray, " n"],
        data: UInt8[np.ndarray, "n 8"],
        length: UInt8[np.ndarray, " n"],
    ) -> list[TpMessage]:
        """Process TP frames given as columns (only TP.CM/TP.DT rows; others are ignored)."""
        out: list[TpMessage] = []
        raw = np.ascontiguousarray(data[:, :8], dtype=np.uint8).tobytes()
        times = np.asarray(timestamp, dtype=np.float64).tolist()
        ids = np.asarray(arbitration_id, dtype=np.uint32).tolist()
        lengths = np.asarray(length).tolist()
        for i, (t, can_id, n_bytes) in enumerate(zip(times, ids, lengths, strict=True)):
            pf = (can_id >> 16) & 0xFF
            sa = can_id & 0xFF
            da = (can_id >> 8) & 0xFF
            payload = raw[8 * i : 8 * i + 8]
            if t > self._next_expiry and t - self._last_sweep >= SWEEP_INTERVAL_S:
                self._sweep(t)
            if pf == _PF_DT:
                self.stats.dt_frames += 1
                if n_bytes < 8:
                    self.stats.dt_bad_length += 1
                    continue
                msg = self._on_dt(t, sa, da, payload)
                if msg is not None:
                    out.append(msg)
            elif pf == _PF_CM:
                self.stats.cm_frames += 1
                if n_bytes < 8:
                    self.stats.invalid_cm += 1
                    continue
                self._on_cm(t, sa, da, payload)
        return out

    def finish(self) -> TransportStats:
        """End of log: sessions still open are counted (and dropped)."""
        self.stats.open_at_end += len(self._sessions)
        self._sessions.clear()
        self._open_bytes = 0
        self._next_expiry = float("inf")
        return self.stats

    # ------------------------------------------------------------------ internals

    def _close(self, key: tuple[int, int]) -> None:
        s = self._sessions.pop(key)
        self._open_bytes -= s.size

    def _sweep(self, t: float) -> None:
        self._last_sweep = t
        if t <= self._next_expiry:
            return
        expired = [k for k, s in self._sessions.items() if t > s.deadline]
        for k in expired:
            self._close(k)
        self.stats.timed_out += len(expired)
        self._next_expiry = min((s.deadline for s in self._sessions.values()), default=float("inf"))

    def _set_deadline(self, s: _Session, deadline: float) -> None:
        s.deadline = deadline
        if deadline < self._next_expiry:
            self._next_expiry = deadline

    def _live(self, key: tuple[int, int], t: float) -> _Session | None:
        s = self._sessions.get(key)
        if s is not None and t > s.deadline:
            self._close(key)
            self.stats.timed_out += 1
            return None
        return s

    def _on_cm(self, t: float, sa: int, da: int, d: bytes) -> None:
        control = d[0]
        pgn = d[5] | (d[6] << 8) | (d[7] << 16)
        if control in (_CM_BAM, _CM_RTS):
            self._open(t, sa, da, d, pgn, is_bam=control == _CM_BAM)
        elif control == _CM_CTS:
            # CTS goes from the receiver (sa) back to the originator (da).
            s = self._live((da, sa), t)
            if s is None or s.is_bam:
                self.stats.cts_orphan += 1
                return
            if t - s.waiting_cts_since > self.limits.tr:
                self.stats.late_responses += 1
            n_allowed, next_seq = d[1], d[2]
            if n_allowed == 0:  # hold the connection open
                s.window_end = 0
                self._set_deadline(s, t + self.limits.t4)
                s.waiting_cts_since = t
                return
            if not 1 <= next_seq <= s.n_packets or next_seq > s.next_seq:
                self.stats.invalid_cm += 1
                return
            if next_seq < s.next_seq:  # retransmission requested: drop the packets from there on
                del s.buf[(next_seq - 1) * 7 :]
                s.next_seq = next_seq
            s.window_end = min(s.n_packets, next_seq + n_allowed - 1)
            self._set_deadline(s, t + self.limits.t2)
            s.waiting_cts_since = float("nan")
        elif control == _CM_EOMA:
            self.stats.eom_acks += 1
        elif control == _CM_ABORT:
            for key in ((sa, da), (da, sa)):
                if key in self._sessions:
                    self._close(key)
                    self.stats.aborted += 1
                    break
        else:
            self.stats.invalid_cm += 1

    def _open(self, t: float, sa: int, da: int, d: bytes, pgn: int, *, is_bam: bool) -> None:
        size = d[1] | (d[2] << 8)
        n_packets = d[3]
        key = (sa, da)
        if key in self._sessions:  # a new TP.CM replaces the old session
            self._close(key)
            self.stats.replaced += 1
        if size > self.limits.max_size:
            self.stats.rejected_size += 1
            return
        if size < MIN_TP_SIZE or n_packets != (size + 6) // 7 or (da == GLOBAL_ADDRESS) != is_bam:
            self.stats.invalid_cm += 1
            return
        lim = self.limits
        if len(self._sessions) >= lim.max_sessions or self._open_bytes + size > lim.max_open_bytes:
            self._sweep(t)
            if len(self._sessions) >= lim.max_sessions or self._open_bytes + size > lim.max_open_bytes:
                self.stats.dropped_at_cap += 1
                return
        s = _Session(
            is_bam=is_bam,
            pgn=pgn,
            size=size,
            n_packets=n_packets,
            buf=bytearray(),
            deadline=t + (lim.t1 if is_bam else lim.t3),
            waiting_cts_since=float("nan") if is_bam else t,
        )
        self._sessions[key] = s
        self._set_deadline(s, s.deadline)
        self._open_bytes += size
        if is_bam:
            self.stats.bam_started += 1
        else:
            self.stats.rts_started += 1
        self.stats.max_open_sessions = max(self.stats.max_open_sessions, len(self._sessions))
        self.stats.max_open_bytes = max(self.stats.max_open_bytes, self._open_bytes)

    def _on_dt(self, t: float, sa: int, da: int, d: bytes) -> TpMessage | None:
        key = (sa, da)
        s = self._live(key, t)
        if s is None:
            self.stats.dt_orphan += 1
            return None
        seq = d[0]
        if not s.is_bam and s.window_end == 0:
            self.stats.dt_unexpected += 1
            return None
        if seq < s.next_seq:
            self.stats.dt_duplicate += 1
            return None
        if seq != s.next_seq or (not s.is_bam and seq > s.window_end):
            self.stats.dt_out_of_order += 1
            self._close(key)
            return None
        s.buf += d[1:8]
        s.next_seq += 1
        if seq == s.n_packets:
            self._close(key)
            if s.is_bam:
                self.stats.completed_bam += 1
            else:
                self.stats.completed_rts += 1
            if self.pgn_filter is not None and s.pgn not in self.pgn_filter:
                return None
            return TpMessage(
                time=t, pgn=s.pgn, source_address=sa, destination_address=da, payload=bytes(s.buf[: s.size])
            )
        if not s.is_bam and seq == s.window_end:
            s.window_end = 0
            self._set_deadline(s, t + self.limits.t3)
            s.waiting_cts_since = t
        else:
            self._set_deadline(s, t + self.limits.t1)
        return None
