"""python-can's CSV (``timestamp,arbitration_id,extended,remote,error,dlc,data``), parsed with numpy.

The format of ``can.CSVWriter``: a header line, then one row per frame with the time in seconds,
the identifier as ``0x..`` hex, three 0/1 flags, the DLC and the data in base64. As python-can's
``CSVReader``: a flag is set only by the exact text ``1``; there is no channel (-1) and no
direction (received). The format has no FD flag: a row with more than 8 data bytes can only be
a CAN FD frame and is marked as one (python-can reads it as a classic frame with DLC > 8).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import BinaryIO

import numpy as np
from jaxtyping import Bool, Int64

from ..frames import FD_LENGTH_TO_DLC, FrameTable
from . import text
from .base import ReadContext
from .text import COMMA_SEPARATORS, LineGroup, LineReader

__all__ = ["HEADER", "looks_like", "read_chunks"]

_B64 = np.full(256, 255, dtype=np.uint8)
for _i, _c in enumerate(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/"):
    _B64[_c] = _i
_PAD = ord("=")


#: The header python-can's ``CSVWriter`` writes.
HEADER = b"timestamp,arbitration_id,extended,remote,error,dlc,data"


def looks_like(head: bytes) -> bool:
    """python-can's CSV starts with its header ``timestamp,arbitration_id,...``."""
    lines = text.first_lines(head, 1)
    return bool(lines) and lines[0].lower().startswith(b"timestamp,arbitration_id")


def _flag(buf: np.ndarray, s: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(value, ok): '1' -> True, '0' -> False, anything else not ok."""
    c = buf[np.clip(s, 0, buf.size - 1)]
    one = (e - s == 1) & (c == 49)
    zero = (e - s == 1) & (c == 48)
    return one, one | zero


def _base64(buf: np.ndarray, s: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decoded bytes (n, 64), their count, ok."""
    n = s.size
    width = e - s
    ok = (width % 4 == 0) & (width <= 88)
    w = 88 if n and int(width.max(initial=0)) > 12 else 12
    ch = text.gather(buf, s, w, pad=_PAD)
    inside = np.arange(w)[None, :] < width[:, None]
    ch = np.where(inside, ch, np.uint8(_PAD))
    is_pad = ch == _PAD
    npad = (inside & is_pad).sum(axis=1)
    # padding only at the end, at most two
    last = width - 1
    ok &= npad <= 2
    tail_pad = (npad == 0) | (is_pad[np.arange(n), np.clip(last, 0, w - 1)])
    tail_pad &= (npad < 2) | (is_pad[np.arange(n), np.clip(last - 1, 0, w - 1)])
    ok &= tail_pad
    sext = _B64[ch]
    ok &= ~(inside & ~is_pad & (sext == 255)).any(axis=1)
    sext = np.where(is_pad | (sext == 255), 0, sext).astype(np.uint8).reshape(n, w // 4, 4)
    b0 = (sext[:, :, 0] << 2) | (sext[:, :, 1] >> 4)
    b1 = ((sext[:, :, 1] & 15) << 4) | (sext[:, :, 2] >> 2)
    b2 = ((sext[:, :, 2] & 3) << 6) | sext[:, :, 3]
    data = np.stack([b0, b1, b2], axis=2).reshape(n, -1).astype(np.uint8)
    nbytes = np.where(ok, width // 4 * 3 - npad, 0)
    out = np.zeros((n, 64), np.uint8)
    k = min(64, data.shape[1])
    out[:, :k] = np.where(np.arange(k)[None, :] < nbytes[:, None], data[:, :k], 0)
    return out, nbytes, ok & (nbytes <= 64)


def _parse_group(g: LineGroup) -> tuple[FrameTable, Bool[np.ndarray, " m"]] | None:
    """Rows of one fixed layout (``t,0xID,e,r,x,dlc,base64`` of up to 8 bytes), read column by column;
    the mask of rows read. None when the layout is another (the line parser decides)."""
    if g.fields != 7:
        return None
    w_id, w_data = g.width(1), g.width(6)
    if not 3 <= w_id <= 10 or any(g.width(k) != 1 for k in (2, 3, 4)) or w_data % 4 or w_data > 12:
        return None
    if g.field_start[6] != g.field_end[5] + 1 or g.field_end[6] != g.matrix.shape[1]:
        return None  # an empty field somewhere: the line parser decides
    m = g.rows.size
    ts, ok = text.decimal_columns(g.field(0))
    ok &= (g.column(1, 0) == ord("0")) & ((g.column(1, 1) | 0x20) == ord("x"))
    ident, ok_i = text.hex_columns(g.field(1)[2:])
    ok &= ok_i & (ident <= 0x1FFFFFFF)
    flags = []
    for k in (2, 3, 4):
        c = g.column(k)
        ok &= (c == ord("0")) | (c == ord("1"))
        flags.append(c == ord("1"))
    ext, remote, error = flags
    dlc, ok_d = text.decimal_columns(g.field(5), integer=True)
    ok &= ok_d & (dlc <= 15)
    # base64: '=' only in the last two columns, the last one first
    cols = g.field(6)
    sext = [_B64[c] for c in cols]
    npad = np.zeros(m, np.int64)
    if cols:
        pad1, pad2 = cols[-1] == _PAD, cols[-2] == _PAD
        ok &= ~pad2 | pad1
        npad = pad1.astype(np.int64) + pad2
        for k, v in enumerate(sext):
            allowed = (pad1 if k == len(cols) - 1 else pad2) if k >= len(cols) - 2 else np.zeros(m, bool)
            ok &= (v != 255) | allowed
            sext[k] = np.where(v == 255, np.uint8(0), v)
    nbytes = w_data // 4 * 3 - npad
    ok &= nbytes <= 8
    data = np.zeros((m, 9), np.uint8)
    for q in range(w_data // 4):
        s0, s1, s2, s3 = sext[4 * q : 4 * q + 4]
        data[:, 3 * q] = (s0 << 2) | (s1 >> 4)
        data[:, 3 * q + 1] = ((s1 & 15) << 4) | (s2 >> 2)
        data[:, 3 * q + 2] = ((s2 & 3) << 6) | s3
    data = np.where((np.arange(8)[None, :] < nbytes[:, None]) & ~remote[:, None], data[:, :8], 0).astype(np.uint8)
    rows = np.flatnonzero(ok)
    table = FrameTable(
        timestamp=ts[rows],
        arbitration_id=ident[rows].astype(np.uint32),
        is_extended=ext[rows],
        dlc=dlc[rows].astype(np.uint8),
        length=np.where(remote, 0, nbytes)[rows].astype(np.uint8),
        data=data[rows],
        channel=np.full(rows.size, -1, np.int16),
        is_error=error[rows],
        is_remote=remote[rows],
        is_fd=np.zeros(rows.size, bool),
        is_rx=np.ones(rows.size, bool),
    )
    return table, ok


class _CsvReader(LineReader):
    """python-can CSV rows after the header line: rows of one fixed layout by columns, any other row
    through the line parser (:func:`_parse_rows`)."""

    separators = COMMA_SEPARATORS

    def __init__(self, ctx: ReadContext) -> None:
        super().__init__(ctx)
        self.lines_before = 1  # the header

    def parse_group(self, group: LineGroup) -> tuple[FrameTable, Bool[np.ndarray, " m"]] | None:
        return _parse_group(group)

    def parse_rest(
        self, buf: np.ndarray, line_no: Int64[np.ndarray, " n"]
    ) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        return _parse_rows(buf, line_no, self.ctx)


def _parse_rows(
    buf: np.ndarray, line_no: Int64[np.ndarray, " n"], ctx: ReadContext
) -> tuple[FrameTable, Int64[np.ndarray, " n"]]:
    """Any row (the line parser): every field found by its commas and checked."""
    starts, ends = text.line_bounds(buf)
    blank = ends == starts
    fs, fe, count = text.split_fields(buf, starts, ends, 44, 7)
    ok = ~blank & (count == 7)
    reason = np.where(ok | blank, "", "not 7 comma-separated fields").astype(object)
    t, ok_t = text.parse_decimal(buf, np.maximum(fs[:, 0], 0), np.maximum(fe[:, 0], 0))
    # identifier: "0x1abc" (python-can's int(text, 16) takes the prefix too)
    s1, e1 = np.maximum(fs[:, 1], 0), np.maximum(fe[:, 1], 0)
    c0, c1 = buf[np.clip(s1, 0, buf.size - 1)], buf[np.clip(s1 + 1, 0, buf.size - 1)] | 0x20
    prefix = (e1 - s1 > 2) & (c0 == 48) & (c1 == ord("x"))
    ident, ok_i = text.parse_hex(buf, s1 + 2 * prefix, e1, 8)
    ok_i &= ident <= 0x1FFFFFFF
    ext, ok_x = _flag(buf, fs[:, 2], fe[:, 2])
    remote, ok_r = _flag(buf, fs[:, 3], fe[:, 3])
    error, ok_e = _flag(buf, fs[:, 4], fe[:, 4])
    dlc_f, ok_d = text.parse_decimal(buf, np.maximum(fs[:, 5], 0), np.maximum(fe[:, 5], 0))
    ok_d &= (dlc_f == np.floor(dlc_f)) & (dlc_f >= 0) & (dlc_f <= 64)
    data, nbytes, ok_b = _base64(buf, np.maximum(fs[:, 6], 0), np.maximum(fe[:, 6], 0))
    dlc = np.where(ok_d, dlc_f, 0).astype(np.int64)
    fd = nbytes > 8
    ok_len = np.where(fd, FD_LENGTH_TO_DLC[np.clip(nbytes, 0, 64)] >= 0, dlc <= 15) & (
        remote | (nbytes <= np.maximum(dlc, 8 * ~fd))
    )
    for good, why in (
        (ok_t, "bad timestamp"),
        (ok_i, "bad identifier"),
        (ok_x & ok_r & ok_e, "a flag is not 0 or 1"),
        (ok_d, "bad DLC"),
        (ok_b, "data is not base64 of up to 64 bytes"),
        (ok_len, "impossible DLC for the data"),
    ):
        reason = np.where(ok & ~good, why, reason)
        ok &= good
    bad = np.flatnonzero(~ok & ~blank)
    if bad.size:
        i = int(bad[0])
        ctx.bad(f"line {int(line_no[i])}", str(reason[i]), count=bad.size)
    ctx.report.skipped += int(blank.sum())
    keep = ok
    length = np.where(remote, 0, nbytes)
    dlc_out = np.where(fd, FD_LENGTH_TO_DLC[np.clip(nbytes, 0, 64)], dlc)
    width = 64 if bool((fd & keep).any()) else 8
    table = FrameTable(
        timestamp=t[keep],
        arbitration_id=ident[keep].astype(np.uint32),
        is_extended=ext[keep],
        dlc=dlc_out[keep].astype(np.uint8),
        length=length[keep].astype(np.uint8),
        data=np.ascontiguousarray(np.where(remote[:, None], 0, data)[keep, :width]).astype(np.uint8),
        channel=np.full(int(keep.sum()), -1, np.int16),
        is_error=error[keep],
        is_remote=remote[keep],
        is_fd=fd[keep],
        is_rx=np.ones(int(keep.sum()), bool),
    )
    return table, line_no[keep]


def read_chunks(stream: BinaryIO, ctx: ReadContext) -> Iterator[tuple[FrameTable, Int64[np.ndarray, " n"]]]:
    """Frame tables (and line numbers) of a python-can CSV log (the first line is the header)."""
    header = stream.readline()
    ctx.bytes_read += len(header)
    if not header.lower().startswith(b"timestamp,arbitration_id"):
        raise ctx.error("line 1", f"not a python-can CSV header ({header[:60]!r})")
    ctx.report.skipped += 1
    yield from _CsvReader(ctx).chunks(stream)
