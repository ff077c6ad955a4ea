"""The Levenberg-Marquardt trainer: closed-form Jacobian, LM minimum vs MINPACK, stopping rule."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import least_squares

from jaxcvt.hydro.lm import (
    LMConfig,
    StopRule,
    forward,
    init_nguyen_widrow,
    jacobian,
    lm_minimise,
    n_params,
    normal_equations,
    split_indices,
    train_lm,
    unpack,
)
from jaxcvt.hydro.snn import snn_eval, snn_eval_numpy

jax.config.update("jax_enable_x64", True)


@pytest.mark.parametrize(("hidden", "n_in", "dtype"), [(5, 3, jnp.float64), (7, 2, jnp.float64), (4, 3, jnp.float32)])
def test_closed_form_jacobian_equals_jacfwd(hidden: int, n_in: int, dtype: jnp.dtype) -> None:
    rng = np.random.default_rng(hidden * 10 + n_in)
    for _ in range(3):
        theta = jnp.asarray(rng.normal(size=n_params(hidden, n_in)), dtype)
        z = jnp.asarray(rng.uniform(size=n_in), dtype)
        ours = jacobian(theta, z, hidden)
        ref = jax.jacfwd(forward)(theta, z, hidden)
        tol = 1e-12 if dtype == jnp.float64 else 1e-5
        np.testing.assert_allclose(np.asarray(ours), np.asarray(ref), rtol=tol, atol=tol)


def test_normal_equations_match_dense_jacobian_across_chunks() -> None:
    rng = np.random.default_rng(1)
    hidden, n_in, n = 4, 3, 1000
    theta = jnp.asarray(rng.normal(size=n_params(hidden, n_in)))
    z = jnp.asarray(rng.uniform(size=(n, n_in)))
    y = jnp.asarray(rng.uniform(size=n))
    # 1000 points in chunks of 256: the last chunk is padded, which must add nothing
    jtj, jte, sse = normal_equations(theta, z, y, hidden, chunk=256)
    J = np.asarray(jax.vmap(jax.jacfwd(forward), in_axes=(None, 0, None))(theta, z, hidden))
    e = np.asarray(y) - np.asarray(jax.vmap(forward, in_axes=(None, 0, None))(theta, z, hidden))
    np.testing.assert_allclose(np.asarray(jtj), J.T @ J, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(jte), J.T @ e, rtol=1e-9, atol=1e-12)
    assert float(sse) == pytest.approx(float(e @ e), rel=1e-12)


def test_lm_minimum_matches_scipy_minpack() -> None:
    rng = np.random.default_rng(7)
    hidden, n_in, n = 3, 2, 300
    z = rng.uniform(size=(n, n_in))
    true = rng.normal(size=n_params(hidden, n_in))
    y_true = np.asarray(jax.vmap(forward, in_axes=(None, 0, None))(jnp.asarray(true), jnp.asarray(z), hidden))
    y = y_true + 0.01 * rng.normal(size=n)
    theta0 = true + 0.05 * rng.normal(size=true.size)

    ours, epochs, reason = lm_minimise(
        theta0, jnp.asarray(z), jnp.asarray(y), hidden, LMConfig(epochs=500, min_grad=1e-13)
    )

    def resid(th: np.ndarray) -> np.ndarray:
        return np.asarray(jax.vmap(forward, in_axes=(None, 0, None))(jnp.asarray(th), jnp.asarray(z), hidden)) - y

    def jac(th: np.ndarray) -> np.ndarray:
        return np.asarray(jax.vmap(jacobian, in_axes=(None, 0, None))(jnp.asarray(th), jnp.asarray(z), hidden))

    ref = least_squares(resid, theta0, jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert ref.success
    sse_ours = float(resid(ours) @ resid(ours))
    sse_ref = float(ref.fun @ ref.fun)
    assert reason in ("minimum gradient reached", "maximum mu reached"), reason
    assert epochs < 500
    assert sse_ours == pytest.approx(sse_ref, rel=1e-9)
    np.testing.assert_allclose(ours, ref.x, rtol=1e-5, atol=1e-6)
    # and the minimum is a real improvement on the start (the test would fail for a no-op trainer)
    assert sse_ours < 0.5 * float(resid(theta0) @ resid(theta0))


def test_stop_rule_stops_at_the_planted_epoch() -> None:
    # validation MSE falls to a minimum at epoch 10, then rises: trainlm stops after max_fail=6
    # epochs without a new best, i.e. at epoch 16, and keeps epoch 10's weights.
    curve = [1.0 / e for e in range(1, 11)] + [0.1 + 0.01 * k for k in range(1, 30)]
    rule = StopRule(max_fail=6)
    stopped_at, reason, bests = None, None, []
    for epoch, val in enumerate(curve, start=1):
        improved, why = rule.update(epoch, val, grad_norm=1.0, mu=1e-3)
        if improved:
            bests.append(epoch)
        if why is not None:
            stopped_at, reason = epoch, why
            break
    assert (stopped_at, reason) == (16, "validation stop")
    assert rule.best_epoch == 10 and bests[-1] == 10


def test_stop_rule_plateau_counts_as_failure_and_other_criteria() -> None:
    rule = StopRule(max_fail=3)
    results = [rule.update(e, v, 1.0, 1e-3)[1] for e, v in enumerate([0.5, 0.4, 0.4, 0.4, 0.4], start=1)]
    assert results == [None, None, None, None, "validation stop"]  # equal is not better
    assert StopRule().update(1, 1.0, grad_norm=1e-8, mu=1.0)[1] == "minimum gradient reached"
    assert StopRule().update(1, 1.0, grad_norm=1.0, mu=1e11)[1] == "maximum mu reached"
    assert StopRule(epochs=5).update(5, 1.0, grad_norm=1.0, mu=1.0)[1] == "maximum epoch reached"


def test_split_is_70_30_disjoint_and_seeded() -> None:
    tr, va = split_indices(1000)
    assert tr.size == 700 and va.size == 300
    assert np.intersect1d(tr, va).size == 0 and np.union1d(tr, va).size == 1000
    tr2, _ = split_indices(1000)
    np.testing.assert_array_equal(tr, tr2)


def test_nguyen_widrow_folds_onto_unit_inputs() -> None:
    hidden, n_in = 8, 3
    theta = init_nguyen_widrow(hidden, n_in, np.random.default_rng(0))
    W1, b1, _, _ = (np.asarray(a) for a in unpack(jnp.asarray(theta), hidden, n_in))
    beta = 0.7 * hidden ** (1 / n_in)
    # W1 = 2 W with |W row| = beta; b1 = b - sum(W): at z = 1/2 (u = 0) activations equal b, |b| <= beta
    np.testing.assert_allclose(np.linalg.norm(W1, axis=1), 2 * beta)
    a_mid = W1 @ np.full(n_in, 0.5) + b1
    assert np.all(np.abs(a_mid) <= beta + 1e-12)
    assert np.ptp(np.abs(a_mid)) > 0.5 * beta  # spread over the active region


def test_train_lm_fits_and_returns_best_validation_weights() -> None:
    rng = np.random.default_rng(3)
    x = np.stack([rng.uniform(2e6, 45e6, 3000), rng.uniform(30.0, 280.0, 3000)], axis=1)
    y = 0.9 - 0.05 * (x[:, 0] / 45e6) ** 2 + 0.03 * np.sin(x[:, 1] / 60.0)
    res = train_lm(x, y, hidden=6, cfg=LMConfig(epochs=60))
    # the returned net is the best-validation one: its validation MSE (recomputed) is the minimum seen
    _, i_va = split_indices(y.size)
    half = 0.5 * (y.max() - y.min())
    val_mse_norm = np.mean(((snn_eval_numpy(res.net, x[i_va]) - y[i_va]) / half) ** 2)
    assert val_mse_norm == pytest.approx(min(res.history["val_mse"]), rel=1e-6)
    assert res.best_epoch == 1 + int(np.argmin(res.history["val_mse"]))
    rmse = np.sqrt(np.mean((snn_eval_numpy(res.net, x) - y) ** 2))
    assert rmse < 0.1 * np.std(y)
    # the stored net evaluates the same in JAX (snn_eval) as in NumPy
    eta, clamped = snn_eval(res.net.astype(jnp.float64), jnp.asarray(x[0]))
    assert not bool(clamped)
    assert float(eta) == pytest.approx(float(snn_eval_numpy(res.net, x[:1])[0]), abs=1e-12)


def test_train_lm_runs_in_float32() -> None:
    rng = np.random.default_rng(4)
    x = np.stack([rng.uniform(2e6, 45e6, 2000), rng.uniform(30.0, 280.0, 2000)], axis=1)
    y = 0.95 - 0.04 * (x[:, 0] / 45e6) + 0.02 * np.cos(x[:, 1] / 80.0)
    res = train_lm(x, y, hidden=4, cfg=LMConfig(epochs=30), dtype=jnp.float32)
    rmse = np.sqrt(np.mean((snn_eval_numpy(res.net, x) - y) ** 2))
    assert res.epochs >= 1 and rmse < 0.1 * np.std(y)


def test_mixed_precision_normal_equations_and_training() -> None:
    rng = np.random.default_rng(5)
    hidden, n_in, n = 6, 3, 3000
    theta = jnp.asarray(rng.normal(size=n_params(hidden, n_in)))
    z = jnp.asarray(rng.uniform(size=(n, n_in)))
    y = jnp.asarray(rng.uniform(size=n))
    full = normal_equations(theta, z, y, hidden, chunk=1024)
    mixed = normal_equations(theta, z, y, hidden, chunk=1024, jacobian_dtype="float32")
    assert mixed[0].dtype == jnp.float64
    np.testing.assert_allclose(np.asarray(mixed[0]), np.asarray(full[0]), rtol=1e-5, atol=1e-5 * float(full[0].max()))
    assert float(mixed[2]) == pytest.approx(float(full[2]), rel=1e-13)  # residuals stay in float64
    x = np.stack([rng.uniform(2e6, 45e6, 3000), rng.uniform(30.0, 280.0, 3000)], axis=1)
    target = 0.9 - 0.05 * (x[:, 0] / 45e6) ** 2 + 0.03 * np.sin(x[:, 1] / 60.0)
    res64 = train_lm(x, target, hidden=6, cfg=LMConfig(epochs=60))
    res_mixed = train_lm(x, target, hidden=6, cfg=LMConfig(epochs=60, jacobian_dtype="float32"))
    rmse = [np.sqrt(np.mean((snn_eval_numpy(r.net, x) - target) ** 2)) for r in (res64, res_mixed)]
    assert rmse[1] < 2.0 * rmse[0] + 1e-5  # mixed precision converges about as well in the same epochs
