"""ASC (Vector ASCII log), parsed with numpy over byte blocks.

Header lines (``date``, ``base hex|dec``, ``internal events logged``, ``//`` comments) are read
first; ``base`` decides whether identifiers, DLCs and data bytes are hex or decimal. Frame lines::

     0.015991 1  18FEF100x       Rx   d 8 F3 FF FF FF FF FF FF FF  [Length = .. BitCount = ..]
     0.016000 1  123             Tx   r 8                           remote frame
     0.020000 2  ErrorFrame                                         error frame
     0.030000 CANFD   1 Rx   2A26473x  [name]  1 0 d 12 01 02 ..    CAN FD (BRS, ESI, DLC, length)

As python-can's ``ASCReader``: timestamps are the numbers as written (relative to the trigger
block start; the ``date`` line goes into the report's notes), an identifier ending in ``x`` is
extended, a classic frame's data are the first ``min(8, length(DLC))`` byte fields, an FD frame's
data length is the decimal field after the DLC (0 = remote). Lines that start with a timestamp but
are not CAN frames (statistics, J1939TP, status events) are counted as skipped; a line that neither
is a known header/event line nor starts with a timestamp, or a frame line that does not parse, is
bad. ``channel`` is the ASC's own 1-based number (python-can subtracts one).

Differences from python-can, only on unusual lines: python-can drops the first line after a header
that lacks ``internal events logged``; a remote frame's hex DLC ``a``-``f`` is read as such (python-can
reads 0); a classic DLC 9-15 is kept as the code (python-can reports 12-64).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import BinaryIO

import numpy as np
from jaxtyping import Bool, Int64

from ..frames import FD_DLC_TO_LENGTH, FD_LENGTH_TO_DLC, FrameTable
from . import text
from .base import ReadContext
from .text import HEX_LUT, SPACE_SEPARATORS, LineGroup, LineReader, TextBlocks

__all__ = ["looks_like", "read_chunks"]

_KNOWN_PREFIXES = (
    b"//",
    b"date",
    b"base",
    b"internal events logged",
    b"no internal events logged",
    b"begin triggerblock",
    b"end triggerblock",
)
_MAX_TOKENS = 80


_HEADER_LINE = re.compile(
    rb"^(date |base (hex|dec)\b|(no )?internal events logged|begin triggerblock|// version)", re.I
)


def looks_like(head: bytes) -> bool:
    """An ASC log starts with its header: ``date ...``, ``base hex|dec ...``, ``internal events logged``."""
    lines = text.first_lines(head, 1)
    return bool(lines) and _HEADER_LINE.match(lines[0]) is not None


def _lower(a: np.ndarray) -> np.ndarray:
    return np.where((a >= 65) & (a <= 90), a | 0x20, a)


def _tok_is(buf: np.ndarray, s: np.ndarray, e: np.ndarray, word: bytes, prefix: bool, ci: bool) -> np.ndarray:
    w = len(word)
    ch = text.gather(buf, np.maximum(s, 0), w, 0)
    if ci:
        ch = _lower(ch)
        word = word.lower()
    same = (ch == np.frombuffer(word, np.uint8)[None, :]).all(axis=1) & (s >= 0)
    return same & ((e - s >= w) if prefix else (e - s == w))


def _all_digits(buf: np.ndarray, s: np.ndarray, e: np.ndarray, width: int = 12) -> np.ndarray:
    ch = text.gather(buf, np.maximum(s, 0), width, 0)
    inside = np.arange(width)[None, :] < (e - s)[:, None]
    dig = (ch >= 48) & (ch <= 57)
    return (s >= 0) & (e > s) & (e - s <= width) & (dig | ~inside).all(axis=1)


class _Header:
    def __init__(self) -> None:
        self.is_hex = True
        self.date = ""


def _read_header(stream: BinaryIO, ctx: ReadContext) -> tuple[_Header, bytes, int]:
    """Header lines at the top; returns the header, the bytes after it, and the next line's number."""
    hdr = _Header()
    line_no = 1
    pending = b""
    while True:
        raw = stream.readline()
        if not raw:
            return hdr, b"", line_no
        text = raw.strip().lower()
        if text.startswith(b"date"):
            hdr.date = raw.strip()[4:].strip().decode("latin-1")
            ctx.report.notes.append(f"ASC measurement date: {hdr.date}")
        elif text.startswith(b"base"):
            parts = text.split()
            if len(parts) < 2 or parts[1] not in (b"hex", b"dec"):
                raise ctx.error(
                    f"line {line_no}", f"bad 'base' line {raw.strip()[:60]!r}; expected 'base hex' or 'base dec'"
                )
            hdr.is_hex = parts[1] == b"hex"
        elif text.startswith(b"//") or text.endswith(b"internal events logged") or not text:
            pass
        else:
            pending = raw
            break
        ctx.report.skipped += 1
        line_no += 1
    return hdr, pending, line_no


def _parse_int_tokens(
    buf: np.ndarray, s: np.ndarray, e: np.ndarray, is_hex: bool, max_width: int
) -> tuple[np.ndarray, np.ndarray]:
    if is_hex:
        v, ok = text.parse_hex(buf, s, e, max_width)
        return v.astype(np.int64), ok
    v, ok = text.parse_decimal(buf, s, e)
    ok &= (v == np.floor(v)) & (v >= 0) & (v < 2**40)
    return np.where(ok, v, 0).astype(np.int64), ok


class _GeneralLines:
    """Any ASC line (classic, remote, error, FD, events, header words): the general parser.

    The steps, in order, each on every line of the block at once: what a line is (:meth:`_classify`),
    its channel, identifier and direction, the classic and the FD payload layout, the data bytes,
    then the frames (:meth:`table`); ``ok`` and ``reason`` carry each line's verdict through them.
    """

    def __init__(self, buf: np.ndarray, line_no: np.ndarray, hdr: _Header) -> None:
        self.buf = buf
        self.line_no = line_no
        self.hdr = hdr
        starts, _ = text.line_bounds(buf)
        self.n = n = starts.size
        self.tok = text.Tokens(buf, starts, _MAX_TOKENS)
        self.reason = np.full(n, "", dtype=object)
        self._classify()
        self._channel()
        self._identifier()
        self._classic_payload()
        self._fd_payload()
        self._data_bytes()

    def _int(self, s: np.ndarray, e: np.ndarray, is_hex: bool, max_width: int) -> tuple[np.ndarray, np.ndarray]:
        return _parse_int_tokens(self.buf, s, e, is_hex, max_width)

    def _classify(self) -> None:
        """Frames (classic, error, FD), lines to skip (header words, other timestamped events), bad lines."""
        buf, n, tok = self.buf, self.n, self.tok
        self.blank = tok.count == 0
        s0, e0 = tok.at(0)
        # a timestamp token: digits '.' digits (python-can's ASC_MESSAGE_REGEX)
        w0 = e0 - s0
        ch0 = text.gather(buf, np.maximum(s0, 0), 24, 0)
        inside = np.arange(24)[None, :] < w0[:, None]
        isdig = inside & (ch0 >= 48) & (ch0 <= 57)
        isdot = inside & (ch0 == 46)
        dotpos = np.argmax(isdot, axis=1)
        is_time = (
            (s0 >= 0)
            & (w0 <= 24)
            & (isdot.sum(axis=1) == 1)
            & ((isdig | isdot) == inside).all(axis=1)
            & (dotpos > 0)
            & (dotpos < w0 - 1)
        )
        self.time, tok_ok = text.parse_decimal(buf, np.maximum(s0, 0), np.maximum(e0, 0))
        is_time &= tok_ok
        # lines that are no frames: known header/event words, or a timestamp and something else
        known = np.zeros(n, bool)
        low = _lower(text.gather(buf, np.maximum(s0, 0), 26, 0))
        for word in _KNOWN_PREFIXES:
            w = np.frombuffer(word, np.uint8)
            known |= (low[:, : w.size] == w[None, :]).all(axis=1)
        s1, e1 = tok.at(1)
        s2, e2 = tok.at(2)
        s3, e3 = tok.at(3)
        self.is_fd = is_time & _tok_is(buf, s1, e1, b"CANFD", prefix=False, ci=False)
        chan_digits = is_time & _all_digits(buf, s1, e1)
        self.is_err = chan_digits & _tok_is(buf, s2, e2, b"errorframe", prefix=True, ci=True)
        dir3_rx = _tok_is(buf, s3, e3, b"Rx", prefix=True, ci=True)
        dir3_tx = _tok_is(buf, s3, e3, b"Tx", prefix=True, ci=True)
        self.is_classic = chan_digits & ~self.is_err & (s3 >= 0) & (dir3_rx | dir3_tx)
        frame = self.is_fd | self.is_err | self.is_classic
        self.skipped = ~self.blank & ~frame & (known | is_time)
        bad_line = ~self.blank & ~frame & ~self.skipped
        self.reason[bad_line] = "not an ASC frame, event or header line"
        self.ok = frame.copy()

    def _reject(self, bad: np.ndarray, why: str) -> None:
        self.reason[self.ok & bad] = why
        self.ok &= ~bad

    def _channel(self) -> None:
        """Classic and error frames: token 1; FD frames (``CANFD ch ...``): token 2."""
        buf, tok = self.buf, self.tok
        s1, e1 = tok.at(1)
        s2, e2 = tok.at(2)
        chan_cl, ok_c1 = self._int(s1, e1, False, 12)
        chan_fd, ok_c2 = self._int(s2, e2, False, 12)
        ok_fd_ch = _all_digits(buf, s2, e2)
        self.channel = np.where(self.is_fd, chan_fd, chan_cl)
        bad = (self.is_fd & ~(ok_fd_ch & ok_c2)) | ((self.is_classic | self.is_err) & ~ok_c1) | (self.channel > 32767)
        self._reject(bad, "bad channel")

    def _identifier(self) -> None:
        """FD error frames (``CANFD ch dir ErrorFrame``), the identifier (``x``: extended), the direction."""
        buf, tok = self.buf, self.tok
        s2, e2 = tok.at(2)
        s3, e3 = tok.at(3)
        s4, e4 = tok.at(4)
        self.fd_err = self.is_fd & _tok_is(buf, s4, e4, b"errorframe", prefix=True, ci=True)
        self.is_error = self.is_err | self.fd_err
        id_s = np.where(self.is_fd, s4, s2)
        id_e = np.where(self.is_fd, e4, e2)
        last = buf[np.maximum(id_e - 1, 0)]
        self.ext = (last == ord("x")) | (last == ord("X"))
        self.ident, id_ok = self._int(np.maximum(id_s, 0), np.maximum(id_e - self.ext, 0), self.hdr.is_hex, 8)
        id_ok &= np.where(self.ext, self.ident <= 0x1FFFFFFF, self.ident <= 0x7FF)
        need_id = (self.is_classic | self.is_fd) & ~self.is_error
        self._reject(need_id & ~id_ok, "bad identifier")
        is_rx = _tok_is(buf, s3, e3, b"Rx", prefix=False, ci=False)
        self.is_rx = np.where(self.is_error & ~self.is_fd, True, is_rx)

    def _classic_payload(self) -> None:
        """Classic frames: ``d|r DLC data..`` (a remote frame may lack its DLC)."""
        buf, tok, n = self.buf, self.tok, self.n
        s4, _ = tok.at(4)
        self.remote_c = self.is_classic & (s4 >= 0) & ((buf[np.maximum(s4, 0)] | 0x20) == ord("r"))
        s5, e5 = tok.at(5)
        dlc_c, dlc_c_ok = self._int(np.maximum(s5, 0), np.maximum(e5, 0), self.hdr.is_hex, 2)
        dlc_c_ok &= (s5 >= 0) & (dlc_c <= 15)
        rem_no_dlc = self.remote_c & (s5 < 0)
        self.dlc_c = np.where(rem_no_dlc, 0, dlc_c)
        dlc_c_ok |= rem_no_dlc
        self.nbytes_c = np.where(self.remote_c, 0, np.minimum(8, FD_DLC_TO_LENGTH[np.clip(self.dlc_c, 0, 15)]))
        self.first_c = np.full(n, 6, np.int64)
        bad = self.is_classic & (~dlc_c_ok | (s4 < 0) | (~self.remote_c & (tok.count < self.first_c + self.nbytes_c)))
        self._reject(bad, "impossible DLC or missing data bytes")

    def _fd_payload(self) -> None:
        """FD frames: ``id [name] brs esi dlc length data..`` (length 0: remote)."""
        buf, tok = self.buf, self.tok
        s5f, e5f = tok.at(5)
        named = self.is_fd & ~self.fd_err & ~_all_digits(buf, s5f, e5f)
        o = np.where(named, 6, 5)
        sd, ed = tok.at(o + 2)
        self.dlc_f, dlc_f_ok = self._int(np.maximum(sd, 0), np.maximum(ed, 0), self.hdr.is_hex, 2)
        sl, el = tok.at(o + 3)
        self.len_f, len_f_ok = self._int(np.maximum(sl, 0), np.maximum(el, 0), False, 3)
        self.fd_frame = self.is_fd & ~self.fd_err
        len_f_ok &= (self.len_f <= 64) & (FD_LENGTH_TO_DLC[np.clip(self.len_f, 0, 64)] >= 0)
        dlc_f_ok &= self.dlc_f <= 15
        self.first_f = o + 4
        bad = self.fd_frame & (~dlc_f_ok | ~len_f_ok | (tok.count < self.first_f + self.len_f))
        self._reject(bad, "impossible DLC/data length or missing data bytes")
        self.remote_f = self.fd_frame & (self.len_f == 0)

    def _data_bytes(self) -> None:
        """The data bytes, flattened over all byte fields of all frames."""
        tok, n = self.tok, self.n
        self.is_remote = self.remote_c | self.remote_f
        length = np.where(self.is_classic, self.nbytes_c, np.where(self.fd_frame, self.len_f, 0))
        self.length = length = np.where(self.ok & ~self.is_error & ~self.is_remote, length, 0)
        first = np.where(self.is_fd, self.first_f, self.first_c)
        width = 64 if bool((self.fd_frame & self.ok).any()) else 8
        self.data = np.zeros((n, width), np.uint8)
        if length.any():
            r = np.repeat(np.arange(n), length)
            j = np.arange(r.size) - np.repeat(np.cumsum(length) - length, length)
            k = first[r] + j
            inside = k < tok.width
            kc = np.minimum(k, tok.width - 1)
            val, vok = self._int(tok.start[r, kc], tok.end[r, kc], self.hdr.is_hex, 2)
            vok &= inside & (val <= 255)
            self.data[r, j] = np.where(vok, val, 0).astype(np.uint8)
            bad_rows = np.zeros(n, bool)
            bad_rows[r[~vok]] = True
            self._reject(bad_rows, "a data byte is not a number 0-255")

    def table(self, ctx: ReadContext) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        """The frames of the good lines; bad lines reported (raise, or counted with ``skip_bad``)."""
        bad_all = np.flatnonzero(~self.blank & ~self.skipped & ~self.ok)
        if bad_all.size:
            i = int(bad_all[0])
            ctx.bad(f"line {int(self.line_no[i])}", str(self.reason[i]) or "bad frame line", count=bad_all.size)
        ctx.report.skipped += int(self.skipped.sum() + self.blank.sum())
        keep = self.ok
        is_error = self.is_error
        dlc = np.where(is_error, 0, np.where(self.is_fd, self.dlc_f, self.dlc_c))
        ident = np.where(is_error, 0, self.ident)
        ext = np.where(is_error, True, self.ext)
        table = FrameTable(
            timestamp=self.time[keep],
            arbitration_id=ident[keep].astype(np.uint32),
            is_extended=ext[keep],
            dlc=dlc[keep].astype(np.uint8),
            length=self.length[keep].astype(np.uint8),
            data=self.data[keep],
            channel=self.channel[keep].astype(np.int16),
            is_error=is_error[keep],
            is_remote=self.is_remote[keep],
            is_fd=self.is_fd[keep],
            is_rx=self.is_rx[keep],
        )
        return table, self.line_no[keep]


class _CanoeColumns:
    """Plain classic data frames in CANoe's fixed columns, without tokenising: the common case.

    CANoe and python-can's writer pad a frame line to fixed columns after the timestamp ``t``:
    ``t ch  ID[x]<pad to 15> Rx|Tx<pad to 4> d dlc XX XX ..``. Lines in exactly that layout, base hex,
    entirely valid, are read here (``shaped``); every other line goes to the general parser, which
    also reports bad ones. The steps, on every line at once: the timestamp token (:meth:`_timestamp`),
    the columns after it (:meth:`_columns`), the data bytes (:meth:`_data`), then the numbers of the
    shaped lines (:meth:`table`).
    """

    def __init__(self, buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, line_no: np.ndarray) -> None:
        self.buf, self.starts, self.ends, self.line_no = buf, starts, ends, line_no
        self._timestamp()
        self._columns()
        self._data()

    def _at(self, p: np.ndarray) -> np.ndarray:
        return text.byte_at(self.buf, p)

    def _timestamp(self) -> None:
        """The first token, digits '.' digits (python-can's ASC_MESSAGE_REGEX): its start s0 and end e0."""
        starts = self.starts
        head = text.gather(self.buf, starts, 24)
        col24 = np.arange(24)[None, :]
        first_ns = np.argmax(head != 32, axis=1)
        after = (head == 32) & (col24 > first_ns[:, None])
        self.s0 = s0 = starts + first_ns
        self.e0 = e0 = starts + np.argmax(after, axis=1)
        isdot = (head == 46) & (col24 >= first_ns[:, None]) & (col24 < (e0 - starts)[:, None])
        dotpos = np.argmax(isdot, axis=1) + starts
        self.shaped = after.any(axis=1) & (head != 32).any(axis=1)
        self.shaped &= (isdot.sum(axis=1) == 1) & (dotpos > s0) & (dotpos < e0 - 1)

    def _columns(self) -> None:
        """One channel digit, the identifier padded to 15, ``Rx``/``Tx`` padded to 4, ``d``, a DLC digit."""
        at, e0 = self._at, self.e0
        self.c1 = c1 = at(e0 + 1)
        shaped = (c1 >= 48) & (c1 <= 57) & (at(e0 + 2) == 32) & (at(e0 + 3) == 32)
        ident_area = text.gather(self.buf, e0 + 4, 16)
        self.id_len = id_len = np.argmax(ident_area == 32, axis=1)
        col16 = np.arange(16)[None, :]
        pad_ok = ((ident_area == 32) | (col16 < id_len[:, None]) | (col16 >= 15)).all(axis=1)
        shaped &= (id_len >= 1) & (id_len <= 9) & pad_ok & (ident_area[:, 15] == 32)
        r0, r1 = at(e0 + 20), at(e0 + 21)
        self.rx = rx = (r0 == ord("R")) & (r1 == ord("x"))
        shaped &= (rx | ((r0 == ord("T")) & (r1 == ord("x")))) & (at(e0 + 22) == 32) & (at(e0 + 23) == 32)
        shaped &= (at(e0 + 24) == 32) & (at(e0 + 25) == ord("d")) & (at(e0 + 26) == 32)
        self.dlc = dlc = HEX_LUT[at(e0 + 27)].astype(np.int64)
        ends = self.ends
        shaped &= (dlc <= 15) & (e0 + 27 < ends) & ((e0 + 28 >= ends) | (at(e0 + 28) == 32))
        self.shaped &= shaped

    def _data(self) -> None:
        """``XX XX ..`` from column e0 + 29, then the end of the line or a space."""
        e0, ends, at = self.e0, self.ends, self._at
        self.nbytes = nbytes = np.minimum(8, FD_DLC_TO_LENGTH[np.clip(self.dlc, 0, 15)])
        area = text.gather(self.buf, e0 + 29, 24)
        self.hi = hi = HEX_LUT[area[:, 0:24:3]]
        self.lo = lo = HEX_LUT[area[:, 1:24:3]]
        gap = area[:, 2:24:3]
        self.active = active = np.arange(8)[None, :] < nbytes[:, None]
        data_end = e0 + 29 + 3 * nbytes - 1
        shaped = ~(active & ((hi == 255) | (lo == 255))).any(axis=1)
        inner = np.arange(8)[None, :] < (nbytes - 1)[:, None]
        shaped &= ~(inner & (gap != 32)).any(axis=1)
        shaped &= (nbytes == 0) | (data_end <= ends)
        shaped &= (nbytes == 0) | (data_end == ends) | (at(data_end) == 32)
        self.shaped &= shaped & (ends > self.starts)

    def table(self) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        """The frames of the shaped lines whose timestamp and identifier parse (the others are given
        back to the general parser, which says what is wrong: ``shaped`` is cleared for them)."""
        rows = np.flatnonzero(self.shaped)
        if rows.size == 0:
            return FrameTable.empty(), np.zeros(0, np.int64)
        e0 = self.e0[rows]
        t, t_ok = text.parse_decimal(self.buf, self.s0[rows], e0)
        id_e = e0 + 4 + self.id_len[rows]
        last = self._at(id_e - 1)
        ext = (last == ord("x")) | (last == ord("X"))
        ident, id_ok = text.parse_hex(self.buf, e0 + 4, id_e - ext, 8)
        id_ok &= np.where(ext, ident <= 0x1FFFFFFF, ident <= 0x7FF)
        good = t_ok & id_ok
        if not good.all():
            self.shaped[rows[~good]] = False
            rows, t, ext, ident = rows[good], t[good], ext[good], ident[good]
        data = np.where(self.active[rows], (self.hi[rows] << 4) | self.lo[rows], 0).astype(np.uint8)
        table = FrameTable.data_frames(
            timestamp=t,
            arbitration_id=ident.astype(np.uint32),
            is_extended=ext,
            dlc=self.dlc[rows].astype(np.uint8),
            length=self.nbytes[rows].astype(np.uint8),
            data=data,
            channel=(self.c1[rows].astype(np.int16) - 48),
            is_rx=self.rx[rows],
        )
        return table, self.line_no[rows]


def _parse_group(g: LineGroup) -> tuple[FrameTable, Bool[np.ndarray, " m"]] | None:
    """Plain classic data frames of one fixed layout (``t ch ID[x] Rx|Tx d dlc XX ..``, base hex), read
    column by column; the mask of lines read. None when the layout is another (the other paths decide)."""
    k = g.fields
    if k < 6 or g.width(3) != 2 or g.width(4) != 1 or g.width(5) != 1 or g.width(1) > 5 or not 1 <= g.width(2) <= 9:
        return None
    m = g.rows.size
    # timestamp: digits '.' digits (python-can's ASC_MESSAGE_REGEX), in one column layout
    t_field = g.field(0)
    dot = [k for k, c in enumerate(t_field) if c[0] == 46]
    if len(dot) != 1 or not 0 < dot[0] < len(t_field) - 1:
        return None
    ts, ok = text.decimal_columns(t_field)
    chan, ok_c = text.decimal_columns(g.field(1), integer=True)
    ok &= ok_c & (chan <= 32767)
    last = g.column(2, -1)
    ext = (last == ord("x")) | (last == ord("X"))
    ident, ok_i = (
        text.hex_columns(g.field(2, drop_last=1)) if g.width(2) > 1 else (np.zeros(m, np.uint64), np.zeros(m, bool))
    )
    plain, ok_p = text.hex_columns(g.field(2))
    ident = np.where(ext, ident, plain)
    ok &= np.where(ext, ok_i & (ident <= 0x1FFFFFFF), ok_p & (g.width(2) <= 8) & (ident <= 0x7FF))
    d0, d1 = g.column(3, 0), g.column(3, 1)
    is_rx = (d0 == ord("R")) & (d1 == ord("x"))
    ok &= (is_rx | ((d0 == ord("T")) & (d1 == ord("x")))) & (g.column(4) == ord("d"))
    dlc = HEX_LUT[g.column(5)].astype(np.int64)
    ok &= dlc <= 15
    nbytes = np.minimum(8, FD_DLC_TO_LENGTH[np.minimum(dlc, 15)])
    have = min(8, k - 6)
    ok &= nbytes <= have
    data = np.zeros((m, 8), np.uint8)
    for j in range(have):
        wanted = nbytes > j
        if g.width(6 + j) != 2:
            ok &= ~wanted
            continue
        hi, lo = HEX_LUT[g.column(6 + j, 0)], HEX_LUT[g.column(6 + j, 1)]
        ok &= ~wanted | ((hi != 255) & (lo != 255))
        data[:, j] = np.where(wanted, (hi << 4) | lo, 0)
    rows = np.flatnonzero(ok)
    table = FrameTable.data_frames(
        timestamp=ts[rows],
        arbitration_id=ident[rows].astype(np.uint32),
        is_extended=ext[rows],
        dlc=dlc[rows].astype(np.uint8),
        length=nbytes[rows].astype(np.uint8),
        data=data[rows],
        channel=chan[rows].astype(np.int16),
        is_rx=is_rx[rows],
    )
    return table, ok


class _AscReader(LineReader):
    """An ASC log after its header (``base`` decides hex or decimal numbers): per block the fixed
    layouts (base hex), other plain classic frames through :class:`_CanoeColumns`, every other line
    through :class:`_GeneralLines`, all in line order."""

    def __init__(self, ctx: ReadContext, hdr: _Header, pending: bytes, line_no: int) -> None:
        super().__init__(ctx)
        self.hdr = hdr
        self.separators = SPACE_SEPARATORS if hdr.is_hex else None
        #: the first line after the header, read while looking for its end, and its number
        self.pending = pending
        self.pending_line = line_no

    def parse_group(self, group: LineGroup) -> tuple[FrameTable, Bool[np.ndarray, " m"]] | None:
        return _parse_group(group)

    def parse_rest(
        self, buf: np.ndarray, line_no: Int64[np.ndarray, " n"]
    ) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        return _GeneralLines(buf, line_no, self.hdr).table(self.ctx)

    def blocks(self, lines: TextBlocks) -> Iterator[tuple[np.ndarray, int]]:
        """The blocks with the pending line in front of the first one; numbered from the header's end
        (TextBlocks numbers the lines after the pending one from 1)."""
        pending, line_no = self.pending, self.pending_line
        offset = line_no if pending else line_no - 1
        first_block = True
        for buf, first in lines:
            if first_block and pending:
                yield np.concatenate([np.frombuffer(pending, np.uint8), buf]), line_no
            else:
                yield buf, first + offset
            first_block = False
        if first_block and pending:
            yield np.frombuffer(pending, np.uint8), line_no

    def fast_path(
        self, buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, line_no: np.ndarray
    ) -> _CanoeColumns | None:
        """Plain classic frames in CANoe's columns (base hex only)."""
        return _CanoeColumns(buf, starts, ends, line_no) if self.hdr.is_hex else None


def read_chunks(stream: BinaryIO, ctx: ReadContext) -> Iterator[tuple[FrameTable, Int64[np.ndarray, " n"]]]:
    """Frame tables (and line numbers) of an ASC log."""
    hdr, pending, line_no = _read_header(stream, ctx)
    yield from _AscReader(ctx, hdr, pending, line_no).chunks(stream)
