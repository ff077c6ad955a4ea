"""Tables suite: the JAX grid solve against the plain-Python reference solver, in one run.

Figures (float32 at the top level, float64 under ``float64``):

* ``jax_points_per_s``: grid points solved per second by the two-pass jit/lax.map solve of the
  whole default grid (every stage, nets in the loop), compile time excluded (``compile_s``);
  ``jax_points_per_s_incl_compile`` includes it;
* ``reference_points_per_s``: :func:`jaxcvt.transmission.reference.solve_point_reference` on a
  random subsample of the same grid (the per-point Python algorithm), extrapolated;
* ``speedup`` = jax / reference, measured in the same run; ``speedup_per_cpu_s`` compares points
  per CPU-second of the process instead (robust when other jobs share the machine; the JAX solve
  uses every core, the reference one);
* ``single_pass_points_per_s`` (non-quick): ``lax.map(solve_point)`` in one pass with the full cap, on
  stage 1 only; ``two_pass_gain``: the same with the earlier two-pass scheme (first cap 12) over one pass;
  ``pool_gain``: the lane pool the build uses over the two-pass scheme (same stage, same run);
* ``flops_per_iteration``: XLA's cost analysis of one vmapped iteration of the loop body per point;
  ``flops_per_point``: XLA's count for the whole solve of a point (init and finish once, the body
  ``mean_iterations`` times), over the float32 solve;
* ``build_s`` = ``build_wall_s`` (non-quick): ``build_tables`` of the default table (compile, the solve,
  inverse, HDF5 writing: the wall time of ``jaxcvt tables build`` less the start-up), with its
  ``inverse_s`` and ``cores_used`` (CPU seconds per wall second during the solve);
* ``peak_rss_mb``: the benchmark process's peak resident memory.

``--quick`` solves a 41 x 41 subgrid of (T_ice, omega_ice) with every lam and stage.
"""

from __future__ import annotations

import resource
import tempfile
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcvt.config import load_params
from jaxcvt.hydro.snn import load_nets
from jaxcvt.tables.build import build_tables
from jaxcvt.tables.engine import GridSolver, iter_stage_blocks, to_device_dtype
from jaxcvt.tables.grid import GridAxes, grid_axes
from jaxcvt.transmission.model import STEPPER, make_model, point_finish, point_init, point_step, solve_point
from jaxcvt.transmission.reference import numpy_nets, solve_point_reference


def _flops(model: Any, dtype: str, n: int = 1024) -> dict[str, float]:
    """XLA's cost analysis per point: one loop iteration, and init + finish (each done once per point)."""
    z = np.zeros(n, dtype=np.dtype(dtype))
    s = np.zeros(n, dtype=np.int32)
    init = jax.vmap(point_init, in_axes=(None, 0, 0, 0, 0))
    loop = init(model, z, z + 100.0, z, s)

    def count(fn: Any, *args: Any) -> float:
        cost = jax.jit(fn).lower(*args).compile().cost_analysis()
        cost = cost[0] if isinstance(cost, list) else cost
        return float(cost.get("flops", 0.0)) / n

    return {
        "flops_per_iteration": count(jax.vmap(point_step, in_axes=(None, 0)), model, loop),
        "flops_init_finish": count(init, model, z, z, z, s)
        + count(jax.vmap(point_finish, in_axes=(None, 0)), model, loop),
    }


def _solve_grid(
    params: Any, dtype: str, axes: Any, stages: list[int], first_cap: int | None, *, pool: bool = True
) -> dict[str, Any]:
    jd = to_device_dtype(dtype)
    model = make_model(params, load_nets(dtype=jd), dtype=jd)
    solver = GridSolver(
        model, STEPPER if pool else solve_point, batch_size=params.grid.batch_size, max_iter=params.grid.max_iter,
        first_pass_max_iter=first_cap,
    )  # fmt: skip
    t0 = time.perf_counter()
    c0 = time.process_time()
    n = n_conv = iters = 0
    for blk in iter_stage_blocks(solver, axes.T_ice, axes.omega_ice, axes.lam, stages, dtype=np.dtype(dtype)):
        n += blk.fields["converged"].size
        n_conv += int(blk.fields["converged"].sum())
        iters += int(blk.fields["iterations"].sum())
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    st = solver.stats
    flops = _flops(model, dtype)
    return {
        **flops,
        "flops_per_point": flops["flops_init_finish"] + flops["flops_per_iteration"] * iters / n,
        "lane_use": st.point_iterations / st.lane_steps if st.lane_steps else None,
        "points": n,
        "cpu_s": cpu,
        # CPU seconds of this process (all threads), compile included: on a machine shared with other
        # jobs, points per CPU-second times the core count is what the run would reach alone
        "points_per_cpu_s": n / cpu,
        "wall_s": wall,
        "compile_s": st.compile_s,
        "points_per_s": n / max(wall - st.compile_s, 1e-9),
        "points_per_s_incl_compile": n / wall,
        "converged_share": n_conv / n,
        "mean_iterations": iters / n,
        "second_pass_share": st.n_second_pass / max(st.n_points, 1),
        "device": f"{jax.devices()[0].device_kind} x{solver.n_dev}",
    }


def _reference(params: Any, axes: Any, n_per_stage: int, seed: int = 0) -> dict[str, Any]:
    to_device_dtype("float64")  # the reference runs in Python floats: load the weights unrounded
    nets = numpy_nets(load_nets(dtype=jnp.float64))
    rng = np.random.default_rng(seed)
    n_stages = len(params.transmission.stages)
    t0 = time.perf_counter()
    c0 = time.process_time()
    n = 0
    for stage in range(n_stages):
        for _ in range(n_per_stage):
            T = float(axes.T_ice[rng.integers(axes.T_ice.size)])
            W = float(axes.omega_ice[rng.integers(axes.omega_ice.size)])
            L = float(axes.lam[rng.integers(axes.lam.size)])
            solve_point_reference(params, nets, T, W, L, stage)
            n += 1
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return {"points": n, "wall_s": wall, "points_per_s": n / wall, "cpu_s": cpu, "points_per_cpu_s": n / cpu}


def run(quick: bool) -> dict[str, Any]:
    params = load_params()
    full = grid_axes(params.grid)
    if quick:
        sub = np.unique(np.linspace(0, full.T_ice.size - 1, 41).round().astype(int))
        subw = np.unique(np.linspace(0, full.omega_ice.size - 1, 41).round().astype(int))
        axes = GridAxes(full.T_ice[sub], full.omega_ice[subw], full.lam)
    else:
        axes = full
    stages = list(range(len(params.transmission.stages)))
    out: dict[str, Any] = {"grid": list(axes.shape), "stages": len(stages), "quick": quick}
    # float32 first: nothing has switched JAX's x64 mode on yet
    solved = {dtype: _solve_grid(params, dtype, axes, stages, 12) for dtype in ("float32", "float64")}
    ref = _reference(params, axes, 50 if quick else 250)
    for dtype, r in solved.items():
        r["speedup"] = r["points_per_s"] / ref["points_per_s"]
        if dtype == "float32":
            out.update(
                jax_points_per_s=r["points_per_s"],
                jax_points_per_s_incl_compile=r["points_per_s_incl_compile"],
                compile_s=r["compile_s"],
                speedup=r["speedup"],
                speedup_per_cpu_s=r["points_per_cpu_s"] / ref["points_per_cpu_s"],
                device=r["device"],
                flops_per_point=r["flops_per_point"],
                flops_per_iteration=r["flops_per_iteration"],
                cores_used=r["cpu_s"] / r["wall_s"],
                float32=r,
            )
        else:
            out["float64"] = r
    out["reference_points_per_s"] = ref["points_per_s"]
    out["reference"] = ref
    out["full_grid_points"] = full.n_points * len(stages)
    out["full_grid_seconds_at_jax_rate"] = out["full_grid_points"] / out["jax_points_per_s"]
    if not quick:
        one = _solve_grid(params, "float32", full, [0], None, pool=False)
        two = _solve_grid(params, "float32", full, [0], 12, pool=False)
        pool = _solve_grid(params, "float32", full, [0], None)
        out["single_pass_points_per_s"] = one["points_per_s"]
        out["two_pass_gain"] = two["points_per_s"] / one["points_per_s"]
        out["pool_gain"] = pool["points_per_s"] / two["points_per_s"]
        out["pool_gain_per_cpu_s"] = pool["points_per_cpu_s"] / two["points_per_cpu_s"]
        with tempfile.TemporaryDirectory() as d:
            rep = build_tables(params, Path(d) / "default.h5", progress=False)
        out["build_s"] = rep.build_s
        out["build_wall_s"] = rep.build_s
        out["inverse_s"] = rep.inverse_s
        out["cores_used"] = rep.as_dict()["cores_used"]
        out["build"] = rep.as_dict()
    # ru_maxrss is in KiB on Linux
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out
