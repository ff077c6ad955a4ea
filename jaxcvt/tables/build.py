"""Build a table file: solve every (T_ice, omega_ice, lam, stage) and stream it into HDF5.

:func:`build_tables` is what ``jaxcvt tables build`` runs. Memory stays bounded: blocks of
T_ice rows are solved, handed to a writer thread (HDF5 compression overlaps the next solve),
written and dropped; the inverse table is then built block by block from the rows already in
the file. :func:`build_or_load_cached` keeps one file per parameter hash in a cache folder.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import math
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import numpy as np
from tqdm.auto import tqdm

from jaxcvt import __version__
from jaxcvt.config import Params
from jaxcvt.errors import TableError
from jaxcvt.hydro.snn import load_nets
from jaxcvt.tables.dtypes import DEFAULT_TABLE_DTYPE
from jaxcvt.tables.engine import BlockResult, GridSolver, iter_stage_blocks, to_device_dtype
from jaxcvt.tables.grid import GridAxes, grid_axes, omega_pin_axis
from jaxcvt.tables.inverse import fold_bits, invert_block
from jaxcvt.tables.store import FORMAT, FORMAT_VERSION, TableWriter, expected_digest, open_tables, solver_code
from jaxcvt.transmission.flags import limit_names
from jaxcvt.transmission.layout import resolve_stages
from jaxcvt.transmission.model import STEPPER, make_model
from jaxcvt.transmission.summary import model_summary

__all__ = ["BuildReport", "build_or_load_cached", "build_tables", "table_digest"]

_INVERSE_INPUTS = ("omega_pin", "T_pin", "eta_total", "p", "converged", "limits")


@dataclass
class BuildReport:
    """What a build did: where the file is, how long it took, how the points came out."""

    path: Path
    n_points: int
    build_s: float
    solve_s: float
    compile_s: float
    write_s: float
    inverse_s: float
    n_converged: int
    n_second_pass: int
    limit_counts: dict[str, int] = field(default_factory=dict)
    n_devices: int = 1
    dtype: str = "float32"
    solve_cpu_s: float = math.nan
    n_float64_pass: int = 0
    mean_iterations: float = math.nan
    lane_use: float = math.nan

    @property
    def points_per_s(self) -> float:
        return self.n_points / self.solve_s if self.solve_s > 0 else math.nan

    def as_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "n_points": self.n_points,
            "build_s": self.build_s,
            "solve_s": self.solve_s,
            "compile_s": self.compile_s,
            "write_s": self.write_s,
            "inverse_s": self.inverse_s,
            "points_per_s": self.points_per_s,
            "converged_share": self.n_converged / max(self.n_points, 1),
            "second_pass_share": self.n_second_pass / max(self.n_points, 1),
            "limit_counts": dict(self.limit_counts),
            "n_devices": self.n_devices,
            "dtype": self.dtype,
            "solve_cpu_s": self.solve_cpu_s,
            # CPU seconds per wall second during the solve (compile included): how much of the cores it used
            "cores_used": self.solve_cpu_s / self.solve_s if self.solve_s > 0 else math.nan,
            "mean_iterations": self.mean_iterations,
            "n_float64_pass": self.n_float64_pass,
            "lane_use": self.lane_use,
        }


def table_digest(params: Params, *, lossless: bool = False, nets_dir: str | Path | None = None) -> str:
    """``params_sha256`` of a table: the table-shaping sections plus the nets' weights (or "lossless")."""
    return expected_digest(params, nets_dir, lossless=lossless)


def _stage_attrs(params: Params) -> list[dict[str, Any]]:
    """The attributes of every /stageK group (docs/tables.md)."""
    out = []
    for number, st in enumerate(resolve_stages(params), start=1):
        out.append(
            {
                "member": str(st.member),
                "tau": float(st.tau),
                "k": float(st.k),
                "lam_start": float(st.lam_start),
                "lam_end": float(st.lam_end),
                "sweep": "descending" if st.lam_start > st.lam_end else "ascending",
                "index": int(st.index),
                "number": number,
            }
        )
    return out


def _params_attrs(params: Params) -> dict[str, Any]:
    """The /params attributes (SI): the model's constants (``model_summary``), the driveline's gear counts
    and efficiency, and the engine's full-load curve (not table-shaping; for derived figures such as the
    maximum-power point)."""
    dl = params.driveline
    return {
        **model_summary(params),
        "eta_m": dl.eta_m,
        "n_gears_2wd": dl.n_gears_2wd,
        "n_gears_4wd": dl.n_gears_4wd,
        "engine_full_load_speed": np.asarray(params.engine.full_load_speed, dtype=np.float64),
        "engine_full_load_torque": np.asarray(params.engine.full_load_torque, dtype=np.float64),
        "engine_P_max": params.engine.P_max,
    }


class _Writer:
    """Background HDF5 writer: compression of one block overlaps the solve of the next."""

    def __init__(self, writer: TableWriter) -> None:
        self.writer = writer
        self.q: queue.Queue[BlockResult | None] = queue.Queue(maxsize=2)
        self.error: BaseException | None = None
        self.busy_s = 0.0
        self.thread = threading.Thread(target=self._run, name="jaxcvt-h5-writer", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while True:
            item = self.q.get()
            if item is None:
                return
            if self.error is not None:
                continue
            t0 = time.perf_counter()
            try:
                self.writer.write_stage_block(item.stage, item.t0, item.fields)
            except BaseException as exc:  # re-raised in the main thread by close()
                self.error = exc
            self.busy_s += time.perf_counter() - t0

    def put(self, block: BlockResult) -> None:
        if self.error is not None:
            raise self.error
        self.q.put(block)

    def close(self) -> None:
        self.q.put(None)
        self.thread.join()
        if self.error is not None:
            raise self.error


@dataclass
class _Tally:
    """What the build counts while the blocks stream past: converged points, bits, the top pinion speed."""

    n_converged: int = 0
    limit_counts: dict[int, int] = field(default_factory=lambda: dict.fromkeys(limit_names(), 0))
    omega_pin_max: float = -math.inf

    def add(self, fields: dict[str, np.ndarray]) -> None:
        self.n_converged += int(np.count_nonzero(fields["converged"]))
        lim = fields["limits"]
        for bit in self.limit_counts:
            self.limit_counts[bit] += int(np.count_nonzero(lim & bit))
        w = fields["omega_pin"]
        if np.isfinite(w).any():
            self.omega_pin_max = max(self.omega_pin_max, float(np.nanmax(w)))

    def named_counts(self) -> dict[str, int]:
        names = limit_names()
        return {names[bit]: c for bit, c in self.limit_counts.items()}


def _root_attrs(
    params: Params, digest: str, dtype: str, lossless: bool, planetary_losses: str | None, solver: GridSolver
) -> dict[str, Any]:
    """The provenance attributes of the file's root (docs/tables.md "Root attributes"), before the solve."""
    return {
        "format": FORMAT,
        "format_version": np.int32(FORMAT_VERSION),
        "jaxcvt_version": __version__,
        "solver_code": solver_code(),
        "params_toml": params.text,
        "params_source": str(params.source),
        "params_sha256": digest,
        "dtype": dtype,
        "toll": float(params.grid.toll),
        "max_iter": np.int32(params.grid.max_iter),
        "first_pass_max_iter": np.int32(solver.first_cap),
        "lossless": bool(lossless),
        "planetary_losses": str(planetary_losses or params.transmission.planetary_losses),
        "created_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "jax_version": jax.__version__,
        "device": str(solver.devices[0].device_kind) + f" x{solver.n_dev}",
    }


#: The float64 pass solves its points in chunks of this many (a few compiled shapes per build).
_STRAGGLER_CHUNK = 1024


class _Float64Pass:
    """The points a float32 solve leaves unconverged (about 0.01 %, at the pinion's standstill, where one
    ulp of flicker in an efficiency moves omega_pin by more than the tolerance: docs/model.md section 8)
    solved again from scratch in float64 with the same solver, and stored rounded to float32."""

    def __init__(self, params: Params, lossless: bool, nets_dir: str | Path | None, planetary_losses: str | None):
        self.args = (params, lossless, nets_dir, planetary_losses)
        self.solver: GridSolver | None = None
        self.n_points = 0
        self.n_converged = 0

    def _solver(self) -> GridSolver:
        if self.solver is None:
            params, lossless, nets_dir, planetary_losses = self.args
            jd = to_device_dtype("float64")  # switches JAX's x64 mode on (as check 7 does)
            nets = None if lossless else load_nets(nets_dir, dtype=jd)
            model = make_model(params, nets, dtype=jd, lossless=lossless, planetary_losses=planetary_losses)
            self.solver = GridSolver(model, STEPPER, batch_size=256, max_iter=params.grid.max_iter)
        return self.solver

    def apply(self, block: BlockResult, axes: GridAxes, stage_index: int) -> None:
        f = block.fields
        bad = ~f["converged"]
        n = int(np.count_nonzero(bad))
        if n == 0:
            return
        iT, iW, iL = np.nonzero(bad)
        f32 = f["omega_pin"].dtype
        # the stored table's own inputs (its axes in its dtype), solved in float64
        inputs = [
            a.astype(f32).astype(np.float64) for a in (axes.T_ice[block.t0 + iT], axes.omega_ice[iW], axes.lam[iL])
        ]
        n_pad = -(-n // _STRAGGLER_CHUNK) * _STRAGGLER_CHUNK
        T, W, L = (np.concatenate([a, np.full(n_pad - n, a[0])]) for a in inputs)
        res = self._solver().solve(T, W, L, np.full(n_pad, stage_index, np.int32))
        for name, v in res.items():
            f[name][bad] = v[:n].astype(f[name].dtype)
        self.n_points += n
        self.n_converged += int(np.count_nonzero(res["converged"][:n]))


def _solve_forward(
    writer: TableWriter,
    solver: GridSolver,
    axes: GridAxes,
    stage_attrs: list[dict[str, Any]],
    block_points: int,
    progress: bool,
    float64_pass: _Float64Pass | None = None,
) -> tuple[_Tally, float]:
    """Solve every stage block by block into the forward datasets; returns the tally and the writer's busy time."""
    tally = _Tally()
    bg = _Writer(writer)
    try:
        n_total = axes.n_points * len(stage_attrs)
        with tqdm(total=n_total, unit="pt", unit_scale=True, desc="tables", disable=not progress) as bar:
            blocks = iter_stage_blocks(
                solver,
                axes.T_ice,
                axes.omega_ice,
                axes.lam,
                [int(a["index"]) for a in stage_attrs],
                dtype=writer.float_dtype,
                block_points=block_points,
                on_block=bar.update,
            )
            descending = {int(a["number"]): a["sweep"] == "descending" for a in stage_attrs}
            index = {int(a["number"]): int(a["index"]) for a in stage_attrs}
            for block in blocks:
                if float64_pass is not None:
                    float64_pass.apply(block, axes, index[block.stage])
                # bit 512 on the folds of omega_pin along the sweep (docs/model.md#light-overrun-near-geared-neutral)
                block.fields["limits"] = fold_bits(block.fields, descending[block.stage])
                tally.add(block.fields)
                bg.put(block)
    finally:
        bg.close()
    return tally, bg.busy_s


def build_tables(
    params: Params,
    out: str | Path,
    *,
    dtype: str = DEFAULT_TABLE_DTYPE,
    lossless: bool = False,
    nets_dir: str | Path | None = None,
    planetary_losses: str | None = None,
    first_pass_max_iter: int | None = 12,
    batch_size: int | None = None,
    block_points: int = 1 << 19,
    compression: str | None = "gzip",
    progress: bool = True,
    axes: GridAxes | None = None,
) -> BuildReport:
    """Solve the grid of ``params`` (every stage) and write the table file ``out`` atomically.

    ``lossless`` sets every efficiency to 1 (check 1 of docs/model.md#physical-checks);
    ``axes`` overrides the grid of the parameter file (tests use small grids; the file then
    records those axes, and ``params_sha256`` still hashes the parameter file).
    """
    t_build = time.perf_counter()
    jdtype = to_device_dtype(dtype)
    axes = axes if axes is not None else grid_axes(params.grid)
    stage_attrs = _stage_attrs(params)
    nets = None if lossless else load_nets(nets_dir, dtype=jdtype)
    digest = table_digest(params, lossless=lossless, nets_dir=nets_dir)
    model = make_model(params, nets, dtype=jdtype, lossless=lossless, planetary_losses=planetary_losses)
    solver = GridSolver(
        model,
        STEPPER,
        batch_size=batch_size or params.grid.batch_size,
        max_iter=params.grid.max_iter,
        first_pass_max_iter=first_pass_max_iter,
    )
    with TableWriter(
        out,
        T_ice=axes.T_ice,
        omega_ice=axes.omega_ice,
        lam=axes.lam,
        float_dtype=np.dtype(dtype),
        root_attrs=_root_attrs(params, digest, dtype, lossless, planetary_losses, solver),
        params_attrs=_params_attrs(params),
        stage_attrs=stage_attrs,
        compression=compression,
    ) as writer:
        straggle = _Float64Pass(params, lossless, nets_dir, planetary_losses) if dtype == "float32" else None
        tally, write_s = _solve_forward(writer, solver, axes, stage_attrs, block_points, progress, straggle)
        t_inv = time.perf_counter()
        _write_inverse(writer, stage_attrs, axes, tally.omega_pin_max, params.grid.omega_pin_step, progress)
        inverse_s = time.perf_counter() - t_inv
        stats = solver.stats
        n_points = axes.n_points * len(stage_attrs)
        writer.set_attrs(
            {
                "n_points": np.int64(n_points),
                "converged_share": tally.n_converged / n_points,
                "second_pass_share": stats.n_second_pass / max(stats.n_points, 1),
                "solve_s": stats.solve_s,
                "compile_s": stats.compile_s,
                "float64_pass_points": np.int64(straggle.n_points if straggle else 0),
                "float64_pass_converged": np.int64(straggle.n_converged if straggle else 0),
                "build_s": time.perf_counter() - t_build,
                **{f"count_{name}": np.int64(c) for name, c in tally.named_counts().items()},
            }
        )
        path = writer.commit()
    return BuildReport(
        path=path,
        n_points=n_points,
        build_s=time.perf_counter() - t_build,
        solve_s=stats.solve_s,
        compile_s=stats.compile_s,
        write_s=write_s,
        inverse_s=inverse_s,
        n_converged=tally.n_converged,
        n_second_pass=stats.n_second_pass,
        limit_counts=tally.named_counts(),
        n_devices=solver.n_dev,
        dtype=dtype,
        solve_cpu_s=stats.solve_cpu_s,
        mean_iterations=stats.point_iterations / max(stats.n_points, 1),
        lane_use=stats.point_iterations / stats.lane_steps if stats.lane_steps else math.nan,
        n_float64_pass=straggle.n_points if straggle else 0,
    )


def _write_inverse(
    writer: TableWriter,
    stage_attrs: list[dict[str, Any]],
    axes: GridAxes,
    omega_pin_max: float,
    step: float,
    progress: bool,
) -> None:
    """Invert every stage's omega_pin(lam) curves, rows of T_ice at a time, from the file being written."""
    try:
        targets = omega_pin_axis(omega_pin_max, step)
    except ValueError as exc:
        raise TableError(f"{writer.path}: cannot build the inverse table: {exc}") from None
    writer.create_inverse(
        targets,
        {
            "omega_pin_step": float(step),
            "overlap_rule": "lowest stage kept, bit 64 set",
            "unreachable": "NaN, stage 0, converged false, limits 0",
        },
    )
    nT = axes.T_ice.size
    rows = 8
    for t0 in tqdm(range(0, nT, rows), desc="inverse", unit="row", unit_scale=rows, disable=not progress):
        t1 = min(t0 + rows, nT)
        per_stage = []
        for attrs in stage_attrs:
            blk = writer.read_stage_block(int(attrs["number"]), t0, t1, _INVERSE_INPUTS)
            lam = axes.lam
            if attrs["sweep"] == "descending":
                blk = {k: v[..., ::-1] for k, v in blk.items()}
                lam = lam[::-1]
            per_stage.append((blk["omega_pin"], blk, lam))
        writer.write_inverse_block(t0, invert_block(per_stage, targets))


@contextlib.contextmanager
def _locked(lock_path: Path) -> Iterator[None]:
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def build_or_load_cached(
    params: Params,
    cache_dir: str | Path,
    *,
    dtype: str = DEFAULT_TABLE_DTYPE,
    lossless: bool = False,
    nets_dir: str | Path | None = None,
    progress: bool = False,
    **build_kwargs: Any,
) -> Path:
    """Path of a table for ``params`` in ``cache_dir``, building it first if none matches.

    Files are named by the parameter hash (``<sha256[:16]>-<dtype>[-lossless].h5``); a file lock
    makes concurrent callers (test workers, parallel commands) build once and share it. A cached file
    built for other parameters or nets, or by other solver code (``solver_code``), is rebuilt.
    """
    digest = table_digest(params, lossless=lossless, nets_dir=nets_dir)
    cache = Path(cache_dir)
    name = f"{digest[:16]}-{dtype}{'-lossless' if lossless else ''}.h5"
    path = cache / name
    with _locked(cache / f".{name}.lock"):
        if path.is_file():
            try:
                with open_tables(path, params, nets_dir=nets_dir, digest=digest):
                    return path
            except TableError:
                path.unlink(missing_ok=True)  # damaged or stale: rebuild
        build_tables(params, path, dtype=dtype, lossless=lossless, nets_dir=nets_dir, progress=progress, **build_kwargs)
    return path
