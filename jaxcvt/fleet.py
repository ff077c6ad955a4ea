"""Batch drawbar mapping over a fleet of CAN logs, on Dask (docs/fleet.md; seed sections 2.2.2 and 3.2).

``run_fleet(inputs, out)`` finds the logs (files, directories, globs; machine = the log's
folder, or a machines CSV), and for each file, on a Dask worker process:

1. hashes it (SHA-256); when ``out`` already holds this file's outputs for the same content
   and the same parameter file, it is skipped (a killed run started again resumes);
2. reads it in chunks and decodes, preprocesses and estimates it through the one
   :class:`jaxcvt.pipeline.Pipeline` (the estimate in chunks of
   :data:`jaxcvt.pipeline.ESTIMATE_CHUNK` samples), classifies the operating mode
   (:mod:`jaxcvt.analysis.modes`);
3. writes the samples as Parquet under ``samples/machine=<id>/date=<YYYY-MM-DD>/`` and its
   integer partial aggregate (:mod:`jaxcvt.analysis.maps`) under ``partials/<id>/``, then a
   JSON sidecar that marks the file done. Every write is atomic.

The main process then merges the partials (exact integer sums, so order and grouping do not
matter), writes ``maps.h5``, ``manifest.csv``, ``run.json`` and the figures, and prints a
summary. A bad file (corrupt, truncated, empty, missing signals) is a row of the manifest,
not the end of the run: exit status 0 when every file is ok, 3 when some are not, 2 for a
fatal error (bad arguments, parameters or tables).

Dask: a LocalCluster of worker *processes* started with ``spawn`` (JAX must not fork), one
thread each, by default one per core; ``scheduler=ADDRESS`` uses a running cluster instead
(the output folder must then be on a file system every worker sees); a single file runs in
this process without a cluster. Each worker process loads the parameters and the table once
(:func:`_worker_state`, a per-process cache).
"""

from __future__ import annotations

import csv
import datetime as _dt
import glob
import hashlib
import io
import json
import logging
import os
import re
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jaxcvt.errors import ConfigError, JaxcvtError

__all__ = [
    "MANIFEST_COLUMNS",
    "FileTask",
    "FleetResult",
    "discover_logs",
    "process_file",
    "run_fleet",
    "start_client",
]

#: Columns of ``manifest.csv`` (the first seven are those docs/fleet.md lists).
MANIFEST_COLUMNS = (
    "file",
    "machine",
    "status",
    "error",
    "samples",
    "valid_samples",
    "sha256",
    "frames",
    "duration_s",
    "notes",
)
#: Log suffixes picked up from a directory (each also ``.gz``).
LOG_SUFFIXES = (".blf", ".asc", ".trc", ".log", ".candump", ".csv", ".mf4", ".parquet")
_SAFE = re.compile(r"[^A-Za-z0-9._-]+")
#: Timestamps at or above this (2001-09-09) are read as Unix time; below, as time since the log start.
_EPOCH_MIN = 1.0e9


# --------------------------------------------------------------------------- discovery


@dataclass(frozen=True)
class FileTask:
    """One log to map: where it is, which machine, its parameters and table, where outputs go."""

    path: str
    machine: str
    params_path: str
    tables_path: str
    out_dir: str
    skip_bad: bool = False
    columns: str | None = None  # a decoded table's column mapping (docs/formats.md)
    four_wd: str | None = None  # --four-wd where the log sends no transfer case state
    pto: str | None = None  # --pto where the log sends no PTO state


def _safe_id(name: str) -> str:
    s = _SAFE.sub("_", name).strip("._")
    return s or "machine"


def _is_log(p: Path) -> bool:
    """A file a folder scan maps: a log suffix; a CSV only when its header is a CAN log's (not a WFT sidecar)."""
    name = p.name.lower()
    if name.endswith(".gz"):
        name = name[:-3]
    suffix = Path(name).suffix
    if not p.is_file() or suffix not in LOG_SUFFIXES:
        return False
    if suffix == ".parquet":
        from jaxcvt.exports import is_table

        return is_table(p)  # a decoded table (docs/formats.md, "Decoded tables as input"), not a truth file
    if suffix != ".csv":
        return True
    from jaxcvt.can.readers import sniff_format
    from jaxcvt.exports import sniff_table

    try:
        if p.name.lower().endswith(".gz"):
            import gzip

            with gzip.open(p, "rb") as f:
                head = f.read(4096)
        else:
            with open(p, "rb") as f:
                head = f.read(4096)
    except (OSError, EOFError):
        return True  # unreadable: let the mapping report it
    return sniff_format(head) in ("csv", "j1939csv") or sniff_table(head)


def _expand(item: str, base: Path | None = None) -> list[Path]:
    p = Path(item)
    if base is not None and not p.is_absolute():
        p = base / p
    if p.is_dir():
        return sorted(f for f in p.rglob("*") if _is_log(f))
    if p.is_file():
        return [p]
    matches = sorted(Path(m) for m in glob.glob(str(p), recursive=True))
    files: list[Path] = []
    for m in matches:
        files.extend(_expand(str(m)) if m.is_dir() else [m] if m.is_file() else [])
    if not files:
        raise JaxcvtError(f"{item}: no such file or directory, and no log matches it as a glob; check the path")
    return files


def discover_logs(
    inputs: Sequence[str], machines_csv: str | Path | None = None, default_params: str | Path | None = None
) -> list[tuple[Path, str, str]]:
    """``(log, machine id, parameter file)`` for every log, sorted and without duplicates.

    Without ``machines_csv`` the machine id is the name of the log's folder. A folder is searched
    recursively for log suffixes; a ``.csv`` found there is taken only when its header is a CAN
    log's (a simulator's ``.wft.csv`` sidecar is not a log). A file named directly is always taken. A machines CSV has
    the header ``path,machine[,params]``: each ``path`` (file, folder or glob, relative to the
    CSV's folder) belongs to ``machine`` and uses ``params`` (default: ``default_params``).
    """
    from jaxcvt.config import DEFAULT_PARAMS_PATH

    dflt = str(Path(default_params).resolve()) if default_params else str(DEFAULT_PARAMS_PATH)
    found: dict[Path, tuple[str, str]] = {}
    if machines_csv is not None:
        mpath = Path(machines_csv)
        try:
            text = mpath.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"{mpath}: cannot read the machines CSV ({exc})") from None
        reader = csv.DictReader(io.StringIO(text))
        if reader.fieldnames is None or not {"path", "machine"} <= set(reader.fieldnames):
            raise ConfigError(f"{mpath}: line 1: the header must be 'path,machine[,params]', got {reader.fieldnames}")
        for lineno, row in enumerate(reader, start=2):
            if not (row.get("path") or "").strip() or not (row.get("machine") or "").strip():
                raise ConfigError(f"{mpath}: line {lineno}: 'path' and 'machine' must both be given")
            params = (row.get("params") or "").strip()
            ppath = str((mpath.parent / params).resolve()) if params else dflt
            for f in _expand(row["path"].strip(), mpath.parent):
                found.setdefault(f.resolve(), (_safe_id(row["machine"].strip()), ppath))
    for item in inputs:
        for f in _expand(item):
            found.setdefault(f.resolve(), (_safe_id(f.resolve().parent.name), dflt))
    if not found:
        raise JaxcvtError("no logs found in the inputs; give files, folders or globs of CAN logs")
    return [(p, m, pp) for p, (m, pp) in sorted(found.items(), key=lambda kv: (kv[1][0], str(kv[0])))]


# --------------------------------------------------------------------------- the worker side

_STATE: dict[tuple[str, str], Any] = {}


def _worker_state(params_path: str, tables_path: str) -> tuple[Any, Any]:
    """Parameters and the :class:`~jaxcvt.pipeline.Pipeline`, loaded once per worker process."""
    key = (params_path, tables_path)
    if key not in _STATE:
        from jaxcvt.config import load_params
        from jaxcvt.pipeline import Pipeline

        params = load_params(params_path)
        _STATE[key] = (params, Pipeline.load(params, tables_path, progress=False))
    return _STATE[key]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _outputs(task: FileTask, sha: str) -> tuple[Path, Path]:
    """The partial aggregate and the sidecar of a file (named by content, so a renamed file still resumes)."""
    stem = _safe_id(Path(task.path).name)
    folder = Path(task.out_dir) / "partials" / task.machine
    return folder / f"{stem}-{sha[:16]}.npz", folder / f"{stem}-{sha[:16]}.json"


def _row(task: FileTask, sha: str, status: str, error: str = "", **kw: Any) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(MANIFEST_COLUMNS, "")
    row.update(
        file=task.path,
        machine=task.machine,
        status=status,
        error=error,
        sha256=sha,
        samples=0,
        valid_samples=0,
        frames=0,
        duration_s=0.0,
    )
    row.update(kw)
    return row


def _dates(time_s: np.ndarray) -> np.ndarray:
    """UTC date of each sample (``unknown`` when the log's timestamps are not Unix time)."""
    if time_s.size == 0 or not np.isfinite(time_s).all() or float(np.nanmin(time_s)) < _EPOCH_MIN:
        return np.full(time_s.shape, "unknown", dtype=object)
    days = np.floor(time_s / 86400.0).astype(np.int64)
    names = {d: (_dt.date(1970, 1, 1) + _dt.timedelta(days=int(d))).isoformat() for d in np.unique(days)}
    return np.array([names[d] for d in days], dtype=object)


def process_file(task: FileTask) -> dict[str, Any]:
    """Map one log (see the module docstring). Returns its manifest row plus ``reused`` and ``seconds``.

    Never raises for a bad log: the problem goes into the row (status ``failed``).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    path = Path(task.path)
    try:
        sha = _sha256(path)
    except OSError as exc:
        return {**_row(task, "", "failed", f"{path}: cannot read the file ({exc})"), "reused": False, "seconds": 0.0}
    npz, sidecar = _outputs(task, sha)
    try:
        params, pipeline = _worker_state(task.params_path, task.tables_path)
    except JaxcvtError as exc:  # a broken parameter file or table is this machine's problem, not a crash
        return {**_row(task, sha, "failed", str(exc)), "reused": False, "seconds": time.perf_counter() - t0}
    if sidecar.is_file() and npz.is_file():
        try:
            done = json.loads(sidecar.read_text(encoding="utf-8"))
            outputs_there = all((Path(task.out_dir) / p).is_file() for p in done.get("samples_files", []))
            if (
                done.get("sha256") == sha
                and done.get("params_sha256") == params.text_sha256
                and done.get("skip_bad") == task.skip_bad
                and outputs_there
            ):
                row = {k: done["row"].get(k, "") for k in MANIFEST_COLUMNS}
                row["file"], row["machine"] = task.path, task.machine
                return {**row, "reused": True, "seconds": time.perf_counter() - t0}
        except (OSError, ValueError, KeyError):
            pass  # unreadable sidecar: map the file again
    stages: dict[str, float] = {}
    try:
        row, files = _map_file(task, sha, params, pipeline, npz, stages)
    except JaxcvtError as exc:
        row, files = _row(task, sha, "failed", str(exc)), []
    except MemoryError:
        row, files = _row(task, sha, "failed", f"{path}: out of memory while mapping; give the worker more memory"), []
    except Exception as exc:  # one file's bug must not end the run; it is reported
        row, files = _row(task, sha, "failed", f"{path}: internal error {type(exc).__name__}: {exc}"), []
    if row["status"] in ("ok", "truncated"):
        from jaxcvt.io import write_json_atomic

        write_json_atomic(
            sidecar,
            {
                "sha256": sha,
                "params_sha256": params.text_sha256,
                "skip_bad": task.skip_bad,
                "row": row,
                "samples_files": files,
            },
        )
    return {
        **row,
        "reused": False,
        "seconds": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "stage_cpu_s": stages,
        "peak_rss_mb": _peak_rss_mb(),
    }


def _peak_rss_mb() -> float:
    """This process's peak resident memory so far, MiB (Linux ru_maxrss is in KiB)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _map_file(
    task: FileTask, sha: str, params: Any, pipeline: Any, npz: Path, stages: dict[str, float]
) -> tuple[dict[str, Any], list[str]]:
    """Map one log; ``stages`` gets the CPU seconds of read+decode, prep, estimate, modes+aggregate, write."""
    import pandas as pd

    from jaxcvt.analysis.maps import aggregate_samples, map_edges
    from jaxcvt.analysis.modes import MODE_NAMES, classify, mode_inputs
    from jaxcvt.can.decode import Decoder
    from jaxcvt.can.readers import ReadReport, iter_log
    from jaxcvt.errors import LogFormatError
    from jaxcvt.estimate import DRAWBAR_UNITS, ESTIMATE_COLUMNS
    from jaxcvt.exports import is_table, read_table
    from jaxcvt.io import write_parquet_atomic
    from jaxcvt.prep.columns import n_rows

    path = Path(task.path)
    stages["_start"] = time.process_time()
    report = ReadReport()
    if is_table(path):
        decoded: Any = read_table(path, params=params, columns=task.columns)
        inner_damage = 0
    else:
        decoder = Decoder(None, params.can)
        # always read past damage, then decide: a damaged tail is 'truncated' (the rest is used);
        # damaged records inside the file fail it unless skip_bad says to leave them out
        for chunk in iter_log(path, skip_bad=True, report=report):
            decoder.feed(chunk, return_new=False)
        decoded = decoder.finish()
        inner_damage = report.bad_lines + report.bad_objects + report.backwards_time
        if inner_damage and not task.skip_bad:
            where = "; ".join((report.bad_locations + report.backwards_locations)[:3])
            raise LogFormatError(
                f"{path}: {inner_damage} damaged records (first: {where}); pass --skip-bad to map the rest of the file"
            )
        if report.frames == 0:
            raise LogFormatError(f"{path}: no CAN frames in the file")
    status = "truncated" if (report.truncated or inner_damage) else "ok"
    notes: list[str] = []
    if report.truncated:
        notes.append(f"truncated at {report.truncated_at}")
    if inner_damage:
        notes.append(f"{inner_damage} damaged records left out (--skip-bad)")

    clock = time.process_time()
    stages["read_decode"] = clock - stages.setdefault("_start", clock)
    out, prep_rep, summary = pipeline.run(decoded, four_wd=task.four_wd, pto=task.pto, stages=stages)
    n = n_rows(out)
    if n == 0:
        raise LogFormatError(f"{path}: no samples after preprocessing (no engine speed in any segment)")
    valid = out["valid"]
    if not valid.any() and prep_rep.missing:
        raise LogFormatError(f"{path}: no valid drawbar sample; missing signals: {'; '.join(prep_rep.missing)}")
    if prep_rep.missing:
        notes.append("missing: " + "; ".join(prep_rep.missing))
    notes.extend(summary["warnings"])
    clock = time.process_time()
    t = out["time"]
    inputs = mode_inputs(decoded, params, time=t, V=out["V_grd"], F_d=out["F_d"])
    mode, mode_rep = classify(inputs, params.maps.modes)
    if not mode_rep.heading_available:
        notes.append("no heading (SPN 165 or GNSS)")
    df = pd.DataFrame({**out, "mode": mode}, columns=[*ESTIMATE_COLUMNS, "mode"])

    edges = map_edges(params.maps)
    agg = aggregate_samples(
        out["F_d"], out["V_grd"], out["sfc"], out["sfc_engine"], valid, mode, edges, 1.0 / params.prep.fs
    )

    stages["modes_aggregate"], clock = time.process_time() - clock, time.process_time()
    column_units = {**DRAWBAR_UNITS, "mode": "index into " + ",".join(MODE_NAMES)}
    meta = {
        "log": str(path),
        "sha256": sha,
        "machine": task.machine,
        "params": params.source,
        "params_sha256": params.text_sha256,
        "status": status,
    }
    dates = _dates(t)
    files: list[str] = []
    stem = f"{_safe_id(path.name)}-{sha[:16]}"
    for d in sorted(set(dates.tolist())):
        rel = Path("samples") / f"machine={task.machine}" / f"date={d}" / f"{stem}.parquet"
        sel = dates == d
        write_parquet_atomic(
            df.loc[sel].reset_index(drop=True) if not sel.all() else df,
            Path(task.out_dir) / rel,
            column_units,
            meta=meta,
        )
        files.append(str(rel))
    agg.to_npz(npz)
    stages["write"] = time.process_time() - clock
    stages.pop("_start", None)
    row = _row(
        task,
        sha,
        status,
        "",
        samples=n,
        valid_samples=int(agg.counters["valid_samples"]),
        frames=int(report.frames),
        duration_s=round(n / params.prep.fs, 3),
        notes="; ".join(notes),
    )
    return row, files


# --------------------------------------------------------------------------- the driver


@dataclass
class FleetResult:
    """What a fleet run produced."""

    out: Path
    rows: list[dict[str, Any]]
    exit_code: int
    maps_path: Path | None
    figures: list[Path] = field(default_factory=list)
    timing: dict[str, Any] = field(default_factory=dict)


def _write_manifest(out: Path, rows: Iterable[dict[str, Any]]) -> None:
    from jaxcvt.io import write_text_atomic

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(MANIFEST_COLUMNS), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in sorted(rows, key=lambda r: (r["machine"], r["file"])):
        w.writerow(r)
    write_text_atomic(out / "manifest.csv", buf.getvalue())


def start_client(scheduler: str | None, workers: int | None, memory_limit: str | None) -> tuple[Any, Any]:
    """A Dask client: to ``scheduler``, or to a new LocalCluster of ``workers`` spawned processes (and the cluster)."""
    import dask
    from dask.distributed import Client, LocalCluster

    dask.config.set({"distributed.worker.multiprocessing-method": "spawn"})
    if scheduler:
        try:
            return Client(scheduler, timeout="60s"), None
        except OSError as exc:
            raise JaxcvtError(f"cannot reach the Dask scheduler at {scheduler} ({exc}); check the address") from None
    n = workers or os.cpu_count() or 1
    # Dask's own chatter (nanny warnings at shutdown) is not the user's business; errors still show
    logging.getLogger("distributed").setLevel(logging.ERROR)
    # one worker per core: keep each worker's XLA on one thread so the workers do not fight
    one_thread = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    env = {
        "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu"),
        "XLA_FLAGS": os.environ.get("XLA_FLAGS", one_thread),
        "OMP_NUM_THREADS": "1",
        "DASK_LOGGING__DISTRIBUTED": os.environ.get("DASK_LOGGING__DISTRIBUTED", "error"),
    }
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        memory_limit=memory_limit or "auto",
        env=env,
    )
    return Client(cluster), cluster


def _traction_curves(params: Any, tables_path: str) -> dict[str, np.ndarray]:
    from jaxcvt.analysis.fleet_figures import max_power_traction_curves
    from jaxcvt.pipeline import estimation_table

    return max_power_traction_curves(params, estimation_table(tables_path, params))


def run_fleet(
    inputs: Sequence[str],
    out: str | Path,
    *,
    params: str | Path | None = None,
    machines_csv: str | Path | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    tables: str | Path | None = None,
    cache_dir: str | Path | None = None,
    skip_bad: bool = False,
    figures: bool = True,
    progress: bool = True,
    memory_limit: str | None = None,
    echo: Callable[[str], None] | None = None,
    client: Any = None,
    columns: str | Path | None = None,
    four_wd: str | None = None,
    pto: str | None = None,
) -> FleetResult:
    """Map every log of ``inputs`` into ``out`` (see the module docstring); the exit code is in the result.

    ``client``: a connected ``dask.distributed.Client`` to use instead of starting one (the caller
    keeps and closes it; the benchmark uses this to time warm workers). ``columns``: the column
    mapping of decoded tables; ``four_wd``/``pto``: what logs without those states had.
    """
    from tqdm.auto import tqdm

    from jaxcvt.analysis.maps import Aggregate, map_edges, merge_all, write_maps_h5
    from jaxcvt.config import load_params
    from jaxcvt.io import write_json_atomic
    from jaxcvt.pipeline import resolve_tables

    say = echo or (lambda s: print(s, file=sys.stderr))
    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    logs = discover_logs(inputs, machines_csv, params)
    param_files = sorted({pp for _, _, pp in logs})
    loaded = {pp: load_params(pp) for pp in param_files}
    edges = {pp: map_edges(p.maps) for pp, p in loaded.items()}
    digests = {e.digest for e in edges.values()}
    fs = {p.prep.fs for p in loaded.values()}
    if len(digests) > 1 or len(fs) > 1:
        raise ConfigError(
            f"the parameter files {param_files} differ in [maps] or prep.fs; the fleet maps need one "
            "set of bin edges and one sample rate: make those sections equal"
        )
    if tables is not None and len(param_files) > 1:
        raise ConfigError("--tables names one table, but the machines use several parameter files; leave it out")
    table_of = {pp: str(resolve_tables(p, tables, cache_dir, progress=progress)) for pp, p in loaded.items()}
    cols = str(Path(columns).resolve()) if columns is not None else None
    tasks = [FileTask(str(f), m, pp, table_of[pp], str(out), skip_bad, cols, four_wd, pto) for f, m, pp in logs]
    machine_params: dict[str, str] = {}
    for t in tasks:
        machine_params.setdefault(t.machine, t.params_path)

    rows: dict[str, dict[str, Any]] = {}
    t_map = time.perf_counter()
    bar = tqdm(total=len(tasks), unit="file", desc="map", disable=not progress, file=sys.stderr)
    frames_total = 0

    def done(r: dict[str, Any]) -> None:
        nonlocal frames_total
        rows[r["file"]] = r
        frames_total += int(r.get("frames") or 0)
        bar.update(1)
        bar.set_postfix(frames=f"{frames_total:,}", failed=sum(x["status"] == "failed" for x in rows.values()))
        _write_manifest(out, rows.values())

    n_workers = 0
    if len(tasks) == 1 and not scheduler and client is None:
        done(process_file(tasks[0]))
    else:
        from dask.distributed import as_completed

        own = client is None
        client, cluster = start_client(scheduler, workers, memory_limit) if own else (client, None)
        try:
            n_workers = len(client.scheduler_info()["workers"])
            futures = {
                client.submit(process_file, t, key=f"map-{i}-{Path(t.path).name}", pure=False): t
                for i, t in enumerate(tasks)
            }
            for fut in as_completed(futures):
                t = futures[fut]
                try:
                    done(fut.result())
                except Exception as exc:  # a lost worker (killed for memory) fails its file only
                    done(
                        {
                            **_row(t, "", "failed", f"{t.path}: the worker was lost ({type(exc).__name__}: {exc})"),
                            "reused": False,
                            "seconds": 0.0,
                        }
                    )
        finally:
            # connections closing under a stopping worker are expected at shutdown: keep them quiet
            quiet = logging.getLogger("distributed")
            level = quiet.level
            quiet.setLevel(logging.CRITICAL)
            try:
                if own:
                    client.close()
                if cluster is not None:
                    cluster.close()
            finally:
                quiet.setLevel(level)
    bar.close()
    t_mapped = time.perf_counter()

    # merge: per machine, then the fleet, from the partials on disk (the same on a resumed run)
    per_machine: dict[str, Aggregate] = {}
    for mid in sorted({t.machine for t in tasks}):
        parts = []
        for t in sorted((t for t in tasks if t.machine == mid), key=lambda t: t.path):
            r = rows[t.path]
            if r["status"] in ("ok", "truncated"):
                parts.append(Aggregate.from_npz(_outputs(t, r["sha256"])[0]))
        agg = merge_all(parts)
        if agg is not None:
            per_machine[mid] = agg
    maps_path: Path | None = None
    figs: list[Path] = []
    fleet = merge_all(per_machine[m] for m in sorted(per_machine))
    if fleet is not None:
        curves = {m: _traction_curves(loaded[machine_params[m]], table_of[machine_params[m]]) for m in per_machine}
        any_edges = next(iter(edges.values()))
        maps_path = write_maps_h5(
            out / "maps.h5", fleet, per_machine, any_edges, curves=curves, attrs={"params": ",".join(param_files)}
        )
        if figures:
            from jaxcvt.analysis.fleet_figures import fleet_figures

            figs = fleet_figures(maps_path, out / "figures")
    _write_manifest(out, rows.values())
    bad = [r for r in rows.values() if r["status"] != "ok"]
    exit_code = 3 if bad else 0
    timing = {
        "files": len(tasks),
        "workers": n_workers,
        "reused": sum(bool(r.get("reused")) for r in rows.values()),
        "map_s": t_mapped - t_map,
        "total_s": time.perf_counter() - t_start,
        "file_seconds": {r["file"]: r.get("seconds", 0.0) for r in rows.values()},
        "peak_rss_mb": max((float(r.get("peak_rss_mb") or 0.0) for r in rows.values()), default=0.0),
        "cpu_s": sum(float(r.get("cpu_s") or 0.0) for r in rows.values() if not r.get("reused")),
        "stage_cpu_s": {
            k: sum(float((r.get("stage_cpu_s") or {}).get(k, 0.0)) for r in rows.values())
            for k in ("read_decode", "prep", "estimate", "modes_aggregate", "write")
        },
    }
    write_json_atomic(
        out / "run.json",
        {"inputs": list(inputs), "exit_code": exit_code, "timing": timing, "tasks": [asdict(t) for t in tasks]},
    )
    result = FleetResult(out, [rows[t.path] for t in tasks], exit_code, maps_path, figs, timing)
    say(summary_table(result, fleet, per_machine))
    return result


def summary_table(result: FleetResult, fleet: Any, per_machine: dict[str, Any]) -> str:
    """The closing table: per machine, files by status, hours, valid hours and time per mode."""
    from jaxcvt.analysis.modes import MODE_NAMES

    head = f"{'machine':<16} {'files':>5} {'ok':>4} {'trunc':>5} {'fail':>4} {'hours':>8} {'valid h':>8}  " + " ".join(
        f"{m[:10]:>10}" for m in MODE_NAMES
    )
    lines = [head, "-" * len(head)]
    groups = sorted({r["machine"] for r in result.rows})
    for mid in [*groups, "fleet"]:
        rows = result.rows if mid == "fleet" else [r for r in result.rows if r["machine"] == mid]
        agg = fleet if mid == "fleet" else per_machine.get(mid)
        st = [r["status"] for r in rows]
        if agg is not None:
            total = max(int(agg.mode_samples.sum()), 1)
            hours = agg.counters["samples"] * agg.sample_period / 3600
            valid_h = agg.counters["valid_samples"] * agg.sample_period / 3600
            shares = " ".join(f"{100 * agg.mode_samples[i] / total:>9.1f}%" for i in range(len(MODE_NAMES)))
        else:
            hours = valid_h = 0.0
            shares = " ".join(f"{'-':>10}" for _ in MODE_NAMES)
        lines.append(
            f"{mid[:16]:<16} {len(rows):>5} {st.count('ok'):>4} {st.count('truncated'):>5} "
            f"{st.count('failed'):>4} {hours:>8.2f} {valid_h:>8.2f}  {shares}"
        )
    for r in result.rows:
        if r["status"] != "ok":
            lines.append(f"  {r['status']}: {r['file']}: {r['error'] or r['notes']}")
    lines.append(
        f"exit status {result.exit_code}; manifest: {result.out / 'manifest.csv'}"
        + (f"; maps: {result.maps_path}" if result.maps_path else "; no maps (no usable file)")
    )
    return "\n".join(lines)
