"""Fast CAN log readers into the columnar :class:`~jaxcvt.can.frames.FrameTable`.

``read_log(path)`` reads a whole log, ``iter_log(path)`` reads it in chunks of at most
``chunk_frames`` frames (bounded memory, so a log larger than memory works). The format comes
from the file name (``FORMATS``; a ``.gz`` suffix adds gzip) or from ``fmt``:

=========== ============================== ====================================================
fmt         suffixes                       how
=========== ============================== ====================================================
blf         .blf                           LOG_CONTAINER objects decompressed, CAN objects
                                           parsed with numpy views over the buffer
asc         .asc                           numpy over byte blocks
trc         .trc                           numpy over byte blocks (2.x; 1.x via python-can's parser)
candump     .log, .candump                 numpy over byte blocks (``-L`` and default text)
csv         .csv                           python-can's CSV (header ``timestamp,arbitration_id``), numpy
j1939csv    .csv (sniffed by its header)   J1939 logger CSV ``,time,pgn,priority,source,...``
mf4         .mf4                           asammdf's record arrays of the bus-logging groups
=========== ============================== ====================================================

Damage (truncated, corrupt, empty or mislabelled file, garbage line, impossible DLC, time
running backwards) raises :class:`~jaxcvt.errors.LogFormatError` naming the file and the line or
byte offset; with ``skip_bad=True`` it is counted in the :class:`ReadReport` and the rest is read.
See ``docs/formats.md``.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np
from jaxtyping import Int64

from ...errors import LogFormatError
from ..frames import FrameTable
from ._base import MAX_LOCATIONS, GzipRaw, ReadContext, ReadReport, stream_damage

__all__ = ["FORMATS", "FORMAT_NAMES", "ReadReport", "detect_format", "iter_log", "read_log", "sniff_format"]

#: File suffix (lower case, without ``.gz``) -> format name.
FORMATS: dict[str, str] = {
    ".blf": "blf",
    ".asc": "asc",
    ".trc": "trc",
    ".log": "candump",
    ".candump": "candump",
    ".csv": "csv",
    ".mf4": "mf4",
}

#: Every format name ``fmt`` accepts.
FORMAT_NAMES = ("blf", "asc", "trc", "candump", "csv", "mf4", "j1939csv")

_LOC_KIND = {
    "blf": "byte",
    "mf4": "record",
}


def sniff_format(head: bytes) -> str | None:
    """The format the first bytes of a (decompressed) file look like, or None."""
    if head.startswith(b"LOGG"):
        return "blf"
    if head.startswith(b"MDF     ") or head.startswith(b"UnFinMF "):
        return "mf4"
    text = head.lstrip(b"\xef\xbb\xbf").lstrip()
    low = text[:4096].lower()
    if low.startswith(b",time,pgn") or low.startswith(b"time,pgn"):
        return "j1939csv"
    if low.startswith(b"timestamp,arbitration_id"):
        return "csv"
    if low.startswith(b";$fileversion") or low.startswith(b";##########"):
        return "trc"
    if low.startswith(b"date ") or low.startswith(b"base ") or b"\nbase hex" in low or b"\nbase dec" in low:
        return "asc"
    if text.startswith(b"(") and b"#" in text.split(b"\n", 1)[0]:
        return "candump"
    first = text.split(b"\n", 1)[0].split()
    if len(first) >= 3 and first[2].startswith(b"[") and first[2].endswith(b"]"):
        return "candump"
    return None


def _is_gzip(path: Path) -> bool:
    return path.suffix.lower() == ".gz"


def detect_format(path: str | os.PathLike[str]) -> str:
    """The format name for ``path`` from its suffix (``.csv``: from its header line)."""
    p = Path(path)
    name = p.name.lower()
    if name.endswith(".gz"):
        name = name[:-3]
    suffix = Path(name).suffix
    if suffix not in FORMATS:
        known = ", ".join(sorted(FORMATS)) + " (each also .gz)"
        raise LogFormatError(f"{p}: unknown log suffix {suffix!r}; known: {known}; or pass fmt= one of {FORMAT_NAMES}")
    fmt = FORMATS[suffix]
    if fmt == "csv":
        try:
            head = _read_head(p)
        except OSError as exc:
            raise LogFormatError(f"{p}: cannot read the file ({exc})") from None
        if sniff_format(head) == "j1939csv":
            fmt = "j1939csv"
    return fmt


def _read_head(p: Path, n: int = 4096) -> bytes:
    if _is_gzip(p):
        with io.BufferedReader(GzipRaw(p)) as f:
            return f.read(n)
    with open(p, "rb") as f:
        return f.read(n)


def _open_stream(p: Path) -> BinaryIO:
    if _is_gzip(p):
        with open(p, "rb") as f:
            magic = f.read(2)
        if magic != b"\x1f\x8b":
            raise LogFormatError(f"{p}: the name ends in .gz but the file is not gzip-compressed; rename it")
        return io.BufferedReader(GzipRaw(p), 1 << 20)  # type: ignore[return-value]
    return open(p, "rb")


def _chunks(ctx: ReadContext, p: Path) -> Iterator[tuple[FrameTable, Int64[np.ndarray, " n"]]]:
    fmt = ctx.fmt
    if fmt == "mf4":
        from . import mf4

        yield from mf4.read_chunks(p, ctx)
        return
    with _open_stream(p) as stream:
        if fmt == "blf":
            from . import blf

            yield from blf.read_chunks(stream, ctx)
        elif fmt == "asc":
            from . import asc

            yield from asc.read_chunks(stream, ctx)
        elif fmt == "trc":
            from . import trc

            yield from trc.read_chunks(stream, ctx)
        elif fmt == "candump":
            from . import candump

            yield from candump.read_chunks(stream, ctx)
        elif fmt == "csv":
            from . import pycan_csv

            yield from pycan_csv.read_chunks(stream, ctx)
        elif fmt == "j1939csv":
            from . import j1939_csv

            yield from j1939_csv.read_chunks(stream, ctx)
        else:  # pragma: no cover - fmt validated by the caller
            raise LogFormatError(f"{p}: unknown format {fmt!r}")
        damage = stream_damage(stream)
        if damage:
            ctx.truncated(damage)


def _where(ctx: ReadContext, loc: int) -> str:
    kind = _LOC_KIND.get(ctx.fmt, "line")
    if kind == "byte":
        return f"byte offset {loc}"
    if kind == "record":
        return f"record {loc}"
    return f"line {loc}"


def iter_log(
    path: str | os.PathLike[str],
    *,
    fmt: str | None = None,
    skip_bad: bool = False,
    chunk_frames: int = 1_000_000,
    report: ReadReport | None = None,
) -> Iterator[FrameTable]:
    """The frames of a log in chunks of at most ``chunk_frames`` frames, in file order.

    Args:
        path: the log (``.gz`` allowed on every format).
        fmt: one of ``FORMAT_NAMES``; None = from the file name (``detect_format``).
        skip_bad: count damaged records in ``report`` and read on, instead of raising.
        chunk_frames: the most frames one yielded table holds.
        report: filled in while reading (frames, damage, notes).

    Raises:
        LogFormatError: unknown suffix, missing/empty/mislabelled file, or (without
            ``skip_bad``) the first damaged record, naming its line or byte offset.
    """
    p = Path(path)
    if chunk_frames < 1:
        raise ValueError(f"chunk_frames must be >= 1, got {chunk_frames}")
    if fmt is None:
        fmt = detect_format(p)
    elif fmt not in FORMAT_NAMES:
        raise LogFormatError(f"{p}: unknown format {fmt!r}; use one of {', '.join(FORMAT_NAMES)}")
    if not p.is_file():
        raise LogFormatError(f"{p}: no such file")
    if p.stat().st_size == 0:
        raise LogFormatError(f"{p}: the file is empty (0 bytes); it holds no {fmt} log")
    rep = report if report is not None else ReadReport()
    ctx = ReadContext(p, fmt, skip_bad, rep)
    ctx.sniffed = sniff_format(_read_head(p))
    yield from _rechunk(_check_time(ctx, _chunks(ctx, p)), chunk_frames, rep)


def _check_time(ctx: ReadContext, chunks: Iterator[tuple[FrameTable, Int64[np.ndarray, " n"]]]) -> Iterator[FrameTable]:
    """Leave out (skip_bad) or raise on frames whose time runs backwards."""
    running_max = -np.inf
    rep = ctx.report
    for table, loc in chunks:
        if not len(table):
            continue
        ts = table.timestamp
        prev = np.maximum.accumulate(np.concatenate(([running_max], ts[:-1])))
        back = ts < prev
        running_max = max(running_max, float(prev[-1]), float(ts[-1]))
        if back.any():
            idx = np.flatnonzero(back)
            i = int(idx[0])
            what = f"time runs backwards ({float(ts[i])!r} s after {float(prev[i])!r} s)"
            if not ctx.skip_bad:
                raise ctx.error(_where(ctx, int(loc[i])), what)
            rep.backwards_time += idx.size
            for j in idx[: max(0, MAX_LOCATIONS - len(rep.backwards_locations))]:
                rep.backwards_locations.append(
                    f"{_where(ctx, int(loc[j]))}: {float(ts[j])!r} s after {float(prev[j])!r} s"
                )
            table = table.take(~back)
        yield table


def _rechunk(tables: Iterator[FrameTable], size: int, rep: ReadReport) -> Iterator[FrameTable]:
    pending: list[FrameTable] = []
    count = 0
    for t in tables:
        while len(t):
            room = size - count
            if len(t) <= room:
                pending.append(t)
                count += len(t)
                break
            pending.append(t.take(slice(0, room)))
            t = t.take(slice(room, None))
            count = size
            if count == size:
                out = FrameTable.concat(pending) if len(pending) > 1 else pending[0]
                rep.frames += len(out)
                yield out
                pending, count = [], 0
        if count == size:
            out = FrameTable.concat(pending) if len(pending) > 1 else pending[0]
            rep.frames += len(out)
            yield out
            pending, count = [], 0
    if pending:
        out = FrameTable.concat(pending) if len(pending) > 1 else pending[0]
        rep.frames += len(out)
        yield out


def read_log(
    path: str | os.PathLike[str],
    *,
    fmt: str | None = None,
    skip_bad: bool = False,
    report: ReadReport | None = None,
) -> FrameTable:
    """All frames of a log as one :class:`FrameTable` (see :func:`iter_log`)."""
    tables = list(iter_log(path, fmt=fmt, skip_bad=skip_bad, chunk_frames=1 << 62, report=report))
    if not tables:
        return FrameTable.empty()
    return tables[0] if len(tables) == 1 else FrameTable.concat(tables)
