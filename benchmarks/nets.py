"""One Levenberg-Marquardt epoch of the U1 volumetric net: jaxcvt's JAX trainer against scipy's MINPACK LM.

Both sides work on the SAME 10^5-point subset of the U1 volumetric map (inputs normalised to
[0, 1], targets in [-1, 1], as the trainer uses them), the same 3-19-1 net and the same
starting weights (Nguyen-Widrow, seed 0), in one run.

What "one epoch" is on each side:

* jaxcvt (:func:`jaxcvt.hydro.lm.lm_epoch`): forms ``J^T J`` and ``J^T e`` with the closed-form
  Jacobian, solves ``(J^T J + mu I) dx = J^T e`` and evaluates the trial step (one trial when it
  succeeds, as it does from this start).
* MINPACK (``scipy.optimize.least_squares(method="lm")``): ``max_nfev=2`` with the analytic
  Jacobian (the same closed form, in NumPy) is the residual at the start, one Jacobian, one
  QR-based LM step and its trial residual: the same work as one trainlm epoch with one trial.
  This is the comparable figure (``scipy_lm_epoch_s``). MINPACK's own step bound may reject that
  one trial (then ``mse_after_one_epoch_scipy`` equals ``mse_start``): the work done is still one
  Jacobian, one factorisation and one trial, which is what is timed. MINPACK's default
  finite-difference Jacobian (lmdif; scipy does not count its n_params difference evaluations in
  ``max_nfev``) is reported beside it (``scipy_lm_fd_epoch_s``, one run) for information.

``lm_epoch_s`` / ``speedup`` are the trainer's default (everything float64, as the committed nets
were trained); ``lm_epoch_mixed_s`` / ``speedup_mixed`` use ``LMConfig(jacobian_dtype="float32")``
(Jacobian and its ``J^T J`` product in float32, residuals and sums in float64).

JIT compilation is excluded (one warm-up call); times are the best of ``repeat`` runs.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares

from benchmarks._common import best_of
from jaxcvt.config import load_params
from jaxcvt.hydro.lm import LMConfig, init_nguyen_widrow, lm_epoch
from jaxcvt.hydro.maps import build_maps

__all__ = ["run"]


def _numpy_residual_and_jac(z: np.ndarray, t: np.ndarray, hidden: int) -> tuple[Any, Any]:
    n_in = z.shape[1]

    k = hidden * n_in

    def parts(theta: np.ndarray) -> tuple[np.ndarray, ...]:
        # the layout of jaxcvt.hydro.lm.pack, in NumPy so the baseline pays no JAX dispatch
        return theta[:k].reshape(hidden, n_in), theta[k : k + hidden], theta[k + hidden : k + 2 * hidden], theta[-1]

    def resid(theta: np.ndarray) -> np.ndarray:
        W1, b1, W2, b2 = parts(theta)
        return np.tanh(z @ W1.T + b1) @ W2 + b2 - t

    def jac(theta: np.ndarray) -> np.ndarray:
        W1, b1, W2, _ = parts(theta)
        h = np.tanh(z @ W1.T + b1)
        g = (1.0 - h * h) * W2
        dW1 = (g[:, :, None] * z[:, None, :]).reshape(z.shape[0], -1)
        return np.concatenate([dW1, g, h, np.ones((z.shape[0], 1))], axis=1)

    return resid, jac


def run(quick: bool = False) -> dict[str, Any]:
    jax.config.update("jax_enable_x64", True)
    n_points = 20_000 if quick else 100_000
    hidden = 19
    repeat = 2 if quick else 3
    maps = build_maps(load_params())
    x = maps.inputs("eta_vol_u1")
    y = maps.target("eta_vol_u1")
    idx = np.sort(np.random.default_rng(42).choice(y.size, n_points, replace=False))
    z = (x[idx] - x.min(axis=0)) / (x.max(axis=0) - x.min(axis=0))
    t = 2.0 * (y[idx] - y.min()) / (y.max() - y.min()) - 1.0
    theta0 = init_nguyen_widrow(hidden, 3, np.random.default_rng(0))
    cfg = LMConfig()
    zj, tj = jnp.asarray(z), jnp.asarray(t)

    _, _, mse1, _ = lm_epoch(theta0, cfg.mu, zj, tj, hidden, cfg)  # warm-up: compiles
    lm_s = best_of(lambda: lm_epoch(theta0, cfg.mu, zj, tj, hidden, cfg), repeat)

    cfg_mixed = LMConfig(jacobian_dtype="float32")
    _, _, mse1_mixed, _ = lm_epoch(theta0, cfg.mu, zj, tj, hidden, cfg_mixed)  # warm-up: compiles
    lm_mixed_s = best_of(lambda: lm_epoch(theta0, cfg.mu, zj, tj, hidden, cfg_mixed), repeat)

    resid, jac = _numpy_residual_and_jac(z, t, hidden)
    ref = least_squares(resid, theta0, jac=jac, method="lm", max_nfev=2)
    scipy_s = best_of(lambda: least_squares(resid, theta0, jac=jac, method="lm", max_nfev=2), repeat)
    n_par = theta0.size
    scipy_fd_s = best_of(lambda: least_squares(resid, theta0, method="lm", max_nfev=2), 1)
    mse0 = float(np.mean(resid(theta0) ** 2))
    return {
        "n_points": n_points,
        "net": f"3-{hidden}-1",
        "n_params": int(n_par),
        "dtype": "float64",
        "lm_epoch_s": lm_s,
        "scipy_lm_epoch_s": scipy_s,
        "scipy_lm_fd_epoch_s": scipy_fd_s,
        "speedup": scipy_s / lm_s,
        "lm_epoch_mixed_s": lm_mixed_s,
        "speedup_mixed": scipy_s / lm_mixed_s,
        "mse_after_one_epoch_jaxcvt_mixed": float(mse1_mixed),
        "speedup_vs_fd": scipy_fd_s / lm_s,
        "baseline": "scipy.optimize.least_squares(method='lm', analytic jac, max_nfev=2): MINPACK lmder, one step",
        "mse_start": mse0,
        "mse_after_one_epoch_jaxcvt": float(mse1),
        "mse_after_one_epoch_scipy": float(np.mean(ref.fun**2)),
        "jax_backend": jax.default_backend(),
    }
