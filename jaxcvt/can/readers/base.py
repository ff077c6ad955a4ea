"""What every reader shares: the read report and the context that turns damage into errors or counts."""

from __future__ import annotations

import io
import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ...errors import LogFormatError

if TYPE_CHECKING:  # the buffer protocol's type (collections.abc.Buffer from Python 3.12)
    from _typeshed import WriteableBuffer

__all__ = ["MAX_LOCATIONS", "GzipRaw", "ReadContext", "ReadReport", "stream_damage", "usable_cores"]

#: How many damage locations a report keeps (the counts go on).
MAX_LOCATIONS = 10


@dataclass
class ReadReport:
    """What a read found: frames, damage (counted, with the first few locations) and notes.

    ``bad_lines`` (text formats) and ``bad_objects`` (binary formats) count records that could not
    be parsed and were left out (only with ``skip_bad=True``; otherwise the first one raises).
    ``backwards_time`` counts frames whose timestamp is earlier than an earlier frame's (left out
    with ``skip_bad=True``). ``skipped`` counts records that are valid but not CAN frames (comments,
    header lines, other BLF object types, LIN groups), which are not damage.
    """

    path: str = ""
    fmt: str = ""
    frames: int = 0
    bad_lines: int = 0
    bad_objects: int = 0
    bad_locations: list[str] = field(default_factory=list)
    truncated: bool = False
    truncated_at: str = ""
    backwards_time: int = 0
    backwards_locations: list[str] = field(default_factory=list)
    skipped: int = 0
    channel_names: dict[int, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def damaged(self) -> bool:
        return bool(self.bad_lines or self.bad_objects or self.truncated or self.backwards_time)

    def summary(self) -> str:
        """A few lines for a CLI to print."""
        lines = [f"{self.path}: {self.frames} frames ({self.fmt})"]
        if self.bad_lines:
            lines.append(f"  bad lines left out: {self.bad_lines} (first: {'; '.join(self.bad_locations[:3])})")
        if self.bad_objects:
            lines.append(f"  bad objects left out: {self.bad_objects} (first: {'; '.join(self.bad_locations[:3])})")
        if self.truncated:
            lines.append(f"  truncated: {self.truncated_at}")
        if self.backwards_time:
            lines.append(
                f"  frames with time running backwards left out: {self.backwards_time} "
                f"(first: {'; '.join(self.backwards_locations[:3])})"
            )
        if self.skipped:
            lines.append(f"  records that are not CAN frames (comments, events, other objects): {self.skipped}")
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class ReadContext:
    """The file being read, the ``skip_bad`` policy and the report damage goes into."""

    def __init__(self, path: Path, fmt: str, skip_bad: bool, report: ReadReport, threads: int | None = None) -> None:
        self.path = path
        self.fmt = fmt
        self.skip_bad = skip_bad
        self.report = report
        #: threads a reader may use (BLF inflation): by default the cores this process may run on
        self.threads = max(1, threads if threads is not None else usable_cores())
        self.bytes_read = 0
        #: The format the file's first bytes look like (a hint for mislabelled files).
        self.sniffed: str | None = None
        report.path = str(path)
        report.fmt = fmt

    def error(self, where: str, what: str, hint: str = "") -> LogFormatError:
        """The error for damage at ``where``; its hint names the Python keyword, its CLI message the flag."""
        msg = f"{self.path}: {where}: {what}"
        if self.sniffed is not None and self.sniffed != self.fmt:
            looks = f"; the file looks like a {self.sniffed} log, not {self.fmt}: rename it or"
            return LogFormatError(
                f"{msg}{looks} pass fmt={self.sniffed!r}", cli_message=f"{msg}{looks} give --format {self.sniffed}"
            )
        if hint:
            return LogFormatError(f"{msg}; {hint}")
        return LogFormatError(
            f"{msg} (read it with skip_bad=True to leave such records out)",
            cli_message=f"{msg} (read it with --skip-bad to leave such records out)",
        )

    def bad(self, where: str, what: str, count: int = 1, kind: str = "line") -> None:
        """A record that cannot be parsed: raise, or with ``skip_bad`` count it and go on."""
        if not self.skip_bad:
            raise self.error(where, what)
        rep = self.report
        if kind == "line":
            rep.bad_lines += count
        else:
            rep.bad_objects += count
        if len(rep.bad_locations) < MAX_LOCATIONS:
            rep.bad_locations.append(f"{where}: {what}")

    def truncated(self, where: str) -> None:
        """The file ends inside a record or its compression is damaged."""
        if not self.skip_bad:
            raise self.error(where, "the file is truncated or its compressed data is damaged")
        self.report.truncated = True
        self.report.truncated_at = where


class GzipRaw(io.RawIOBase):
    """gzip decompression that keeps every byte before damage (``gzip.GzipFile`` loses a whole read).

    A truncated or corrupt stream ends early with ``damage`` saying where; several gzip members
    in a row are read as one stream, as gzip does.
    """

    def __init__(self, path: Path) -> None:
        self._f = open(path, "rb")  # noqa: SIM115 - closed in close()
        self._z = zlib.decompressobj(wbits=31)
        self._buf = b""
        self._eof = False
        self.compressed_read = 0
        #: None, or what went wrong and where (compressed byte offset)
        self.damage: str | None = None

    def readable(self) -> bool:
        return True

    def readinto(self, b: WriteableBuffer) -> int:
        view = memoryview(b).cast("B")
        want = len(view)
        while len(self._buf) < want and not self._eof:
            raw = self._f.read(1 << 20)
            if not raw:
                if not self._z.eof and (self.compressed_read or self._z.unconsumed_tail):
                    self.damage = f"the gzip stream ends early (at compressed byte {self.compressed_read})"
                self._eof = True
                break
            before = self.compressed_read
            self.compressed_read += len(raw)
            saved = self._z.copy()  # to read the part before damage again (zlib returns nothing of a failed call)
            try:
                out = self._inflate(raw)
            except zlib.error as exc:
                self._z = saved
                out, at = self._inflate_up_to_damage(raw)
                self.damage = f"the gzip data is corrupt near compressed byte {before + at} ({exc})"
                self._eof = True
            self._buf += out
        n = min(want, len(self._buf))
        view[:n] = self._buf[:n]
        self._buf = self._buf[n:]
        return n

    def _inflate(self, raw: bytes) -> bytes:
        """Decompress ``raw``, a new member after one that ended (``zlib.error`` on damage)."""
        out = self._z.decompress(raw)
        while self._z.eof and self._z.unused_data:
            rest = self._z.unused_data
            self._z = zlib.decompressobj(wbits=31)
            out += self._z.decompress(rest)
        return out

    def _inflate_up_to_damage(self, raw: bytes) -> tuple[bytes, int]:
        """What ``raw`` decompresses to before its damage, and the damaged byte's offset in ``raw``.

        The read that failed is done again from the state before it, in pieces, and the piece that
        fails byte by byte: every byte the stream yields before the damage is kept.
        """
        out = bytearray()
        pos, step = 0, 4096
        while pos < len(raw):
            saved = self._z.copy()
            try:
                out += self._inflate(raw[pos : pos + step])
            except zlib.error:
                if step == 1:
                    return bytes(out), pos
                self._z, step = saved, 1
                continue
            pos += step
        return bytes(out), pos

    def close(self) -> None:
        self._f.close()
        super().close()


def stream_damage(stream: object) -> str | None:
    """The damage a GzipRaw under ``stream`` ran into, if any."""
    raw = getattr(stream, "raw", stream)
    return getattr(raw, "damage", None)
