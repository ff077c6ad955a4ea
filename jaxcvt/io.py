"""Atomic output files: a temporary file in the target's folder, then a rename.

A reader never sees a half-written file, and a run killed mid-write leaves the previous
version (or nothing) behind, never a truncated one.
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import tempfile
import threading
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

__all__ = ["ParquetRowGroupWriter", "atomic_path", "write_json_atomic", "write_parquet_atomic", "write_text_atomic"]


_UMASK_LOCK = threading.Lock()


def _new_file_mode(target: Path) -> int:
    """The mode a plain ``open(target, "w")`` would give: the existing file's, else 0666 less the umask."""
    try:
        return stat.S_IMODE(target.stat().st_mode)
    except OSError:
        pass
    with _UMASK_LOCK:  # the umask can only be read by setting it; no other thread of ours sets it
        mask = os.umask(0o022)
        os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``, on error removed.

    The file gets the mode a plain write would give it (``mkstemp``'s 0600 would hide outputs
    from the other users of a shared folder): the replaced file's, or 0666 less the umask.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, _new_file_mode(target))
    finally:
        os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    return write_text_atomic(path, json.dumps(obj, indent=2, default=_json_default) + "\n")


def _json_default(v: Any) -> Any:
    try:
        return float(v)
    except (TypeError, ValueError):
        return str(v)


def write_parquet_atomic(
    df: pd.DataFrame, path: str | Path, units: Mapping[str, str] | None = None, meta: Mapping[str, Any] | None = None
) -> Path:
    """Write ``df`` as Parquet with per-column units (field metadata ``unit``) and ``jaxcvt`` schema metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    if units:
        fields = [f.with_metadata({b"unit": units[f.name].encode()}) if f.name in units else f for f in table.schema]
        table = table.cast(pa.schema(fields, metadata=table.schema.metadata))
    schema_meta = dict(table.schema.metadata or {})
    schema_meta[b"jaxcvt"] = json.dumps(
        {"units": dict(units or {}), **(dict(meta) if meta else {})}, default=_json_default
    ).encode()
    table = table.replace_schema_metadata(schema_meta)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


class ParquetRowGroupWriter:
    """Parquet written in row groups as rows come (bounded memory), atomically, with units and ``jaxcvt`` metadata.

    ``write(columns)`` buffers equal-length arrays and writes a row group of ``row_group_rows``
    whenever that many are buffered; ``meta`` (settable until the end) goes into the schema
    metadata under ``jaxcvt`` with the units, as :func:`write_parquet_atomic` writes it. Use as a
    context manager: the file appears under ``path`` only when the block ends without an error.
    Parquet keeps the schema (with its metadata) in the footer but a writer fixes it at the start,
    so the row groups go to a scratch file first and are copied, one at a time, into the final
    file under the schema with ``meta``.
    """

    def __init__(
        self,
        path: str | Path,
        columns: Sequence[str],
        units: Mapping[str, str] | None = None,
        *,
        row_group_rows: int = 1 << 17,
    ) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        self.units = dict(units or {})
        self.row_group_rows = int(row_group_rows)
        self.meta: dict[str, Any] = {}
        self.rows = 0
        self._buf: list[Mapping[str, Any]] = []
        self._n_buf = 0
        self._writer: Any = None
        self._schema: Any = None
        self._scratch_path: Path | None = None

    def __enter__(self) -> ParquetRowGroupWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.", suffix=".rows")
        os.close(fd)
        self._scratch_path = Path(tmp)
        return self

    def write(self, cols: Mapping[str, Any]) -> None:
        """Add rows (a mapping with every column; any number of rows)."""
        n = len(cols[self.columns[0]]) if cols else 0
        if n == 0:
            return
        self._buf.append(cols)
        self._n_buf += n
        self.rows += n
        if self._n_buf >= self.row_group_rows:
            self._flush()

    def _flush(self, *, final: bool = False) -> None:
        """Write the buffered rows in whole row groups (``final``: all of them, the last group shorter)."""
        import numpy as np
        import pyarrow as pa
        import pyarrow.parquet as pq

        if self._buf:
            arrays = {c: np.concatenate([np.asarray(b[c]) for b in self._buf]) for c in self.columns}
        elif final and self._writer is None:  # no rows at all: an empty file with the columns
            arrays = {c: np.zeros(0) for c in self.columns}
        else:
            return
        n = len(arrays[self.columns[0]])
        cut = n if final else n - n % self.row_group_rows
        rest = {c: a[cut:] for c, a in arrays.items()}
        self._buf, self._n_buf = ([rest], n - cut) if n > cut else ([], 0)
        table = pa.Table.from_pydict({c: a[:cut] for c, a in arrays.items()})
        if self._writer is None:
            fields = [
                f.with_metadata({b"unit": self.units[f.name].encode()}) if f.name in self.units else f
                for f in table.schema
            ]
            self._schema = pa.schema(fields)
            assert self._scratch_path is not None
            self._writer = pq.ParquetWriter(self._scratch_path, self._schema)
        self._writer.write_table(table.cast(self._schema), row_group_size=self.row_group_rows)

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        import pyarrow.parquet as pq

        assert self._scratch_path is not None
        try:
            if exc_type is None:
                self._flush(final=True)
            if self._writer is not None:
                self._writer.close()
            if exc_type is None:
                meta = json.dumps({"units": self.units, **self.meta}, default=_json_default).encode()
                schema = self._schema.with_metadata({b"jaxcvt": meta})
                src = pq.ParquetFile(self._scratch_path)
                with atomic_path(self.path) as tmp, pq.ParquetWriter(tmp, schema) as dst:
                    for i in range(src.num_row_groups):
                        dst.write_table(src.read_row_group(i).replace_schema_metadata(schema.metadata))
        finally:
            self._scratch_path.unlink(missing_ok=True)  # never kept, on success or error
