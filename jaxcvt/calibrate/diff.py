"""The drawbar force as a differentiable JAX function of the calibration parameters (docs/calibrate.md).

Per preprocessed sample and flat parameter vector ``theta`` (:data:`jaxcvt.calibrate.space.FLAT_KEYS`):

1. Eq. (4) with ``theta``'s intercepts: ``T_ice = T_ice_prior - (sum beta_0 - sum beta_0_prior) / omega_ice``
   (the preprocessing computed ``T_ice_prior`` with the file's Eq. (3) powers; the slopes are not fitted);
2. the pinion speed to match: the measured one, or ``V_th / r * i_axle`` where the preprocessing derived it;
3. ``lam*``: the root of ``omega_pin(lam; theta) - omega_pin_meas`` in the sample's stage, by the secant
   method from the inverse table's ``lam`` with the direct solver :func:`jaxcvt.transmission.model.solve_point`;
4. ``T_pin`` at ``lam*`` and Eqs. (5)-(7) (:func:`jaxcvt.estimate.drawbar_point` with ``eta_m`` and
   ``E, F, G, H`` of ``theta``).

Derivatives are taken at the converged point by the implicit function theorem, never through the
solver's ``while_loop`` (its tangents stop with the primal: docs/calibrate.md, "Derivatives through a loop"):

* the solution ``z = (eta, lam)``: the four efficiencies of the convergence loop's fixed point
  ``eta = G(eta; lam, theta)`` and the lam of the pinion-speed root, together the zero of
  ``R(z; theta) = [G(eta; lam) - eta, omega_pin(eta, lam) - omega_pin_meas]``. ``G`` is the nets (scaled by
  ``[hydrostatic.loss_scale]``) at the state that the solver gives at FIXED efficiencies, which the public
  solver computes when its nets are constants equal to ``eta`` (two loop passes, exact);
* a ``custom_jvp`` on the root: ``dz = -(dR/dz)^-1 dR/dtheta``, ``dR/dz`` a dense 5 x 5 Jacobian taken once
  at ``z`` (the inner fixed point and the outer root of docs/calibrate.md in one linear solve).

The modes (fixed by the loss-free solution) and the active limit branch are those of the primal: a
comparison has no tangent, so a limited sample contributes its one-sided derivative.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxcvt.config import Params
from jaxcvt.estimate import DrawbarConstants, constants_from_params, drawbar_point
from jaxcvt.hydro.snn import SNN, HydroNets, load_nets, snn_eval
from jaxcvt.transmission import flags
from jaxcvt.transmission.layout import resolve_stages
from jaxcvt.transmission.model import Model, PointState, make_model, scale_efficiency, solve_point

from .space import IDX, flat_prior

__all__ = [
    "NEAR_LIMIT",
    "NO_ROOT",
    "CalSample",
    "CalSetup",
    "SampleResult",
    "force_point",
    "forces",
    "jacobian",
    "make_setup",
]

Scalar = Float[Array, ""]

#: Newton steps on lam at most, and the pinion-speed residual (relative) that ends them.
NEWTON_MAX = 16
NEWTON_RTOL = 1e-11
#: The secant's second start point: this far from the table's lam, towards the stage's inside.
SECANT_STEP = 1e-3
#: Bits of the solution at lam* that make a sample unusable for the fit (limits, backwards, no convergence,
#: mode mismatch); bit 16 (a net input at its map's edge) and 64 only inform.
BAD_BITS = flags.MASKING_TABLE_BITS
_BIG = 1e30


class CalSample(NamedTuple):
    """One preprocessed sample (SI) with the inverse table's start for lam (``stage`` 0-based)."""

    T_ice: Scalar  # Eq. (4) with the parameter file's parasitic powers
    omega_ice: Scalar
    omega_pin: Scalar
    V_th: Scalar
    V_grd: Scalar
    four_wd: Bool[Array, ""]
    pin_derived: Bool[Array, ""]
    lam0: Scalar
    stage: Int[Array, ""]


class CalSetup(NamedTuple):
    """Everything but theta: the prior model (tight tolerance), Eq. (5)-(7) constants, stage ranges."""

    model: Model
    consts: DrawbarConstants
    prior: Float[Array, " P"]
    lam_lo: Float[Array, " K"]
    lam_hi: Float[Array, " K"]
    rear_axle_ratio: Scalar


class SampleResult(NamedTuple):
    F_d: Scalar
    lam: Scalar
    T_pin: Scalar
    bits: Int[Array, ""]  # the solution's limit bits at lam*, the estimate's Eq. (5)-(7) bits, NO_ROOT, NEAR_LIMIT


NO_ROOT = 1 << 20
#: A sample whose solution lies within :data:`LIMIT_MARGIN` of a limit (pressure, unit speed, pinion torque):
#: left out of the fit, because the machine being fitted may be on that limit where the model is not.
NEAR_LIMIT = 1 << 21
LIMIT_MARGIN = 0.95


def _model_at(setup: CalSetup, theta: Float[Array, " P"]) -> Model:
    m = setup.model
    scale = jnp.stack([theta[IDX[f"hydrostatic.loss_scale.{k}"]] for k in ("vol_u1", "mec_u1", "vol_u2", "mec_u2")])
    return m._replace(
        eta_OG=theta[IDX["transmission.eta_OG"]], eta_gw=theta[IDX["transmission.eta_gw"]], loss_scale=scale
    )


def _constant_nets(eta: Float[Array, " 4"], like: HydroNets) -> HydroNets:
    """Four nets that return ``eta`` exactly everywhere: the solver then solves at fixed efficiencies."""

    def one(value: Scalar, net: SNN) -> SNN:
        n_in = net.x_min.shape[0]
        z = jnp.zeros((1, n_in), value.dtype)
        return SNN(
            W1=z,
            b1=jnp.zeros((1,), value.dtype),
            W2=jnp.zeros((1,), value.dtype),
            b2=value,
            x_min=jnp.full((n_in,), -_BIG, value.dtype),
            x_max=jnp.full((n_in,), _BIG, value.dtype),
            y_min=value,
            y_max=value,
        )

    return HydroNets(*(one(eta[j], net) for j, net in enumerate(like)))


def _state_at_eta(model: Model, eta: Float[Array, " 4"], s: CalSample, T_ice: Scalar, lam: Scalar) -> PointState:
    fixed = model._replace(nets=_constant_nets(eta, model.nets), loss_scale=jnp.ones(4, eta.dtype))
    return solve_point(fixed, T_ice, s.omega_ice, lam, s.stage, max_iter=4)


def _net_map(model: Model, st: PointState, lam: Scalar) -> Float[Array, " 4"]:
    """The scaled nets at a state (inputs as magnitudes, docs/model.md#solver-semantics)."""
    n = model.nets
    x1 = jnp.stack([jnp.abs(st.p), jnp.abs(lam), jnp.abs(st.omega_u1)])
    x2 = jnp.stack([jnp.abs(st.p), jnp.abs(st.omega_u2)])
    raw = [snn_eval(net, x)[0] for net, x in zip(n, (x1, x1, x2, x2), strict=True)]
    return jnp.stack([scale_efficiency(e, model.loss_scale[j]) for j, e in enumerate(raw)])


def _residual(
    model: Model, s: CalSample, T_ice: Scalar, omega_pin_meas: Scalar, z: Float[Array, " 5"]
) -> Float[Array, " 5"]:
    """``R(z) = [G(eta; lam) - eta, omega_pin(eta, lam) - omega_pin_meas]`` at ``z = (eta, lam)``: zero at
    the sample's solution (the solver's fixed point at the lam that matches the measured pinion speed)."""
    eta, lam = z[:4], z[4]
    st = _state_at_eta(model, eta, s, T_ice, lam)
    return jnp.concatenate([_net_map(model, st, lam) - eta, (st.omega_pin - omega_pin_meas)[None]])


def _primal_root(model: Model, lo: Scalar, hi: Scalar, s: CalSample, T_ice: Scalar, omega_pin_meas: Scalar) -> Any:
    """Secant on lam with the full solver (tight tolerance) from the inverse table's lam; returns z = (eta, lam)."""
    tol = NEWTON_RTOL * jnp.maximum(jnp.abs(omega_pin_meas), 1.0)

    def solve(lam: Scalar) -> tuple[Scalar, Float[Array, " 4"]]:
        st = solve_point(model, T_ice, s.omega_ice, lam, s.stage)
        return st.omega_pin - omega_pin_meas, jnp.stack([st.eta_vol_u1, st.eta_mec_u1, st.eta_vol_u2, st.eta_mec_u2])

    lam_a = jnp.clip(s.lam0, lo, hi)
    lam_b = jnp.clip(lam_a + jnp.where(lam_a + SECANT_STEP > hi, -SECANT_STEP, SECANT_STEP), lo, hi)
    r2, eta2 = jax.vmap(solve)(jnp.stack([lam_a, lam_b]))

    Carry = tuple[Int[Array, ""], Scalar, Scalar, Scalar, Scalar, Float[Array, " 4"]]

    def cond(c: Carry) -> Bool[Array, ""]:
        i, lam_p, r_p, lam, r, _eta = c
        return (i < NEWTON_MAX) & (jnp.abs(r) > tol) & (r != r_p) & (lam != lam_p)

    def body(c: Carry) -> Carry:
        i, lam_p, r_p, lam, r, _eta = c
        lam_new = jnp.clip(lam - r * (lam - lam_p) / (r - r_p), lo, hi)
        r_new, eta_new = solve(lam_new)
        return i + 1, lam, r, lam_new, r_new, eta_new

    init = (jnp.int32(0), lam_a, r2[0], lam_b, r2[1], eta2[1])
    _, _, _, lam, _, eta = jax.lax.while_loop(cond, body, init)
    return jnp.concatenate([eta, lam[None]])


@jax.custom_jvp
def _root(setup: CalSetup, theta: Float[Array, " P"], s: CalSample, T_ice: Scalar, omega_pin_meas: Scalar) -> Any:
    model = _model_at(setup, theta)
    return _primal_root(model, setup.lam_lo[s.stage], setup.lam_hi[s.stage], s, T_ice, omega_pin_meas)


@_root.defjvp
def _root_jvp(primals: tuple, tangents: tuple) -> tuple[Float[Array, " 5"], Float[Array, " 5"]]:
    """Implicit function theorem at the root: ``dz = -(dR/dz)^-1 (dR/dtheta dtheta + ...)``; the setup and
    the sample's own fields are data (no tangent)."""
    setup, theta, s, T_ice, omega_pin_meas = primals
    _, t_theta, _, t_T, t_w = tangents
    z = _root(setup, theta, s, T_ice, omega_pin_meas)

    def R_of(th: Float[Array, " P"], T: Scalar, w: Scalar, zz: Float[Array, " 5"]) -> Float[Array, " 5"]:
        return _residual(_model_at(setup, th), s, T, w, zz)

    _, rhs = jax.jvp(lambda th, T, w: R_of(th, T, w, z), (theta, T_ice, omega_pin_meas), (t_theta, t_T, t_w))
    jac_z = jax.jacfwd(lambda zz: R_of(theta, T_ice, omega_pin_meas, zz))(z)
    return z, -jnp.linalg.solve(jac_z, rhs)


def force_point(setup: CalSetup, theta: Float[Array, " P"], s: CalSample) -> SampleResult:
    """The modelled drawbar force of one sample at parameters ``theta`` (pure JAX; jacfwd through it)."""
    model = _model_at(setup, theta)
    beta_prior = sum(setup.prior[IDX[f"parasitic.{c}.beta_0"]] for c in ("precharge", "lube", "cooling"))
    beta = sum(theta[IDX[f"parasitic.{c}.beta_0"]] for c in ("precharge", "lube", "cooling"))
    T_ice = s.T_ice - (beta - beta_prior) / s.omega_ice  # Eq. (4), only the intercepts move
    radius = theta[IDX["driveline.rolling_radius_rear"]]
    omega_pin_meas = jnp.where(s.pin_derived, s.V_th / radius * setup.rear_axle_ratio, s.omega_pin)
    z = _root(setup, theta, s, T_ice, omega_pin_meas)
    lam = z[4]
    st = _state_at_eta(model, z[:4], s, T_ice, lam)
    scale = jnp.maximum(jnp.abs(omega_pin_meas), 1.0)
    no_root = ~(jnp.abs(st.omega_pin - omega_pin_meas) <= 1e3 * NEWTON_RTOL * scale) | ~jnp.isfinite(lam)
    consts = setup.consts._replace(
        eta_m=theta[IDX["driveline.eta_m"]],
        traction=jnp.stack([theta[IDX[f"traction.{c}"]] for c in "EFGH"]),
    )
    nan = jnp.asarray(jnp.nan, T_ice.dtype)
    F_d, _slip, _sfc, eq_bits = drawbar_point(consts, st.T_pin, omega_pin_meas, s.V_th, s.V_grd, s.four_wd, nan, nan)
    m = setup.model
    near = (
        (jnp.abs(st.p) > LIMIT_MARGIN * m.p_max)
        | (jnp.abs(st.omega_u1) > LIMIT_MARGIN * m.omega_u1_max)
        | (jnp.abs(st.omega_u2) > LIMIT_MARGIN * m.omega_u2_max)
        | (jnp.abs(st.T_pin) > LIMIT_MARGIN * m.T_pin_max)
    )
    bits = st.limits | eq_bits | jnp.where(no_root, NO_ROOT, 0) | jnp.where(near, NEAR_LIMIT, 0)
    return SampleResult(F_d, lam, st.T_pin, bits.astype(jnp.int32))


@jax.jit
def forces(setup: CalSetup, theta: Float[Array, " P"], samples: CalSample) -> SampleResult:
    """:func:`force_point` over many samples."""
    return jax.vmap(force_point, in_axes=(None, None, 0))(setup, theta, samples)


@jax.jit
def jacobian(
    setup: CalSetup, theta: Float[Array, " P"], A: Float[Array, "P n"], samples: CalSample
) -> tuple[Float[Array, " N"], Float[Array, "N n"], Int[Array, " N"], Float[Array, " N"]]:
    """Forces, their exact Jacobian in the free parameters (``theta = prior + A (x - x0)``, jacfwd), bits, lam*."""

    def per_sample(s: CalSample) -> tuple[Scalar, Float[Array, " n"], Int[Array, ""], Scalar]:
        def f(dx: Float[Array, " n"]) -> tuple[Scalar, tuple[Scalar, Int[Array, ""], Scalar]]:
            res = force_point(setup, theta + A @ dx, s)
            return res.F_d, (res.F_d, res.bits, res.lam)

        J, (F, bits, lam) = jax.jacfwd(f, has_aux=True)(jnp.zeros(A.shape[1], theta.dtype))
        return F, J, bits, lam

    return jax.vmap(per_sample)(samples)


def make_setup(
    params: Params,
    nets: HydroNets | None = None,
    *,
    dtype: jnp.dtype = jnp.float64,
    toll: float = 1e-13,
    max_iter: int = 100,
) -> CalSetup:
    """The prior of ``params`` as a :class:`CalSetup`: the direct solver at a tight tolerance (the FD-grade
    primal that the implicit derivatives assume), the Eq. (5)-(7) constants and the stages' lam ranges."""
    the_nets = load_nets(dtype=dtype) if nets is None else nets.astype(dtype)
    model = make_model(params, the_nets, dtype=dtype)._replace(
        toll=jnp.asarray(toll, dtype), max_iter=jnp.asarray(max_iter, jnp.int32)
    )
    stages = resolve_stages(params)
    lo = [min(st.lam_start, st.lam_end) for st in stages]
    hi = [max(st.lam_start, st.lam_end) for st in stages]
    return CalSetup(
        model=model,
        consts=constants_from_params(params, dtype=dtype),
        prior=jnp.asarray(flat_prior(params), dtype),
        lam_lo=jnp.asarray(lo, dtype),
        lam_hi=jnp.asarray(hi, dtype),
        rear_axle_ratio=jnp.asarray(params.driveline.rear_axle_ratio, dtype),
    )
