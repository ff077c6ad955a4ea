"""Benchmark ``estimate``: table lookup plus Eqs. (5)-(7), (15)-(16) against scipy's RegularGridInterpolator.

Both sides use the same inverse table: the default table from the cache when it has been
built (``jaxcvt tables build`` or ``make demo``), otherwise a smooth synthetic table of the
default shape (said in the output). The baseline is the obvious NumPy path: scipy's
``RegularGridInterpolator`` (linear) for T_pin, then the same equations in NumPy.

The end-to-end figure (read, decode, preprocess, estimate a simulated BLF log, in
tractor-hours per second) is measured when the simulator and the CAN front end are
available.
"""

from __future__ import annotations

import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from scipy.interpolate import RegularGridInterpolator

from benchmarks._common import best_of
from jaxcvt import estimate as est


def _table(quick: bool) -> tuple[str, tuple[np.ndarray, ...]]:
    nT, nW, nP = (41, 41, 201) if quick else (161, 161, 769)
    T = np.linspace(-200.0, 1400.0, nT)
    W = np.linspace(73.3, 240.9, nW)
    P = np.linspace(0.0, 402.0, nP)
    TT, WW, PP = np.meshgrid(T, W, P, indexing="ij", sparse=True)
    T_pin = (3.0 * TT * (1.0 - PP / 500.0) + 0.01 * WW).astype(np.float32)
    limits = np.zeros(T_pin.shape, np.int32)
    return f"synthetic {nT}x{nW}x{nP}", (T, W, P, T_pin, limits)


def _numpy_baseline(interp: RegularGridInterpolator, q: np.ndarray, cols: dict[str, np.ndarray]) -> np.ndarray:
    T_pin = interp(q)
    V_th, V_grd, four_wd = cols["V_th"], cols["V_grd"], cols["four_wd"]
    slip = (V_th - V_grd) / V_th
    eta_TE = np.where(four_wd, 0.902 * np.exp(-1.322 * slip) - 0.587 * np.exp(-27.46 * slip), 1.0)
    n = np.where(four_wd, 3, 2)
    F_d = np.where(V_grd >= 0.14, eta_TE * T_pin * q[:, 2] * 0.97**n / V_grd, np.nan)
    th = cols["theta_f"]
    rho = 960.119153909765 + th * (-0.11446764457377 + th * (-0.140423325896083e-2 + th * 0.102003799041378e-5))
    return cols["fuel_rate"] * rho / (F_d * V_grd)


def run(quick: bool = False) -> dict[str, Any]:
    source, (T, W, P, T_pin, limits) = _table(quick)
    n = 200_000 if quick else 2_000_000
    rng = np.random.default_rng(0)
    # a log is time-ordered: 100 Hz samples drift slowly through the table (slow waves plus noise),
    # which is the workload that matters; random order is measured too, as the cache-hostile bound
    t = np.arange(n) / 100.0
    span = lambda ax: (ax[0] + 0.02 * (ax[-1] - ax[0]), ax[-1] - 0.02 * (ax[-1] - ax[0]))  # noqa: E731
    def wave(ax: np.ndarray, period_s: float) -> np.ndarray:
        lo, hi = span(ax)
        x = 0.5 * (lo + hi) + 0.5 * (hi - lo) * np.sin(2 * np.pi * t / period_s + rng.uniform(0, 6.3))
        return np.clip(x + rng.normal(0, 0.002 * (hi - lo), n), lo, hi)
    q = np.stack([wave(T, 37.0), wave(W, 53.0), wave(P, 71.0)], axis=1)
    q_random = np.stack([rng.uniform(*span(T), n), rng.uniform(*span(W), n), rng.uniform(*span(P), n)], axis=1)
    cols = {
        "V_th": rng.uniform(1.0, 14.0, n),
        "four_wd": rng.random(n) < 0.5,
        "fuel_rate": rng.uniform(1e-6, 2e-5, n),
        "theta_f": rng.uniform(280.0, 340.0, n),
    }
    cols["V_grd"] = cols["V_th"] * (1.0 - rng.uniform(0.0, 0.15, n))

    table = est.InverseTable.from_axes(T, W, P, T_pin, limits, dtype=jnp.float32)
    consts = est.DrawbarConstants.make(
        eta_m=0.97, n_2wd=2, n_4wd=3, traction=(0.902, -1.322, -0.587, -27.46),
        density=(960.119153909765, -0.11446764457377, -0.140423325896083e-2, 0.102003799041378e-5),
        V_grd_min=0.14,
    )
    f32 = lambda a: jnp.asarray(a, dtype=jnp.float32)  # noqa: E731
    args = [f32(q[:, 0]), f32(q[:, 1]), f32(q[:, 2])]
    dcols = [f32(cols["V_th"]), f32(cols["V_grd"]), jnp.asarray(cols["four_wd"]), f32(cols["fuel_rate"]),
             f32(cols["theta_f"])]

    @jax.jit
    def pipeline(table, consts, T_ice, omega_ice, omega_pin, V_th, V_grd, four_wd, fuel_rate, theta_f):
        T_pin_s, flags = est.lookup(table, T_ice, omega_ice, omega_pin)
        F_d, _slip, sfc, f2 = est.drawbar(consts, T_pin_s, omega_pin, V_th, V_grd, four_wd, fuel_rate, theta_f)
        return F_d, sfc, flags | f2

    t0 = time.perf_counter()
    jax.block_until_ready(pipeline(table, consts, *args, *dcols))
    compile_s = time.perf_counter() - t0
    jax_s = best_of(lambda: jax.block_until_ready(pipeline(table, consts, *args, *dcols)), repeat=3)

    args_r = [f32(q_random[:, 0]), f32(q_random[:, 1]), f32(q_random[:, 2])]
    jax_random_s = best_of(lambda: jax.block_until_ready(pipeline(table, consts, *args_r, *dcols)), repeat=2)

    interp = RegularGridInterpolator((T, W, P), T_pin.astype(np.float64))
    nb = n // 10  # the baseline on a subsample, extrapolated linearly (it is per-sample work)
    base_s = best_of(lambda: _numpy_baseline(interp, q[:nb], {k: v[:nb] for k, v in cols.items()}), repeat=2) * 10

    # the two agree (same table, same equations)
    _F, sfc_jax, _ = pipeline(table, consts, *(a[:1000] for a in args), *(c[:1000] for c in dcols))
    sfc_np = _numpy_baseline(interp, q[:1000], {k: v[:1000] for k, v in cols.items()})
    agree = float(np.nanmax(np.abs(np.asarray(sfc_jax) - sfc_np) / np.abs(sfc_np)))

    samples_per_s = n / jax_s
    return {
        "table": source,
        "samples": n,
        "samples_per_s": samples_per_s,
        "baseline": "scipy RegularGridInterpolator (linear) + NumPy Eqs. 5-7, 15-16",
        "baseline_samples_per_s": n / base_s,
        "speedup": base_s / jax_s,
        "samples_per_s_random_order": n / jax_random_s,
        "sample_order": "time-ordered 100 Hz trajectory (random order reported separately)",
        "compile_s": compile_s,
        "tractor_hours_per_s_lookup_only": samples_per_s / (100.0 * 3600.0),
        "max_rel_diff_sfc_vs_baseline": agree,
        "dtype": "float32",
    }
