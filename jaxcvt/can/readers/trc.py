"""TRC (PEAK-System PCAN-View / PCAN-Explorer trace), through python-can's line parser.

python-can's ``TRCReader`` reads the header (``;$FILEVERSION``, ``;$STARTTIME``, ``;$COLUMNS``;
versions 1.0, 1.1, 1.3, 2.0 and 2.1) and turns each line into a ``Message``; this module feeds it
the file line by line, so that a line python-can cannot parse becomes a bad line with its number
(python-can itself stops with an exception), and converts the messages to columns every 50,000
frames. The per-frame Python cost is python-can's (the brief allows it for TRC: measured in
``docs/formats.md``). Times are python-can's: the offset in ms / 1000 plus the start time
(versions >= 1.1). ``channel`` is the TRC's bus number, as python-can reports it (1 when the
format has none).
"""

from __future__ import annotations

import io
import logging
from collections.abc import Iterator
from typing import Any, BinaryIO

import numpy as np
from jaxtyping import Int64

from ..frames import FrameTable
from ._base import ReadContext
from .reference import from_messages

__all__ = ["read_chunks"]

CHUNK = 50_000


def read_chunks(stream: BinaryIO, ctx: ReadContext) -> Iterator[tuple[FrameTable, Int64[np.ndarray, " n"]]]:
    """Frame tables (and line numbers) of a TRC trace."""
    import can

    text = io.TextIOWrapper(stream, encoding="latin-1", newline=None)
    # python-can logs every unsupported line type at INFO and every unparsable one at WARNING;
    # damage is reported through ctx instead.
    log = logging.getLogger("can.io.trc")
    old_level = log.level
    log.setLevel(logging.ERROR)
    try:
        reader: Any = can.TRCReader(text)
        # python-can's header parser consumes lines until the first non-comment one and returns it
        lines_before = _LineCounter(text)
        reader.file = lines_before
        try:
            first = reader._extract_header()
        except (ValueError, NotImplementedError) as exc:
            raise ctx.error(f"line {lines_before.count}", f"bad TRC header ({exc})", "") from None
        msgs: list[Any] = []
        locs: list[int] = []
        line_no = lines_before.count
        pending = [(line_no, first)] if first else []

        def lines() -> Iterator[tuple[int, str]]:
            yield from pending
            n = line_no
            for raw in text:
                n += 1
                yield n, raw

        for n, raw in lines():
            line = raw.strip()
            if not line or line.startswith(";"):
                ctx.report.skipped += 1
                continue
            try:
                cols = tuple(line.split(maxsplit=reader._num_columns))
                msg = reader._parse_cols(cols)
            except (ValueError, IndexError, KeyError, OverflowError) as exc:
                ctx.bad(f"line {n}", f"not a TRC frame line ({type(exc).__name__}: {exc})")
                continue
            if msg is None:
                if _known_other_record(reader, cols):
                    ctx.report.skipped += 1
                else:
                    ctx.bad(f"line {n}", f"not a TRC record (unknown type in {line[:40]!r})")
                continue
            if (msg.dlc > 15 and not msg.is_fd) or len(msg.data) > 64 or msg.arbitration_id > 0x1FFFFFFF:
                ctx.bad(f"line {n}", f"impossible frame (DLC {msg.dlc}, {len(msg.data)} data bytes)")
                continue
            msgs.append(msg)
            locs.append(n)
            if len(msgs) >= CHUNK:
                yield from_messages(msgs, fmt="trc"), np.array(locs, dtype=np.int64)
                msgs, locs = [], []
        if msgs:
            yield from_messages(msgs, fmt="trc"), np.array(locs, dtype=np.int64)
    except UnicodeDecodeError as exc:  # latin-1 decodes every byte; kept for other encodings
        raise ctx.error("text", f"cannot decode ({exc})") from None
    finally:
        log.setLevel(old_level)
        text.detach()


#: TRC record types that are not CAN frames (status, error counter, error frame, event; v1.x warnings)
_OTHER_TYPES = {"ST", "EC", "ER", "EV", "Warng", "Error"}


def _known_other_record(reader: Any, cols: tuple[str, ...]) -> bool:
    """Whether a line python-can skipped is a TRC record of another kind (not garbage)."""
    from can.io.trc import TRCFileVersion

    version = reader.file_version
    try:
        if version in (TRCFileVersion.V2_0, TRCFileVersion.V2_1):
            kind = cols[reader.columns["T"]]
        elif version == TRCFileVersion.V1_1:
            kind = cols[2]
        elif version == TRCFileVersion.V1_3:
            kind = cols[3]
        else:  # 1.0: the bus information line has the identifier FFFFFFFF
            return cols[2] == "FFFFFFFF"
    except (IndexError, KeyError):
        return False
    return kind in _OTHER_TYPES


class _LineCounter:
    """An iterator over a text stream that counts the lines it handed out."""

    def __init__(self, text: io.TextIOWrapper) -> None:
        self.text = text
        self.count = 0

    def __iter__(self) -> _LineCounter:
        return self

    def __next__(self) -> str:
        line = self.text.readline()
        if not line:
            raise StopIteration
        self.count += 1
        return line
