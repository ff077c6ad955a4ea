"""The reports' wiring into ``jaxcvt drawbar``, ``validate`` and ``map``: provenance from the arguments, then write.

The command handlers call one function each (imported inside the handler, so building the
argument parsers imports nothing of this package):

* :func:`drawbar_report` after ``jaxcvt drawbar ... --report`` (also when the estimate failed);
* :func:`validation_report` at the end of ``jaxcvt validate`` (also when nothing could be compared);
* :func:`map_report` after ``jaxcvt map``.

The physical checks of the table (:func:`jaxcvt.tables.checks.run_checks`, without the companion
re-solves) read the whole table file, about 20 s for the default table: they run once per table
and their result is kept in ``<table cache>/checks/<params_sha256>-<size>.json``; a failed check
becomes a warning of every report made with that table.
"""

from __future__ import annotations

import argparse
import contextlib
import json
from pathlib import Path
from typing import Any

from jaxcvt.config import load_params
from jaxcvt.errors import JaxcvtError
from jaxcvt.io import write_json_atomic
from jaxcvt.report.drawbar import write_drawbar_report
from jaxcvt.report.fleet import write_fleet_report
from jaxcvt.report.provenance import Provenance, table_info
from jaxcvt.report.sections import table_check_warnings
from jaxcvt.report.validation import write_validation_report

__all__ = [
    "DRAWBAR_REPORT_COLUMNS",
    "drawbar_report",
    "map_report",
    "read_drawbar_output",
    "table_warnings",
    "validation_report",
]


def table_warnings(table_path: str | Path | None, cache_dir: str | Path | None = None) -> list[str]:
    """The failed physical checks of a table, as warnings (cached per table; see the module docstring)."""
    if table_path is None or not Path(table_path).is_file():
        return []
    from types import SimpleNamespace

    from jaxcvt.pipeline import default_cache_dir
    from jaxcvt.tables.checks import run_checks

    info = table_info(table_path)
    cache = (
        Path(cache_dir or default_cache_dir())
        / "checks"
        / f"{info.get('params_sha256', 'unknown')}-{info.get('size', 0)}.json"
    )
    if cache.is_file():
        try:
            rows = json.loads(cache.read_text(encoding="utf-8"))
            return table_check_warnings([SimpleNamespace(**r) for r in rows])
        except (OSError, ValueError, TypeError):
            pass  # a damaged cache entry: check again
    try:
        results = run_checks(table_path, recompute=False)
    except JaxcvtError as exc:
        return [f"the table's physical checks could not run: {exc}"]
    rows = [{"number": r.number, "name": r.name, "passed": r.passed, "detail": r.detail} for r in results]
    with contextlib.suppress(OSError):  # a read-only cache only costs the next report the same check
        write_json_atomic(cache, rows)
    return table_check_warnings(results)


def _provenance(kind: str, args: argparse.Namespace, table_path: Any) -> Provenance:
    params = load_params(getattr(args, "params", None))
    prov = Provenance.from_params(kind, params, table=table_info(table_path))
    for w in table_warnings(table_path, getattr(args, "cache", None)):
        prov.warn(w)
    return prov


#: Columns of the drawbar Parquet file the drawbar report reads (``sfc_engine`` when the estimate has it).
DRAWBAR_REPORT_COLUMNS = ("time", "F_d", "V_grd", "V_th", "slip", "sfc", "sfc_engine", "P_drawbar", "valid")


def read_drawbar_output(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """The columns the drawbar report needs from ``jaxcvt drawbar``'s Parquet file, and its run summary.

    The report reads the file the command wrote (not rows held in memory), so it works the same
    whether the estimate was kept in memory or streamed to the file.
    """
    import pyarrow.parquet as pq

    schema = pq.read_schema(path)
    cols = [c for c in DRAWBAR_REPORT_COLUMNS if c in schema.names]
    meta = json.loads((schema.metadata or {}).get(b"jaxcvt", b"{}"))
    samples = pq.read_table(path, columns=cols).to_pandas()
    summary = {k: v for k, v in meta.items() if k != "units"}
    return samples, summary


def drawbar_report(args: argparse.Namespace, result: Any = None, error: str | None = None) -> list[Path]:
    """``F.report.html`` and ``F.report.json`` beside ``args.out`` for a ``jaxcvt drawbar`` run.

    With ``result`` (the run succeeded) the samples are read back from ``args.out``; with ``error``
    (the estimate failed) the report says why there is nothing to show.
    """
    table_path = result.meta.get("tables") if result is not None else args.tables
    prov = _provenance("drawbar", args, table_path)
    prov.add_input(args.log, "log")
    if getattr(args, "gnss", None) is not None:
        prov.add_input(args.gnss, "GNSS sidecar")
    if error is not None:
        prov.warn(f"the estimate failed: {error}")
    params = load_params(args.params)
    samples, summary = None, {"log": str(args.log)}
    if result is not None:
        samples, summary = read_drawbar_output(args.out)
        summary = {**summary, **result.summary()}
    return write_drawbar_report(samples, summary, params, args.out, prov, error=error)


def validation_report(
    args: argparse.Namespace, result: Any, validation: Any, title: str, reason: str | None = None
) -> list[Path]:
    """``DIR/report.html`` (and ``report.md``, ``report.json``, figures) for a ``jaxcvt validate`` run."""
    prov = _provenance("validation", args, result.meta.get("tables"))
    prov.add_input(args.log, "log")
    if args.measured is not None:
        prov.add_input(args.measured, "measured force (WFT CSV)")
    return write_validation_report(validation, args.out, prov, title=title, drawbar=result, reason=reason)


def map_report(args: argparse.Namespace) -> list[Path]:
    """``DIR/report.html`` and ``DIR/report.json`` for a ``jaxcvt map`` run (from the files it wrote)."""
    run_json = Path(args.out) / "run.json"
    tables = None
    if run_json.is_file():
        tasks = json.loads(run_json.read_text(encoding="utf-8")).get("tasks") or []
        tables = tasks[0].get("tables_path") if tasks else None
    prov = _provenance("fleet", args, tables)
    if getattr(args, "machines", None) is not None:
        prov.add_input(args.machines, "machines CSV")
    return write_fleet_report(args.out, prov)
