"""CAN log to drawbar force: decode, preprocess, look up, estimate (seed sections 2.1.2-2.1.4).

The one path every front end uses (``jaxcvt drawbar``, ``jaxcvt validate``, the fleet worker,
``jaxcvt live``), so they cannot drift apart. :class:`Pipeline` holds what a run needs once
(parameters, the inverse table, the Eq. (5)-(7), (15)-(16) constants) and offers two ways in:

* :meth:`Pipeline.run` / :meth:`Pipeline.run_log`: a whole decoded log (or a log file) to a
  :class:`DrawbarResult`;
* :meth:`Pipeline.stream`: the chunk interface, a :class:`PipelineStream` (push a chunk of decoded
  signals, pull estimated rows; the preprocessor's state is carried inside). The live estimator
  streams through it with the causal preprocessor, the streamed ``jaxcvt drawbar`` with the
  zero-phase :class:`~jaxcvt.prep.streaming.StreamingPreprocessor`.

Both work on arrays (:data:`jaxcvt.prep.Columns`) per chunk; DataFrames are made at the edges.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import jax.numpy as jnp
import numpy as np
import pandas as pd

from jaxcvt import units
from jaxcvt.config import Params
from jaxcvt.estimate import (
    ESTIMATE_COLUMNS,
    FLAG_OUT_OF_TABLE,
    FLAG_UNREACHABLE,
    DrawbarConstants,
    EstimateTally,
    InverseTable,
    constants_from_params,
    empty_estimate,
    estimate_columns,
    inverse_from_tables,
)
from jaxcvt.prep import PrepReport
from jaxcvt.prep.columns import Columns, concat_columns, n_rows, take_rows
from jaxcvt.transmission.flags import Limit

__all__ = [
    "ESTIMATE_CHUNK",
    "MAX_BUCKET",
    "MIN_BUCKET",
    "MISMATCH_SHARE",
    "ChunkPreprocessor",
    "DrawbarResult",
    "Pipeline",
    "PipelineStream",
    "bucket",
    "default_cache_dir",
    "drawbar_from_log",
    "estimation_table",
    "machine_fit",
    "pad_columns",
    "resolve_tables",
]

#: Above this share of the moving samples on unreachable / mode-mismatch cells or outside the table, the log
#: is said not to look like the parameter file's machine.
MISMATCH_SHARE = 0.20
#: Estimate bits that say a sample does not fit the table's machine (:func:`machine_fit`).
UNMATCHED_FLAGS = FLAG_UNREACHABLE | FLAG_OUT_OF_TABLE | int(Limit.MODE_MISMATCH)
#: Rows per estimate call of a whole log: bounds the JAX working set independently of the log's length.
ESTIMATE_CHUNK = 1 << 19
#: Padded batch sizes of a streamed estimate: a pull's rows are cut into chunks of at most ``MAX_BUCKET``
#: and each is padded to the next power of two from ``MIN_BUCKET``, so a stream uses three shapes,
#: compiled once (:meth:`Pipeline.warm_up`), instead of one per batch.
MIN_BUCKET = 256
MAX_BUCKET = 1024
#: Rows per estimate call of a streamed log (:meth:`Pipeline.stream_log`): one compiled shape for every block.
STREAM_ESTIMATE_ROWS = 1 << 14

Key = tuple[int, int]


def bucket(n: int) -> int:
    """The padded size for ``n`` rows (a power of two in ``[MIN_BUCKET, MAX_BUCKET]``)."""
    return min(MAX_BUCKET, max(MIN_BUCKET, 1 << max(0, (n - 1).bit_length())))


def pad_columns(cols: Columns, size: int) -> Columns:
    """``cols`` extended to ``size`` rows (NaN, False, 0): a fixed shape for the jitted estimator."""
    n = n_rows(cols)
    if n == size:
        return cols
    out = {}
    for c, a in cols.items():
        fill = np.nan if a.dtype.kind == "f" else (False if a.dtype.kind == "b" else 0)
        out[c] = np.concatenate([a, np.full(size - n, fill, dtype=a.dtype)])
    return out


def default_cache_dir() -> Path:
    """Where tables built on demand are kept: ``$JAXCVT_CACHE`` or ``~/.cache/jaxcvt/tables``."""
    env = os.environ.get("JAXCVT_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "jaxcvt" / "tables"


def resolve_tables(
    params: Params, tables: str | Path | None = None, cache_dir: str | Path | None = None, progress: bool = True
) -> Path:
    """The table file to use: ``tables`` if given, else the cached table for ``params`` (built when missing)."""
    if tables is not None:
        return Path(tables)
    from jaxcvt.tables.build import build_or_load_cached

    return build_or_load_cached(params, cache_dir or default_cache_dir(), progress=progress)


def estimation_table(
    path: str | Path, params: Params, *, allow_mismatch: bool = False, dtype: jnp.dtype = jnp.float32
) -> InverseTable:
    """Open a table file (its provenance checked against ``params``) and load its inverse table."""
    from jaxcvt.tables.store import open_tables

    with open_tables(path, params, allow_mismatch=allow_mismatch) as t:
        return inverse_from_tables(t, dtype=dtype)


def _valid_groups(path: Path, column: str) -> Any:
    """The valid, non-NaN values of ``column`` of a drawbar Parquet file, one row group at a time."""
    import pyarrow.parquet as pq

    f = pq.ParquetFile(path)
    for i in range(f.num_row_groups):
        g = f.read_row_group(i, columns=[column, "valid"])
        x = g.column(column).to_numpy()
        x = x[g.column("valid").to_numpy() & ~np.isnan(x)]
        yield x.astype(np.float64)


def _file_stats(path: Path, column: str, bins: int = 1 << 16) -> dict[str, float]:
    """:meth:`DrawbarResult.valid_stats` of a file: two passes (moments and a histogram), then the median's bin."""
    n, total, lo, hi = 0, 0.0, math.inf, -math.inf
    for x in _valid_groups(path, column):
        if x.size:
            n, total = n + x.size, total + float(x.sum())
            lo, hi = min(lo, float(x.min())), max(hi, float(x.max()))
    if n == 0:
        return {"count": 0}
    edges = np.linspace(lo, hi, bins + 1)
    hist = np.zeros(bins, np.int64)
    for x in _valid_groups(path, column):
        hist += np.histogram(x, bins=edges)[0]
    cum = np.cumsum(hist)
    ranks = ((n - 1) // 2, n // 2)  # the two middle ranks (np.median's rule)
    picked = []
    for r in ranks:
        b = int(np.searchsorted(cum, r + 1))
        below = int(cum[b - 1]) if b else 0
        inside = np.sort(
            np.concatenate(
                [x[(x >= edges[b]) & ((x < edges[b + 1]) | (b == bins - 1))] for x in _valid_groups(path, column)]
            )
        )
        picked.append(float(inside[r - below]))
    return {"count": n, "mean": total / n, "median": 0.5 * (picked[0] + picked[1]), "max": hi}


@dataclass
class DrawbarResult:
    """The estimate of one log and what each stage reported.

    ``samples``: the estimated rows; ``None`` when they were streamed to a file
    (:meth:`Pipeline.stream_log`), where ``valid_values`` holds what the summary prints.
    """

    samples: pd.DataFrame | None
    decode: Any
    prep: Any
    estimate: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)
    rows_path: Path | None = None  # where streamed rows went

    def valid_stats(self, column: str) -> dict[str, float]:
        """Count, mean, median and max of ``column`` over the valid samples with a number (NaN excluded).

        Streamed rows are read back from their file a row group at a time; the median is then found
        by narrowing a histogram to the bin that holds it (exact, in bounded memory).
        """
        if self.samples is not None:
            df = self.samples
            x = df.loc[df["valid"].to_numpy(bool), column].to_numpy(np.float64)
            x = x[~np.isnan(x)]
            if not x.size:
                return {"count": 0}
            return {"count": int(x.size), "mean": float(x.mean()), "median": float(np.median(x)), "max": float(x.max())}
        if self.rows_path is None:
            return {"count": 0}
        return _file_stats(self.rows_path, column)

    def summary(self) -> dict[str, Any]:
        stats = self.decode
        return {
            **self.meta,
            "frames": getattr(stats, "frames", None),
            "prep": self.prep.to_dict() if hasattr(self.prep, "to_dict") else self.prep,
            "estimate": self.estimate,
        }


def machine_fit_counts(
    n_moving: int, n_unmatched_moving: int, summary: dict[str, Any], params: Params
) -> dict[str, Any]:
    """:func:`machine_fit` from its two counts (a stream adds them up chunk by chunk)."""
    share = n_unmatched_moving / n_moving if n_moving else float("nan")
    summary["unmatched_moving"] = int(n_unmatched_moving)
    summary["unmatched_share_of_moving"] = share
    words: list[str] = list(summary.get("warnings", []))
    if n_moving == 0:
        words.append(
            f"no moving samples (ground speed below {units.m_s_to_kmh(params.estimate.V_grd_min):g} km/h "
            "throughout, or no ground speed): no drawbar force estimated"
        )
    elif share > MISMATCH_SHARE:
        words.append(
            f"{100 * share:.0f} % of the {n_moving} moving samples fall on unreachable or mode-mismatch cells or "
            f"outside the table: the log may not come from the machine of the parameter file "
            f"({params.machine.name}, {params.source})"
        )
    summary["warnings"] = words
    return summary


def _fit_counts(rows: Mapping[str, Any], params: Params) -> tuple[int, int]:
    flags = np.asarray(rows["flags"]).astype(np.int64)
    moving = np.asarray(rows["V_grd"], dtype=np.float64) >= params.estimate.V_grd_min
    bad = (flags & UNMATCHED_FLAGS) != 0
    return int(moving.sum()), int((bad & moving).sum())


def machine_fit(df: pd.DataFrame | Mapping[str, np.ndarray], summary: dict[str, Any], params: Params) -> dict[str, Any]:
    """Whether the log looks like the parameter file's machine; adds words to the estimate ``summary``.

    Among the moving samples (ground speed at or above ``estimate.V_grd_min``), the share that
    falls on unreachable or mode-mismatch cells or outside the table: a log of another tractor
    (other gear ratios, another engine) lands there. Above :data:`MISMATCH_SHARE` the summary
    says the log may not come from the machine of the parameter file, naming it; a log without
    moving samples says so in words. ``df``: estimated rows, a frame or columns.
    """
    return machine_fit_counts(*_fit_counts(df, params), summary, params)


class ChunkPreprocessor(Protocol):
    """What :class:`PipelineStream` needs of a preprocessor: push decoded samples, pull 100 Hz rows.

    :class:`jaxcvt.prep.CausalPreprocessor` (live, ``--causal``) and
    :class:`jaxcvt.prep.streaming.StreamingPreprocessor` (zero-phase, bounded memory) are two.
    """

    @property
    def report(self) -> PrepReport: ...
    def push(self, spn: int, source_address: int, time: Any, value: Any) -> None: ...
    def pull_columns(self, until_time: float) -> Columns: ...
    def finish_columns(self) -> Columns: ...


class PipelineStream:
    """The chunk interface: push chunks of decoded signals, pull estimated rows (state carried inside).

    ``push(new)`` takes ``{(spn, sa): (time, value)}`` (what :meth:`jaxcvt.can.decode.Decoder.feed`
    returns); ``pull(until)`` preprocesses the rows complete up to log time ``until`` and returns
    their estimate (:data:`jaxcvt.estimate.ESTIMATE_COLUMNS`); ``finish()`` the last rows. The counts
    of every pulled row add up to :meth:`summary`, which equals the whole log's.
    """

    def __init__(self, pipeline: Pipeline, pre: ChunkPreprocessor, *, padded: bool | int = False) -> None:
        self.pipeline = pipeline
        self.pre = pre
        self.padded = padded
        self.tally = EstimateTally(float(pipeline.params.estimate.V_grd_min))
        self._moving = 0
        self._unmatched = 0

    @property
    def report(self) -> PrepReport:
        """The preprocessor's report (so far)."""
        return self.pre.report

    def push(self, new: Mapping[Key, tuple[np.ndarray, np.ndarray]]) -> None:
        """Add one chunk of decoded samples (SI units), any number of (SPN, source address) keys."""
        for (spn, sa), (t, v) in new.items():
            self.pre.push(spn, sa, t, v)

    def pull(self, until_time: float) -> Columns:
        """The estimated rows of every grid time up to ``until_time`` not emitted yet."""
        return self._estimate(self.pre.pull_columns(until_time))

    def finish(self) -> Columns:
        """End of the stream: the estimated rows the preprocessor still holds."""
        return self._estimate(self.pre.finish_columns())

    def _estimate(self, prep: Columns) -> Columns:
        out = self.pipeline.estimate(prep, padded=self.padded)
        if n_rows(out):
            self.tally.add(out)
            m, u = _fit_counts(out, self.pipeline.params)
            self._moving += m
            self._unmatched += u
        return out

    def summary(self, warnings: list[str] | None = None) -> dict[str, Any]:
        """The estimate's counts over every row pulled so far, with :func:`machine_fit`'s words."""
        s = self.tally.summary()
        s["warnings"] = list(warnings if warnings is not None else self.pre.report.warnings)
        return machine_fit_counts(self._moving, self._unmatched, s, self.pipeline.params)


@dataclass
class Pipeline:
    """Parameters, inverse table and estimation constants: decode -> preprocess -> estimate, once for all.

    Build with :meth:`load` (table file resolved, provenance checked) or directly from a loaded
    table. ``brixius`` (in ``meta``) says which traction model the constants carry.
    """

    params: Params
    table: InverseTable
    consts: DrawbarConstants
    dtype: Any = jnp.float32
    brixius: bool = False
    tables_path: Path | None = None

    @classmethod
    def from_table(
        cls, params: Params, table: InverseTable, *, brixius: bool = False, dtype: Any = jnp.float32
    ) -> Pipeline:
        """A pipeline over a loaded inverse table (the constants from ``params``)."""
        return cls(params, table, constants_from_params(params, brixius=brixius, dtype=dtype), dtype, brixius)

    @classmethod
    def load(
        cls,
        params: Params,
        tables: str | Path | None = None,
        cache_dir: str | Path | None = None,
        *,
        allow_mismatch: bool = False,
        brixius: bool = False,
        progress: bool = True,
    ) -> Pipeline:
        """Resolve the table (``tables`` or the cache, built when missing), load its inverse table."""
        path = resolve_tables(params, tables, cache_dir, progress=progress)
        pipe = cls.from_table(params, estimation_table(path, params, allow_mismatch=allow_mismatch), brixius=brixius)
        pipe.tables_path = path
        return pipe

    # ------------------------------------------------------------------ per chunk

    def estimate(self, prep: Columns, *, padded: bool | int = False) -> Columns:
        """Estimated rows of preprocessed rows (arrays in, arrays out).

        ``padded=True``: cut into chunks of at most :data:`MAX_BUCKET` rows, each padded to a power
        of two (a live stream's few compiled shapes); ``padded=N``: chunks of ``N`` rows, the last
        padded (one compiled shape for a streamed log's blocks); else chunks of :data:`ESTIMATE_CHUNK`.
        """
        n = n_rows(prep)
        if n == 0:
            return empty_estimate()
        step = (MAX_BUCKET if padded is True else int(padded)) if padded else ESTIMATE_CHUNK
        if n <= step and not padded:
            return estimate_columns(prep, self.table, self.consts, dtype=self.dtype)
        parts = []
        for a in range(0, n, step):
            chunk = take_rows(prep, slice(a, a + step))
            m = n_rows(chunk)
            if padded:
                chunk = pad_columns(chunk, bucket(m) if padded is True else step)
            out = estimate_columns(chunk, self.table, self.consts, dtype=self.dtype)
            parts.append(take_rows(out, slice(0, m)) if padded else out)
        return concat_columns(parts)

    def warm_up(self, prep_columns: tuple[str, ...], max_rows: int = MAX_BUCKET) -> None:
        """Compile the padded estimate for every bucket size up to ``max_rows`` (before a live stream)."""
        dtypes = {"four_wd": np.bool_, "pto": np.bool_, "segment": np.int64, "flags": np.uint32}
        empty: Columns = {c: np.zeros(0, dtype=dtypes.get(c, np.float64)) for c in prep_columns}
        size = MIN_BUCKET
        while size <= bucket(max_rows):
            estimate_columns(pad_columns(empty, size), self.table, self.consts, dtype=self.dtype)
            size *= 2

    def stream(self, pre: ChunkPreprocessor, *, padded: bool | int = False) -> PipelineStream:
        """The chunk interface over a preprocessor (see :class:`PipelineStream`; ``padded``: :meth:`estimate`'s)."""
        return PipelineStream(self, pre, padded=padded)

    # ------------------------------------------------------------------ whole logs

    def run(
        self,
        decoded: Any,
        *,
        causal: bool = False,
        gnss: Any = None,
        four_wd: str | None = None,
        pto: str | None = None,
        stages: dict[str, float] | None = None,
    ) -> tuple[Columns, PrepReport, dict[str, Any]]:
        """A whole decoded log: (estimated rows, the preprocessing report, the estimate summary).

        ``stages`` gets the CPU seconds of ``prep`` and ``estimate`` (the fleet's stage shares).
        """
        from jaxcvt.prep import preprocess_columns

        clock = time.process_time()
        prep, rep = preprocess_columns(decoded, self.params, causal=causal, gnss=gnss, four_wd=four_wd, pto=pto)
        if stages is not None:
            stages["prep"], clock = time.process_time() - clock, time.process_time()
        out = self.estimate(prep)
        if stages is not None:
            stages["estimate"] = time.process_time() - clock
        tally = EstimateTally(float(self.params.estimate.V_grd_min))
        tally.add(out)
        summary = tally.summary()
        summary["warnings"] = list(rep.warnings)
        machine_fit(out, summary, self.params)
        return out, rep, summary

    def run_log(
        self,
        log: str | Path,
        *,
        dbc: Any = None,
        causal: bool = False,
        skip_bad: bool = False,
        gnss: Any = None,
        fmt: str | None = None,
        columns: Any = None,
        four_wd: str | None = None,
        pto: str | None = None,
    ) -> DrawbarResult:
        """Decode ``log`` (or read a decoded table), preprocess it at 100 Hz and estimate (:func:`drawbar_from_log`)."""
        from jaxcvt.exports import open_signals

        decoded = open_signals(log, dbc=dbc, params=self.params, skip_bad=skip_bad, fmt=fmt, columns=columns)
        out, rep, summary = self.run(decoded, causal=causal, gnss=gnss, four_wd=four_wd, pto=pto)
        meta = {
            "log": str(log),
            "causal": causal,
            "traction_model": "brixius" if self.brixius else "eq6-fit",
            "filter": rep.filter,
        }
        columns_read = getattr(decoded, "table", None)  # a decoded table: its columns used and ignored
        if columns_read is not None:
            meta["table"] = columns_read.to_dict()
        df = pd.DataFrame(out, columns=list(ESTIMATE_COLUMNS))
        return DrawbarResult(df, decoded.stats, rep, summary, meta)

    def stream_log(
        self,
        log: str | Path,
        out: str | Path,
        *,
        dbc: Any = None,
        skip_bad: bool = False,
        gnss: Any = None,
        fmt: str | None = None,
        four_wd: str | None = None,
        pto: str | None = None,
        chunk_frames: int = 1 << 18,
        block_s: float | None = None,
        progress: bool = False,
    ) -> DrawbarResult:
        """:meth:`run_log` in bounded memory: the estimated rows go to Parquet ``out`` in row groups.

        Two passes over the log: the first decodes it to count (the sources, the pinion-speed mode
        and the input rate the whole-log path chooses from the whole log, :mod:`jaxcvt.prep.streaming`),
        the second decodes again and streams decode -> zero-phase preprocessing -> estimate ->
        Parquet, holding a block of rows at a time. The rows equal :meth:`run_log`'s to 1e-6 of each
        signal's range; the summary's counts are equal. A CAN log only (a decoded table is read whole).
        """
        from tqdm.auto import tqdm

        from jaxcvt.can.decode import Decoder
        from jaxcvt.can.readers import ReadReport, iter_log
        from jaxcvt.estimate import DRAWBAR_UNITS
        from jaxcvt.io import ParquetRowGroupWriter
        from jaxcvt.prep.streaming import BLOCK_S, StreamCensus, open_stream

        census = StreamCensus()
        decoder = Decoder(dbc, self.params.can, keep_series=False)
        read = ReadReport()
        name = Path(log).name
        with tqdm(desc=f"count {name}", unit=" frames", unit_scale=True, disable=not progress) as bar:
            for frames in iter_log(log, fmt=fmt, skip_bad=skip_bad, chunk_frames=chunk_frames, report=read):
                census.add(decoder.feed(frames))
                bar.update(len(frames))
        decoded = decoder.finish()
        census.name({k: s.name for k, s in decoded.series.items()})
        pre = open_stream(census, self.params, gnss=gnss, four_wd=four_wd, pto=pto, block_s=block_s or BLOCK_S)
        stream = self.stream(pre, padded=STREAM_ESTIMATE_ROWS)
        decoder = Decoder(dbc, self.params.can, keep_series=False)
        with ParquetRowGroupWriter(out, ESTIMATE_COLUMNS, DRAWBAR_UNITS) as writer:
            with tqdm(desc=f"estimate {name}", unit=" frames", unit_scale=True, disable=not progress) as bar:
                for frames in iter_log(log, fmt=fmt, skip_bad=skip_bad, chunk_frames=chunk_frames):
                    stream.push(decoder.feed(frames))
                    writer.write(stream.pull(float(np.nanmax(frames.timestamp))))
                    bar.update(len(frames))
            writer.write(stream.finish())
            decoder.finish()
            meta = {
                "log": str(log),
                "causal": False,
                "traction_model": "brixius" if self.brixius else "eq6-fit",
                "filter": pre.report.filter,
                "streamed": True,
            }
            result = DrawbarResult(None, decoded.stats, pre.report, stream.summary(), meta)
            writer.meta = result.summary()
        result.rows_path = Path(out)
        return result


def drawbar_from_log(
    log: str | Path,
    params: Params,
    table: InverseTable,
    *,
    dbc: Any = None,
    causal: bool = False,
    skip_bad: bool = False,
    gnss: Any = None,
    brixius: bool = False,
    fmt: str | None = None,
    columns: Any = None,
    four_wd: str | None = None,
    pto: str | None = None,
) -> DrawbarResult:
    """Decode ``log`` (or read a decoded table), preprocess it at 100 Hz, and estimate drawbar force, slip and SFC.

    ``columns``: a decoded table's column mapping (docs/formats.md); ``four_wd``/``pto``: ``on``,
    ``off`` or ``unknown`` where the log sends no such state. :meth:`Pipeline.run_log`.
    """
    return Pipeline.from_table(params, table, brixius=brixius).run_log(
        log,
        dbc=dbc,
        causal=causal,
        skip_bad=skip_bad,
        gnss=gnss,
        fmt=fmt,
        columns=columns,
        four_wd=four_wd,
        pto=pto,
    )
