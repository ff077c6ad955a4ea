"""The differentiable estimator against central finite differences, float64 (docs/calibrate.md).

Random unlimited operating points of every stage become samples (the solver's pinion speed is the
"measured" one, the secant starts a little off the true lam as from a table); the exact Jacobian in all
fifteen calibration parameters (``jax.jacfwd`` through the implicit derivatives) matches central
differences of the primal to 1e-4 relative. At points where a limit acts it is finite (the branch held fixed).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcvt.calibrate.diff import CalSample, forces, jacobian, make_setup
from jaxcvt.calibrate.space import FLAT_KEYS, free_space
from jaxcvt.config import load_params
from jaxcvt.transmission import flags
from jaxcvt.transmission.layout import resolve_stages
from jaxcvt.transmission.model import solve_point

PER_STAGE = 2


def _samples(setup, params, *, limited: bool, seed: int) -> CalSample:
    """``PER_STAGE`` solved points per stage (unlimited, or with the pressure limit acting), as samples."""
    rng = np.random.default_rng(seed)
    stages = resolve_stages(params)
    solve = jax.jit(jax.vmap(solve_point, in_axes=(None, 0, 0, 0, 0)))
    rows = []
    for k, st in enumerate(stages):
        lo, hi = sorted((st.lam_start, st.lam_end))
        n = 64
        T = rng.uniform(900.0, 1300.0, n) if limited else rng.uniform(150.0, 900.0, n)
        w = rng.uniform(120.0, 220.0, n)
        lam = rng.uniform(lo + 0.1, hi - 0.1, n)
        out = solve(setup.model, jnp.asarray(T), jnp.asarray(w), jnp.asarray(lam), jnp.full(n, k, jnp.int32))
        bits = np.asarray(out.limits)
        ok = np.asarray(out.converged) & (np.asarray(out.omega_pin) * np.sign(st.k) > 5.0)
        if limited:  # a limit branch acts (in the default machine: the pressure limit, low stages)
            ok &= (bits & flags.LIMIT_BITS) != 0
        else:
            ok &= (bits & flags.MASKING_TABLE_BITS) == 0
        idx = np.flatnonzero(ok)[:PER_STAGE]
        assert limited or idx.size == PER_STAGE, f"stage {k + 1}: too few unlimited points"
        for j, i in enumerate(idx):
            omega_pin = float(out.omega_pin[i])
            V_th = abs(omega_pin) / params.driveline.rear_axle_ratio * params.driveline.rolling_radius_rear
            four_wd = j % 2 == 0
            V_grd = V_th * (0.88 if four_wd else 0.99)
            start = float(np.clip(lam[i] + rng.uniform(-0.03, 0.03), lo, hi))
            rows.append((T[i], w[i], omega_pin, V_th, V_grd, four_wd, j == 1, start, k))
    assert len(rows) >= 2
    cols = list(zip(*rows, strict=True))
    f64 = lambda v: jnp.asarray(v, jnp.float64)  # noqa: E731
    return CalSample(
        *(f64(c) for c in cols[:5]), jnp.asarray(cols[5]), jnp.asarray(cols[6]), f64(cols[7]), jnp.asarray(cols[8])
    )


@pytest.fixture(scope="module")
def setup_and_params():
    params = load_params()
    return make_setup(params), params


def test_jacobian_matches_central_differences(setup_and_params) -> None:
    setup, params = setup_and_params
    samples = _samples(setup, params, limited=False, seed=3)
    theta = setup.prior
    space = free_space(params, list(FLAT_KEYS))
    F, J, bits, _lam = jacobian(setup, theta, jnp.asarray(space.A), samples)
    F, J, bits = np.asarray(F), np.asarray(J), np.asarray(bits)
    assert np.all((bits & (flags.MASKING_TABLE_BITS | (1 << 20))) == 0), bits
    assert np.all(np.isfinite(F)) and np.all(np.abs(F) > 100.0)
    # the primal reproduces the solver's own point: lam found from the pinion speed gives its torque back
    res = forces(setup, theta, samples)
    np.testing.assert_allclose(np.asarray(res.F_d), F, rtol=1e-12)
    fd = np.zeros_like(J)
    for j in range(len(FLAT_KEYS)):
        h = 1e-5 * max(abs(float(theta[j])), 1.0)
        up = np.asarray(forces(setup, theta.at[j].add(h), samples).F_d)
        down = np.asarray(forces(setup, theta.at[j].add(-h), samples).F_d)
        fd[:, j] = (up - down) / (2 * h)
    err = np.abs(J - fd)
    tol = 1e-4 * np.abs(fd) + 1e-9 * np.abs(F)[:, None]
    worst = np.unravel_index(np.argmax(err / tol), err.shape)
    assert np.all(err <= tol), (FLAT_KEYS[worst[1]], J[worst], fd[worst], worst[0])
    # every kind of parameter moves the force somewhere (the test is not passing on zeros)
    moved = np.abs(J).max(axis=0) > 0
    assert moved.all(), [k for k, m in zip(FLAT_KEYS, moved, strict=True) if not m]


def test_jacobian_is_finite_at_limited_points(setup_and_params) -> None:
    setup, params = setup_and_params
    samples = _samples(setup, params, limited=True, seed=5)
    space = free_space(params)
    F, J, bits, _lam = (np.asarray(a) for a in jacobian(setup, setup.prior, jnp.asarray(space.A), samples))
    assert np.all((bits & flags.LIMIT_BITS) != 0)
    assert np.all(np.isfinite(F)) and np.all(np.isfinite(J))
