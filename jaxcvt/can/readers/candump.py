"""candump logs (Linux can-utils), both layouts, parsed with numpy over byte blocks.

``candump -L`` lines (python-can's ``CanutilsLogReader`` format)::

    (1436509052.249713) can0 0CF00400#F17D7D0000FFFFFF [R|T]
    (1436509052.250001) can0 123#R            remote frame (``#R5``: remote with DLC 5)
    (1436509052.250002) can0 123##1A1B..      CAN FD, the digit after ``##`` the FD flags

and the default text output (optionally with a ``-t`` timestamp first)::

    (1436509052.249713)  can0  0CF00400   [8]  F1 7D 7D 00 00 FF FF FF
      can0  123   [4]  remote request
      can0  123  [12]  01 02 .. (CAN FD)

An identifier of more than three hex digits is extended (as python-can decides). An identifier
with the error flag (0x20000000) and the bus-error class (0x80) is an error frame (id 0, no data,
no channel, received: as python-can makes it). ``channel``: the interface name's trailing number
(``can0`` -> 0, ``vcan1`` -> 1; a name that is only digits is that number, as python-can), the
names are in ``ReadReport.channel_names``. Default-text lines without a timestamp get NaN times.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import BinaryIO, cast

import numpy as np
from jaxtyping import Bool, Int64

from ..frames import FD_LENGTH_TO_DLC, FrameTable
from . import text
from .base import ReadContext
from .text import HEX_LUT, FixedLayouts, LineGroup, LineReader

__all__ = ["looks_like", "read_chunks"]

CAN_ERR_FLAG = 0x20000000
CAN_ERR_BUSERROR = 0x00000080
_NAME_WIDTH = 16


# "(1436509052.249713) can0 0CF00400#F17D..." (-L) and "[(t)] can0 0CF00400 [8] F1 7D ..." (default, -t)
_DASH_L_LINE = re.compile(rb"^\(\s*\d+(\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]+##?[0-9A-Fa-fRr]")
_TEXT_LINE = re.compile(rb"^(\(\s*\d+(\.\d+)?\)\s+)?\S+\s+[0-9A-Fa-f]+\s+\[\d{1,2}\]")


def looks_like(head: bytes) -> bool:
    """candump lines: ``(t) iface ID#DATA`` (``-L``) or ``[(t)] iface ID [n] XX ..`` (default, ``-t``)."""
    lines = text.first_lines(head, 1)
    return bool(lines) and (_DASH_L_LINE.match(lines[0]) is not None or _TEXT_LINE.match(lines[0]) is not None)


class ChannelMap:
    """Interface name -> channel number, kept over the whole file."""

    def __init__(self, ctx: ReadContext) -> None:
        self.ctx = ctx
        self.numbers: dict[bytes, int] = {}

    def number(self, name: bytes) -> int:
        if name in self.numbers:
            return self.numbers[name]
        digits = name[len(name.rstrip(b"0123456789")) :]
        num = int(digits) if digits and int(digits) < 32000 else -1
        used = set(self.numbers.values())
        if num < 0 or num in used:
            num = max([*used, 99]) + 1
            self.ctx.report.notes.append(f"interface {name.decode(errors='replace')!r} numbered channel {num}")
        self.numbers[name] = num
        self.ctx.report.channel_names[num] = name.decode(errors="replace")
        return num

    def map(self, names: np.ndarray) -> np.ndarray:
        out = np.full(names.size, -1, dtype=np.int16)
        todo = np.arange(names.size)
        for _ in range(8):  # a log has a few interfaces: compare, no sorting
            if not todo.size:
                return out
            name = names[todo[0]]
            same = names[todo] == name
            out[todo[same]] = self.number(bytes(name).rstrip(b"\0"))
            todo = todo[~same]
        if not todo.size:
            return out
        uniq, inverse = np.unique(names[todo], return_inverse=True)
        nums = np.array([self.number(bytes(u).rstrip(b"\0")) for u in uniq], dtype=np.int16)
        out[todo] = nums[inverse.reshape(-1)]
        return out


def _names(buf: np.ndarray, s: np.ndarray, e: np.ndarray) -> np.ndarray:
    chars = text.gather(buf, s, _NAME_WIDTH, pad=0)
    chars = np.where(np.arange(_NAME_WIDTH)[None, :] < (e - s)[:, None], chars, 0).astype(np.uint8)
    return np.ascontiguousarray(chars).view(f"S{_NAME_WIDTH}").reshape(-1)


class _GeneralLines:
    """Any candump line (both layouts, every special case): the general tokenising parser.

    The steps, each on every line of the block at once: the layout of each line and its timestamp
    (:meth:`_classify`), the identifier, the ``-L`` payload and direction, the default-text payload,
    the data bytes, then the frames (:meth:`table`); ``ok`` and ``reason`` carry each line's verdict.
    """

    def __init__(self, buf: np.ndarray, line_no: np.ndarray) -> None:
        self.buf = buf
        self.line_no = line_no
        starts, _ = text.line_bounds(buf)
        self.n = starts.size
        self.tok = text.Tokens(buf, starts, 80)
        self.reason = np.full(self.n, "not a candump line", dtype=object)
        self._classify()
        self._identifier()
        self._dash_l_payload()
        self._text_payload()
        self._data_bytes()

    def _reject(self, bad: np.ndarray, why: str) -> None:
        self.reason[self.ok & bad] = why
        self.ok &= ~bad

    def _classify(self) -> None:
        """``-L`` line (``(t) iface ID#DATA [R|T]``) or default text (``[(t)] iface ID [n] ..``); the time."""
        buf, tok, n = self.buf, self.tok, self.n
        count = tok.count
        self.blank = count == 0
        s0, e0 = tok.at(0)
        has_time = (count >= 1) & (buf[np.maximum(s0, 0)] == 40) & (buf[np.maximum(e0 - 1, 0)] == 41) & (e0 - s0 >= 3)
        self.t_val, t_ok = text.parse_decimal(buf, s0 + 1, np.maximum(e0 - 1, s0 + 1), where=has_time)
        t_ok &= has_time
        self.has_time = has_time
        self.o = o = has_time.astype(np.int64)  # token offset: 1 when the line starts with a timestamp
        self.si, self.ei = tok.at(o)  # interface
        self.sf, self.ef = sf, ef = tok.at(o + 1)  # -L frame "ID#DATA" or default-text id
        self.sb, self.eb = sb, eb = tok.at(o + 2)  # default text "[n]"
        hashes = np.flatnonzero(buf == 35)
        hidx = np.searchsorted(hashes, np.maximum(sf, 0))
        self.hpos = hpos = (
            np.where(hidx < hashes.size, hashes[np.minimum(hidx, max(hashes.size - 1, 0))], -1)
            if hashes.size
            else (np.full(n, -1, np.int64))
        )
        self.is_l = has_time & (count >= 3) & (count <= 4) & (sf >= 0) & (hpos > sf) & (hpos < ef)
        self.is_default = ~self.is_l & (sb >= 0) & (buf[np.maximum(sb, 0)] == 91) & (buf[np.maximum(eb - 1, 0)] == 93)
        self.ok = ~self.blank & (self.is_l | self.is_default) & (self.ei - self.si <= _NAME_WIDTH - 1)
        ok_time_needed = self.is_l | (self.is_default & has_time)
        self._reject(ok_time_needed & ~t_ok, "bad timestamp")

    def _identifier(self) -> None:
        """Hex; more than three digits: extended (python-can's rule)."""
        id_end = np.where(self.is_l, self.hpos, self.ef)
        self.ident, id_ok = text.parse_hex(self.buf, np.maximum(self.sf, 0), np.maximum(id_end, 0), 8)
        self.extended = (id_end - self.sf) > 3
        id_ok &= self.extended | (self.ident <= 0x7FF)
        self._reject(~id_ok, "bad identifier")

    def _dash_l_payload(self) -> None:
        """``ID#DATA``, ``ID#R[dlc]`` (remote), ``ID##<flags><data>`` (FD); the fourth field R or T."""
        buf, tok, is_l, ef = self.buf, self.tok, self.is_l, self.ef
        p = self.hpos + 1
        self.is_fd_l = is_l & (p < ef) & (text.byte_at(buf, p) == 35)
        flags_ch = HEX_LUT[text.byte_at(buf, p + 1)]
        fd_flags_ok = ~self.is_fd_l | ((p + 1 < ef) & (flags_ch != 255))
        self.pdata = pdata = np.where(self.is_fd_l, p + 2, p)
        first_data = text.byte_at(buf, pdata)
        self.is_remote_l = is_l & ~self.is_fd_l & (pdata < ef) & ((first_data == 82) | (first_data == 114))
        rdlc, rdlc_ok = text.parse_decimal(buf, pdata + 1, np.maximum(ef, pdata + 1), where=self.is_remote_l)
        self.rdlc = np.where(ef > pdata + 1, rdlc, 0)
        rdlc_ok = (ef == pdata + 1) | (
            rdlc_ok & (self.rdlc == np.floor(self.rdlc)) & (self.rdlc >= 0) & (self.rdlc <= 15)
        )
        nchar = ef - pdata
        self.nbytes_l = nbytes_l = np.where(self.is_remote_l, 0, nchar // 2)
        l_ok = fd_flags_ok & np.where(self.is_remote_l, rdlc_ok, nchar % 2 == 0)
        l_ok &= np.where(
            self.is_fd_l, (nbytes_l <= 64) & (FD_LENGTH_TO_DLC[np.clip(nbytes_l, 0, 64)] >= 0), nbytes_l <= 8
        )
        self._reject(is_l & ~l_ok, "impossible DLC or bad data")
        s3, e3 = tok.at(self.o + 2)
        c3 = buf[np.maximum(s3, 0)] | 0x20
        count = tok.count
        dir_ok = ~is_l | (count == 3) | ((e3 - s3 == 1) & ((c3 == ord("r")) | (c3 == ord("t"))))
        self._reject(~dir_ok, "the fourth field is not R or T")
        self.is_rx = ~(is_l & (count == 4) & (c3 == ord("t")))

    def _text_payload(self) -> None:
        """``[n] XX XX ..`` or ``[n] remote request``; a two-digit length (``[08]``) is CAN FD."""
        buf, tok, is_default, sb, eb = self.buf, self.tok, self.is_default, self.sb, self.eb
        blen, blen_ok = text.parse_decimal(buf, sb + 1, np.maximum(eb - 1, sb + 1), where=is_default)
        blen_ok &= (blen == np.floor(blen)) & (blen >= 0) & (blen <= 64)
        self.nbytes_d = nbytes_d = np.where(blen_ok, blen, 0).astype(np.int64)
        first_tok = self.o + 3
        sr, er = tok.at(first_tok)
        self.is_remote_d = is_remote_d = (
            is_default
            & (sr >= 0)
            & (er - sr == 6)
            & (text.gather(buf, np.maximum(sr, 0), 6, 0) == np.frombuffer(b"remote", np.uint8)).all(axis=1)
        )
        self.fd_d = is_default & ((nbytes_d > 8) | (eb - sb == 4))
        d_ok = blen_ok & (FD_LENGTH_TO_DLC[np.clip(nbytes_d, 0, 64)] >= 0)
        expected = np.where(is_remote_d, first_tok + 2, first_tok + nbytes_d)
        count = tok.count
        d_ok &= (count == expected) | (~is_remote_d & (count > expected))  # -x and ASCII columns after
        self._reject(is_default & ~d_ok, "impossible DLC or wrong number of data bytes")

    def _data_bytes(self) -> None:
        buf, tok, n, is_l, is_default = self.buf, self.tok, self.n, self.is_l, self.is_default
        width = 64 if bool(((self.is_fd_l | self.fd_d) & self.ok).any()) else 8
        data = np.zeros((n, width), np.uint8)
        if is_l.any():
            nbytes = np.where(is_l & ~self.is_remote_l, self.nbytes_l, 0)
            dl, dl_ok = text.parse_hex_bytes(buf, np.maximum(self.pdata, 0), nbytes, width)
            data = np.where(is_l[:, None], dl, data)
            self._reject(is_l & ~dl_ok, "data is not hex")
        if is_default.any():
            nbytes_d = self.nbytes_d
            kmax = int(min(width, max(int(nbytes_d[is_default & ~self.is_remote_d].max(initial=0)), 1)))
            # tokens are at per-line offsets (o + 3); take the two cases apart
            dd = np.zeros((n, width), np.uint8)
            dd_ok = np.ones(n, bool)
            for off in (0, 1):
                rows = is_default & ~self.is_remote_d & (self.o == off)
                if rows.any():
                    vals, valid = text.token_bytes(buf, tok.start, tok.end, off + 3, kmax)
                    need = np.arange(kmax)[None, :] < nbytes_d[:, None]
                    dd[rows, :kmax] = vals[rows]
                    dd_ok[rows] = ~(need & ~valid)[rows].any(axis=1)
            data = np.where(is_default[:, None], dd, data)
            self._reject(is_default & ~dd_ok, "data bytes are not two-digit hex")
        self.data = data

    def table(self, ctx: ReadContext, chans: ChannelMap) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        """The frames of the good lines; bad lines reported (raise, or counted with ``skip_bad``)."""
        bad = np.flatnonzero(~self.ok & ~self.blank)
        if bad.size:
            i = int(bad[0])
            ctx.bad(f"line {int(self.line_no[i])}", str(self.reason[i]), count=bad.size)
        keep, is_l = self.ok, self.is_l
        ident = self.ident.astype(np.uint64)
        is_err = ((ident & CAN_ERR_FLAG) != 0) & ((ident & CAN_ERR_BUSERROR) != 0)
        is_fd = np.where(is_l, self.is_fd_l, self.fd_d)
        is_remote = np.where(is_l, self.is_remote_l, self.is_remote_d) & ~is_err
        length = np.where(is_l, self.nbytes_l, np.where(self.is_remote_d, 0, self.nbytes_d))
        dlc = np.where(is_fd, FD_LENGTH_TO_DLC[np.clip(length, 0, 64)], length)
        dlc = np.where(is_remote, np.where(is_l, self.rdlc, self.nbytes_d), dlc)
        arb = np.where(is_err, 0, ident & 0x1FFFFFFF).astype(np.uint32)
        length = np.where(is_err, 0, length)
        dlc = np.where(is_err, 0, dlc)
        data = np.where(is_err[:, None], 0, self.data)
        ts_out = np.where(self.has_time, self.t_val, np.nan)
        channel = chans.map(_names(self.buf, np.maximum(self.si[keep], 0), np.maximum(self.ei[keep], 0)))
        # python-can makes an error frame with only a time stamp: no channel, received
        channel = np.where(is_err[keep], -1, channel)
        is_rx = self.is_rx | is_err
        table = FrameTable(
            timestamp=ts_out[keep].astype(np.float64),
            arbitration_id=arb[keep],
            is_extended=np.where(is_err, True, self.extended)[keep],
            dlc=dlc[keep].astype(np.uint8),
            length=length[keep].astype(np.uint8),
            data=np.ascontiguousarray(data[keep]),
            channel=channel.astype(np.int16),
            is_error=is_err[keep],
            is_remote=is_remote[keep],
            is_fd=is_fd[keep],
            is_rx=is_rx[keep],
        )
        if bool((self.is_default & ~self.has_time & keep).any()) and not any(
            "timestamp" in x for x in ctx.report.notes
        ):
            ctx.report.notes.append("lines without a timestamp (candump without -t): their times are NaN")
        return table, self.line_no[keep]


def _pick(positions: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``positions[idx]``, a huge number where idx is past the end."""
    if positions.size == 0:
        return np.full(idx.shape, 1 << 62, dtype=np.int64)
    return np.where(idx < positions.size, positions[np.minimum(idx, positions.size - 1)], 1 << 62)


def _next_at_or_after(positions: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first of the sorted ``positions`` at or after each ``at`` (a huge number where none), and its index."""
    idx = np.searchsorted(positions, at)
    return _pick(positions, idx), idx


class _DashLLines:
    """``candump -L`` lines, found by their separators only (no tokenising): the common case, fast.

    The steps: the shape of each line from the positions of ``)``, spaces and ``#`` (:meth:`_shape`),
    then on the shaped lines the timestamp and identifier (:meth:`_identifier`), the payload layout
    (:meth:`_payload`), the data bytes and a remote frame's DLC (:meth:`_data`); :meth:`table` makes
    the frames. ``shaped`` marks the lines this path handled (parsed or reported bad); the others go
    to the general parser.
    """

    REASONS = ("", "bad timestamp", "bad identifier", "impossible DLC or bad data", "data is not hex")

    def __init__(
        self,
        buf: np.ndarray,
        starts: np.ndarray,
        ends: np.ndarray,
        line_no: np.ndarray,
        ctx: ReadContext,
        chans: ChannelMap,
    ) -> None:
        self.buf = buf
        self.line_no = line_no
        self.ctx, self.chans = ctx, chans
        #: per shaped line: 0, or the first reason it fails for (an index into REASONS)
        self.why: Int64[np.ndarray, " m"] = np.zeros(0, np.int64)
        self._shape(starts, ends)
        if self.rows.size:
            self._identifier()
            self._payload()
            self._data()

    def _at(self, p: np.ndarray) -> np.ndarray:
        return text.byte_at(self.buf, p)

    def _fail(self, bad: np.ndarray, code: int) -> None:
        """The first reason (an index into REASONS) a shaped line fails for."""
        self.why = np.where((self.why == 0) & bad, code, self.why)

    def _shape(self, starts: np.ndarray, ends: np.ndarray) -> None:
        """``(t) iface ID#DATA [R|T]``: each separator the first of its kind after the one before."""
        buf, at = self.buf, self._at
        close, _ = _next_at_or_after(np.flatnonzero(buf == 41), starts)  # ')'
        spaces = np.flatnonzero(buf == 32)
        s1, i1 = _next_at_or_after(spaces, close + 2)  # the space after the interface name
        s2 = _pick(spaces, i1 + 1)
        s3 = _pick(spaces, i1 + 2)
        hpos, _ = _next_at_or_after(np.flatnonzero(buf == 35), s1 + 1)  # '#'
        frame_end = np.where(s2 < ends, s2, ends)
        c_dir = at(s2 + 1) | 0x20
        suffix = (s2 < ends) & (s3 >= ends) & (ends - s2 == 2) & ((c_dir == ord("r")) | (c_dir == ord("t")))
        self.shaped = (
            (ends > starts)
            & (at(starts) == 40)
            & (close < ends)
            & (at(close + 1) == 32)
            & (s1 < ends)
            & (s1 > close + 2)
            & (s1 - close - 2 <= _NAME_WIDTH - 1)
            & (hpos > s1 + 1)
            & (hpos < frame_end)
            & ((s2 >= ends) | suffix)
        )
        self.rows = rows = np.flatnonzero(self.shaped)
        self.st, self.cl, self.i_end, self.hp, self.fe = (
            starts[rows],
            close[rows],
            s1[rows],
            hpos[rows],
            frame_end[rows],
        )
        # "T" after the frame: transmitted
        self.is_rx = ~(suffix[rows] & ((at(s2[rows] + 1) | 0x20) == ord("t")))
        self.why = np.zeros(rows.size, np.int64)

    def _identifier(self) -> None:
        """The timestamp in ``(..)`` and the identifier before ``#``: more than three digits, extended."""
        self.ts, ok = text.parse_decimal(self.buf, self.st + 1, self.cl)
        self._fail(~ok, 1)
        self.ident, id_ok = text.parse_hex(self.buf, self.i_end + 1, self.hp, 8)
        self.extended = self.hp - self.i_end - 1 > 3
        self._fail(~(id_ok & (self.extended | (self.ident <= 0x7FF))), 2)

    def _payload(self) -> None:
        """``#DATA``, ``#R[dlc]`` (remote) or ``##<flags><data>`` (FD); the byte count fits the kind."""
        hp, fe = self.hp, self.fe
        c1 = self._at(hp + 1)
        self.is_fd = is_fd = (hp + 1 < fe) & (c1 == 35)
        self.is_remote = is_remote = ~is_fd & (hp + 1 < fe) & ((c1 | 0x20) == ord("r"))
        flags_ok = ~is_fd | ((hp + 2 < fe) & (HEX_LUT[self._at(hp + 2)] != 255))
        self.pdata = np.where(is_fd, hp + 3, hp + 1)
        self.nchar = nchar = fe - self.pdata
        self.nbytes = nbytes = np.where(is_remote, 0, nchar // 2)
        size_ok = flags_ok & np.where(
            is_remote,
            nchar <= 3,
            (nchar % 2 == 0) & np.where(is_fd, FD_LENGTH_TO_DLC[np.clip(nbytes, 0, 64)] >= 0, nbytes <= 8),
        )
        self.size_ok = size_ok = size_ok & (nbytes <= 64)
        self._fail(~size_ok, 3)

    def _data(self) -> None:
        """The data bytes (hex pairs) and a remote frame's DLC digits."""
        width = 64 if bool((self.is_fd & self.size_ok).any()) else 8
        self.data, data_ok = text.parse_hex_bytes(
            self.buf, self.pdata, np.where(self.size_ok & ~self.is_remote, self.nbytes, 0), width
        )
        self._fail(~data_ok, 4)
        self.rdlc = np.zeros(self.rows.size, np.int64)
        if self.is_remote.any():
            rr = np.flatnonzero(self.is_remote & (self.nchar > 1))
            val, vok = text.parse_decimal(self.buf, self.pdata[rr] + 1, self.fe[rr])
            vok &= (val == np.floor(val)) & (val >= 0) & (val <= 15)
            self.rdlc[rr] = np.where(vok, val, 0).astype(np.int64)
            bad_r = np.zeros(self.rows.size, bool)
            bad_r[rr[~vok]] = True
            self._fail(bad_r, 3)

    def table(self) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        """The frames of the good lines (error frames as python-can makes them); bad lines reported."""
        ctx, chans = self.ctx, self.chans
        if self.rows.size == 0:
            return FrameTable.empty(), np.zeros(0, np.int64)
        bad = np.flatnonzero(self.why != 0)
        if bad.size:
            i = int(bad[0])
            ctx.bad(f"line {int(self.line_no[self.rows[i]])}", self.REASONS[int(self.why[i])], count=bad.size)
        k = self.why == 0
        ident = self.ident
        is_err = ((ident & CAN_ERR_FLAG) != 0) & ((ident & CAN_ERR_BUSERROR) != 0)
        is_remote = self.is_remote & ~is_err
        length = np.where(is_err | is_remote, 0, self.nbytes)
        dlc = np.where(self.is_fd, FD_LENGTH_TO_DLC[np.clip(length, 0, 64)], np.where(is_remote, self.rdlc, length))
        dlc = np.where(is_err, 0, dlc)
        data = np.where(is_err[:, None], 0, self.data)
        # interface names: usually one or two, compared as 16-byte strings
        channel = np.where(is_err, -1, chans.map(_names(self.buf, self.cl + 2, self.i_end)))
        table = FrameTable(
            timestamp=self.ts[k],
            arbitration_id=np.where(is_err, 0, ident & 0x1FFFFFFF)[k].astype(np.uint32),
            is_extended=(self.extended | is_err)[k],
            dlc=dlc[k].astype(np.uint8),
            length=length[k].astype(np.uint8),
            data=np.ascontiguousarray(data[k]),
            channel=channel[k].astype(np.int16),
            is_error=is_err[k],
            is_remote=is_remote[k],
            is_fd=self.is_fd[k],
            is_rx=(self.is_rx | is_err)[k],
        )
        return table, self.line_no[self.rows][k]


def _parse_group(g: LineGroup) -> tuple[FrameTable, Bool[np.ndarray, " m"]] | None:
    """``candump -L`` classic data frames of one fixed layout (``(t) iface ID#DATA [R|T]``), read column
    by column; the mask of lines read. None when the layout is another (the other paths decide)."""
    if g.fields not in (3, 4) or g.width(1) > _NAME_WIDTH - 1 or g.width(0) < 3:
        return None
    frame = g.field(2)
    hashes = [k for k, c in enumerate(frame) if c[0] == 35]
    if len(hashes) != 1 or not 1 <= hashes[0] <= 8:
        return None
    id_len = hashes[0]
    nchar = len(frame) - id_len - 1
    if nchar % 2 or nchar > 16:
        return None
    m = g.rows.size
    ok = (g.column(0, 0) == 40) & (g.column(0, -1) == 41) & (frame[id_len] == 35)
    ts, ok_t = text.decimal_columns(g.field(0)[1:-1])
    ok &= ok_t
    ident, ok_i = text.hex_columns(frame[:id_len])
    extended = id_len > 3
    ok &= ok_i & (extended | (ident <= 0x7FF))
    # error frames (error flag and bus-error class) go the fast path's way
    ok &= ~(((ident & CAN_ERR_FLAG) != 0) & ((ident & CAN_ERR_BUSERROR) != 0))
    nbytes = nchar // 2
    data = np.zeros((m, 8), np.uint8)
    for j in range(nbytes):
        hi, lo = HEX_LUT[frame[id_len + 1 + 2 * j]], HEX_LUT[frame[id_len + 2 + 2 * j]]
        ok &= (hi != 255) & (lo != 255)
        data[:, j] = (hi << 4) | lo
    if g.fields == 4:
        if g.width(3) != 1:
            return None
        c = g.column(3) | 0x20
        ok &= (c == ord("r")) | (c == ord("t"))
        is_rx = c != ord("t")
    else:
        is_rx = np.ones(m, bool)
    rows = np.flatnonzero(ok)
    names = np.zeros((rows.size, _NAME_WIDTH), np.uint8)
    names[:, : g.width(1)] = np.stack(g.field(1), axis=1)[rows]
    g.extra = np.ascontiguousarray(names).view(f"S{_NAME_WIDTH}").reshape(-1)
    table = FrameTable.data_frames(
        timestamp=ts[rows],
        arbitration_id=ident[rows].astype(np.uint32),
        is_extended=np.full(rows.size, extended),
        dlc=np.full(rows.size, nbytes, np.uint8),
        length=np.full(rows.size, nbytes, np.uint8),
        data=data[rows],
        # numbered on the reading thread from the names in g.extra: the numbers are shared state
        channel=np.zeros(rows.size, np.int16),
        is_rx=is_rx[rows],
    )
    return table, ok


class _CandumpReader(LineReader):
    """A candump log: the interfaces numbered over the whole file (:class:`ChannelMap`); per block the
    fixed layouts, other ``-L`` lines through :class:`_DashLLines`, the rest through :class:`_GeneralLines`."""

    blank_lines_to_rest = False  # the general parser passes over them: no need to send them

    def __init__(self, ctx: ReadContext) -> None:
        super().__init__(ctx)
        self.chans = ChannelMap(ctx)

    def parse_group(self, group: LineGroup) -> tuple[FrameTable, Bool[np.ndarray, " m"]] | None:
        return _parse_group(group)

    def parse_rest(
        self, buf: np.ndarray, line_no: Int64[np.ndarray, " n"]
    ) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        return _GeneralLines(buf, line_no).table(self.ctx, self.chans)

    def fast_path(self, buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, line_no: np.ndarray) -> _DashLLines:
        return _DashLLines(buf, starts, ends, line_no, self.ctx, self.chans)

    def finish(self, fl: FixedLayouts) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        """The fixed layouts' interfaces numbered here (the numbers are shared state), then the rest."""
        for (table, _), names in zip(fl.parts, fl.extras, strict=True):
            table.channel[:] = self.chans.map(cast(np.ndarray, names))  # _parse_group put the names there
        return super().finish(fl)


def read_chunks(stream: BinaryIO, ctx: ReadContext) -> Iterator[tuple[FrameTable, Int64[np.ndarray, " n"]]]:
    """Frame tables (and line numbers) of a candump log."""
    yield from _CandumpReader(ctx).chunks(stream)
