"""TRC (PEAK-System PCAN-View / PCAN-Explorer trace): numpy for 2.x frame lines, a line parser for the rest.

The header (``;$FILEVERSION``, ``;$STARTTIME``, ``;$COLUMNS``; versions 1.0, 1.1, 1.3, 2.0 and 2.1,
PEAK's "PCAN-Trace File Format" document) is read as python-can's ``TRCReader`` reads it: a
version other than those is read as 1.0, as python-can does. Frame records of versions 2.0/2.1
(types DT, FD, FB, FE, BI, RR) are read with numpy over byte blocks, field by field as
python-can's reader reads them; any other line (versions 1.x, other record types, anything that
does not parse there) goes through :func:`parse_record`, one line at a time, the same fields with
Python's own ``int``/``float``, so a line that cannot be parsed becomes a bad line with its number
(python-can itself stops with an exception). ``tests/test_readers_trc.py`` checks both against
python-can's ``LogReader`` frame for frame. Times are python-can's: the offset in ms / 1000 plus
the start time (1.0 has none). ``channel`` is the TRC's bus number, as python-can reports it (1
when the format has none); an identifier of more than four hex digits is extended (python-can's
rule).
"""

from __future__ import annotations

import datetime
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import BinaryIO

import numpy as np
from jaxtyping import Bool, Int64

from ..frames import FD_LENGTH_TO_DLC, FrameTable
from . import text
from .base import ReadContext
from .text import HEX_LUT, SPACE_SEPARATORS, FixedLayouts, LineGroup, LineReader

__all__ = ["TrcHeader", "TrcRecord", "looks_like", "parse_header", "parse_record", "read_chunks"]

#: The versions with their own line layout; any other ``;$FILEVERSION`` is read as 1.0 (python-can's rule).
VERSIONS = ("1.0", "1.1", "1.3", "2.0", "2.1")
#: TRC record types that are CAN frames (2.x) and which of them are CAN FD
_V2_FRAME_TYPES = (b"DT", b"FD", b"FB", b"FE", b"BI", b"RR")
_V2_FD_TYPES = (b"FD", b"FB", b"FE", b"BI")
#: TRC record types that are not CAN frames (status, error counter, error frame, event; 1.x warnings)
_OTHER_TYPES = {"ST", "EC", "ER", "EV", "Warng", "Error"}
#: The TRC start time counts days from this epoch (the OLE automation date PCAN writes)
_OLE_EPOCH = datetime.datetime(1899, 12, 30, tzinfo=datetime.UTC)


def looks_like(head: bytes) -> bool:
    """A TRC trace starts with ``;$FILEVERSION=..`` (1.1 and later) or a ``;####`` banner (1.0)."""
    lines = text.first_lines(head, 1)
    return bool(lines) and lines[0].upper().startswith((b";$FILEVERSION", b";##########"))


@dataclass
class TrcHeader:
    """What a TRC header says: the version, the start time (Unix seconds, 0 without one) and, for 2.x,
    the column letters with their positions."""

    version: str = "1.0"
    start_time: float = 0.0
    columns: dict[str, int] = field(default_factory=dict)
    #: splits of a record line (python-can's): the last column of 2.x (the data) keeps its spaces
    max_split: int = -1

    @property
    def is_v2(self) -> bool:
        return self.version in ("2.0", "2.1")


def parse_header(lines: list[str]) -> TrcHeader:
    """The header from its ``;`` lines, key by key as python-can's ``TRCReader`` reads them (the text
    after the first ``=``, up to a second one); ValueError where a value is bad."""
    hdr = TrcHeader()
    for raw in lines:
        line = raw.strip()
        parts = line.split("=")
        if len(parts) < 2:
            continue
        if line.startswith(";$FILEVERSION"):
            hdr.version = parts[1] if parts[1] in VERSIONS[1:] else "1.0"
        elif line.startswith(";$STARTTIME"):
            hdr.start_time = (_OLE_EPOCH + datetime.timedelta(days=float(parts[1]))).timestamp()
        elif line.startswith(";$COLUMNS"):
            names = parts[1].split(",")
            hdr.columns = {name: names.index(name) for name in names}
            hdr.max_split = len(names) - 1
    if hdr.is_v2 and not hdr.columns:
        raise ValueError("the file has no column information (;$COLUMNS)")
    return hdr


@dataclass(frozen=True)
class TrcRecord:
    """One frame line's fields, as python-can's ``Message`` would hold them."""

    timestamp: float
    arbitration_id: int
    is_extended: bool
    channel: int
    dlc: int
    data: bytes
    is_remote: bool
    is_fd: bool
    is_rx: bool


def _len_to_dlc(length: int) -> int:
    """python-can's ``len2dlc``: the DLC code of a data length (15 beyond 64 bytes)."""
    if length <= 8:
        return length
    code = FD_LENGTH_TO_DLC[min(length, 64)]
    while code < 0:
        length += 1
        code = FD_LENGTH_TO_DLC[min(length, 64)]
    return int(code)


def _v1_record(cols: list[str], layout: tuple[int, int, int, int | None], start_time: float) -> TrcRecord | None:
    """Versions 1.0, 1.1 and 1.3: (direction, identifier, DLC, bus) columns; None for another record."""
    k_dir, k_id, k_dlc, k_bus = layout
    if k_dir >= 0 and cols[k_dir] not in ("Tx", "Rx"):
        return None
    ident = cols[k_id]
    if k_dir < 0 and ident == "FFFFFFFF":  # 1.0: the bus information line
        return None
    dlc = int(cols[k_dlc])
    first = k_dlc + 1
    remote = len(cols) > first and cols[first] == "RTR"
    data = b"" if remote else bytes(int(cols[first + i], 16) for i in range(dlc))
    return TrcRecord(
        timestamp=float(cols[1]) / 1000 + start_time,
        arbitration_id=int(ident, 16),
        is_extended=len(ident) > 4,
        channel=int(cols[k_bus]) if k_bus is not None else 1,
        dlc=dlc,
        data=data,
        is_remote=remote,
        is_fd=False,
        is_rx=cols[k_dir] == "Rx" if k_dir >= 0 else True,
    )


#: Version 1.x columns: (direction, identifier, DLC, bus); -1: no direction column
_V1_LAYOUTS: dict[str, tuple[int, int, int, int | None]] = {
    "1.0": (-1, 2, 3, None),
    "1.1": (2, 3, 4, None),
    "1.3": (3, 4, 6, 2),
}


def _v2_record(cols: list[str], hdr: TrcHeader) -> TrcRecord | None:
    """Versions 2.0 and 2.1: the columns ``;$COLUMNS`` names; None for a record that is not a frame."""
    c = hdr.columns
    kind = cols[c["T"]]
    if kind.encode() not in _V2_FRAME_TYPES:
        return None
    if "l" in c:
        dlc = _len_to_dlc(int(cols[c["l"]]))
    elif "L" in c:
        dlc = int(cols[c["L"]])
    else:
        raise ValueError("no length (l) or DLC (L) column")
    remote = kind == "RR"
    return TrcRecord(
        timestamp=float(cols[c["O"]]) / 1000 + hdr.start_time,
        arbitration_id=int(cols[c["I"]], 16),
        is_extended=len(cols[c["I"]]) > 4,
        channel=int(cols[c["B"]]) if "B" in c else 1,
        dlc=dlc,
        data=bytes.fromhex(cols[c["D"]]) if dlc and not remote else b"",
        is_remote=remote,
        is_fd=kind.encode() in _V2_FD_TYPES,
        is_rx=cols[c["d"]] == "Rx",
    )


def parse_record(line: str, hdr: TrcHeader) -> TrcRecord | None:
    """One record line as python-can reads it; None for a record that is not a CAN frame.

    Raises ValueError, IndexError or KeyError where python-can's parser would (a bad line).
    """
    cols = line.split(maxsplit=hdr.max_split)
    if hdr.is_v2:
        return _v2_record(cols, hdr)
    return _v1_record(cols, _V1_LAYOUTS[hdr.version], hdr.start_time)


def _is_other_record(line: str, hdr: TrcHeader) -> bool:
    """Whether a line that is no frame is a TRC record of another kind (not garbage)."""
    cols = line.split(maxsplit=hdr.max_split)
    try:
        if hdr.is_v2:
            kind = cols[hdr.columns["T"]]
        elif hdr.version == "1.0":  # the bus information line has the identifier FFFFFFFF
            return cols[2] == "FFFFFFFF"
        else:
            kind = cols[_V1_LAYOUTS[hdr.version][0]]
    except (IndexError, KeyError):
        return False
    return kind in _OTHER_TYPES


def _records_table(records: list[TrcRecord]) -> FrameTable:
    """Records as a FrameTable (an FD frame's ``dlc`` is already its code, as TRC 2.x writes it)."""
    n = len(records)
    width = 64 if any(len(r.data) > 8 for r in records) else 8
    data = np.zeros((n, width), np.uint8)
    for i, r in enumerate(records):
        data[i, : len(r.data)] = np.frombuffer(r.data, np.uint8)
    return FrameTable(
        timestamp=np.array([r.timestamp for r in records], np.float64),
        arbitration_id=np.array([r.arbitration_id for r in records], np.uint32),
        is_extended=np.array([r.is_extended for r in records], bool),
        dlc=np.array([r.dlc for r in records], np.uint8),
        length=np.array([len(r.data) for r in records], np.uint8),
        data=data,
        channel=np.array([r.channel for r in records], np.int16),
        is_error=np.zeros(n, bool),
        is_remote=np.array([r.is_remote for r in records], bool),
        is_fd=np.array([r.is_fd for r in records], bool),
        is_rx=np.array([r.is_rx for r in records], bool),
    )


def _impossible(r: TrcRecord) -> str | None:
    """Why a parsed record cannot be a CAN frame (None when it can)."""
    if not 0 <= r.dlc <= 15 or len(r.data) > 64:
        return f"impossible frame (DLC {r.dlc}, {len(r.data)} data bytes)"
    if r.arbitration_id > 0x1FFFFFFF or r.arbitration_id < 0:
        return f"impossible identifier 0x{r.arbitration_id:X}"
    if not -32768 <= r.channel <= 32767:
        return f"impossible bus number {r.channel}"
    return None


def _parse_lines(
    lines: list[tuple[int, str]], hdr: TrcHeader, ctx: ReadContext
) -> tuple[FrameTable, Int64[np.ndarray, " n"]]:
    """Lines through :func:`parse_record`, one at a time; comments and other records counted as skipped."""
    records: list[TrcRecord] = []
    locs: list[int] = []
    for n, raw in lines:
        line = raw.strip()
        if not line or line.startswith(";"):
            ctx.report.skipped += 1
            continue
        try:
            rec = parse_record(line, hdr)
        except (ValueError, IndexError, KeyError, OverflowError) as exc:
            ctx.bad(f"line {n}", f"not a TRC frame line ({type(exc).__name__}: {exc})")
            continue
        if rec is None:
            if _is_other_record(line, hdr):
                ctx.report.skipped += 1
            else:
                ctx.bad(f"line {n}", f"not a TRC record (unknown type in {line[:40]!r})")
            continue
        why = _impossible(rec)
        if why is not None:
            ctx.bad(f"line {n}", why)
            continue
        records.append(rec)
        locs.append(n)
    if not records:
        return FrameTable.empty(), np.zeros(0, np.int64)
    return _records_table(records), np.array(locs, dtype=np.int64)


def _parse_group(g: LineGroup, hdr: TrcHeader) -> tuple[FrameTable, Bool[np.ndarray, " m"]] | None:
    """TRC 2.x classic data frames (``DT``) of one fixed layout, read column by column as python-can's
    ``_parse_msg_v2_x`` reads them; the mask of lines read. None when the layout is another."""
    cols = hdr.columns
    first_data = hdr.max_split
    if cols.get("D") != first_data or "L" not in cols or g.fields < first_data or max(cols.values()) > first_data:
        return None
    k_t, k_o, k_i, k_d, k_l = cols["T"], cols["O"], cols["I"], cols["d"], cols["L"]
    if g.width(k_t) != 2 or not 1 <= g.width(k_i) <= 8 or g.width(k_l) > 2:
        return None
    m = g.rows.size
    ok = (g.column(k_t, 0) == ord("D")) & (g.column(k_t, 1) == ord("T")) & (g.col(0) != ord(";"))
    t_ms, ok_t = text.decimal_columns(g.field(k_o))
    ident, ok_i = text.hex_columns(g.field(k_i))
    ok &= ok_t & ok_i & (ident <= 0x1FFFFFFF)
    is_rx = (g.column(k_d, 0) == ord("R")) & (g.column(k_d, 1) == ord("x")) if g.width(k_d) == 2 else np.zeros(m, bool)
    if "B" in cols:
        bus, ok_b = text.decimal_columns(g.field(cols["B"]), integer=True)
        ok &= ok_b & (bus <= 32767)
        channel = np.where(ok, bus, 0).astype(np.int16)
    else:
        channel = np.ones(m, np.int16)
    dlc, ok_l = text.decimal_columns(g.field(k_l), integer=True)
    ok &= ok_l & (dlc <= 15)
    n_tokens = g.fields - first_data
    if n_tokens > 8:
        return None
    # python-can takes the rest of the line for a DLC > 0 and no data for a DLC of 0
    n_data = np.where(dlc > 0, n_tokens, 0)
    data = np.zeros((m, 8), np.uint8)
    for j in range(n_tokens):
        if g.width(first_data + j) != 2:
            return None
        hi, lo = HEX_LUT[g.column(first_data + j, 0)], HEX_LUT[g.column(first_data + j, 1)]
        wanted = n_data > j
        ok &= ~wanted | ((hi != 255) & (lo != 255))
        data[:, j] = np.where(wanted, (hi << 4) | lo, 0)
    rows = np.flatnonzero(ok)
    table = FrameTable.data_frames(
        timestamp=t_ms[rows] / 1000.0 + hdr.start_time,
        arbitration_id=ident[rows].astype(np.uint32),
        is_extended=np.full(rows.size, g.width(k_i) > 4),  # python-can's rule
        dlc=dlc[rows].astype(np.uint8),
        length=n_data[rows].astype(np.uint8),
        data=data[rows],
        channel=channel[rows],
        is_rx=is_rx[rows],
    )
    return table, ok


def _type_code(kind: bytes) -> int:
    """A two-letter record type as one number (first letter high)."""
    return (kind[0] << 8) | kind[1]


class _V2Lines:
    """TRC 2.x frame lines with numpy, token by token, field by field as python-can's ``_parse_msg_v2_x``
    reads them: the record type (:meth:`_kind`), time, identifier, direction and bus (:meth:`_fields`),
    the length or DLC column (:meth:`_length`), the data (:meth:`_data`). ``handled`` marks the lines
    read here: plain frame records that parse completely; every other line goes to :func:`parse_record`.
    """

    def __init__(self, buf: np.ndarray, line_no: Int64[np.ndarray, " n"], hdr: TrcHeader) -> None:
        self.buf, self.line_no, self.hdr = buf, line_no, hdr
        self.starts, self.ends = text.line_bounds(buf)
        n = self.starts.size
        self.n_cols = hdr.max_split + 1
        cols = hdr.columns
        self.tok = text.Tokens(buf, self.starts, self.n_cols + 64)
        self.handled = np.zeros(n, bool)
        usable = "D" in cols and cols["D"] == self.n_cols - 1 and self.tok.width >= self.n_cols - 1 and n > 0
        if usable and ("l" in cols or "L" in cols):
            self._kind()
            self._fields()
            self._length()
            self._data()
            self.handled = self.ok

    def _kind(self) -> None:
        """Frame records (DT, FD, FB, FE, BI, RR) with all their columns; not a ``;`` comment."""
        buf, tok = self.buf, self.tok
        s_t, e_t = tok.at(self.hdr.columns["T"])
        two = e_t - s_t == 2
        kind = (text.byte_at(buf, s_t).astype(np.uint16) << 8) | text.byte_at(buf, s_t + 1)
        self.is_fd = two & np.isin(kind, [_type_code(t) for t in _V2_FD_TYPES])
        self.is_remote = two & (kind == _type_code(b"RR"))
        is_frame = two & np.isin(kind, [_type_code(t) for t in _V2_FRAME_TYPES])
        self.ok = is_frame & (tok.count >= self.n_cols - 1) & (text.byte_at(buf, self.starts) != ord(";"))

    def _number(self, column: str) -> tuple[np.ndarray, np.ndarray]:
        """A decimal column of the lines still ok (and whether it parsed)."""
        s, e = self.tok.at(self.hdr.columns[column])
        return text.parse_decimal(self.buf, np.maximum(s, 0), np.maximum(e, 0), where=self.ok)

    def _fields(self) -> None:
        """Time offset (ms), identifier (more than four digits: extended, python-can's rule), Rx/Tx, bus."""
        buf, tok, cols = self.buf, self.tok, self.hdr.columns
        self.t_ms, t_ok = self._number("O")
        self.ok &= t_ok
        s_i, e_i = tok.at(cols["I"])
        self.ident, id_ok = text.parse_hex(buf, np.maximum(s_i, 0), np.maximum(e_i, 0), 8)
        self.ok &= id_ok & (self.ident <= 0x1FFFFFFF)
        self.extended = (e_i - s_i) > 4
        s_d, e_d = tok.at(cols["d"])
        self.is_rx = (e_d - s_d == 2) & (text.byte_at(buf, s_d) == ord("R")) & (text.byte_at(buf, s_d + 1) == ord("x"))
        if "B" in cols:
            bus, b_ok = self._number("B")
            self.ok &= b_ok & (bus == np.floor(bus)) & (bus >= 0) & (bus <= 32767)
            self.channel = np.where(self.ok, bus, 0).astype(np.int64)
        else:
            self.channel = np.ones(self.starts.size, np.int64)

    def _length(self) -> None:
        """The DLC code: from the data length ``l`` (an FD length) or the ``L`` column itself."""
        if "l" in self.hdr.columns:
            length, l_ok = self._number("l")
            self.ok &= l_ok & (length == np.floor(length)) & (length >= 0) & (length <= 64)
            self.dlc = FD_LENGTH_TO_DLC[np.clip(np.where(self.ok, length, 0).astype(np.int64), 0, 64)]
            self.ok &= self.dlc >= 0
        else:
            dlc, l_ok = self._number("L")
            self.ok &= l_ok & (dlc == np.floor(dlc)) & (dlc >= 0) & (dlc <= 15)
            self.dlc = np.where(self.ok, dlc, 0).astype(np.int64)

    def _data(self) -> None:
        """python-can takes ``bytes.fromhex`` of the rest of the line when the DLC is > 0 and not remote."""
        tok, dlc, first_data = self.tok, self.dlc, self.n_cols - 1
        count = tok.count
        self.n_data = n_data = np.where((dlc > 0) & ~self.is_remote, np.maximum(count - first_data, 0), 0)
        self.ok &= np.where(self.is_fd, n_data <= 64, n_data <= 8) & (count <= tok.width)
        width = 64 if bool((self.is_fd & self.ok).any()) else 8
        data, valid = text.token_bytes(self.buf, tok.start, tok.end, first_data, width)
        need = np.arange(width)[None, :] < n_data[:, None]
        self.ok &= ~(need & ~valid).any(axis=1)
        # python-can keeps no data for a DLC of 0 but takes an empty rest for a DLC > 0 (no bytes)
        self.ok &= (dlc == 0) | self.is_remote | (n_data > 0) | (count == first_data)
        self.data = np.where(need, data, 0).astype(np.uint8)

    def table(self) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        """The frames of the handled lines and their line numbers."""
        rows = np.flatnonzero(self.handled)
        if rows.size == 0:
            return FrameTable.empty(), np.zeros(0, np.int64)
        table = FrameTable(
            timestamp=self.t_ms[rows] / 1000.0 + self.hdr.start_time,
            arbitration_id=self.ident[rows].astype(np.uint32),
            is_extended=self.extended[rows],
            dlc=self.dlc[rows].astype(np.uint8),
            length=self.n_data[rows].astype(np.uint8),
            data=np.ascontiguousarray(self.data[rows]),
            channel=self.channel[rows].astype(np.int16),
            is_error=np.zeros(rows.size, bool),
            is_remote=self.is_remote[rows],
            is_fd=self.is_fd[rows],
            is_rx=self.is_rx[rows],
        )
        return table, self.line_no[rows]

    def other_lines(self) -> list[tuple[int, str]]:
        """The lines not read here, with their numbers, for :func:`parse_record`."""
        return [
            (int(self.line_no[i]), bytes(self.buf[self.starts[i] : self.ends[i]]).decode("latin-1"))
            for i in np.flatnonzero(~self.handled)
        ]


class _TrcReader(LineReader):
    """A TRC trace after its header: 2.x frame lines with numpy (fixed layouts first, then token by
    token), every other line through :func:`parse_record`."""

    def __init__(self, ctx: ReadContext, hdr: TrcHeader, lines_before: int) -> None:
        super().__init__(ctx)
        self.hdr = hdr
        self.lines_before = lines_before
        self.separators = SPACE_SEPARATORS if hdr.is_v2 else None

    def parse_group(self, group: LineGroup) -> tuple[FrameTable, Bool[np.ndarray, " m"]] | None:
        return _parse_group(group, self.hdr)

    def parse_rest(
        self, buf: np.ndarray, line_no: Int64[np.ndarray, " n"]
    ) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        starts, ends = text.line_bounds(buf)
        lines = [(int(line_no[i]), bytes(buf[starts[i] : ends[i]]).decode("latin-1")) for i in range(starts.size)]
        return _parse_lines(lines, self.hdr, self.ctx)

    def finish(self, fl: FixedLayouts) -> tuple[FrameTable, Int64[np.ndarray, " k"]]:
        """A block after its fixed layouts: other 2.x frame lines token by token, the rest line by
        line, all in line order."""
        if not self.hdr.is_v2:
            return super().finish(fl)
        rest = ~fl.handled
        buf = fl.buf[np.repeat(rest, np.diff(np.append(fl.starts, fl.buf.size)))] if fl.handled.any() else fl.buf
        lines = _V2Lines(buf, fl.line_no[rest], self.hdr)
        return text.join_by_line([*fl.parts, lines.table(), _parse_lines(lines.other_lines(), self.hdr, self.ctx)])


def _read_header(stream: BinaryIO, ctx: ReadContext) -> tuple[TrcHeader, str, int]:
    """The header: its ``;`` lines, then the first record (returned with its line number)."""
    head: list[bytes] = []
    while True:
        raw = stream.readline()
        if not raw:
            break
        head.append(raw)
        if not raw.strip().startswith(b";"):
            break
    ctx.bytes_read += sum(len(h) for h in head)
    lines = [h.decode("latin-1") for h in head]
    has_record = bool(lines) and not lines[-1].strip().startswith(";")
    try:
        hdr = parse_header(lines[:-1] if has_record else lines)
    except ValueError as exc:
        raise ctx.error(f"line {len(head)}", f"bad TRC header ({exc})", "") from None
    ctx.report.skipped += len(head) - has_record
    return hdr, lines[-1] if has_record else "", len(head)


def read_chunks(stream: BinaryIO, ctx: ReadContext) -> Iterator[tuple[FrameTable, Int64[np.ndarray, " n"]]]:
    """Frame tables (and line numbers) of a TRC trace."""
    hdr, first, n_head = _read_header(stream, ctx)
    if first:
        yield _parse_lines([(n_head, first)], hdr, ctx)
    yield from _TrcReader(ctx, hdr, n_head).chunks(stream)
