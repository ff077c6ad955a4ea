"""The IHMCVT static model and its per-point convergence loop, in JAX (seed Appendix A, Fig. A3).

Everything here is a pure function of ONE operating point ``(T_ice, omega_ice, lam, stage)``;
vectorise from outside (``jax.vmap``, ``lax.map``, sharding). ``stage`` may be a traced int32:
the per-stage constants are arrays indexed by it.

Sign convention (documented in ``docs/model.md``): every torque is the torque the neighbouring
part applies TO the named member or unit shaft, so ``T * omega > 0`` is power flowing INTO it.
Exceptions: ``T_ice`` is the engine's torque on shaft a and ``T_pin`` the torque the
transmission delivers to the pinion, so both are positive in forward traction.

Per point (docs/model.md#solver-semantics):

1. the loss-free solution of the point (all efficiencies 1) fixes the modes once: U1 pump or
   motor (sign of its power), the power direction through the OG, and which planetary members
   drive in the carrier frame;
2. ``state_0`` is solved with unit hydrostatic efficiencies and those modes;
3. ``lax.while_loop``: evaluate the four nets at the current state, relax the update (Aitken
   dynamic relaxation after a plain first step; an addition to the seed, docs/model.md section 4),
   solve kinematics and statics with the limit branches (unit speeds, pressure, wheel torque, in
   Fig. A3 order) folded in with ``jnp.where``; stop on the summed relative change, the 4-ulp rule,
   or ``max_iter``;
4. flag a state whose power directions contradict the modes (bit 256, see ``flags``).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from jaxcvt.config import Params
from jaxcvt.errors import SolverError
from jaxcvt.hydro.snn import SNN, HydroNets, snn_eval
from jaxcvt.transmission import flags
from jaxcvt.transmission.layout import lossless_member_speed, resolve_stages
from jaxcvt.transmission.stopping import FLOORS, RELAX_MAX, RELAX_MIN, ULP_RULE, four
from jaxcvt.transmission.summary import driveline_efficiency

__all__ = [
    "FLOORS",
    "STEPPER",
    "Model",
    "PointLoop",
    "PointState",
    "PointStepper",
    "make_model",
    "point_active",
    "point_finish",
    "point_init",
    "point_step",
    "scale_efficiency",
    "solve_point",
    "unit_nets",
]

_BIG = 1e30  # domain of the constant unit nets used when lossless


Scalar = Float[Array, ""]


class Model(NamedTuple):
    """Every constant the solver needs (SI), as a PyTree of arrays; per-stage arrays have length K."""

    tau_OG: Scalar
    eta_OG: Scalar
    tau_I: Scalar
    tau_RU2: Scalar
    eta_gw: Scalar
    D_u1: Scalar
    D_u2: Scalar
    omega_u1_max: Scalar
    omega_u2_max: Scalar
    p_max: Scalar
    T_pin_max: Scalar  # T_wheels_max / (rear_axle_ratio * eta_driveline)
    toll: Scalar
    max_iter: Int[Array, ""]
    lossless: Bool[Array, ""]
    seed_literal: Bool[Array, ""]
    stage_is_carrier: Bool[Array, " K"]
    stage_tau: Float[Array, " K"]  # 1.0 placeholder for a carrier (never used there)
    stage_k: Float[Array, " K"]
    stage_forward: Float[Array, " K"]  # sign of the loss-free pinion speed inside the stage
    stage_den_side: Float[Array, " K"]  # sign of the statics denominator just inside the sweep
    nets: HydroNets
    loss_scale: Float[Array, " 4"]  # [hydrostatic.loss_scale] exponents, in the nets' order

    @property
    def n_stages(self) -> int:
        return int(self.stage_k.shape[0])

    @property
    def dtype(self) -> Any:
        return self.tau_OG.dtype


class PointState(NamedTuple):
    """The solution at one point: exactly the per-stage datasets of the tables (SI)."""

    omega_pin: Scalar
    T_pin: Scalar
    omega_u1: Scalar
    omega_u2: Scalar
    T_u1: Scalar
    T_u2: Scalar
    p: Scalar
    eta_vol_u1: Scalar
    eta_mec_u1: Scalar
    eta_vol_u2: Scalar
    eta_mec_u2: Scalar
    eta_total: Scalar
    T_ice_effective: Scalar
    iterations: Int[Array, ""]
    converged: Bool[Array, ""]
    limits: Int[Array, ""]


def unit_nets(dtype: Any = jnp.float32) -> HydroNets:
    """Four constant nets that return exactly 1 everywhere and never clamp (the lossless model)."""

    def one(n_in: int) -> SNN:
        return SNN(
            W1=jnp.zeros((1, n_in), dtype),
            b1=jnp.zeros((1,), dtype),
            W2=jnp.zeros((1,), dtype),
            b2=jnp.asarray(1.0, dtype),
            x_min=jnp.full((n_in,), -_BIG, dtype),
            x_max=jnp.full((n_in,), _BIG, dtype),
            y_min=jnp.asarray(1.0, dtype),
            y_max=jnp.asarray(1.0, dtype),
        )

    return HydroNets(one(3), one(3), one(2), one(2))


def make_model(
    params: Params,
    nets: HydroNets | None,
    *,
    dtype: Any = jnp.float32,
    lossless: bool = False,
    planetary_losses: str | None = None,
) -> Model:
    """Collect the constants of ``params`` and the nets into a :class:`Model` of ``dtype`` arrays.

    ``lossless=True`` sets every efficiency to 1 (hydrostatic units, OG, planetary meshes and the
    driveline of the wheel-torque limit) and ignores ``nets``; otherwise ``nets`` is required.
    ``planetary_losses`` overrides the parameter file's ``transmission.planetary_losses``.
    """
    if nets is None and not lossless:
        raise SolverError("make_model: nets=None is only allowed with lossless=True; load the nets with load_nets()")
    mode = planetary_losses if planetary_losses is not None else params.transmission.planetary_losses
    if mode not in ("carrier-frame", "seed-literal"):
        raise SolverError(f"planetary_losses must be 'carrier-frame' or 'seed-literal', got {mode!r}")
    if jnp.dtype(dtype) == jnp.float64 and not jax.config.read("jax_enable_x64"):
        raise SolverError("float64 requested but JAX x64 is disabled; set jax.config.update('jax_enable_x64', True)")
    stages = resolve_stages(params)
    tr, hy = params.transmission, params.hydrostatic

    def a(x: Any, dt: Any = dtype) -> Array:
        return jnp.asarray(x, dtype=dt)

    forward, side = [], []
    for st in stages:
        lam_in = st.lam_start + 0.5 * (st.lam_end - st.lam_start)
        w_mid = st.k * lossless_member_speed(params, st.member, st.tau, 1.0, lam_in)
        w_end = st.k * lossless_member_speed(params, st.member, st.tau, 1.0, st.lam_end)
        forward.append(math.copysign(1.0, w_end if w_end != 0.0 else w_mid))
        # den(lam) = R*tau_RU2 - lam*(D_u1/D_u2)*c_H*tau_OG/c_OG: its slope sign times the sweep direction
        slope = -(hy.D_u1 / hy.D_u2) * tr.tau_OG
        side.append(math.copysign(1.0, slope * (st.lam_end - st.lam_start)))
    eff = 1.0 if lossless else None
    eta_dl = 1.0 if lossless else driveline_efficiency(params)
    the_nets = unit_nets(dtype) if lossless or nets is None else nets.astype(dtype)
    return Model(
        tau_OG=a(tr.tau_OG),
        eta_OG=a(eff if eff is not None else tr.eta_OG),
        tau_I=a(tr.tau_I),
        tau_RU2=a(tr.tau_RU2),
        eta_gw=a(eff if eff is not None else tr.eta_gw),
        D_u1=a(hy.D_u1),
        D_u2=a(hy.D_u2),
        omega_u1_max=a(hy.omega_u1_max),
        omega_u2_max=a(hy.omega_u2_max),
        p_max=a(hy.p_max),
        T_pin_max=a(params.limits.T_wheels_max / (params.driveline.rear_axle_ratio * eta_dl)),
        toll=a(params.grid.toll),
        max_iter=a(params.grid.max_iter, jnp.int32),
        lossless=a(lossless, jnp.bool_),
        seed_literal=a(mode == "seed-literal", jnp.bool_),
        stage_is_carrier=a([s.is_carrier for s in stages], jnp.bool_),
        stage_tau=a([1.0 if s.is_carrier else s.tau for s in stages]),
        stage_k=a([s.k for s in stages]),
        stage_forward=a(forward),
        stage_den_side=a(side),
        nets=the_nets,
        loss_scale=a((1.0,) * 4 if lossless else hy.loss_scale.as_tuple()),
    )


def scale_efficiency(eta: Float[ArrayLike, "*b"], k: Float[ArrayLike, "*b"]) -> Float[Array, "*b"]:
    """``eta ** k`` of ``[hydrostatic.loss_scale]`` (docs/calibrate.md), written ``eta * eta**(k-1)`` through
    ``exp``/``log`` so that ``k = 1`` returns ``eta`` bit for bit (tables at the defaults do not move) and
    the derivative in ``k`` is ``eta**k log(eta)`` there too."""
    eta = jnp.asarray(eta)
    return eta * jnp.exp((jnp.asarray(k, eta.dtype) - 1.0) * jnp.log(eta))


# --------------------------------------------------------------------------- one point


class _Modes(NamedTuple):
    """Power directions fixed once per point from its loss-free solution (True = the first case)."""

    u1_pumps: Bool[Array, ""]  # U1 takes mechanical power in (U2 then motors)
    og_forward: Bool[Array, ""]  # power flows from shaft a into the OG towards U1
    s1_drives: Bool[Array, ""]  # carrier-frame power flows into the set at s1
    r_drives: Bool[Array, ""]  # ... at the ring
    m_drives: Bool[Array, ""]  # ... at the output member (suns only; the carrier has none)
    s1_in: Bool[Array, ""]  # seed-literal A.10/A.11: absolute power into the set at s1
    r_in: Bool[Array, ""]  # ... at the ring


class _Sol(NamedTuple):
    """Kinematics, statics and limit bits at given efficiencies and modes."""

    omega_u1: Scalar
    omega_u2: Scalar
    omega_r: Scalar
    omega_c: Scalar
    omega_m: Scalar
    omega_pin: Scalar
    T_1: Scalar
    T_s1: Scalar
    T_r: Scalar
    T_u1: Scalar
    T_u2: Scalar
    T_m: Scalar
    T_pin: Scalar
    p: Scalar
    T_ice_effective: Scalar
    limits: Int[Array, ""]


def _bit(cond: Bool[Array, ""], bit: int) -> Int[Array, ""]:
    """``bit`` where ``cond`` else 0, as int32 (mixing int32 and int64 in ``|`` crashes jax 0.10 eagerly)."""
    return jnp.where(cond, jnp.int32(bit), jnp.int32(0))


def _pow_sign(x: Scalar, positive: Bool[Array, ""]) -> Scalar:
    """``x**(+1)`` where ``positive`` else ``x**(-1)``: the seed's ``eta^sign(...)``."""
    return jnp.where(positive, x, 1.0 / x)


class _Fixed(NamedTuple):
    """What does not change while one point iterates (hoisted out of the loop): the inputs, the modes
    and every factor of kinematics and statics that the efficiencies do not enter."""

    T_ice: Scalar
    omega_ice: Scalar
    lam: Scalar
    is_carrier: Bool[Array, ""]
    tau_m: Scalar
    k: Scalar
    forward: Scalar  # sign of the loss-free pinion speed inside the stage
    den_side: Scalar  # sign of the statics denominator just inside the sweep
    modes: _Modes
    omega_u1: Scalar  # A.1 with the U1 speed limit applied (independent of the efficiencies)
    u1_bits: Int[Array, ""]
    c_OG: Scalar
    R: Scalar  # -T_s1/T_r
    mem_eq: Scalar  # output member torque per unit T_u2 by torque equilibrium
    e_1: Scalar
    e_r: Scalar


def _factors(
    m: Model,
    stage: Int[Array, ""],
    T_ice: Scalar,
    omega_ice: Scalar,
    lam: Scalar,
    modes: _Modes,
    eta_OG: Scalar,
    eta_gw: Scalar,
) -> _Fixed:
    """The efficiency-independent part of kinematics (A.1) and statics (A.4-A.6, planetary per sections 8-9)."""
    is_carrier = m.stage_is_carrier[stage]
    tau_m = m.stage_tau[stage]
    # ---- A.1; the unit speed limit clamps the speed where it enters (first branch of Fig. A3)
    omega_u1_free = m.tau_OG * omega_ice
    omega_u1 = jnp.clip(omega_u1_free, -m.omega_u1_max, m.omega_u1_max)
    u1_bits = _bit(jnp.abs(omega_u1_free) > m.omega_u1_max, flags.U1_SPEED)
    c_OG = _pow_sign(eta_OG, modes.og_forward)  # A.4: T_u1 = c_OG * T_1 / tau_OG
    a_1 = jnp.where(modes.s1_drives, eta_gw, 1.0)
    a_r = jnp.where(modes.r_drives, eta_gw, 1.0)
    a_m = jnp.where(modes.m_drives, eta_gw, 1.0)
    # R = -T_s1/T_r: carrier-frame (Willis basic efficiency) or the loss-free A.5/A.6 of the literal form
    R_cf = jnp.where(is_carrier, m.tau_I * a_r / a_1, m.tau_I * (a_r * tau_m - a_m) / (a_1 * tau_m - a_m * m.tau_I))
    R_lit = jnp.where(is_carrier, m.tau_I, m.tau_I * (tau_m - 1.0) / (tau_m - m.tau_I))
    R = jnp.where(m.seed_literal, R_lit, R_cf)
    return _Fixed(
        T_ice=T_ice,
        omega_ice=omega_ice,
        lam=lam,
        is_carrier=is_carrier,
        tau_m=tau_m,
        k=m.stage_k[stage],
        forward=m.stage_forward[stage],
        den_side=m.stage_den_side[stage],
        modes=modes,
        omega_u1=omega_u1,
        u1_bits=u1_bits,
        c_OG=c_OG,
        R=R,
        mem_eq=-(R * m.tau_RU2 - m.tau_RU2),
        e_1=_pow_sign(eta_gw, modes.s1_in),
        e_r=_pow_sign(eta_gw, modes.r_in),
    )


def _solve_eta(m: Model, f: _Fixed, eta: tuple[Scalar, Scalar, Scalar, Scalar]) -> _Sol:
    """Kinematics (A.2-A.3), statics (A.7-A.9) and the limits of Fig. A3 at efficiencies ``eta``."""
    eta_vol_u1, eta_mec_u1, eta_vol_u2, eta_mec_u2 = eta
    lam, omega_ice, T_ice = f.lam, f.omega_ice, f.T_ice
    d_ratio = m.D_u1 / m.D_u2
    pumps = f.modes.u1_pumps

    # ---- kinematics: A.3, the mode from the power (docs/model.md#physical-convention)
    K_w = lam * d_ratio * _pow_sign(eta_vol_u1 * eta_vol_u2, pumps)
    omega_u2_free = K_w * f.omega_u1
    omega_u2 = jnp.clip(omega_u2_free, -m.omega_u2_max, m.omega_u2_max)
    omega_r = omega_u2 / m.tau_RU2
    omega_c = (m.tau_I * omega_ice - omega_r) / (m.tau_I - 1.0)  # A.2 solved for the carrier
    omega_sun = omega_c + (omega_r - omega_c) / f.tau_m
    omega_m = jnp.where(f.is_carrier, omega_c, omega_sun)
    omega_pin = f.k * omega_m
    bits = f.u1_bits | _bit(jnp.abs(omega_u2_free) > m.omega_u2_max, flags.U2_SPEED)

    # ---- statics, every torque proportional to T_u2
    c_H = _pow_sign(eta_mec_u1 * eta_mec_u2, ~pumps)  # A.7: T_u1 = -lam*D_u1/D_u2*c_H*T_u2
    g = -2.0 * jnp.pi / m.D_u2 * _pow_sign(eta_mec_u2, ~pumps)  # A.8: p = g * T_u2
    # A.9 with T_s1 = R*tau_RU2*T_u2 and T_1 = T_u1*tau_OG/c_OG: T_ice = den * T_u2
    den = f.R * m.tau_RU2 - lam * d_ratio * c_H * m.tau_OG / f.c_OG
    # output member torque per unit T_u2: torque equilibrium, or the literal A.10/A.11 power balance
    safe_wm = jnp.where(omega_m == 0.0, 1.0, omega_m)
    mem_lit = jnp.where(
        omega_m == 0.0, f.mem_eq, -(f.e_1 * f.R * m.tau_RU2 * omega_ice - f.e_r * m.tau_RU2 * omega_r) / safe_wm
    )
    mem = jnp.where(m.seed_literal, mem_lit, f.mem_eq)
    pin_per_u2 = -mem / f.k

    # ---- pressure limit (second branch): |p| > p_max reduces the transmitted engine torque
    den_zero = den == 0.0
    sgn_den = jnp.where(den_zero, f.den_side, jnp.sign(den))
    T_u2_free = jnp.where(den_zero, 0.0, T_ice / jnp.where(den_zero, 1.0, den))
    p_hit = jnp.abs(g * T_ice) > m.p_max * jnp.abs(den)  # |g*T_ice/den| > p_max without dividing by 0
    p_lim = jnp.sign(g) * jnp.sign(T_ice) * sgn_den * m.p_max
    p = jnp.where(p_hit, p_lim, g * T_u2_free)
    T_u2 = jnp.where(p_hit, p_lim / g, T_u2_free)
    bits = bits | _bit(p_hit, flags.PRESSURE)

    # ---- wheel-torque limit (third branch): mechanical outputs at the limit, then the pressure
    T_pin = pin_per_u2 * T_u2
    w_hit = jnp.abs(T_pin) > m.T_pin_max
    T_pin = jnp.where(w_hit, jnp.sign(T_pin) * m.T_pin_max, T_pin)
    T_u2 = jnp.where(w_hit, T_pin / jnp.where(w_hit, pin_per_u2, 1.0), T_u2)
    p = jnp.where(w_hit, g * T_u2, p)
    bits = bits | _bit(w_hit, flags.WHEEL_TORQUE)

    T_ice_eff = jnp.where(p_hit | w_hit, den * T_u2, T_ice)
    T_r = -m.tau_RU2 * T_u2
    T_s1 = -f.R * T_r
    T_u1 = -lam * d_ratio * c_H * T_u2
    T_1 = T_u1 * m.tau_OG / f.c_OG
    T_m = mem * T_u2
    backwards = omega_pin * f.forward < 0.0
    bits = bits | _bit(backwards, flags.BACKWARDS)
    return _Sol(
        f.omega_u1, omega_u2, omega_r, omega_c, omega_m, omega_pin,
        T_1, T_s1, T_r, T_u1, T_u2, T_m, T_pin, p, T_ice_eff, bits.astype(jnp.int32),
    )  # fmt: skip


def _solve_fixed(
    m: Model,
    stage: Int[Array, ""],
    T_ice: Scalar,
    omega_ice: Scalar,
    lam: Scalar,
    eta: tuple[Scalar, Scalar, Scalar, Scalar],
    modes: _Modes,
    eta_OG: Scalar,
    eta_gw: Scalar,
) -> _Sol:
    """Kinematics (A.1-A.3), statics (A.4-A.9, planetary per sections 8-9) and the limits of Fig. A3."""
    return _solve_eta(m, _factors(m, stage, T_ice, omega_ice, lam, modes, eta_OG, eta_gw), eta)


def _modes_from(sol: _Sol, omega_ice: Scalar, is_carrier: Bool[Array, ""]) -> _Modes:
    """Power directions of the loss-free solution. A power of exactly 0 (lam = 0, T_ice = 0) counts as
    U1 pumping / OG forward / member not driving (the documented lam = 0 rule)."""
    rel_s1 = sol.T_s1 * (omega_ice - sol.omega_c)
    rel_r = sol.T_r * (sol.omega_r - sol.omega_c)
    rel_m = jnp.where(is_carrier, 0.0, sol.T_m * (sol.omega_m - sol.omega_c))
    return _Modes(
        u1_pumps=sol.T_u1 * sol.omega_u1 >= 0.0,
        og_forward=sol.T_1 * omega_ice >= 0.0,
        s1_drives=rel_s1 > 0.0,
        r_drives=rel_r > 0.0,
        m_drives=rel_m > 0.0,
        s1_in=sol.T_s1 * omega_ice >= 0.0,
        r_in=sol.T_r * sol.omega_r >= 0.0,
    )


def _mode_mismatch(sol: _Sol, omega_ice: Scalar, is_carrier: Bool[Array, ""], modes: _Modes, literal: Any) -> Any:
    """True where a power direction of ``sol`` strictly contradicts ``modes`` (flag bit 256)."""

    def against(assumed: Bool[Array, ""], power: Scalar) -> Bool[Array, ""]:
        return (assumed & (power < 0.0)) | (~assumed & (power > 0.0))

    rel_m = jnp.where(is_carrier, 0.0, sol.T_m * (sol.omega_m - sol.omega_c))
    hst = against(modes.u1_pumps, sol.T_u1 * sol.omega_u1) | against(modes.og_forward, sol.T_1 * omega_ice)
    frame = (
        against(modes.s1_drives, sol.T_s1 * (omega_ice - sol.omega_c))
        | against(modes.r_drives, sol.T_r * (sol.omega_r - sol.omega_c))
        | against(modes.m_drives, rel_m)
    )
    absolute = against(modes.s1_in, sol.T_s1 * omega_ice) | against(modes.r_in, sol.T_r * sol.omega_r)
    return hst | jnp.where(literal, absolute, frame)


def _eval_nets(nets: HydroNets, p: Scalar, lam: Scalar, omega_u1: Scalar, omega_u2: Scalar) -> tuple[Any, Any]:
    """The four efficiencies at a state; nets take magnitudes (docs/model.md#solver-semantics)."""
    # Matrix products, not element-wise sums: XLA's CPU backend runs the (batch x 3) @ (3 x hidden)
    # products as library calls and fuses tanh around them; spelled out element-wise the hidden-unit sum
    # becomes a short minor-axis reduction and the step ran 2x slower (docs/tables.md#where-the-time-goes).
    x1 = jnp.stack([jnp.abs(p), jnp.abs(lam), jnp.abs(omega_u1)])
    x2 = jnp.stack([jnp.abs(p), jnp.abs(omega_u2)])
    ev1, c1 = snn_eval(nets.eta_vol_u1, x1)
    em1, c2 = snn_eval(nets.eta_mec_u1, x1)
    ev2, c3 = snn_eval(nets.eta_vol_u2, x2)
    em2, c4 = snn_eval(nets.eta_mec_u2, x2)
    return (ev1, em1, ev2, em2), c1 | c2 | c3 | c4


def _rel(new: Scalar, old: Scalar, floor: float) -> Scalar:
    return jnp.abs(new - old) / jnp.maximum(jnp.abs(new), floor)


class _State(NamedTuple):
    """The loop's carry: only what changes between iterations and what the next one reads (all in the
    model's dtype, plus one int32 and two bools; no int64 or float64 in a float32 solve)."""

    i: Int[Array, ""]
    done: Bool[Array, ""]
    eta: tuple[Scalar, Scalar, Scalar, Scalar]
    resid: tuple[Scalar, Scalar, Scalar, Scalar]  # last residual: net value minus the eta it was evaluated with
    relax: Scalar
    clamped: Bool[Array, ""]
    # the solution at ``eta``, as far as the next iteration and the stopping rule read it
    omega_u2: Scalar
    p: Scalar
    T_pin: Scalar
    omega_pin: Scalar
    T_ice_effective: Scalar


class PointLoop(NamedTuple):
    """One point part-way through its convergence loop: the hoisted constants and the carry.

    :func:`point_init`, :func:`point_step` and :func:`point_finish` are :func:`solve_point` taken
    apart, so that an engine can run many points' loops side by side and refill a lane as soon as its
    point stops (``jaxcvt.tables.engine``); every point still follows exactly its own loop.
    """

    fixed: _Fixed
    state: _State


def _state_of(
    sol: _Sol, i: Int[Array, ""], done: Bool[Array, ""], eta: Any, resid: Any, relax: Scalar, clamped: Any
) -> _State:
    return _State(
        i, done, eta, resid, relax, clamped, sol.omega_u2, sol.p, sol.T_pin, sol.omega_pin, sol.T_ice_effective
    )


def point_init(
    model: Model,
    T_ice: Float[ArrayLike, ""],
    omega_ice: Float[ArrayLike, ""],
    lam: Float[ArrayLike, ""],
    stage: Int[ArrayLike, ""],
) -> PointLoop:
    """Steps 1-2 of the solver (module docstring): the loss-free solution fixes the modes, then
    ``state_0`` with unit hydrostatic efficiencies and those modes."""
    dt = model.dtype
    T_ice = jnp.asarray(T_ice, dt)
    omega_ice = jnp.asarray(omega_ice, dt)
    lam = jnp.asarray(lam, dt)
    stage = jnp.asarray(stage, jnp.int32)
    one = jnp.ones_like(T_ice)
    zero = jnp.zeros_like(T_ice)
    zero_b = jnp.zeros_like(T_ice, dtype=jnp.bool_)
    eta_one = (one, one, one, one)
    any_modes = _Modes(*(zero_b,) * 7)
    # loss-free solution: every efficiency 1 (modes do not matter there), fixes the modes once
    lossfree = _solve_fixed(model, stage, T_ice, omega_ice, lam, eta_one, any_modes, one, one)
    modes = _modes_from(lossfree, omega_ice, model.stage_is_carrier[stage])
    fixed = _factors(model, stage, T_ice, omega_ice, lam, modes, model.eta_OG, model.eta_gw)
    sol0 = _solve_eta(model, fixed, eta_one)
    i0 = jnp.zeros_like(T_ice, dtype=jnp.int32)
    return PointLoop(fixed, _state_of(sol0, i0, zero_b, eta_one, (zero,) * 4, one, zero_b))


def point_step(model: Model, loop: PointLoop) -> PointLoop:
    """One iteration of step 3: the nets at the current state, the relaxed update, the new solution,
    the stopping rule. Iterating a point that has stopped changes nothing the tables store except
    ``i``; engines step only active points (:func:`point_active`)."""
    f, c = loop.fixed, loop.state
    eta_raw, clamped = _eval_nets(model.nets, c.p, f.lam, f.omega_u1, c.omega_u2)
    eta_net = four(scale_efficiency(e, model.loss_scale[j]) for j, e in enumerate(eta_raw))
    # the nets' output ranges, scaled like their outputs (eta**k is increasing in eta)
    eta_lo = four(scale_efficiency(n.y_min, model.loss_scale[j]) for j, n in enumerate(model.nets))
    eta_hi = four(scale_efficiency(n.y_max, model.loss_scale[j]) for j, n in enumerate(model.nets))
    resid = four(e_n - e_o for e_n, e_o in zip(eta_net, c.eta, strict=True))
    # Aitken dynamic relaxation: omega_k = -omega_{k-1} * r_{k-1}.(r_k - r_{k-1}) / |r_k - r_{k-1}|^2
    d_r = tuple(r - r_old for r, r_old in zip(resid, c.resid, strict=True))
    num = sum(r_old * d for r_old, d in zip(c.resid, d_r, strict=True))
    den = sum(d * d for d in d_r)
    aitken = -c.relax * num / jnp.where(den == 0.0, 1.0, den)
    relax = jnp.where((c.i == 0) | (den == 0.0), c.relax, jnp.clip(aitken, RELAX_MIN, RELAX_MAX))
    eta = four(jnp.clip(e_o + relax * r, lo, hi) for e_o, r, lo, hi in zip(c.eta, resid, eta_lo, eta_hi, strict=True))
    sol = _solve_eta(model, f, eta)
    change = (
        _rel(sol.T_pin, c.T_pin, FLOORS["T_pin"])
        + _rel(sol.omega_pin, c.omega_pin, FLOORS["omega_pin"])
        + _rel(sol.p, c.p, FLOORS["p"])
        + _rel(sol.T_ice_effective, c.T_ice_effective, FLOORS["T_ice_effective"])
    )
    settled = jnp.asarray(True)
    for new, old in zip(eta, c.eta, strict=True):
        change = change + _rel(new, old, FLOORS["eta"])
        # spacing (nextafter) has no derivative; the test only decides when to stop
        settled = settled & (jnp.abs(new - old) <= ULP_RULE * jnp.spacing(jax.lax.stop_gradient(new)))
    done = (change < model.toll) | settled
    return PointLoop(f, _state_of(sol, c.i + 1, done, eta, resid, relax, clamped))


def point_active(model: Model, loop: PointLoop, max_iter: Any = None) -> Bool[Array, ""]:
    """The loop's condition: not stopped and under the cap (the model's ``max_iter`` unless given)."""
    cap = model.max_iter if max_iter is None else max_iter
    return (~loop.state.done) & (loop.state.i < cap)


def point_finish(model: Model, loop: PointLoop) -> PointState:
    """Step 4: the full solution at the final efficiencies, ``eta_total`` and the flag bits."""
    f, c = loop.fixed, loop.state
    dt = model.dtype
    s = _solve_eta(model, f, c.eta)  # the solution the last iteration computed (a pure function of eta)
    P_ice = s.T_ice_effective * f.omega_ice
    # no engine power, no efficiency: defined as 0 (T_ice = 0, or geared neutral at the pressure limit)
    eta_total = jnp.where(P_ice == 0.0, 0.0, s.T_pin * s.omega_pin / jnp.where(P_ice == 0.0, 1.0, P_ice))
    bits = s.limits | _bit(c.clamped, flags.NET_CLAMP) | _bit(~c.done, flags.NOT_CONVERGED)
    mismatch = _mode_mismatch(s, f.omega_ice, f.is_carrier, f.modes, model.seed_literal)
    bits = bits | _bit(mismatch, flags.MODE_MISMATCH)
    ev1, em1, ev2, em2 = c.eta
    return PointState(
        omega_pin=s.omega_pin,
        T_pin=s.T_pin,
        omega_u1=s.omega_u1,
        omega_u2=s.omega_u2,
        T_u1=s.T_u1,
        T_u2=s.T_u2,
        p=s.p,
        eta_vol_u1=ev1,
        eta_mec_u1=em1,
        eta_vol_u2=ev2,
        eta_mec_u2=em2,
        eta_total=eta_total.astype(dt),
        T_ice_effective=s.T_ice_effective,
        iterations=c.i.astype(jnp.int32),
        converged=c.done,
        limits=bits.astype(jnp.int32),
    )


def solve_point(
    model: Model,
    T_ice: Float[ArrayLike, ""],
    omega_ice: Float[ArrayLike, ""],
    lam: Float[ArrayLike, ""],
    stage: Int[ArrayLike, ""],
    *,
    max_iter: int | None = None,
) -> PointState:
    """Solve one operating point (pure JAX; vmappable, jittable). ``stage`` is the 0-based stage index.

    ``max_iter`` (a Python int, static) overrides the parameter file's iteration cap.
    """
    loop = point_init(model, T_ice, omega_ice, lam, stage)
    cap = model.max_iter if max_iter is None else jnp.asarray(max_iter, jnp.int32)
    fixed = loop.fixed  # loop-invariant: closed over, not carried

    def cond(c: _State) -> Bool[Array, ""]:
        return point_active(model, PointLoop(fixed, c), cap)

    def body(c: _State) -> _State:
        return point_step(model, PointLoop(fixed, c)).state

    out = lax_while(cond, body, loop.state)
    return point_finish(model, PointLoop(fixed, out))


class PointStepper(NamedTuple):
    """:func:`solve_point` taken apart (init, one step, the loop condition, finish), for an engine that
    runs the loops of many points side by side and refills stopped lanes (``jaxcvt.tables.engine``)."""

    init: Any
    step: Any
    active: Any
    finish: Any


#: The solver as a :class:`PointStepper`; every function is of one point, like :func:`solve_point`.
STEPPER = PointStepper(point_init, point_step, point_active, point_finish)


def lax_while(cond: Any, body: Any, init: _State) -> _State:
    """``lax.while_loop`` (kept as one name so the loop is easy to find and to instrument)."""
    return jax.lax.while_loop(cond, body, init)
