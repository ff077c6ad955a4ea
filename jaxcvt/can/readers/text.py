"""Vectorised parsing of text logs: whole byte blocks at once, no Python object per line.

A block of complete lines becomes one ``uint8`` array. Lines and whitespace-separated tokens
are found with a few array passes; hexadecimal and decimal fields are parsed column by column
over all lines at once. Decimal numbers are converted exactly the way Python's ``float()``
does (correctly rounded): a field whose digits form an integer ``N < 2**53``
over ``10**k``, both exact in float64, so one IEEE division rounds correctly (Clinger's fast
path). Anything else (exponents, more digits) falls back to ``float()`` for just those fields.
"""

from __future__ import annotations

import zlib
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import BinaryIO, Protocol

import numpy as np
from jaxtyping import Bool, Float64, Int64, UInt8, UInt64

from ..frames import FrameTable
from .base import ReadContext, stream_damage

__all__ = [
    "COMMA_SEPARATORS",
    "HEX_LUT",
    "SPACE_SEPARATORS",
    "FastPath",
    "FixedLayouts",
    "LineGroup",
    "LineReader",
    "TextBlocks",
    "Tokens",
    "byte_at",
    "decimal_columns",
    "first_lines",
    "gather",
    "gather_records",
    "hex_columns",
    "iter_text_blocks",
    "join_by_line",
    "line_bounds",
    "parse_decimal",
    "parse_hex",
    "parse_hex_bytes",
    "parse_line_groups",
    "pipelined",
    "read_fixed_layouts",
    "token_bytes",
    "tokenize",
]

#: Hex digit value of every byte; 255 for a byte that is not a hex digit.
HEX_LUT = np.full(256, 255, dtype=np.uint8)
for _i, _c in enumerate(b"0123456789abcdef"):
    HEX_LUT[_c] = _i
for _i, _c in enumerate(b"ABCDEF"):
    HEX_LUT[_c] = 10 + _i

_IS_SPACE = np.zeros(256, dtype=bool)
_IS_SPACE[[9, 10, 11, 12, 13, 32]] = True

BLOCK_BYTES = 4 * 1024 * 1024


def first_lines(head: bytes, n: int = 3) -> list[bytes]:
    """The first ``n`` non-empty lines of a file's first bytes, stripped (a UTF-8 byte-order mark removed)."""
    text = head[3:] if head.startswith(b"\xef\xbb\xbf") else head
    lines = [ln.strip() for ln in text.split(b"\n")[: 4 * n + 4]]
    return [ln for ln in lines if ln][:n]


class TextBlocks:
    """Blocks of whole lines of a text log and the 1-based number of each block's first line.

    Iterating reads the blocks; what the end of the file says (a damaged gzip stream, a line cut by
    the damage) is reported by :meth:`finish`, which the reader calls once it has handled every block,
    so that damage is reported after the frames before it even when blocks are read ahead
    (:func:`pipelined`). A damaged gzip stream ends the file: an error, or with ``skip_bad`` the
    report's ``truncated`` flag and whatever was read before the damage.
    """

    def __init__(self, stream: BinaryIO, ctx: ReadContext, block_bytes: int | None = None) -> None:
        self.stream = stream
        self.ctx = ctx
        self.block_bytes = BLOCK_BYTES if block_bytes is None else block_bytes
        self._damage: str | None = None
        self._cut_line: int | None = None

    def __iter__(self) -> Iterator[tuple[UInt8[np.ndarray, " nbytes"], int]]:
        ctx = self.ctx
        line_no = 1
        tail = b""
        while True:
            try:
                chunk = self.stream.read(self.block_bytes)
            except (EOFError, OSError, zlib.error) as exc:
                self._damage = f"the compressed stream is damaged after {ctx.bytes_read} bytes ({exc})"
                chunk = b""
            if not chunk:
                self._damage = self._damage or stream_damage(self.stream)
                if self._damage:
                    if tail:  # the line the damage cut off is not trusted
                        self._cut_line = line_no
                elif tail:
                    yield np.frombuffer(tail, dtype=np.uint8), line_no
                return
            ctx.bytes_read += len(chunk)
            data = tail + chunk if tail else chunk
            cut = data.rfind(b"\n")
            if cut < 0:
                tail = data
                continue
            block, tail = data[: cut + 1], data[cut + 1 :]
            yield np.frombuffer(block, dtype=np.uint8), line_no
            line_no += block.count(b"\n")

    def finish(self) -> None:
        """Report what the end of the file said (raises without ``skip_bad``)."""
        if self._damage:
            self.ctx.truncated(self._damage)
            if self._cut_line is not None:
                self.ctx.bad(f"line {self._cut_line}", "cut off by the damage at the end of the file")


def iter_text_blocks(
    stream: BinaryIO, ctx: ReadContext, block_bytes: int | None = None
) -> Iterator[tuple[UInt8[np.ndarray, " nbytes"], int]]:
    """:class:`TextBlocks` for a reader that handles each block before the next is read."""
    blocks = TextBlocks(stream, ctx, block_bytes)
    yield from blocks
    blocks.finish()


def line_bounds(buf: UInt8[np.ndarray, " nbytes"]) -> tuple[Int64[np.ndarray, " n"], Int64[np.ndarray, " n"]]:
    """Start and end (exclusive, without the newline and a trailing ``\\r``) of every line."""
    nl = np.flatnonzero(buf == 10)
    if buf.size and buf[-1] != 10:
        nl = np.append(nl, buf.size)
    starts = np.empty(nl.size, dtype=np.int64)
    if nl.size:
        starts[0] = 0
        starts[1:] = nl[:-1] + 1
    ends = nl.astype(np.int64)
    has_cr = (ends > starts) & (buf[np.maximum(ends - 1, 0)] == 13)
    ends = ends - has_cr
    return starts, ends


def tokenize(
    buf: UInt8[np.ndarray, " nbytes"], starts: Int64[np.ndarray, " n"], max_tokens: int
) -> tuple[Int64[np.ndarray, "n k"], Int64[np.ndarray, "n k"], Int64[np.ndarray, " n"]]:
    """Whitespace-separated tokens of every line: starts, ends (-1 where absent), count per line.

    ``starts`` must be every line of ``buf`` (as ``line_bounds`` gives them).
    """
    n = starts.size
    if buf.size == 0:
        empty = np.full((n, 1), -1, dtype=np.int64)
        return empty, empty.copy(), np.zeros(n, dtype=np.int64)
    # token edges: where "not whitespace" switches on (a start) and off (an end), in one pass
    not_space = (~_IS_SPACE[buf]).view(np.int8)
    edges = np.flatnonzero(np.diff(not_space, prepend=np.int8(0), append=np.int8(0)))
    tok_start, tok_end = edges[0::2], edges[1::2]
    # each line's first token; a token's line by repeating line numbers (tokens and lines are sorted)
    first = np.searchsorted(tok_start, starts)
    line = np.repeat(np.arange(n, dtype=np.int64), np.diff(first, append=tok_start.size))
    rank = np.arange(tok_start.size) - first[line]
    count = np.diff(first, append=tok_start.size).astype(np.int64)
    max_tokens = max(1, min(max_tokens, int(count.max()) if n else 1))
    # scatter through flat indices (much cheaper than 2-D fancy indexing)
    flat = line * max_tokens + rank
    if int(count.max(initial=0)) > max_tokens:
        keep = rank < max_tokens
        flat, tok_start, tok_end = flat[keep], tok_start[keep], tok_end[keep]
    ts_flat = np.full(n * max_tokens, -1, dtype=np.int64)
    te_flat = np.full(n * max_tokens, -1, dtype=np.int64)
    ts_flat[flat] = tok_start
    te_flat[flat] = tok_end
    return ts_flat.reshape(n, max_tokens), te_flat.reshape(n, max_tokens), count


class Tokens:
    """The whitespace-separated tokens of every line of a block (:func:`tokenize`), token ``k`` of each
    line by :meth:`at` (``k`` one number or one per line)."""

    def __init__(self, buf: UInt8[np.ndarray, " nbytes"], starts: Int64[np.ndarray, " n"], max_tokens: int) -> None:
        self.start, self.end, self.count = tokenize(buf, starts, max_tokens)
        self.n = int(starts.size)
        self.width = int(self.start.shape[1])
        self._rows = np.arange(self.n)

    def at(self, k: np.ndarray | int) -> tuple[Int64[np.ndarray, " n"], Int64[np.ndarray, " n"]]:
        """Start and end of token ``k`` of every line; -1 where a line has no such token."""
        kk = np.broadcast_to(np.asarray(k, dtype=np.int64), (self.n,))
        absent = kk >= np.minimum(self.count, self.width)
        kc = np.minimum(kk, self.width - 1)
        return np.where(absent, -1, self.start[self._rows, kc]), np.where(absent, -1, self.end[self._rows, kc])


def byte_at(buf: UInt8[np.ndarray, " nbytes"], pos: Int64[np.ndarray, " n"]) -> UInt8[np.ndarray, " n"]:
    """``buf[pos]``, positions clipped into the buffer (the caller masks what is outside)."""
    return buf[np.clip(pos, 0, buf.size - 1)]


def gather(
    buf: UInt8[np.ndarray, " nbytes"], start: Int64[np.ndarray, " n"], width: int, pad: int = 32
) -> UInt8[np.ndarray, "n width"]:
    """``buf[start + j]`` for j < width as an (n, width) array; ``pad`` outside the buffer."""
    n = start.size
    if buf.size < width or n == 0:
        out = np.full((n, width), pad, dtype=np.uint8)
        if buf.size and n:
            idx = start[:, None] + np.arange(width, dtype=np.int64)[None, :]
            inside = (idx >= 0) & (idx < buf.size)
            out[inside] = buf[idx[inside]]
        return out
    # buf seen as overlapping width-byte records, one at every byte offset: a fancy index then
    # copies whole records (memcpy each), no index matrix
    s = np.clip(start, 0, buf.size - width)
    records = np.ndarray((buf.size - width + 1,), dtype=np.dtype(f"V{width}"), buffer=buf, strides=(1,))
    out = records[s].view(np.uint8).reshape(n, width)
    edge = np.flatnonzero(s != start)
    if edge.size:
        idx = start[edge, None] + np.arange(width, dtype=np.int64)[None, :]
        inside = (idx >= 0) & (idx < buf.size)
        out[edge] = np.where(inside, buf[np.clip(idx, 0, buf.size - 1)], np.uint8(pad))
    return out


def gather_records(buf: UInt8[np.ndarray, " nbytes"], pos: Int64[np.ndarray, " n"], dtype: np.dtype) -> np.ndarray:
    """Structured records of ``dtype`` starting at byte offsets ``pos`` (any alignment; zero past the end)."""
    size = dtype.itemsize
    if buf.size >= size and pos.size and int(pos.min()) >= 0 and int(pos.max()) <= buf.size - size:
        if pos.size > 1:
            step = int(pos[1] - pos[0])
            if step > 0 and bool((np.diff(pos) == step).all()):
                # evenly spaced (a run of equal objects): a strided view, no copy at all
                return np.ndarray((pos.size,), dtype=dtype, buffer=buf, offset=int(pos[0]), strides=(step,))
        records = np.ndarray((buf.size - size + 1,), dtype=dtype, buffer=buf, strides=(1,))
        return records[pos]
    return np.ascontiguousarray(gather(buf, pos, size, pad=0)).view(dtype).reshape(-1)


def parse_hex(
    buf: UInt8[np.ndarray, " nbytes"], start: Int64[np.ndarray, " n"], end: Int64[np.ndarray, " n"], max_width: int
) -> tuple[UInt64[np.ndarray, " n"], Bool[np.ndarray, " n"]]:
    """Hex numbers in ``buf[start:end]``; ok is False where the field is empty, too wide or not hex."""
    width = end - start
    ok = (width >= 1) & (width <= max_width)
    n = start.size
    if n == 0:
        return np.zeros(0, dtype=np.uint64), ok
    w = int(min(max_width, max(int(width.max()), 1)))
    # right-aligned: the last digit in the last column, so column j is worth 16**(w-1-j)
    digits = HEX_LUT[gather(buf, end - w, w)]
    active = np.arange(w)[None, :] >= (w - width)[:, None]
    ok &= ~(active & (digits == 255)).any(axis=1)
    d = np.where(active, digits, np.uint8(0))
    if w <= 13:
        # digit times 16**k summed in float64 (BLAS): exact, every value is below 2**52
        val = (d.astype(np.float64) @ (16.0 ** np.arange(w - 1, -1, -1))).astype(np.uint64)
    else:
        shift = (np.uint64(4) * np.arange(w - 1, -1, -1, dtype=np.uint64))[None, :]
        val = (d.astype(np.uint64) << shift).sum(axis=1, dtype=np.uint64)
    return val, ok


def parse_hex_bytes(
    buf: UInt8[np.ndarray, " nbytes"], start: Int64[np.ndarray, " n"], nbytes: Int64[np.ndarray, " n"], width: int
) -> tuple[UInt8[np.ndarray, "n width"], Bool[np.ndarray, " n"]]:
    """Contiguous hex pairs (``"0A1B.."``): ``nbytes`` bytes from ``start``, zero-padded to ``width``."""
    n = start.size
    if n == 0:
        return np.zeros((0, width), dtype=np.uint8), np.ones(0, dtype=bool)
    chars = HEX_LUT[gather(buf, start, 2 * width)]
    hi, lo = chars[:, 0::2], chars[:, 1::2]
    active = np.arange(width)[None, :] < nbytes[:, None]
    ok = ~(active & ((hi == 255) | (lo == 255))).any(axis=1)
    data = np.where(active, (hi << 4) | lo, 0).astype(np.uint8)
    return data, ok


def token_bytes(
    buf: UInt8[np.ndarray, " nbytes"],
    ts: Int64[np.ndarray, "n k"],
    te: Int64[np.ndarray, "n k"],
    first: int,
    width: int,
) -> tuple[UInt8[np.ndarray, "n width"], Bool[np.ndarray, "n width"]]:
    """Byte values of the two-digit hex tokens ``first .. first+width-1`` of each line.

    Returns the bytes and, per cell, whether that token is present and a valid two-digit hex number.
    """
    n = ts.shape[0]
    cols = ts[:, first : first + width]
    if cols.shape[1] < width:
        cols = np.pad(cols, ((0, 0), (0, width - cols.shape[1])), constant_values=-1)
        ends = np.pad(te[:, first : first + width], ((0, 0), (0, width - te[:, first:].shape[1])), constant_values=-1)
    else:
        ends = te[:, first : first + width]
    present = cols >= 0
    safe = np.where(present, cols, 0)
    hi = HEX_LUT[buf[safe]] if buf.size else np.zeros((n, width), np.uint8)
    lo = HEX_LUT[buf[np.minimum(safe + 1, max(buf.size - 1, 0))]] if buf.size else hi
    valid = present & (ends - cols == 2) & (hi != 255) & (lo != 255)
    data = np.where(valid, (hi << 4) | lo, 0).astype(np.uint8)
    return data, valid


_POW10 = 10.0 ** np.arange(23)


_INT_POW10 = 10 ** np.arange(19, dtype=np.int64)
_FLOAT_CHARS = np.zeros(256, dtype=bool)
_FLOAT_CHARS[np.frombuffer(b"0123456789.+-eE_", np.uint8)] = True


def _parse_fixed_decimal(
    buf: UInt8[np.ndarray, " nbytes"], start: Int64[np.ndarray, " n"], width: Int64[np.ndarray, " n"]
) -> Float64[np.ndarray, " n"] | None:
    """The common case: unsigned numbers with the same count of decimals (a logger writing ``%.6f``),
    widths may differ. None when that is not so (the general path then decides)."""
    w = int(width.max())
    if w < 1 or w > 19 or int(width.min()) < 1:
        return None
    end = start + width
    ch = gather(buf, end - w, w)  # right-aligned: the dot sits in one column for every field
    col = np.arange(w)
    row0 = np.flatnonzero((ch[0] == 46) & (col >= w - int(width[0])))
    if row0.size > 1:
        return None
    d = ch - np.uint8(48)  # wraps above 9 for anything that is not a digit
    if row0.size:
        dot = int(row0[0])
        if not bool((ch[:, dot] == 46).all()) or not bool((width >= w - dot).all()):
            return None
        d[:, dot] = 0
    else:
        dot = -1
    d = np.where(col[None, :] >= (w - width)[:, None], d, np.uint8(0))
    if not bool((d <= 9).all()):
        return None
    frac = w - 1 - dot if dot >= 0 else 0
    if w - (1 if dot >= 0 else 0) > 17:
        return None
    # a digit's power of ten: the digits after it (the dot column has weight 0)
    expo = np.where(col < dot, w - 2 - col, w - 1 - col) if dot >= 0 else w - 1 - col
    weights = np.where(col == dot, 0.0, 10.0 ** np.maximum(expo, 0))
    mant = d.astype(np.float64) @ weights  # exact while below 2**53 (integer terms and partial sums)
    if not bool((mant < 2.0**53).all()):
        return None
    return mant / _POW10[frac]


def _cast_decimal(
    buf: UInt8[np.ndarray, " nbytes"], start: Int64[np.ndarray, " n"], width: Int64[np.ndarray, " n"]
) -> Float64[np.ndarray, " n"] | None:
    """Every field through numpy's string-to-float cast (correctly rounded, as ``float()``), when all
    of them are numbers; None otherwise (the general path then finds the bad ones)."""
    w = int(width.max())
    if int(width.min()) < 1 or w > 64:
        return None
    raw = gather(buf, start, w, pad=0)
    inside = np.arange(w)[None, :] < width[:, None]
    if not bool((_FLOAT_CHARS[raw] | ~inside).all()):
        return None
    raw = np.where(inside, raw, np.uint8(0))
    try:
        return np.ascontiguousarray(raw).view(f"S{w}").reshape(-1).astype(np.float64)
    except ValueError:
        return None


def parse_decimal(
    buf: UInt8[np.ndarray, " nbytes"],
    start: Int64[np.ndarray, " n"],
    end: Int64[np.ndarray, " n"],
    where: Bool[np.ndarray, " n"] | None = None,
) -> tuple[Float64[np.ndarray, " n"], Bool[np.ndarray, " n"]]:
    """Decimal numbers in ``buf[start:end]``, bit-identical to Python's ``float()``; ok False where invalid.

    ``where``: only these fields are parsed (the others get 0.0 and ok False).
    """
    n = start.size
    if where is not None:
        idx = np.flatnonzero(where)
        val = np.zeros(n, dtype=np.float64)
        ok = np.zeros(n, dtype=bool)
        if idx.size:
            val[idx], ok[idx] = parse_decimal(buf, start[idx], end[idx])
        return val, ok
    if n == 0:
        return np.zeros(0, dtype=np.float64), np.zeros(0, dtype=bool)
    width = end - start
    fixed = _parse_fixed_decimal(buf, start, width)
    if fixed is not None:
        return fixed, np.ones(n, dtype=bool)
    cast = _cast_decimal(buf, start, width)
    if cast is not None:
        return cast, np.isfinite(cast)
    w = int(min(max(int(width.max()), 1), 24))
    # right-aligned: the field's last character in the last column
    ch = gather(buf, end - w, w)
    col = np.arange(w)[None, :]
    active = col >= (w - width)[:, None]
    first = w - width  # column of the field's first character
    neg = (ch[np.arange(n), np.clip(first, 0, w - 1)] == 45) & (width > 1)
    body = active & ~(neg[:, None] & (col == first[:, None]))
    isdig = body & (ch >= 48) & (ch <= 57)
    isdot = body & (ch == 46)
    ndig = isdig.sum(axis=1)
    ndot = isdot.sum(axis=1)
    simple = (width >= 1) & (width <= w) & (ndot <= 1) & (ndig >= 1) & ((isdig | isdot) == body).all(axis=1)
    frac = np.where(ndot == 1, w - 1 - np.argmax(isdot, axis=1), 0)
    group = np.where(ndot == 1, frac, -1)  # digits after the dot; -1: no dot
    digits = np.where(isdig, ch - np.uint8(48), np.uint8(0)).astype(np.float64)
    mant = np.zeros(n, dtype=np.float64)
    # Digits times powers of ten, summed as float64: exact while the total stays below 2**53
    # (every term and partial sum is then an exactly representable integer).
    j = np.arange(w)
    present = group[simple]
    if not present.size:
        groups: list[int] | np.ndarray = []
    elif bool((present == present[0]).all()):
        groups = [int(present[0])]
    else:
        groups = np.unique(present)
    for g in groups:
        sel = simple & (group == g)
        if g < 0:
            expo = w - 1 - j
        else:
            dotcol = w - 1 - g
            expo = np.where(j > dotcol, w - 1 - j, w - 2 - j)
        weights = np.where(expo >= 0, 10.0 ** np.clip(expo, 0, 22), 0.0)
        if g >= 0:
            weights[w - 1 - g] = 0.0
        if sel.all():
            mant = digits @ weights
        else:
            rows = np.flatnonzero(sel)
            mant[rows] = digits[rows] @ weights
    simple &= mant < 2.0**53
    val = mant / _POW10[np.minimum(frac, 22)]
    val = np.where(neg, -val, val)
    ok = simple.copy()
    # Long or exotic numbers (17+ digits, exponents): numpy's string-to-float cast, which is
    # correctly rounded like float(); per field with float() only if some field is not a number.
    slow = ~simple & (width >= 1) & (width <= 64) & (_FLOAT_CHARS[ch] | ~active).all(axis=1)
    idx = np.flatnonzero(slow)
    if idx.size:
        wmax = int(width[idx].max())
        raw = gather(buf, start[idx], wmax, pad=0)
        raw = np.where(np.arange(wmax)[None, :] < width[idx][:, None], raw, 0).astype(np.uint8)
        fields = np.ascontiguousarray(raw).view(f"S{wmax}").reshape(-1)
        try:
            vals = fields.astype(np.float64)
            val[idx] = vals
            ok[idx] = np.isfinite(vals)
        except ValueError:
            for i in idx:
                text = bytes(buf[start[i] : end[i]])
                try:
                    val[i] = float(text)
                    ok[i] = bool(np.isfinite(val[i]))
                except ValueError:
                    ok[i] = False
    return val, ok


def split_fields(
    buf: UInt8[np.ndarray, " nbytes"],
    starts: Int64[np.ndarray, " n"],
    ends: Int64[np.ndarray, " n"],
    sep: int,
    max_fields: int,
) -> tuple[Int64[np.ndarray, "n k"], Int64[np.ndarray, "n k"], Int64[np.ndarray, " n"]]:
    """Fields of every line split at byte ``sep``: starts, ends (-1 where absent), field count.

    The last kept field runs to the end of the line (it may hold further separators).
    """
    n = starts.size
    seps = np.flatnonzero(buf == sep)
    if starts.size and starts[0] == 0:
        # every line of buf is in `starts` (line_bounds): repeat line numbers over the sorted separators
        line = np.repeat(np.arange(n, dtype=np.int64), np.diff(np.searchsorted(seps, starts), append=seps.size))
    else:
        line = np.searchsorted(starts, seps, side="right") - 1
    inside = (line >= 0) & (line < n) & (seps < ends[np.clip(line, 0, max(n - 1, 0))])
    seps, line = seps[inside], line[inside]
    first = np.searchsorted(seps, starts)
    rank = np.arange(seps.size) - first[line]
    count = np.bincount(line, minlength=n).astype(np.int64) + 1
    fs = np.full((n, max_fields), -1, dtype=np.int64)
    fe = np.full((n, max_fields), -1, dtype=np.int64)
    fs[:, 0] = starts
    keep = rank < max_fields - 1
    fe[line[keep], rank[keep]] = seps[keep]
    fs[line[keep], rank[keep] + 1] = seps[keep] + 1
    # the last present field of each line ends at the line's end
    last = np.minimum(count, max_fields) - 1
    fe[np.arange(n), last] = ends
    return fs, fe, count


#: Whitespace (space and tab) as separators of :func:`uniform_line_groups`.
SPACE_SEPARATORS = np.zeros(256, dtype=bool)
SPACE_SEPARATORS[[9, 32]] = True
#: The comma as separator.
COMMA_SEPARATORS = np.zeros(256, dtype=bool)
COMMA_SEPARATORS[44] = True
#: Smallest group of equal lines worth a template.
MIN_GROUP_LINES = 64


class LineGroup:
    """Lines of one block with the same length and the same separator columns, read by columns.

    Every line of the group has its fields (runs of non-separator bytes) in the same columns
    (``field_start``, ``field_end``, from the group's template line): the lines are one byte matrix
    (a copy per line), byte ``c`` of every line one column of it (``col``, made contiguous once
    read), and a logger's fixed layout is parsed with a few operations per column.
    """

    def __init__(self, matrix: UInt8[np.ndarray, "m w"], rows: Int64[np.ndarray, " m"], template: np.ndarray) -> None:
        self.matrix = matrix
        self.rows = rows
        self.template = template
        edges = np.flatnonzero(np.diff(np.concatenate(([0], (~template).astype(np.int8), [0]))))
        self.field_start = edges[0::2]
        self.field_end = edges[1::2]
        self._cols: dict[int, UInt8[np.ndarray, " m"]] = {}
        #: what a group parser leaves for the reading thread (candump: the interface names)
        self.extra: object = None

    @property
    def fields(self) -> int:
        return int(self.field_start.size)

    def col(self, c: int) -> UInt8[np.ndarray, " m"]:
        """Byte ``c`` of every line."""
        got = self._cols.get(c)
        if got is None:  # one strided copy: later operations run on contiguous bytes
            got = self._cols[c] = np.ascontiguousarray(self.matrix[:, c])
        return got

    def column(self, field: int, offset: int = 0) -> UInt8[np.ndarray, " m"]:
        """Byte ``offset`` of field ``field`` (negative: from the field's end) of every line."""
        return self.col(int(self.field_start[field] + offset if offset >= 0 else self.field_end[field] + offset))

    def field(self, k: int, drop_last: int = 0) -> list[UInt8[np.ndarray, " m"]]:
        """The columns of field ``k`` (without its last ``drop_last`` bytes)."""
        return [self.col(c) for c in range(int(self.field_start[k]), int(self.field_end[k]) - drop_last)]

    def width(self, k: int) -> int:
        return int(self.field_end[k] - self.field_start[k])

    def select(self, keep: Bool[np.ndarray, " m"]) -> LineGroup:
        """The group's lines where ``keep``."""
        out = LineGroup(self.matrix[keep], self.rows[keep], self.template)
        out._cols = {c: v[keep] for c, v in self._cols.items()}
        return out


def parse_line_groups(
    buf: UInt8[np.ndarray, " nbytes"],
    starts: Int64[np.ndarray, " n"],
    ends: Int64[np.ndarray, " n"],
    line_no: Int64[np.ndarray, " n"],
    separators: Bool[np.ndarray, " 256"],
    parse_group: Callable[[LineGroup], tuple[FrameTable, np.ndarray] | None],
    min_lines: int | None = None,
    max_templates: int = 4,
) -> tuple[list[tuple[FrameTable, Int64[np.ndarray, " k"]]], Bool[np.ndarray, " n"], list[object]]:
    """Parse the lines of a block that come in fixed layouts, one :class:`LineGroup` at a time.

    A logger writes most lines of a block in a few fixed layouts (one timestamp width, identifier
    width and data length each). Lines of one length are tried against templates: the first line not
    yet read, then the first of those left, and so on (``max_templates``); a line joins a template's
    group when every separator column of the template is a separator in it too. That a field holds
    no separator is for ``parse_group`` to check (it validates every byte it reads and returns the
    mask of the group's lines it read, or None when the layout is not its own). Returns the frames
    with their line numbers, the mask of the lines read (the others are for the caller's paths) and
    each part's ``LineGroup.extra``.
    """
    min_lines = MIN_GROUP_LINES if min_lines is None else min_lines
    handled = np.zeros(starts.size, bool)
    parts: list[tuple[FrameTable, Int64[np.ndarray, " k"]]] = []
    extras: list[object] = []
    length = ends - starts
    if not length.size:
        return parts, handled, extras
    counts = np.bincount(length)
    for width in np.flatnonzero(counts >= min_lines):
        if width == 0:
            continue
        rows = np.flatnonzero(length == width)
        matrix = gather(buf, starts[rows], int(width))
        for _ in range(max_templates):
            g = LineGroup(matrix, rows, separators[matrix[0]])
            same = np.ones(rows.size, bool)
            for c in np.flatnonzero(g.template):
                same &= separators[g.col(int(c))]
            done = np.zeros(rows.size, bool)
            if same.sum() >= min_lines:
                used = g if same.all() else g.select(same)
                got = parse_group(used)
                if got is not None:
                    table, ok = got
                    done[np.flatnonzero(same)[ok]] = True
                    parts.append((table, line_no[rows[done]]))
                    extras.append(used.extra)
                    handled[rows[done]] = True
            done[0] = True  # the template line is not tried again
            rows, matrix = rows[~done], matrix[~done]
            if rows.size < min_lines:
                break
    return parts, handled, extras


class FixedLayouts:
    """One block's lines with the frames of its fixed layouts already read (:func:`read_fixed_layouts`);
    ``handled`` marks those lines, the others are for the reader's own paths."""

    def __init__(self, buf: UInt8[np.ndarray, " nbytes"], first_line: int) -> None:
        self.buf = buf
        self.starts, self.ends = line_bounds(buf)
        self.line_no = first_line + np.arange(self.starts.size, dtype=np.int64)
        self.parts: list[tuple[FrameTable, Int64[np.ndarray, " k"]]] = []
        self.extras: list[object] = []
        self.handled = np.zeros(self.starts.size, bool)


def read_fixed_layouts(
    buf: UInt8[np.ndarray, " nbytes"],
    first_line: int,
    separators: Bool[np.ndarray, " 256"] | None,
    parse_group: Callable[[LineGroup], tuple[FrameTable, np.ndarray] | None],
) -> FixedLayouts:
    """Lines and fixed-layout frames of one block (``separators`` None: no fixed layouts). Touches no
    shared state, so it runs on a worker thread (:func:`pipelined`)."""
    out = FixedLayouts(buf, first_line)
    if separators is not None:
        out.parts, out.handled, out.extras = parse_line_groups(
            buf, out.starts, out.ends, out.line_no, separators, parse_group
        )
    return out


def pipelined(
    blocks: Iterator[tuple[UInt8[np.ndarray, " nbytes"], int]],
    first_pass: Callable[[UInt8[np.ndarray, " nbytes"], int], FixedLayouts],
    threads: int,
) -> Iterator[FixedLayouts]:
    """``first_pass`` of each block, in order, the next blocks' on ``threads - 1`` worker threads while
    the caller finishes this one (numpy releases the GIL in its array loops); at most ``threads``
    blocks wait, so memory stays bounded. ``threads`` = 1: everything on this thread."""
    if threads <= 1:
        for buf, first in blocks:
            yield first_pass(buf, first)
        return
    with ThreadPoolExecutor(max_workers=threads - 1) as pool:
        waiting: deque[Future[FixedLayouts]] = deque()
        try:
            for buf, first in blocks:
                waiting.append(pool.submit(first_pass, buf, first))
                if len(waiting) >= threads:
                    yield waiting.popleft().result()
            while waiting:
                yield waiting.popleft().result()
        finally:
            for job in waiting:
                job.cancel()


def decimal_columns(
    cols: list[UInt8[np.ndarray, " m"]], *, integer: bool = False
) -> tuple[Float64[np.ndarray, " m"], Bool[np.ndarray, " m"]]:
    """Unsigned decimals (digits, at most one dot, in the same column on every line; ``integer``: no
    dot) of a fixed-width field given by its columns, bit-identical to Python's ``float()``: an exact
    integer mantissa below 2**53 over a power of ten, one correctly rounded division."""
    if not cols or len(cols) > 18:
        m = cols[0].size if cols else 0
        return np.zeros(m), np.zeros(m, bool)
    dots = [k for k, c in enumerate(cols) if c[0] == 46]
    m = cols[0].size
    if len(dots) > (0 if integer else 1):
        return np.zeros(m), np.zeros(m, bool)
    ok = np.ones(m, bool)
    mant = np.zeros(m, np.float64)
    for k, c in enumerate(cols):
        if dots and k == dots[0]:
            ok &= c == 46
            continue
        d = c - np.uint8(48)
        ok &= d <= 9
        mant = mant * 10.0 + d
    ok &= mant < 2.0**53
    frac = len(cols) - 1 - dots[0] if dots else 0
    return mant / (10.0**frac), ok


def hex_columns(cols: list[UInt8[np.ndarray, " m"]]) -> tuple[UInt64[np.ndarray, " m"], Bool[np.ndarray, " m"]]:
    """Hex numbers of a fixed-width field given by its columns (every byte a hex digit)."""
    m = cols[0].size if cols else 0
    ok = np.ones(m, bool)
    val = np.zeros(m, np.uint64)
    for c in cols:
        d = HEX_LUT[c]
        ok &= d != 255
        val = (val << np.uint64(4)) | d
    return val, ok


def join_by_line(parts: list[tuple[FrameTable, Int64[np.ndarray, " n"]]]) -> tuple[FrameTable, Int64[np.ndarray, " n"]]:
    """Frames of several parsers of one block, back in line order."""
    parts = [p for p in parts if len(p[0])]
    if not parts:
        return FrameTable.empty(), np.zeros(0, np.int64)
    if len(parts) == 1:
        return parts[0]
    both = FrameTable.concat([t for t, _ in parts])
    locs = np.concatenate([loc for _, loc in parts])
    order = np.argsort(locs, kind="stable")
    return both.take(order), locs[order]


def merge_slow_lines(
    buf: UInt8[np.ndarray, " nbytes"],
    starts: Int64[np.ndarray, " n"],
    line_no: Int64[np.ndarray, " n"],
    rest: Bool[np.ndarray, " n"],
    table: FrameTable,
    locs: Int64[np.ndarray, " m"],
    parse_rest: Callable[[np.ndarray, np.ndarray], tuple[FrameTable, np.ndarray]],
) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
    """Parse the lines a fast path did not handle (``rest``) with ``parse_rest`` and merge by line number.

    ``parse_rest(sub_buffer, line_numbers)`` gets the unhandled lines as a buffer of their own;
    the frames of both paths come back in file order.
    """
    if not rest.any():
        return table, locs
    line_bytes = np.diff(np.append(starts, buf.size))
    t2, l2 = parse_rest(buf[np.repeat(rest, line_bytes)], line_no[rest])
    if not len(table):
        return t2, l2
    both = FrameTable.concat([table, t2])
    locs_all = np.concatenate([locs, l2])
    order = np.argsort(locs_all, kind="stable")
    return both.take(order), locs_all[order]


class FastPath(Protocol):
    """A cheaper parser of a format's common lines (``LineReader.fast_path``): ``shaped`` marks the lines
    it handled (parsed or reported bad), valid once :meth:`table` has run; the others go to ``parse_rest``."""

    shaped: Bool[np.ndarray, " n"]

    def table(self) -> tuple[FrameTable, Int64[np.ndarray, " k"]]: ...


class LineReader(ABC):
    """One text log being read: what holds over the whole file (its header, the interfaces numbered so
    far) lives on the object; each block gets a first pass over its fixed layouts
    (:meth:`parse_group`, on worker threads through :func:`pipelined`, touching none of that state),
    then :meth:`finish` on the reading thread, which by default sends every other line through
    :meth:`parse_rest`, and the frames of both come back in line order.
    """

    #: Separators of the fixed layouts tried first (None: no fixed-layout pass).
    separators: Bool[np.ndarray, " 256"] | None = SPACE_SEPARATORS
    #: Whether blank lines go to :meth:`parse_rest` (a format that counts them) or are passed over.
    blank_lines_to_rest = True

    def __init__(self, ctx: ReadContext) -> None:
        self.ctx = ctx
        #: lines read before the first block (a header read line by line)
        self.lines_before = 0

    def parse_group(self, group: LineGroup) -> tuple[FrameTable, Bool[np.ndarray, " m"]] | None:
        """The frames of one fixed layout and the mask of its lines read; None: the other paths decide."""
        return None

    @abstractmethod
    def parse_rest(
        self, buf: UInt8[np.ndarray, " nbytes"], line_no: Int64[np.ndarray, " n"]
    ) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        """Any line of the format (the general parser): frames, their line numbers, damage reported."""

    def first_pass(self, buf: UInt8[np.ndarray, " nbytes"], first_line: int) -> FixedLayouts:
        """A block's lines and the frames of its fixed layouts (runs on a worker thread)."""
        return read_fixed_layouts(buf, first_line + self.lines_before, self.separators, self.parse_group)

    def fast_path(
        self,
        buf: UInt8[np.ndarray, " nbytes"],
        starts: Int64[np.ndarray, " n"],
        ends: Int64[np.ndarray, " n"],
        line_no: Int64[np.ndarray, " n"],
    ) -> FastPath | None:
        """The format's fast path over the lines the fixed layouts left (None: there is none)."""
        return None

    def finish(self, fl: FixedLayouts) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        """A block after its first pass: the lines left through :meth:`fast_path`, the rest through
        :meth:`parse_rest`, all in line order."""
        handled = fl.handled.copy()
        parts = list(fl.parts)
        rest = np.flatnonzero(~handled)
        fast = self.fast_path(fl.buf, fl.starts[rest], fl.ends[rest], fl.line_no[rest])
        if fast is not None:
            parts.append(fast.table())  # first: it may give lines back to parse_rest
            handled[rest[fast.shaped]] = True
        table, locs = join_by_line(parts)
        left = ~handled if self.blank_lines_to_rest else ~handled & (fl.ends > fl.starts)
        return merge_slow_lines(fl.buf, fl.starts, fl.line_no, left, table, locs, self.parse_rest)

    def blocks(self, text: TextBlocks) -> Iterator[tuple[UInt8[np.ndarray, " nbytes"], int]]:
        """The blocks to parse and the number of each one's first line as :class:`TextBlocks` counts it."""
        return iter(text)

    def chunks(self, stream: BinaryIO) -> Iterator[tuple[FrameTable, Int64[np.ndarray, " n"]]]:
        """Frame tables and line numbers of the rest of ``stream``, block by block."""
        text = TextBlocks(stream, self.ctx)
        for fl in pipelined(self.blocks(text), self.first_pass, self.ctx.threads):
            yield self.finish(fl)
        text.finish()
