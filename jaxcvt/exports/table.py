"""Decoded signal tables (CSV or Parquet, plain or gzip) read into the decoder's :class:`DecodedLog`.

A table has one time column (``time``, ``timestamp``, ``timestamps`` or ``t``, any case, with an
optional unit such as ``time [s]``; seconds, or ISO 8601 text with or without a zone, read as UTC
when it has none) and signal columns named as :mod:`jaxcvt.exports.names` describes, or through a
mapping file (:func:`load_column_map`). Each recognised column becomes a
:class:`~jaxcvt.can.decode.SignalSeries` of its SPN at the table's times, in the decoder's units
(SI, with percent and degrees kept), so preprocessing, the estimate and the mode classifier read
a table exactly as they read a decoded CAN log. Empty cells are NaN (not available). A column
jaxcvt does not know is ignored and listed in the report; a known column that cannot be used (text
in a numeric column, a unit that does not convert) is an error naming the column.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
import re
import shutil
import tempfile
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from jaxcvt import units
from jaxcvt.can.dbc import DecodePlan
from jaxcvt.can.decode import (
    ENGINE_PGNS,
    TRANSMISSION_PGNS,
    DecodedLog,
    DecodeStats,
    NanCounts,
    SignalSeries,
    decode_log,
)
from jaxcvt.can.j1939 import (
    SPN_ACTUAL_ENGINE_PERCENT_TORQUE,
    SPN_ACTUAL_ENGINE_PERCENT_TORQUE_FRACTION,
    SPN_COMPASS_BEARING,
    SPN_ENGINE_FUEL_RATE,
    SPN_ENGINE_SPEED,
    SPN_LATITUDE,
    SPN_LONGITUDE,
    SPN_NAVIGATION_BASED_VEHICLE_SPEED,
    SPN_WHEEL_BASED_VEHICLE_SPEED,
)
from jaxcvt.can.readers import FORMAT_NAMES, detect_format
from jaxcvt.config import Can
from jaxcvt.errors import ConfigError, LogFormatError
from jaxcvt.exports.names import (
    CHANNELS,
    GNSS_BARE,
    GNSS_MESSAGES,
    GNSS_VALID,
    SignalDef,
    decoded_unit,
    known_message,
    lookup_signal,
    norm,
    signal_by_spn,
)

__all__ = [
    "TABLE_FORMAT",
    "TABLE_SIGNATURE",
    "TABLE_SUFFIXES",
    "TIME_NAMES",
    "ColumnMap",
    "ColumnUse",
    "DecodedTable",
    "is_table",
    "load_column_map",
    "read_table",
    "sniff_table",
    "split_unit",
]

#: Names of the time column (compared lower case, letters and digits only, unit removed).
TIME_NAMES = ("time", "times", "timestamp", "timestamps", "t", "timeutc", "timestamputc", "datetime")
#: The ``fmt`` (CLI ``--format``) that names a decoded table.
TABLE_FORMAT = "table"
#: What content detection looks for in a decoded table, for the error that lists what was tried.
TABLE_SIGNATURE = "decoded table (a header with a time column and a signal column; CSV, TSV or Parquet)"
#: Suffixes of table files (each also ``.gz``); a ``.csv`` is a table only when its header says so.
TABLE_SUFFIXES = (".parquet", ".pq", ".csv", ".tsv", ".txt")
#: Source address given to navigation (GNSS) quantities when ``[can] vehicle_source`` is -1 (0x1C, navigation).
NAVIGATION_SA = 28
_NAV_SPNS = frozenset({SPN_NAVIGATION_BASED_VEHICLE_SPEED, SPN_COMPASS_BEARING, SPN_LATITUDE, SPN_LONGITUDE})
_NA_TEXT = frozenset({"", "nan", "na", "n/a", "null", "none", "-", "--"})
_TRUE_TEXT = frozenset({"true", "on", "yes", "engaged", "4wd", "1"})
_FALSE_TEXT = frozenset({"false", "off", "no", "disengaged", "notengaged", "2wd", "0"})
_UNIT_RE = re.compile(r"^(.*?)\s*(?:\[([^\]]*)\]|\(([^)]*)\))\s*$")
_SPN_RE = re.compile(r"^spn[\s_.\-]*(\d+)$", re.IGNORECASE)
_HEAD_BYTES = 65536

# Units a column may be given in, per decoded unit, and the name jaxcvt.units converts from.
_UNIT_NAMES: dict[str, dict[str, str]] = {
    "rad/s": {"rpm": "rpm", "1/min": "rpm", "min-1": "rpm", "u/min": "rpm", "rad/s": "rad/s"},
    "m/s": {"km/h": "km/h", "kmh": "km/h", "kph": "km/h", "m/s": "m/s", "mps": "m/s", "knot": "knot", "kn": "knot"},
    "m3/s": {"l/h": "l/h", "lph": "l/h", "lh": "l/h", "m3/s": "m3/s", "m^3/s": "m3/s"},
    "K": {"degc": "degC", "°c": "degC", "c": "degC", "deg c": "degC", "k": "K"},
    "%": {"%": "%", "percent": "%", "pct": "%"},
    "deg": {"deg": "deg", "°": "deg", "degree": "deg", "degrees": "deg", "rad": "rad"},
    "N m": {"nm": "N m", "n m": "N m", "n·m": "N m", "n.m": "N m"},
    "": {"": "", "-": ""},
}


def split_unit(header: str) -> tuple[str, str | None]:
    """``'CAN1.EEC1.EngineSpeed [rpm]'`` -> (``'CAN1.EEC1.EngineSpeed'``, ``'rpm'``); no unit: None."""
    m = _UNIT_RE.match(header.strip())
    if m is None:
        return header.strip(), None
    return m.group(1).strip(), (m.group(2) if m.group(2) is not None else m.group(3)).strip()


def _is_time_name(header: str) -> bool:
    # "time_s" and "timestamp_s" normalise to "times" / "timestamps"
    return norm(split_unit(header)[0]) in TIME_NAMES


# --------------------------------------------------------------------------- mapping file


@dataclass(frozen=True)
class ColumnMap:
    """A user's mapping (``--columns map.toml``): column -> SPN (and unit), or ignored; the time column.

    File form::

        time = "Zeitstempel"                          # optional: the time column's name
        [columns]
        "Motordrehzahl" = { spn = 190, unit = "rpm" }
        "GPS speed" = { channel = "V_nav", unit = "km/h" }
        "Pflug unten" = { ignore = true }

    ``channel`` is one of :data:`jaxcvt.exports.names.CHANNELS` (prep's channel names and the
    navigation quantities); ``unit`` defaults to the SPN's J1939 unit.
    """

    source: str
    columns: Mapping[str, tuple[int | None, str | None]]  # column -> (spn or None = ignore, unit)
    time: str | None = None


def load_column_map(path: str | Path) -> ColumnMap:
    """Read a mapping file (TOML); errors name the file and the key."""
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{p}: column mapping file not found (--columns)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read the column mapping file (--columns): {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML (--columns): {exc}") from None
    unknown = set(raw) - {"time", "columns"}
    if unknown:
        raise ConfigError(f"{p}: unknown top-level key(s) {sorted(unknown)}; expected 'time' and [columns]")
    time = raw.get("time")
    if time is not None and not isinstance(time, str):
        raise ConfigError(f"{p}: 'time' must be the name of the time column (a string)")
    cols: dict[str, tuple[int | None, str | None]] = {}
    table = raw.get("columns", {})
    if not isinstance(table, dict):
        raise ConfigError(f'{p}: [columns] must be a table of column = {{ spn = N, unit = "..." }}')
    for col, spec in table.items():
        where = f"{p}: columns.{col!r}"
        if not isinstance(spec, dict):
            raise ConfigError(f'{where}: expected {{ spn = N }}, {{ channel = "NAME" }} or {{ ignore = true }}')
        extra = set(spec) - {"spn", "channel", "unit", "ignore"}
        if extra:
            raise ConfigError(f"{where}: unknown key(s) {sorted(extra)}; use spn, channel, unit or ignore")
        if spec.get("ignore") is True:
            cols[col] = (None, None)
            continue
        if ("spn" in spec) == ("channel" in spec):
            raise ConfigError(f'{where}: give exactly one of spn = N or channel = "NAME"')
        if "spn" in spec:
            spn = spec["spn"]
            if not isinstance(spn, int) or signal_by_spn(spn) is None:
                raise ConfigError(
                    f"{where}: spn = {spn!r} is not an SPN jaxcvt reads; known: "
                    f"{sorted({*CHANNELS.values()})} (see docs/formats.md, 'Decoded tables as input')"
                )
        else:
            ch = spec["channel"]
            if ch not in CHANNELS:
                raise ConfigError(f"{where}: channel = {ch!r} is unknown; choose one of {sorted(CHANNELS)}")
            spn = CHANNELS[ch]
        unit = spec.get("unit")
        if unit is not None and not isinstance(unit, str):
            raise ConfigError(f'{where}: unit must be a string such as "km/h"')
        cols[col] = (spn, unit)
    return ColumnMap(str(p), cols, time)


# --------------------------------------------------------------------------- sniffing


def sniff_table(head: bytes) -> bool:
    """Whether the first bytes of a (decompressed) text file are a decoded table's header.

    A header line with a time column (:data:`TIME_NAMES`) and at least one column naming a signal
    jaxcvt reads, that is not python-can's CSV (``timestamp,arbitration_id,...``) or the J1939 logger
    CSV (``,time,pgn,...``). A table with vendor names only is read when named directly (with
    ``--columns``), not found by a folder scan.
    """
    text = head.decode("utf-8", errors="replace").lstrip("\ufeff")
    line = next((ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")), "")
    return _signal_header([f.strip().strip('"').strip("'") for f in re.split(r"[,;\t]", line)])


def _signal_header(fields: list[str]) -> bool:
    """A time column and at least one signal jaxcvt reads, and not a CAN log's CSV header.

    A wheel-force sidecar (``time,F_x_FL,...``) or a simulator's truth file has a time column but
    no signal column: no decoded table.
    """
    names = {norm(split_unit(f)[0]) for f in fields}
    if "arbitrationid" in names or ("pgn" in names and "data" in names):
        return False
    if len(fields) < 2 or not any(_is_time_name(f) for f in fields):
        return False
    # a bare "heading" or "lat" alone (a simulator's truth file has one) does not make a signal table
    return any(
        (r[0] is not None and not r[2].startswith("GNSS signal")) or bool(r[3])
        for r in (_resolve(f, None) for f in fields if not _is_time_name(f))
    )


def _strip_gz(p: Path) -> tuple[str, bool]:
    name = p.name.lower()
    return (name[:-3], True) if name.endswith(".gz") else (name, False)


def _head(p: Path) -> bytes:
    gz = _strip_gz(p)[1]
    try:
        if gz:
            with gzip.open(p, "rb") as f:
                return f.read(_HEAD_BYTES)
        with open(p, "rb") as f:
            return f.read(_HEAD_BYTES)
    except (OSError, EOFError):
        return b""


def _has_time_column(path: str | Path) -> bool:
    """A text file whose header has a time column (a vendor table read through a mapping file)."""
    p = Path(path)
    if Path(_strip_gz(p)[0]).suffix in (".parquet", ".pq"):
        return True
    text = _head(p).decode("utf-8", errors="replace").lstrip("\ufeff")
    line = next((ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")), "")
    fields = [f.strip().strip('"') for f in re.split(r"[,;\t]", line)]
    names = {norm(split_unit(f)[0]) for f in fields}
    if "arbitrationid" in names or ("pgn" in names and "data" in names):  # a CAN log's CSV
        return False
    return any(_is_time_name(f) for f in fields)


def is_table(path: str | Path) -> bool:
    """A Parquet or text file whose columns are a decoded table's (:func:`sniff_table`; a gzip Parquet always)."""
    p = Path(path)
    name, gz = _strip_gz(p)
    suffix = Path(name).suffix
    if suffix in (".parquet", ".pq"):
        if gz or not p.is_file():
            return True  # named directly; a gzip Parquet has no cheap schema to look at
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            schema = pq.read_schema(p)
        except (OSError, pa.ArrowException):
            return True  # unreadable: read_table says why
        index = json.loads((schema.metadata or {}).get(b"pandas", b"{}") or b"{}").get("index_columns", [])
        return _signal_header([*schema.names, *(c for c in index if isinstance(c, str))])
    if suffix not in TABLE_SUFFIXES or not p.is_file():
        return False
    return sniff_table(_head(p))


# --------------------------------------------------------------------------- the result


@dataclass(frozen=True)
class ColumnUse:
    """How one column was read."""

    column: str
    spn: int
    unit: str  # the unit the values were given in
    how: str  # the naming form that matched: "bus.message.signal", "SPN", "mapping", ...
    values: int = 0  # finite cells


@dataclass
class TableReport:
    """What reading a table found (for ``summary()`` and the Parquet metadata)."""

    rows: int = 0
    time_column: str = ""
    time_note: str = ""
    rate_hz: float = math.nan
    used: list[ColumnUse] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)  # unknown columns
    duplicates: list[str] = field(default_factory=list)  # a second column for an SPN already read
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["used"] = [dataclasses.asdict(u) for u in self.used]
        return d


class DecodedTable(DecodedLog):
    """A decoded table as the decoder's :class:`DecodedLog`: ``series[(spn, sa)]`` plus the table's own facts.

    Extra attributes: ``path``, ``times`` (every row's time, s), ``labels`` (the ``labels`` column as
    text, or None), ``table`` (:class:`TableReport`: columns used and ignored, rate).
    """

    def __init__(
        self,
        path: Path,
        series: dict[tuple[int, int], SignalSeries],
        stats: DecodeStats,
        can_config: Any,
        times: np.ndarray,
        table: TableReport,
        labels: np.ndarray | None,
    ) -> None:
        plan = DecodePlan(source=f"decoded table {path.name}", messages=())
        super().__init__(series, stats, plan, can_config)
        self.path = path
        self.times = times
        self.table = table
        self.labels = labels

    @property
    def rate_hz(self) -> float:
        """The table's row rate (1 / median interval between rows), Hz."""
        return self.table.rate_hz

    def signal_rate_hz(self, spn: int) -> float:
        """The rate of one signal's finite samples (1 / median interval), Hz; NaN when it has fewer than two."""
        s = self.get(spn, -1)
        if s is None:
            return math.nan
        t = s.time[np.isfinite(s.value)]
        if t.size < 2:
            return math.nan
        dt = float(np.median(np.diff(t)))
        return 1.0 / dt if dt > 0 else math.nan

    def summary(self, gap_max: float = 1.0) -> str:
        tr = self.table
        span = float(self.times[-1] - self.times[0]) if self.times.size else 0.0
        lines = [
            f"table: {self.path}: {tr.rows} rows over {span:.1f} s ({tr.rate_hz:.3g} Hz); time column "
            f"{tr.time_column!r}{' (' + tr.time_note + ')' if tr.time_note else ''}"
        ]
        for u in tr.used:
            what = "validity flag of SPN" if u.how == "GNSS validity" else "SPN"
            lines.append(f"table:   {u.column!r} -> {what} {u.spn} ({u.how}, {u.unit or 'no unit'}): {u.values} values")
        if tr.duplicates:
            lines.append("table: not used (a column for that SPN came first): " + "; ".join(tr.duplicates))
        if tr.ignored:
            lines.append(f"table: ignored ({len(tr.ignored)} unknown column(s)): " + ", ".join(tr.ignored))
        lines.extend(f"table: {n}" for n in tr.notes)
        for spn in (
            SPN_ENGINE_SPEED,
            SPN_ACTUAL_ENGINE_PERCENT_TORQUE,
            SPN_WHEEL_BASED_VEHICLE_SPEED,
            SPN_ENGINE_FUEL_RATE,
        ):
            if self.get(spn, -1) is not None:
                n, longest = self.gaps(spn, -1, gap_max)
                lines.append(f"table: gaps SPN {spn}: {n} longer than {gap_max:g} s (longest interval {longest:.3f} s)")
        return "\n".join(lines)


# --------------------------------------------------------------------------- reading


def _index_as_column(df: pd.DataFrame) -> pd.DataFrame:
    """A named index (pandas' ``to_parquet`` keeps asammdf's ``timestamps`` index) becomes a column."""
    if not isinstance(df.index, pd.RangeIndex) and any(n is not None for n in df.index.names):
        return df.reset_index()
    return df


def _read_frame(p: Path) -> pd.DataFrame:
    """The raw table: Parquet (plain or gzip) or delimited text (``,`` ``;`` or tab, decimal ``.`` or ``,``)."""
    name, gz = _strip_gz(p)
    if not p.is_file():
        raise LogFormatError(f"{p}: no such file")
    if p.stat().st_size == 0:
        raise LogFormatError(f"{p}: the file is empty (0 bytes)")
    if gz:
        with open(p, "rb") as f:
            if f.read(2) != b"\x1f\x8b":
                raise LogFormatError(f"{p}: the name ends in .gz but the file is not gzip-compressed; rename it")
    if Path(name).suffix in (".parquet", ".pq"):
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            if gz:  # Parquet needs random access: unpack to a temporary file, in blocks
                with tempfile.NamedTemporaryFile(suffix=".parquet") as tmp, gzip.open(p, "rb") as src:
                    shutil.copyfileobj(src, tmp, 1 << 20)
                    tmp.flush()
                    return _index_as_column(pq.read_table(tmp.name).to_pandas())
            return _index_as_column(pq.read_table(p).to_pandas())
        except (OSError, EOFError, pa.ArrowException) as exc:
            raise LogFormatError(f"{p}: not a readable Parquet file: {exc}") from None
    opener = gzip.open if gz else open
    try:
        with opener(p, "rb") as f:
            head = f.read(_HEAD_BYTES)
    except (OSError, EOFError) as exc:
        raise LogFormatError(f"{p}: cannot read the file: {exc}") from None
    text = head.decode("utf-8", errors="replace").lstrip("\ufeff")
    first = next((ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")), "")
    sep = max((",", ";", "\t"), key=first.count)
    try:
        return pd.read_csv(
            p,
            sep=sep,
            dtype=str,
            keep_default_na=False,
            comment=None,
            compression="gzip" if gz else None,
            encoding="utf-8-sig",
            skip_blank_lines=True,
        )
    except (OSError, EOFError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise LogFormatError(f"{p}: not a readable {'gzip ' if gz else ''}CSV table: {exc}") from None


def _numbers(values: pd.Series, column: str, p: Path, *, state: bool, comma_decimal: bool) -> np.ndarray:
    """A column as float64: numbers, empty = NaN; state columns also take true/false/on/off. Text is an error."""
    if values.dtype.kind in "fiub":
        return values.to_numpy(dtype=np.float64)
    if values.dtype.kind == "M":
        raise LogFormatError(f"{p}: column {column!r} holds date-times, not numbers; is it a second time column?")
    text = values.astype(str).str.strip()
    low = text.str.lower()
    na = low.isin(_NA_TEXT)
    src = text.str.replace(",", ".", regex=False) if comma_decimal else text
    out = pd.to_numeric(src.where(~na, None), errors="coerce").to_numpy(dtype=np.float64)
    bad = np.isnan(out) & ~na.to_numpy()
    if state and bad.any():
        words = low.str.replace(r"[^a-z0-9]", "", regex=True)
        out = np.where(bad & words.isin(_TRUE_TEXT).to_numpy(), 1.0, out)
        out = np.where(bad & words.isin(_FALSE_TEXT).to_numpy(), 0.0, out)
        bad = np.isnan(out) & ~na.to_numpy()
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise LogFormatError(
            f"{p}: column {column!r}, data row {i + 1}: {text.iloc[i]!r} is not a number "
            f"({int(bad.sum())} such cells); fix the export, or ignore the column in a --columns mapping "
            f"({{ ignore = true }})"
        )
    return out


def _times(col: pd.Series, column: str, p: Path, rep: TableReport, comma_decimal: bool = False) -> np.ndarray:
    """Seconds from numbers or ISO 8601 text (UTC where no zone is given); errors name the first bad row."""
    if col.dtype.kind == "M":
        ts = pd.to_datetime(col)
        if ts.dt.tz is None:
            ts = ts.dt.tz_localize("UTC")
            rep.time_note = "date-times without a zone, read as UTC"
        return _epoch_seconds(ts)
    if col.dtype.kind in "fiu":
        return col.to_numpy(dtype=np.float64)
    text = col.astype(str).str.strip()
    num = pd.to_numeric(text.str.replace(",", ".", regex=False) if comma_decimal else text, errors="coerce")
    if num.notna().all():
        return num.to_numpy(dtype=np.float64)
    try:
        ts = pd.to_datetime(text, format="ISO8601", utc=False)
    except (ValueError, TypeError):
        ts = None
    if ts is None or ts.isna().any():
        bad = int(np.flatnonzero(num.isna().to_numpy())[0]) if ts is None else int(np.flatnonzero(ts.isna())[0])
        raise LogFormatError(
            f"{p}: time column {column!r}, data row {bad + 1}: {text.iloc[bad]!r} is neither seconds nor an "
            "ISO 8601 date-time (e.g. 2024-05-02T10:15:30.25Z)"
        )
    if isinstance(ts.dtype, pd.DatetimeTZDtype):
        ts = ts.dt.tz_convert("UTC")
    else:
        zoned = text.str.contains(r"(?:Z|[+-]\d\d:?\d\d)$", regex=True)
        if zoned.any():
            raise LogFormatError(f"{p}: time column {column!r} mixes date-times with and without a zone")
        ts = ts.dt.tz_localize("UTC")
        rep.time_note = "ISO 8601 without a zone, read as UTC"
    return _epoch_seconds(ts)


def _epoch_seconds(ts: pd.Series) -> np.ndarray:
    """UTC date-times -> seconds since 1970 (whatever the datetime unit pandas chose)."""
    return ((ts - pd.Timestamp(0, tz="UTC")) / pd.Timedelta(seconds=1)).to_numpy(dtype=np.float64)


def _source_address(sig: SignalDef, can: Any) -> int:
    """Where the decoder would look for this signal by default (``[can]``), so prep finds it there."""
    if sig.pgn in ENGINE_PGNS:
        return can.engine_source if can.engine_source >= 0 else 0
    if sig.pgn in TRANSMISSION_PGNS:
        return can.transmission_source if can.transmission_source >= 0 else 3
    if can.vehicle_source >= 0:
        return can.vehicle_source
    return NAVIGATION_SA if sig.spn in _NAV_SPNS else 0


def _resolve(header: str, colmap: ColumnMap | None) -> tuple[int | None, str | None, str, tuple[int, ...]]:
    """(SPN or None, unit or None, naming form, SPNs this column validates) of one column."""
    name, unit = split_unit(header)
    if colmap is not None and (header in colmap.columns or name in colmap.columns):
        spn, map_unit = colmap.columns.get(header, colmap.columns.get(name, (None, None)))
        return spn, unit or map_unit, "mapping", ()
    m = _SPN_RE.match(name)
    if m:
        spn = int(m.group(1))
        return (spn if signal_by_spn(spn) is not None else None), unit, "SPN", ()
    parts = [x for x in name.split(".") if x]
    if not parts:
        return None, unit, "", ()
    signal = parts[-1]
    message = parts[-2] if len(parts) >= 2 else None
    form = "bus.message.signal" if len(parts) >= 3 else ("message.signal" if message else "signal")
    if message is not None:
        key = (norm(message), norm(signal))
        if key in GNSS_MESSAGES:
            spn, u = GNSS_MESSAGES[key]
            return spn, unit or u, f"GNSS {form}", ()
        if key in GNSS_VALID:
            return None, unit, "GNSS validity", GNSS_VALID[key]
    sig = lookup_signal(message, signal)
    if sig is not None:
        return sig.spn, unit, form, ()
    if (message is None or not known_message(message)) and norm(signal) in GNSS_BARE:
        spn, u = GNSS_BARE[norm(signal)]
        return spn, unit or u, f"GNSS {form}", ()
    return None, unit, "", ()


def _convert(values: np.ndarray, unit: str, sig: SignalDef, column: str, p: Path) -> np.ndarray:
    """Values in ``unit`` -> the decoder's unit of ``sig`` (jaxcvt.units); an impossible unit is an error."""
    target = decoded_unit(sig)
    table = _UNIT_NAMES.get(target, {})
    key = table.get(unit.strip().lower()) if unit is not None else None
    if key is None:
        raise LogFormatError(
            f"{p}: column {column!r}: unit {unit!r} cannot be converted to {target or 'a plain number'} "
            f"(SPN {sig.spn}, {sig.title}); accepted: {sorted(set(table)) or ['no unit']}"
        )
    if target == "%":
        return values
    if target == "deg":
        return units.rad_to_deg(values) if key == "rad" else values
    if key in ("", target):
        return values
    return np.asarray(units.from_unit(values, key), dtype=np.float64)


def read_table(
    path: str | Path,
    *,
    params: Any = None,
    columns: ColumnMap | str | Path | None = None,
    labels: str | None = None,
) -> DecodedTable:
    """Read a decoded table into a :class:`DecodedTable` (see the module docstring).

    ``params``: its ``[can]`` source addresses decide where each series is filed (so prep finds
    it); ``columns``: a :class:`ColumnMap` or the path of a mapping file; ``labels``: the name of a
    column of hand labels to keep as text (``DecodedTable.labels``), not read as a signal.
    """
    p = Path(path)
    can = params.can if params is not None else Can()
    colmap = load_column_map(columns) if isinstance(columns, (str, Path)) else columns
    df = _read_frame(p)
    if df.empty:
        raise LogFormatError(f"{p}: the table has a header but no rows")
    rep = TableReport(rows=len(df))
    headers = [str(c) for c in df.columns]
    if colmap is not None and colmap.time is not None:
        if colmap.time not in headers:
            raise LogFormatError(f"{p}: time column {colmap.time!r} named in {colmap.source} is not in the table")
        time_col = colmap.time
    else:
        found = [h for h in headers if _is_time_name(h)]
        if not found:
            raise LogFormatError(
                f"{p}: no time column; name one 'time', 'timestamp(s)' or 't' (seconds or ISO 8601), "
                f'or give it as time = "..." in a --columns mapping; columns: {headers[:12]}'
            )
        time_col = found[0]
    comma_decimal = False
    if not p.name.lower().removesuffix(".gz").endswith((".parquet", ".pq")):
        sample = " ".join(str(v) for v in df.iloc[: min(len(df), 50)].to_numpy().ravel())
        comma_decimal = bool(re.search(r"\d,\d", sample)) and not re.search(r"\d\.\d", sample)
    rep.time_column = time_col
    t = _times(df[time_col], time_col, p, rep, comma_decimal)
    if not np.isfinite(t).all():
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise LogFormatError(f"{p}: time column {time_col!r}, data row {i + 1}: no time")
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        i = int(back[0]) + 1
        raise LogFormatError(
            f"{p}: time column {time_col!r}, data row {i + 1}: time runs backwards ({t[i]!r} s after {t[i - 1]!r} s)"
        )
    dts = np.diff(t)
    dts = dts[dts > 0]
    rep.rate_hz = 1.0 / float(np.median(dts)) if dts.size else math.nan
    label_values: np.ndarray | None = None
    if labels is not None:
        if labels not in headers:
            raise LogFormatError(f"{p}: labels column {labels!r} (--labels) is not in the table; columns: {headers}")
        label_values = df[labels].astype(str).str.strip().to_numpy(dtype=object)
        label_values[pd.Series(label_values).str.lower().isin(_NA_TEXT).to_numpy()] = None
    series: dict[tuple[int, int], SignalSeries] = {}
    first_column: dict[int, str] = {}
    validity: list[tuple[str, np.ndarray, tuple[int, ...]]] = []
    fraction: np.ndarray | None = None
    for h in headers:
        if h in (time_col, labels):
            continue
        spn, unit, how, validates = _resolve(h, colmap)
        if validates:
            valid = _numbers(df[h], h, p, state=True, comma_decimal=comma_decimal)
            validity.append((h, valid, validates))
            rep.used.append(ColumnUse(h, validates[0], "", how, int(np.isfinite(valid).sum())))
            continue
        if spn is None:
            if how != "mapping":  # explicitly ignored columns are not "unknown"
                rep.ignored.append(h)
            continue
        sig = signal_by_spn(spn)
        assert sig is not None
        if spn in first_column:
            rep.duplicates.append(f"{h!r} (SPN {spn}, already from {first_column[spn]!r})")
            continue
        first_column[spn] = h
        values = _numbers(df[h], h, p, state=sig.kind == "state", comma_decimal=comma_decimal)
        given = unit if unit is not None else sig.unit
        values = _convert(values, given, sig, h, p)
        rep.used.append(ColumnUse(h, spn, given, how, int(np.isfinite(values).sum())))
        if spn == SPN_ACTUAL_ENGINE_PERCENT_TORQUE_FRACTION:
            fraction = values
            continue
        sa = _source_address(sig, can)
        series[(spn, sa)] = SignalSeries(spn, sig.pgn, sa, h, decoded_unit(sig), t, values)
    for h, valid, spns in validity:
        for key in [k for k in series if k[0] in spns]:
            s = series[key]
            series[key] = dataclasses.replace(s, value=np.where(valid == 0, np.nan, s.value))
        rep.notes.append(f"{h!r}: {int((valid == 0).sum())} rows marked invalid -> NaN in SPN {list(spns)}")
    if fraction is not None:
        key513 = next((k for k in series if k[0] == SPN_ACTUAL_ENGINE_PERCENT_TORQUE), None)
        if key513 is None:
            rep.notes.append("SPN 4154 (percent torque fraction) without SPN 513: not used")
        else:
            key = key513
            s = series[key]
            # the decoder adds the 0.125 % fraction to the integer percent (J1939-71, SPN 4154)
            series[key] = dataclasses.replace(s, value=s.value + np.where(np.isfinite(fraction), fraction, 0.0))
            rep.notes.append("SPN 513 includes the fraction SPN 4154")
    if not series:
        raise LogFormatError(
            f"{p}: no column of the table names a signal jaxcvt reads (see docs/formats.md, 'Decoded tables as "
            f"input'); unknown columns: {rep.ignored[:12]}; map them with --columns map.toml"
        )
    stats = DecodeStats(time_start=float(t[0]), time_end=float(t[-1]))
    for key, s in series.items():
        stats.samples[key] = len(s)
        stats.nan_counts[key] = NanCounts(not_available=int(np.isnan(s.value).sum()))
    return DecodedTable(p, dict(sorted(series.items())), stats, can, t, rep, label_values)


def open_signals(
    path: str | Path,
    *,
    params: Any = None,
    dbc: Any = None,
    skip_bad: bool = False,
    fmt: str | None = None,
    report: Any = None,
    progress: bool = False,
    columns: ColumnMap | str | Path | None = None,
    labels: str | None = None,
) -> DecodedLog:
    """The decoded signals of ``path``: a decoded table (:func:`read_table`) or a CAN log (``decode_log``).

    ``fmt="table"`` forces the table reader; otherwise a file named directly is a table when its
    header has a time column and is not a CAN log's CSV (a folder scan asks more: :func:`is_table`).
    ``columns``/``labels`` apply to tables only (a CAN log given ``columns`` is an error).
    """
    if fmt == TABLE_FORMAT or (fmt is None and (is_table(path) or _has_time_column(path))):
        return read_table(path, params=params, columns=columns, labels=labels)
    if fmt is not None and fmt not in FORMAT_NAMES:
        names = ", ".join([*FORMAT_NAMES, TABLE_FORMAT])
        raise LogFormatError(
            f"{path}: unknown format {fmt!r}; pass fmt= one of {names}",
            cli_message=f"{path}: unknown --format {fmt!r}; give one of {names}",
        )
    if fmt is None:  # a file that is no table and whose name says nothing: the error lists both searches
        fmt = detect_format(path, also_tried=(TABLE_SIGNATURE,))
    if columns is not None:
        raise LogFormatError(f"{path}: --columns applies to decoded tables, and this file is a CAN log")
    if labels is not None:
        raise LogFormatError(f"{path}: --labels needs a decoded table with a labels column; this file is a CAN log")
    return decode_log(path, dbc=dbc, params=params, skip_bad=skip_bad, fmt=fmt, report=report, progress=progress)
