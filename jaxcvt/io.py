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
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pandas as pd

__all__ = ["atomic_path", "write_json_atomic", "write_parquet_atomic", "write_text_atomic"]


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
