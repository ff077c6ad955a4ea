"""BLF (Vector Binary Logging Format): containers decompressed, CAN objects parsed with numpy.

Layout (as python-can's ``can/io/blf.py``, after Toby Lorenz' vector_blf): a 144-byte file header
(``LOGG``, start time as SYSTEMTIME), then top-level objects, each ``LOBJ`` + header size (u16) +
header version (u16) + object size (u32) + object type (u32). The top-level objects are
LOG_CONTAINERs (type 10) holding zlib-compressed (method 2) or stored (method 0) bytes; the
decompressed stream is a sequence of objects that may cross container boundaries.

Decompressed containers are joined into batches of a few MB. In a batch every ``LOBJ`` is a
candidate object start; each candidate's successor is the first candidate within 4 bytes past its
end (the padding python-can skips with ``index(b"LOBJ", pos, pos + 8)``). The real objects are the
chain from the batch's first object, found for all candidates at once by pointer doubling (a
``LOBJ`` inside a frame's payload is never on the chain). CAN_MESSAGE (1), CAN_MESSAGE2 (86),
CAN_ERROR_EXT (73), CAN_FD_MESSAGE (100) and CAN_FD_MESSAGE_64 (101) are then read with gathers
at fixed offsets; other object types are counted as skipped (as python-can ignores them).

Timestamps: the object's ticks (10 us when the header flags are 1, else 1 ns) as a correctly
rounded division, plus the file's start time, bit-identical to python-can's ``Decimal`` arithmetic.
``channel`` is the BLF's own 1-based number (python-can subtracts one).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from decimal import Decimal
from typing import BinaryIO

import numpy as np
from jaxtyping import Int64, UInt8

from ..frames import FrameTable
from ._base import ReadContext

__all__ = ["read_chunks"]

FILE_HEADER = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
OBJ_BASE = struct.Struct("<4sHHLL")
LOG_CONTAINER_HDR = struct.Struct("<H6xL4x")

CAN_MESSAGE = 1
LOG_CONTAINER = 10
CAN_ERROR_EXT = 73
CAN_MESSAGE2 = 86
CAN_FD_MESSAGE = 100
CAN_FD_MESSAGE_64 = 101
_CAN_TYPES = (CAN_MESSAGE, CAN_MESSAGE2, CAN_ERROR_EXT, CAN_FD_MESSAGE, CAN_FD_MESSAGE_64)
#: Bytes each CAN object type's fixed part needs after the object header.
_BODY = {CAN_MESSAGE: 16, CAN_MESSAGE2: 16, CAN_ERROR_EXT: 32, CAN_FD_MESSAGE: 84, CAN_FD_MESSAGE_64: 40}

BATCH_BYTES = 8 << 20
_FD_LEN = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], dtype=np.int64)
_LOBJ = np.frombuffer(b"LOBJ", dtype=np.uint8)


def _systemtime_to_timestamp(st: tuple[int, ...]) -> float:
    """The file's start time in Unix seconds (0 when the header has none), as python-can computes it."""
    import datetime

    try:
        t = datetime.datetime(st[0], st[1], st[3], st[4], st[5], st[6], st[7] * 1000, tzinfo=datetime.UTC)
        return t.timestamp()
    except ValueError:
        return 0.0


def _u(buf: UInt8[np.ndarray, " n"], pos: Int64[np.ndarray, " m"], nbytes: int) -> Int64[np.ndarray, " m"]:
    """Little-endian unsigned integers of ``nbytes`` bytes at ``pos`` (any alignment)."""
    out = np.zeros(pos.size, dtype=np.uint64)
    for j in range(nbytes - 1, -1, -1):
        out = (out << np.uint64(8)) | buf[pos + j].astype(np.uint64)
    return out.astype(np.int64) if nbytes < 8 else out  # type: ignore[return-value]


class _Walker:
    """Finds the object chain in batches of decompressed bytes; keeps the unfinished tail."""

    def __init__(self, ctx: ReadContext, start: float) -> None:
        self.ctx = ctx
        self.start = start
        self.tail = b""
        self.tail_loc = 0  # file offset of the container the tail starts in
        self.resync = False

    def chain(self, buf: UInt8[np.ndarray, " n"]) -> tuple[Int64[np.ndarray, " m"], int, list[tuple[int, str]]]:
        """Object starts on the chain, where the unfinished tail begins, and breaks (offset, why)."""
        n = buf.size
        if n < 4:
            return np.zeros(0, np.int64), 0, []
        hit = (buf[:-3] == 76) & (buf[1:-2] == 79) & (buf[2:-1] == 66) & (buf[3:] == 74)
        cand = np.flatnonzero(hit).astype(np.int64)
        m = cand.size
        complete = cand + 16 <= n
        size = np.zeros(m, np.int64)
        size[complete] = _u(buf, cand[complete] + 8, 4)
        end = cand + size
        # successor: first candidate within [end, end + 4]
        j = np.searchsorted(cand, end)
        jj = np.minimum(j, max(m - 1, 0))
        found = (j < m) & (cand[jj] <= end + 4) if m else np.zeros(0, bool)
        END, BREAK = m, m + 1  # sentinels: the tail starts here / the stream is broken here
        nxt = np.where(found, jj, np.where(end + 8 > n, END, BREAK))
        nxt = np.where(complete & (size >= 16), nxt, np.where(complete, BREAK, END))
        # an object reaching past the batch end continues in the next container
        nxt = np.where(complete & (size >= 16) & (end > n), END, nxt)
        table = np.concatenate([nxt, [END, BREAK]]).astype(np.int64)

        breaks: list[tuple[int, str]] = []
        on_chain: list[np.ndarray] = []
        pos = 0
        while True:
            k = int(np.searchsorted(cand, pos))  # first candidate at or after pos
            if k < m and (cand[k] <= pos + 4 or self.resync):
                root = k  # python-can looks for the next LOBJ in [pos, pos + 8)
            elif pos + 8 > n:
                tail_at = pos  # not enough bytes for an object: they continue in the next container
                break
            else:
                breaks.append((pos, "no object header (LOBJ) where the next object should start"))
                if k >= m:
                    tail_at = n
                    break
                root = k
            self.resync = False
            visited = self._follow(table, root, m)
            on_chain.append(cand[visited])
            last = int(visited[-1])
            if int(table[last]) == END:
                tail_at = int(cand[last]) if (not complete[last] or end[last] > n) else int(end[last])
                break
            if complete[last] and size[last] < 16:
                why = f"object size {int(size[last])} is below the 16-byte header"
            else:
                why = "no object header (LOBJ) after the object"
            breaks.append((int(cand[last]), why))
            # leave the broken object out and look for the next one
            on_chain[-1] = on_chain[-1][:-1]
            self.resync = True
            pos = int(cand[last]) + 1
        starts = np.concatenate(on_chain) if on_chain else np.zeros(0, np.int64)
        return starts, tail_at, breaks

    @staticmethod
    def _follow(table: Int64[np.ndarray, " m2"], root: int, m: int) -> Int64[np.ndarray, " k"]:
        """Nodes visited from ``root`` until a sentinel (>= m), by pointer doubling."""
        visited = np.array([root], dtype=np.int64)
        jump = table
        while True:
            last = int(visited[-1])
            if last >= m:
                break
            step = jump[visited]
            # keep the prefix before the first sentinel in the new half
            visited = np.concatenate([visited, step])
            sent = np.flatnonzero(visited >= m)
            if sent.size:
                visited = visited[: sent[0]]
                break
            jump = jump[jump]
        return visited


def _parse_objects(
    buf: UInt8[np.ndarray, " n"],
    starts: Int64[np.ndarray, " m"],
    start_time: float,
    ctx: ReadContext,
    locs: tuple[np.ndarray, np.ndarray],
) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
    obj_type = _u(buf, starts + 12, 4)
    version = _u(buf, starts + 6, 2)
    header_size = _u(buf, starts + 4, 2)
    obj_size = _u(buf, starts + 8, 4)
    is_can = np.isin(obj_type, _CAN_TYPES) & ((version == 1) | (version == 2))
    ctx.report.skipped += int((~is_can).sum())
    s = starts[is_can]
    obj_type, version, header_size, obj_size = obj_type[is_can], version[is_can], header_size[is_can], obj_size[is_can]
    d = s + np.where(version == 1, 32, 40)
    need = np.zeros(s.size, np.int64)
    for t, body in _BODY.items():
        need[obj_type == t] = body
    fits = d + need <= s + obj_size
    container_loc = locs[1][np.searchsorted(locs[0], s, side="right") - 1]
    if not fits.all():
        i = int(np.flatnonzero(~fits)[0])
        ctx.bad(
            f"byte offset {int(container_loc[i])} (log container), object at offset {int(s[i])} of the data",
            f"object of type {int(obj_type[i])} is too short ({int(obj_size[i])} bytes)",
            count=int((~fits).sum()),
            kind="object",
        )
        s, d, obj_type, version, header_size, obj_size, container_loc = (
            a[fits] for a in (s, d, obj_type, version, header_size, obj_size, container_loc)
        )
    k = s.size
    flags = _u(buf, s + 16, 4)
    ticks = _u(buf, s + 24, 8)
    ten_us = flags == 1
    big = ticks >= np.uint64(1 << 53)
    ts = np.where(ten_us, ticks.astype(np.float64) / 1e5, ticks.astype(np.float64) / 1e9)
    for i in np.flatnonzero(big):  # beyond float64's exact integers: python-can's Decimal path
        factor = Decimal("1e-5") if ten_us[i] else Decimal("1e-9")
        ts[i] = float(Decimal(int(ticks[i])) * factor)
    ts = ts + start_time

    arb = np.zeros(k, np.int64)
    dlc = np.zeros(k, np.int64)
    length = np.zeros(k, np.int64)
    chan = np.zeros(k, np.int64)
    is_fd = np.zeros(k, bool)
    is_remote = np.zeros(k, bool)
    is_rx = np.ones(k, bool)
    is_error = obj_type == CAN_ERROR_EXT
    data_at = np.zeros(k, np.int64)
    width = 8

    m = (obj_type == CAN_MESSAGE) | (obj_type == CAN_MESSAGE2)
    if m.any():
        p = d[m]
        chan[m] = _u(buf, p, 2)
        fl = buf[p + 2]
        dlc[m] = buf[p + 3]
        arb[m] = _u(buf, p + 4, 4)
        is_remote[m] = (fl & 0x80) != 0
        is_rx[m] = (fl & 0x01) == 0
        length[m] = np.minimum(dlc[m], 8)
        data_at[m] = p + 8
    m = is_error
    if m.any():
        p = d[m]
        chan[m] = _u(buf, p, 2)
        dlc[m] = buf[p + 10]
        arb[m] = _u(buf, p + 16, 4)
        length[m] = np.minimum(dlc[m], 8)
        data_at[m] = p + 24
    m = obj_type == CAN_FD_MESSAGE
    if m.any():
        p = d[m]
        chan[m] = _u(buf, p, 2)
        fl = buf[p + 2]
        dlc[m] = buf[p + 3]
        arb[m] = _u(buf, p + 4, 4)
        fd_flags = buf[p + 13]
        length[m] = buf[p + 14]
        is_remote[m] = (fl & 0x80) != 0
        is_rx[m] = (fl & 0x01) == 0
        is_fd[m] = (fd_flags & 0x1) != 0
        data_at[m] = p + 20
        width = 64
    m = obj_type == CAN_FD_MESSAGE_64
    avail = np.full(k, 64, np.int64)
    if m.any():
        p = d[m]
        chan[m] = buf[p]
        dlc[m] = buf[p + 1]
        length[m] = buf[p + 2]
        arb[m] = _u(buf, p + 4, 4)
        fd_flags = _u(buf, p + 12, 4)
        direction = buf[p + 34]
        ext_off = buf[p + 35].astype(np.int64)
        is_remote[m] = (fd_flags & 0x0010) != 0
        is_fd[m] = (fd_flags & 0x1000) != 0
        is_rx[m] = direction == 0
        data_at[m] = p + 40
        # python-can (issue 1905): bytes beyond the object are zero
        avail[m] = np.where(ext_off > 0, ext_off, obj_size[m]) - header_size[m] - 40
        width = 64

    fd_like = (obj_type == CAN_FD_MESSAGE) | (obj_type == CAN_FD_MESSAGE_64)
    bad = (dlc > 15) | (length > np.where(fd_like, 64, 8)) | (chan > 32767)
    bad |= fd_like & ~is_remote & (length > _FD_LEN[np.minimum(dlc, 15)]) & (dlc <= 15)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        ctx.bad(
            f"byte offset {int(container_loc[i])} (log container), object at offset {int(s[i])} of the data",
            f"impossible frame: DLC {int(dlc[i])}, {int(length[i])} data bytes, channel {int(chan[i])}",
            count=int(bad.sum()),
            kind="object",
        )
    # a remote frame carries no data (python-can drops it too)
    length = np.where(is_remote, 0, length)
    # payload: the first `length` bytes at data_at, but never past the batch's valid bytes
    avail = np.minimum(avail, np.maximum(s + obj_size - data_at, 0))
    col = np.arange(width)[None, :]
    idx = np.minimum(data_at[:, None] + col, buf.size - 1)
    take = (col < length[:, None]) & (col < avail[:, None])
    data = np.where(take, buf[idx], 0).astype(np.uint8)
    keep = ~bad
    table = FrameTable(
        timestamp=ts[keep],
        arbitration_id=(arb[keep] & 0x1FFFFFFF).astype(np.uint32),
        is_extended=(arb[keep] & 0x80000000) != 0,
        dlc=dlc[keep].astype(np.uint8),
        length=length[keep].astype(np.uint8),
        data=data[keep],
        channel=chan[keep].astype(np.int16),
        is_error=is_error[keep],
        is_remote=is_remote[keep],
        is_fd=is_fd[keep],
        is_rx=is_rx[keep],
    )
    return table, container_loc[keep]


def read_chunks(stream: BinaryIO, ctx: ReadContext) -> Iterator[tuple[FrameTable, Int64[np.ndarray, " n"]]]:
    """Frame tables (and the file offset of each frame's log container) of a BLF file."""
    head = stream.read(FILE_HEADER.size)
    ctx.bytes_read = len(head)
    if len(head) < FILE_HEADER.size or head[:4] != b"LOGG":
        raise ctx.error("byte offset 0", "not a BLF file (no LOGG signature)", "")
    header = FILE_HEADER.unpack(head)
    start_time = _systemtime_to_timestamp(header[14:22])
    rest = header[1] - FILE_HEADER.size
    if rest < 0 or len(stream.read(rest)) < rest:
        raise ctx.error("byte offset 4", f"bad file header size {header[1]}", "")
    offset = header[1]
    walker = _Walker(ctx, start_time)
    parts: list[bytes] = []
    part_locs: list[int] = []
    part_offsets: list[int] = []
    batch = 0

    def flush(final: bool) -> Iterator[tuple[FrameTable, Int64[np.ndarray, " n"]]]:
        nonlocal parts, part_locs, part_offsets, batch
        if not parts and not walker.tail:
            return
        data = walker.tail + b"".join(parts)
        offs = np.array([0, *[o + len(walker.tail) for o in part_offsets]], dtype=np.int64)
        locs = np.array([walker.tail_loc, *part_locs], dtype=np.int64)
        buf = np.frombuffer(data, dtype=np.uint8)
        starts, tail_at, breaks = walker.chain(buf)
        for where, why in breaks:
            loc = int(locs[np.searchsorted(offs, where, side="right") - 1])
            ctx.bad(f"byte offset {loc} (log container), offset {where} of the data", why, kind="object")
        # objects that end past the batch wait for the next container
        starts = starts[starts < tail_at]
        if starts.size:
            yield _parse_objects(buf, starts, start_time, ctx, (offs, locs))
        ti = int(np.searchsorted(offs, tail_at, side="right") - 1)
        walker.tail_loc = int(locs[max(ti, 0)])
        walker.tail = data[tail_at:]
        parts, part_locs, part_offsets, batch = [], [], [], 0
        if final and walker.tail.strip(b"\0"):
            ctx.truncated(f"byte offset {walker.tail_loc} (log container): the last object is incomplete")

    while True:
        base = stream.read(OBJ_BASE.size)
        if not base:
            break
        if len(base) < OBJ_BASE.size:
            ctx.truncated(f"byte offset {offset}: the file ends inside an object header")
            break
        sig, _hsize, _hver, obj_size, obj_type = OBJ_BASE.unpack(base)
        if sig != b"LOBJ" or obj_size < OBJ_BASE.size:
            ctx.bad(f"byte offset {offset}", "no object header (LOBJ) at the top level", kind="object")
            # resynchronise on the next top-level LOBJ
            found = _seek_lobj(stream, base)
            if found is None:
                break
            offset += found
            continue
        body = stream.read(obj_size - OBJ_BASE.size)
        complete = len(body) == obj_size - OBJ_BASE.size
        pad = stream.read(obj_size % 4)
        ctx.bytes_read += len(base) + len(body) + len(pad)
        if not complete:
            ctx.truncated(
                f"byte offset {offset}: the file ends inside an object ({len(body) + 16} of {obj_size} bytes)"
            )
        if obj_type != LOG_CONTAINER:
            ctx.report.skipped += 1
            offset += obj_size + obj_size % 4
            if not complete:
                break
            continue
        if len(body) < LOG_CONTAINER_HDR.size:
            offset += obj_size + obj_size % 4
            break
        method, _usize = LOG_CONTAINER_HDR.unpack_from(body)
        payload = body[LOG_CONTAINER_HDR.size :]
        try:
            if method == 0:
                raw = payload
            elif method == 2:
                raw = zlib.decompressobj().decompress(payload)
            else:
                ctx.bad(f"byte offset {offset}", f"unknown compression method {method}", kind="object")
                raw = b""
        except zlib.error as exc:
            ctx.bad(f"byte offset {offset} (log container)", f"compressed data is corrupt ({exc})", kind="object")
            raw = b""
            walker.tail = b""
            walker.resync = True
        if raw:
            part_offsets.append(batch)
            part_locs.append(offset)
            parts.append(raw)
            batch += len(raw)
        offset += obj_size + obj_size % 4
        if batch >= BATCH_BYTES:
            yield from flush(final=False)
        if not complete:
            break
    yield from flush(final=True)


def _seek_lobj(stream: BinaryIO, already: bytes) -> int | None:
    """Skip to the next b"LOBJ" (leaving the stream just after its 16-byte header is *not* done:
    the stream is positioned at the signature's start by re-reading); the bytes skipped, or None."""
    skipped = 0
    window = already
    while True:
        k = window.find(b"LOBJ", 1 if skipped == 0 else 0)
        if k >= 0:
            rest = window[k:]
            # put the remainder back by seeking (gzip and plain files both support relative seeks)
            stream.seek(-len(rest), 1)
            return skipped + k
        skipped += max(len(window) - 3, 0)
        window = window[-3:] + stream.read(1 << 20)
        if len(window) <= 3:
            return None
