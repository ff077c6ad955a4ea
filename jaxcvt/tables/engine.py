"""The vectorised grid solve: one per-point function mapped over blocks of the grid.

The physics lives in :func:`jaxcvt.transmission.model.solve_point` (one operating point);
this module only applies it from outside (architecture.md).

The solver's own functions come as a :class:`~jaxcvt.transmission.model.PointStepper` (the loop of
``solve_point`` taken apart: init, one step, the condition, finish). They run in a *lane pool*
(docs/tables.md#how-the-grid-is-solved): ``lanes`` points iterate side by side, vmapped; every
``steps`` iterations the lanes whose point stopped are finished, written to their place in the output
and refilled with the next points, so a lane never idles for a slow neighbour and no point is
solved twice. Every point follows exactly its own loop, so the result equals ``vmap(solve_point)``.
One pass, one compiled program per block shape.

Any other per-point function (``PointFn``, e.g. a test problem) runs the older two-pass scheme:

* ``lax.map(point_fn, xs, batch_size=B)``: lax.map vmaps the per-point function itself over
  batches of B points and scans over the batches, so a slow lane stalls only its own batch;
* jit-compiled once per shape (the model is an argument, not a baked-in constant);
* sharded over every local device with ``shard_map`` on the flat point axis (GPUs, or CPU
  devices made with ``--cpu-devices N``);
* two passes (docs/model.md#design-history): every point first runs with a low iteration cap; the
  few that have not converged are gathered into dense batches and solved again from scratch
  with the full cap. A point that converged in the first pass stopped by the same rule it
  would have stopped by under the full cap, so the result equals a single pass exactly.
  The cap is the Model's ``max_iter`` array, so every pass runs the same compiled program
  on fixed-size chunks (one compile per build);
* blocks are ordered lam-major (all (T_ice, omega_ice) of one lam together), so the slow
  lam values (geared neutral, the pinion's standstill) fill their own batches.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import Mesh, PartitionSpec
from jax.stages import Compiled, Wrapped
from jaxtyping import Array, Float, Int

from jaxcvt.errors import SolverError
from jaxcvt.tables.dtypes import TABLE_DTYPES
from jaxcvt.transmission.model import PointStepper

__all__ = [
    "BlockResult",
    "GridSolver",
    "PointFn",
    "SolveStats",
    "configure_cpu_devices",
    "iter_stage_blocks",
]


#: Batches per compiled call: enough work per dispatch, few padded points in the small second pass.
CHUNK_BATCHES = 16
#: Iterations between two refills of the lane pool (measured in docs/tables.md#where-the-time-goes:
#: finishing and refilling cost about one iteration of every lane, a stopped lane idles until the refill).
POOL_STEPS = 2
#: Lanes finished and refilled per round, as a share of the lanes (a stopped lane beyond them waits a round).
POOL_SLOTS = 0.375


class PointFn(Protocol):
    """``point_fn(model, T_ice, omega_ice, lam, stage, *, max_iter=...)`` returning a NamedTuple of scalars."""

    def __call__(
        self, model: Any, T_ice: Array, omega_ice: Array, lam: Array, stage: Array, *, max_iter: int | None = None
    ) -> Any: ...


def configure_cpu_devices(n: int) -> None:
    """Split the host CPU into ``n`` JAX devices; must run before JAX creates its backends."""
    try:
        jax.config.update("jax_num_cpu_devices", int(n))
    except RuntimeError:  # the backends already exist: fine if they have the devices asked for
        have = len(jax.devices("cpu"))
        if have != n:
            raise SolverError(
                f"--cpu-devices {n}: JAX already started with {have} CPU device(s); set it before anything uses JAX"
            ) from None


@dataclass
class SolveStats:
    """What the solve did (per build): counts, time, the two passes."""

    n_points: int = 0
    n_second_pass: int = 0
    n_padded: int = 0
    compile_s: float = 0.0
    solve_s: float = 0.0
    solve_cpu_s: float = 0.0  # CPU seconds of the process (every thread) while solving, compile included
    first_pass_max_iter: int = 0
    max_iter: int = 0
    n_devices: int = 1
    lane_steps: int = 0  # lane pool: lane-iterations run (stopped lanes waiting for a refill included)
    point_iterations: int = 0  # iterations the points needed

    def as_dict(self) -> dict[str, Any]:
        return {
            "lane_steps": self.lane_steps,
            "point_iterations": self.point_iterations,
            "lane_use": self.point_iterations / self.lane_steps if self.lane_steps else None,
            "n_points": self.n_points,
            "n_second_pass": self.n_second_pass,
            "second_pass_share": self.n_second_pass / max(self.n_points, 1),
            "compile_s": self.compile_s,
            "solve_s": self.solve_s,
            "solve_cpu_s": self.solve_cpu_s,
            "cores_used": self.solve_cpu_s / self.solve_s if self.solve_s > 0 else None,
            "first_pass_max_iter": self.first_pass_max_iter,
            "max_iter": self.max_iter,
            "n_devices": self.n_devices,
            "n_padded": self.n_padded,
        }


class BlockResult(NamedTuple):
    """One solved block of one stage, on the table's layout (rows of T_ice, all omega_ice, all lam)."""

    stage: int  # 1-based stage number
    t0: int
    fields: dict[str, np.ndarray]  # each (n_rows, nW, nL)


class GridSolver:
    """Two-pass, jit-compiled, optionally sharded solve of flat point arrays."""

    def __init__(
        self,
        model: Any,
        point_fn: PointFn | PointStepper,
        *,
        batch_size: int,
        max_iter: int,
        first_pass_max_iter: int | None = 12,
        devices: list[Any] | None = None,
        pool_steps: int = POOL_STEPS,
    ) -> None:
        self.model = model
        self.point_fn = point_fn
        self.devices = devices if devices is not None else jax.local_devices()
        self.n_dev = len(self.devices)
        self.batch_size = int(batch_size)
        self.max_iter = int(max_iter)
        self.pool_steps = int(pool_steps)
        self.stepper = point_fn if isinstance(point_fn, PointStepper) else None
        if self.stepper is not None:
            first_pass_max_iter = None  # the pool runs every point to its own stop: one pass
        cap = self.max_iter if first_pass_max_iter is None else min(int(first_pass_max_iter), self.max_iter)
        #: iteration caps of the passes: the low first cap (if any), then the full cap
        self.caps = (cap, self.max_iter) if cap < self.max_iter else (self.max_iter,)
        self.first_cap = self.caps[0]
        #: points per call in every pass: whole batches on every device
        self.chunk = CHUNK_BATCHES * self.batch_size * self.n_dev
        self.stats = SolveStats(first_pass_max_iter=self.first_cap, max_iter=self.max_iter, n_devices=self.n_dev)
        # The cap is a field of the solver's Model (a traced array): one compiled program serves
        # every pass. A point function without such a model gets one static-cap program per pass.
        fields = getattr(model, "_fields", ())
        if "max_iter" in fields:
            dt = np.asarray(model.max_iter).dtype
            self._models = [model._replace(max_iter=np.asarray(c, dtype=dt)) for c in self.caps]
            self._fns = [self._make(None)] * len(self.caps)
        else:
            self._models = [model] * len(self.caps)
            self._fns = [self._make(c) for c in self.caps]
        self._compiled: dict[tuple[int, int], Compiled] = {}

    def _make(self, max_iter: int | None) -> Wrapped:
        point_fn = self.point_fn
        batch = self.batch_size
        run: Callable[..., Any]
        if isinstance(point_fn, PointStepper):
            run = _pool_program(point_fn, batch, self.pool_steps)
        else:

            def run(model: Any, T: Array, W: Array, L: Array, S: Array) -> Any:
                def one(x: tuple[Array, Array, Array, Array]) -> Any:
                    return point_fn(model, x[0], x[1], x[2], x[3], max_iter=max_iter)

                n = T.shape[0]
                return (
                    lax.map(one, (T, W, L, S), batch_size=min(batch, n)),
                    jnp.arange(n, dtype=jnp.int32),
                    jnp.zeros((1,), jnp.int32),
                )

        if self.n_dev > 1:
            mesh = Mesh(np.asarray(self.devices), ("points",))
            spec = PartitionSpec("points")
            run = jax.shard_map(
                run,
                mesh=mesh,
                in_specs=(PartitionSpec(), spec, spec, spec, spec),
                out_specs=spec,
                check_vma=False,
            )
        return jax.jit(run)

    @property
    def quantum(self) -> int:
        """Chunks are padded to a multiple of this (one batch on every device; the pool: one point per device)."""
        return self.n_dev if self.stepper is not None else self.batch_size * self.n_dev

    def _call(self, which: int, T: np.ndarray, W: np.ndarray, L: np.ndarray, S: np.ndarray) -> Any:
        fn = self._fns[which]
        model = self._models[which]
        key = (id(fn), T.shape[0])
        compiled = self._compiled.get(key)
        if compiled is None:
            t0 = time.perf_counter()
            compiled = fn.lower(model, T, W, L, S).compile()
            self.stats.compile_s += time.perf_counter() - t0
            self._compiled[key] = compiled
        return compiled(model, T, W, L, S)

    def solve(
        self,
        T: Float[np.ndarray, " n"],
        W: Float[np.ndarray, " n"],
        L: Float[np.ndarray, " n"],
        S: Int[np.ndarray, " n"],
    ) -> dict[str, np.ndarray]:
        """Solve ``n`` points (any n; chunks are padded); every PointState field as a NumPy array."""
        t_start = time.perf_counter()
        c_start = time.process_time()
        n = T.shape[0]
        q = self.quantum
        # one shape per n: the blocks of a build share it; the pool takes the whole block in one call
        chunk = -(-n // q) * q if self.stepper is not None else min(self.chunk, -(-n // q) * q)
        out: dict[str, np.ndarray] = {}
        todo = np.arange(n)
        for p in range(len(self.caps)):
            if p == 1:
                self.stats.n_second_pass += int(todo.size)
            # Dispatch every chunk of this pass first (JAX runs them asynchronously), then collect.
            pending = []
            for c0 in range(0, todo.size, chunk):
                part = todo[c0 : c0 + chunk]
                idx = np.concatenate([part, np.full(chunk - part.size, part[0], dtype=part.dtype)])
                self.stats.n_padded += int(chunk - part.size)
                pending.append((part, self._call(p, T[idx], W[idx], L[idx], S[idx])))
            for part, (res, order, rounds) in pending:
                got = jax.device_get(res)._asdict()
                # the pool returns each device's points in the order they stopped, with their local index
                local = chunk // self.n_dev
                order = np.asarray(jax.device_get(order)).reshape(self.n_dev, local)
                pos = (order + np.arange(self.n_dev)[:, None] * local).ravel()
                lanes = min(self.batch_size, local)
                self.stats.lane_steps += int(np.sum(jax.device_get(rounds))) * self.pool_steps * lanes
                if not out:
                    out = {name: np.empty(n, dtype=np.asarray(v).dtype) for name, v in got.items()}
                keep_ = pos < part.size
                for name, v in got.items():
                    out[name][part[pos[keep_]]] = np.asarray(v)[keep_]
            todo = np.flatnonzero(~out["converged"])
            if todo.size == 0:
                break
        self.stats.n_points += n
        if self.stepper is not None:
            self.stats.point_iterations += int(out["iterations"].sum(dtype=np.int64))
        self.stats.solve_s += time.perf_counter() - t_start
        self.stats.solve_cpu_s += time.process_time() - c_start
        return out


def _pool_program(stepper: PointStepper, lanes_max: int, steps: int) -> Callable[..., Any]:
    """The lane pool over flat point arrays (module docstring): returns (every PointState field of every
    point, the number of refill rounds run as a (1,) array)."""
    init = jax.vmap(stepper.init, in_axes=(None, 0, 0, 0, 0))
    step = jax.vmap(stepper.step, in_axes=(None, 0))
    active = jax.vmap(stepper.active, in_axes=(None, 0))
    finish = jax.vmap(stepper.finish, in_axes=(None, 0))

    def keep(mask: Array, new: Any, old: Any) -> Any:
        return jax.tree.map(lambda a, b: jnp.where(mask, a, b), new, old)

    def run(model: Any, T: Array, W: Array, L: Array, S: Array) -> Any:
        n = T.shape[0]
        lanes = min(lanes_max, n)
        slots = max(1, int(lanes * POOL_SLOTS))
        n_i = jnp.int32(n)
        idx0 = jnp.arange(lanes, dtype=jnp.int32)
        loop0 = init(model, T[:lanes], W[:lanes], L[:lanes], S[:lanes])
        # results are appended in the order the points stop (an in-place dynamic_update_slice; a scatter
        # into the (n,) outputs made XLA copy them every round), with each point's index alongside
        out0 = jax.tree.map(lambda a: jnp.zeros((n + slots,), a.dtype), jax.eval_shape(finish, model, loop0))
        where0 = jnp.full((n + slots,), n, jnp.int32)
        k_slot = jnp.arange(slots, dtype=jnp.int32)

        def cond(c: tuple[Any, ...]) -> Any:
            return c[4] < n_i

        def body(c: tuple[Any, ...]) -> tuple[Any, ...]:
            loop, idx, nxt, (out, where), written, rounds = c
            valid = idx < n_i

            def one(_: Any, lp: Any) -> Any:
                return keep(active(model, lp) & valid, step(model, lp), lp)

            loop = lax.fori_loop(0, steps, one, loop)
            # the first `slots` stopped lanes are finished and refilled (the others wait, inactive)
            stopped = valid & ~active(model, loop)
            rank = jnp.cumsum(stopped, dtype=jnp.int32) - 1
            slot_of_lane = jnp.where(stopped & (rank < slots), rank, slots)
            lane = jnp.full((slots,), lanes, jnp.int32).at[slot_of_lane].set(idx0, mode="drop")
            used = lane < lanes
            lane_c = jnp.minimum(lane, lanes - 1)
            done = finish(model, jax.tree.map(lambda a: a[lane_c], loop))
            # the used slots are the first n_done: the unused ones are overwritten by the next round
            out = jax.tree.map(lambda o, r: lax.dynamic_update_slice(o, r, (written,)), out, done)
            where = lax.dynamic_update_slice(where, jnp.where(used, idx[lane_c], n_i), (written,))
            n_done = jnp.sum(used, dtype=jnp.int32)
            # refill those lanes with the next points, in order; past the end a lane goes idle
            new_idx = nxt + k_slot
            take = used & (new_idx < n_i)
            src = jnp.minimum(new_idx, n_i - 1)
            fresh = init(model, T[src], W[src], L[src], S[src])
            put = jnp.where(take, lane, lanes)
            loop = jax.tree.map(lambda a, f: a.at[put].set(f, mode="drop"), loop, fresh)
            idx = idx.at[jnp.where(used, lane, lanes)].set(jnp.where(take, new_idx, n_i), mode="drop")
            return loop, idx, nxt + jnp.sum(take, dtype=jnp.int32), (out, where), written + n_done, rounds + 1

        c0 = (loop0, idx0, jnp.int32(lanes), (out0, where0), jnp.int32(0), jnp.int32(0))
        res = lax.while_loop(cond, body, c0)
        out, where = res[3]
        return jax.tree.map(lambda a: a[:n], out), where[:n], res[5][None]

    return run


def iter_stage_blocks(
    solver: GridSolver,
    T_ice: np.ndarray,
    omega_ice: np.ndarray,
    lam: np.ndarray,
    stage_indices: list[int],
    *,
    dtype: Any,
    block_points: int = 1 << 19,
    on_block: Callable[[int], None] | None = None,
    sort: bool = True,
) -> Iterator[BlockResult]:
    """Solve the whole grid, stage by stage, in blocks of T_ice rows; yield each block on the table layout.

    ``stage_indices`` are the solver's 0-based stage indices; the yielded ``stage`` is 1-based.
    Every block has the same padded size (the last block repeats its last T_ice row), so the
    solve compiles once. With ``sort``, the points of a block are solved in the order of the
    iteration counts of the previous block's last T_ice row (results are put back in place).
    """
    nT, nW, nL = T_ice.size, omega_ice.size, lam.size
    plane = nW * nL
    q = solver.quantum
    rows = max(1, min(nT, block_points // plane))
    # Pad each block to a multiple of the quantum so every batch is full.
    n_block = -(-(rows * plane) // q) * q
    np_dtype = np.dtype(dtype)
    Tc = np.asarray(T_ice, dtype=np_dtype)
    Wc = np.asarray(omega_ice, dtype=np_dtype)
    Lc = np.asarray(lam, dtype=np_dtype)
    for s_index in stage_indices:
        predicted: np.ndarray | None = None  # iterations of the previous block's last row, (nL, nW)
        for t0 in range(0, nT, rows):
            t1 = min(t0 + rows, nT)
            t_rows = np.concatenate([Tc[t0:t1], np.full(rows - (t1 - t0), Tc[t1 - 1], dtype=np_dtype)])
            # lam-major: index order (lam, T, W), W fastest.
            Lg, Tg, Wg = np.meshgrid(Lc, t_rows, Wc, indexing="ij")
            flat = [a.ravel() for a in (Tg, Wg, Lg)]
            order = None
            if sort and predicted is not None and solver.stepper is None:
                # The grid is smooth in T_ice: the previous row's iteration counts predict this block's, so
                # sorting by them fills each batch with points that stop together.
                pred = np.broadcast_to(predicted[:, None, :], (nL, rows, nW)).ravel()
                order = np.argsort(pred, kind="stable")
                flat = [a[order] for a in flat]
            pad = n_block - flat[0].size
            if pad:
                flat = [np.concatenate([a, np.full(pad, a[-1], dtype=np_dtype)]) for a in flat]
            S = np.full(n_block, s_index, dtype=np.int32)
            res = solver.solve(flat[0], flat[1], flat[2], S)
            fields = {}
            for name, v in res.items():
                v = v[: rows * plane]
                if order is not None:
                    v_sorted, v = v, np.empty_like(v)
                    v[order] = v_sorted
                v = v.reshape(nL, rows, nW).transpose(1, 2, 0)
                fields[name] = np.ascontiguousarray(v[: t1 - t0])
            if "iterations" in fields:
                predicted = fields["iterations"][t1 - t0 - 1].T.copy()  # (nW, nL) -> (nL, nW)
            if on_block is not None:
                on_block((t1 - t0) * plane)
            yield BlockResult(stage=s_index + 1, t0=t0, fields=fields)


def to_device_dtype(dtype: str) -> Any:
    """The JAX dtype for a table dtype name; float64 switches JAX's 64-bit mode on."""
    if dtype == "float64":
        jax.config.update("jax_enable_x64", True)
        return jnp.float64
    if dtype == "float32":
        return jnp.float32
    raise SolverError(f"dtype {dtype!r}: use {' or '.join(TABLE_DTYPES)}")
