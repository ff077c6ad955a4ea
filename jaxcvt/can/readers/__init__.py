"""Fast CAN log readers into the columnar :class:`~jaxcvt.can.frames.FrameTable`.

``read_log(path)`` reads a whole log, ``iter_log(path)`` reads it in chunks of at most
``chunk_frames`` frames (bounded memory, so a log larger than memory works). The readers form one
table, :data:`READERS` (name, suffixes, content signature, reader); the format comes from ``fmt``,
else from a suffix that names one (``FORMATS``; ``.gz`` adds gzip), else from the file's first
bytes (:func:`detect_format`, for ``.txt``, ``.log``, ``.csv``, no suffix or an unknown one):

=========== ============================== ====================================================
fmt         suffixes                       how
=========== ============================== ====================================================
blf         .blf                           LOG_CONTAINER objects inflated on a thread pool,
                                           CAN objects by a run walk and structured views
asc         .asc                           numpy over byte blocks (fixed layouts by columns)
trc         .trc                           numpy over byte blocks (2.x; 1.x via python-can's parser)
candump     .log, .candump                 numpy over byte blocks (``-L`` and default text)
csv         .csv                           python-can's CSV (header ``timestamp,arbitration_id``), numpy
j1939csv    (by its header)                J1939 logger CSV ``,time,pgn,priority,source,...``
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
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
from jaxtyping import Int64

from ...errors import LogFormatError
from ..frames import FrameTable
from . import asc, blf, candump, j1939_csv, mf4, pycan_csv, trc
from .base import MAX_LOCATIONS, GzipRaw, ReadContext, ReadReport, stream_damage

__all__ = [
    "FORMATS",
    "FORMAT_NAMES",
    "READERS",
    "VAGUE_SUFFIXES",
    "LogReader",
    "ReadReport",
    "detect_format",
    "iter_log",
    "read_log",
    "sniff_format",
]

Chunks = Iterator[tuple[FrameTable, Int64[np.ndarray, " n"]]]


@dataclass(frozen=True)
class LogReader:
    """One log format: its name, suffixes, content signature and reader (python-can's table of readers)."""

    name: str
    #: what the signature looks for, for the error that lists what was tried
    signature: str
    #: file suffixes (lower case, without ``.gz``) that name this format
    suffixes: tuple[str, ...]
    #: whether a file's first bytes (decompressed) are this format's
    looks_like: Callable[[bytes], bool]
    #: ``read_chunks(stream, ctx)``, or ``read_chunks(path, ctx)`` when ``reads_path``
    read_chunks: Callable[..., Chunks]
    #: the reader opens the file itself (asammdf needs a path)
    reads_path: bool = False
    #: what a damage location counts: "line", "byte" (offset) or "record"
    location: str = "line"


#: Every reader, in the order content detection tries them (binary signatures first, then headers,
#: then candump's line shapes, which have no header).
READERS: tuple[LogReader, ...] = (
    LogReader("blf", "BLF (LOGG signature)", (".blf",), blf.looks_like, blf.read_chunks, location="byte"),
    LogReader(
        "mf4", "MF4 (MDF signature)", (".mf4",), mf4.looks_like, mf4.read_chunks, reads_path=True, location="record"
    ),
    LogReader(
        "j1939csv",
        "J1939 logger CSV (header ,time,pgn,priority,source,destination,data)",
        (),
        j1939_csv.looks_like,
        j1939_csv.read_chunks,
    ),
    LogReader(
        "csv",
        "python-can CSV (header timestamp,arbitration_id,...)",
        (".csv",),
        pycan_csv.looks_like,
        pycan_csv.read_chunks,
    ),
    LogReader("trc", "TRC (;$FILEVERSION header)", (".trc",), trc.looks_like, trc.read_chunks),
    LogReader("asc", "ASC (date / base hex|dec header)", (".asc",), asc.looks_like, asc.read_chunks),
    LogReader(
        "candump",
        "candump ((t) can0 ID#DATA, or [(t)] can0 ID [n] XX ..)",
        (".log", ".candump"),
        candump.looks_like,
        candump.read_chunks,
    ),
)
_BY_NAME = {r.name: r for r in READERS}

#: File suffix (lower case, without ``.gz``) -> format name.
FORMATS: dict[str, str] = {suffix: r.name for r in READERS for suffix in r.suffixes}
#: Every format name ``fmt`` accepts.
FORMAT_NAMES: tuple[str, ...] = tuple(r.name for r in READERS)
#: Suffixes that do not say the format: the file's first bytes decide (the suffix's format, if any,
#: is the fallback when they match nothing).
VAGUE_SUFFIXES = frozenset({".txt", ".log", ".csv", ""})
HEAD_BYTES = 4096


def sniff_format(head: bytes) -> str | None:
    """The format the first bytes of a (decompressed) file look like, or None."""
    return next((r.name for r in READERS if r.looks_like(head)), None)


def _is_gzip(path: Path) -> bool:
    return path.suffix.lower() == ".gz"


def log_suffix(path: Path) -> str:
    """The suffix that names the format: lower case, ``.gz`` left out."""
    name = path.name.lower()
    if name.endswith(".gz"):
        name = name[:-3]
    return Path(name).suffix


def _check_file(p: Path) -> None:
    if p.is_dir():
        raise LogFormatError(f"{p}: is a directory, not a log file; give one log file (a folder of logs: jaxcvt map)")
    if not p.is_file():
        raise LogFormatError(f"{p}: no such file")
    if p.stat().st_size == 0:
        raise LogFormatError(f"{p}: the file is empty (0 bytes); it holds no CAN log")


def detect_format(path: str | os.PathLike[str], *, also_tried: tuple[str, ...] = ()) -> str:
    """The format name of ``path``: from its suffix, or from its first bytes when the suffix says nothing.

    A definite suffix (``.blf``, ``.asc``, ``.trc``, ``.mf4``, ``.candump``) names the format. For a
    suffix that says nothing (``VAGUE_SUFFIXES``: ``.txt``, ``.log``, ``.csv``, none; each also
    ``.gz``) or an unknown one, the first bytes decide (``READERS`` in order); when they match no
    format, a vague suffix's own format stands (``.log``: candump, ``.csv``: python-can CSV, whose
    reader then names the bad line), and any other file is an error that lists what was tried
    (``also_tried``: what a caller tried before, e.g. the decoded-table header of :mod:`jaxcvt.exports`).
    """
    p = Path(path)
    suffix = log_suffix(p)
    if suffix in FORMATS and suffix not in VAGUE_SUFFIXES:
        return FORMATS[suffix]
    _check_file(p)
    sniffed = sniff_format(_read_head(p))
    if sniffed is not None:
        return sniffed
    if suffix in FORMATS:
        return FORMATS[suffix]
    tried = "; ".join([*(r.signature for r in READERS), *also_tried])
    known = ", ".join(sorted(FORMATS)) + " (each also .gz)"
    what = (
        f"unknown log suffix {suffix!r}" if suffix not in VAGUE_SUFFIXES else f"the suffix {suffix!r} names no format"
    )
    message = f"{p}: {what} and its first bytes match no log format (tried: {tried}); known suffixes: {known}"
    raise LogFormatError(
        f"{message}; or pass fmt= one of {', '.join(FORMAT_NAMES)}",
        cli_message=f"{message}; or give --format, one of {', '.join(FORMAT_NAMES)}",
    )


def _read_head(p: Path, n: int = HEAD_BYTES) -> bytes:
    try:
        if _is_gzip(p):
            _check_gzip(p)
            with io.BufferedReader(GzipRaw(p)) as f:
                return f.read(n)
        with open(p, "rb") as f:
            return f.read(n)
    except OSError as exc:
        raise LogFormatError(f"{p}: cannot read the file ({exc})") from None


def _check_gzip(p: Path) -> None:
    with open(p, "rb") as f:
        magic = f.read(2)
    if magic != b"\x1f\x8b":
        raise LogFormatError(f"{p}: the name ends in .gz but the file is not gzip-compressed; rename it")


def _open_stream(p: Path) -> BinaryIO:
    if _is_gzip(p):
        _check_gzip(p)
        return io.BufferedReader(GzipRaw(p), 1 << 20)
    return open(p, "rb")


def _chunks(ctx: ReadContext, reader: LogReader, p: Path) -> Chunks:
    if reader.reads_path:
        yield from reader.read_chunks(p, ctx)
        return
    with _open_stream(p) as stream:
        yield from reader.read_chunks(stream, ctx)
        damage = stream_damage(stream)
        if damage:
            ctx.truncated(damage)


def _where(reader: LogReader, loc: int) -> str:
    if reader.location == "byte":
        return f"byte offset {loc}"
    if reader.location == "record":
        return f"record {loc}"
    return f"line {loc}"


def iter_log(
    path: str | os.PathLike[str],
    *,
    fmt: str | None = None,
    skip_bad: bool = False,
    chunk_frames: int = 1_000_000,
    report: ReadReport | None = None,
    threads: int | None = None,
) -> Iterator[FrameTable]:
    """The frames of a log in chunks of at most ``chunk_frames`` frames, in file order.

    Args:
        path: the log (``.gz`` allowed on every format).
        fmt: one of ``FORMAT_NAMES``; None = from the file name (``detect_format``).
        skip_bad: count damaged records in ``report`` and read on, instead of raising.
        chunk_frames: the most frames one yielded table holds.
        report: filled in while reading (frames, damage, notes).
        threads: threads the reader may use (BLF inflation); None: the cores this process may run
            on (``os.sched_getaffinity``); 1 for a worker whose siblings use the other cores.

    Raises:
        LogFormatError: unknown suffix, missing/empty/mislabelled file, or (without
            ``skip_bad``) the first damaged record, naming its line or byte offset.
    """
    p = Path(path)
    if chunk_frames < 1:
        raise ValueError(f"chunk_frames must be >= 1, got {chunk_frames}")
    if fmt is not None and fmt not in _BY_NAME:
        raise LogFormatError(
            f"{p}: unknown format {fmt!r}; pass fmt= one of {', '.join(FORMAT_NAMES)}",
            cli_message=f"{p}: unknown --format {fmt!r}; give one of {', '.join(FORMAT_NAMES)}",
        )
    _check_file(p)
    if fmt is None:
        fmt = detect_format(p)
    reader = _BY_NAME[fmt]
    rep = report if report is not None else ReadReport()
    ctx = ReadContext(p, fmt, skip_bad, rep, threads)
    ctx.sniffed = sniff_format(_read_head(p))
    yield from _rechunk(_check_time(ctx, reader, _chunks(ctx, reader, p)), chunk_frames, rep)


def _check_time(ctx: ReadContext, reader: LogReader, chunks: Chunks) -> Iterator[FrameTable]:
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
                raise ctx.error(_where(reader, int(loc[i])), what)
            rep.backwards_time += idx.size
            for j in idx[: max(0, MAX_LOCATIONS - len(rep.backwards_locations))]:
                rep.backwards_locations.append(
                    f"{_where(reader, int(loc[j]))}: {float(ts[j])!r} s after {float(prev[j])!r} s"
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
    threads: int | None = None,
) -> FrameTable:
    """All frames of a log as one :class:`FrameTable` (see :func:`iter_log`)."""
    tables = list(iter_log(path, fmt=fmt, skip_bad=skip_bad, chunk_frames=1 << 62, report=report, threads=threads))
    if not tables:
        return FrameTable.empty()
    return tables[0] if len(tables) == 1 else FrameTable.concat(tables)
