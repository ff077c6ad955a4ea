"""The forward model: from a mission's speed and force to the engine and transmission state, with the DIRECT solver.

Per sample (seed Eqs. 5-7 read backwards, Appendix A solved forwards):

1. Kinematics: ``omega_pin = V_th * rear_axle_ratio / rolling_radius_rear``.
2. Eq. (5) inverted: pinion power ``P_pin = F_d V_grd / (eta_TE(s) eta_m^n)``, ``T_pin = P_pin / omega_pin``
   (``eta_TE`` from :mod:`jaxcvt.sim.soil`: Eq. (6) by default, 1 in 2WD; n = 2 in 2WD, 3 in 4WD).
3. Control strategy (docs/sim.md), bounded by the full-load curve:

   * field pass and headland: a governor with droop, ``omega_field`` at no load falling linearly
     to ``omega_field_loaded`` at full power (seed Appendix B: 1950 -> 1800 rpm);
   * transport: an economy line, the lowest speed in ``[omega_eco_min, omega_eco_max]`` whose
     ``eco_torque_fraction`` of full-load torque covers the power (Appendix B: 1000-2000 rpm);
   * idle: low idle, or the field speed with the PTO engaged;
   * never below the speed the top stage needs for the wheel speed; a first-order lag
     (``tau_omega``) smooths the set point.

4. Solve: a Newton-type iteration on ``(T_ice, lam)`` at that engine speed with the direct solver
   :func:`jaxcvt.transmission.model.solve_point` (not a table): ``lam`` from the pinion-speed error
   with the loss-free slope, ``T_ice`` from the pinion-torque error with a secant slope (the
   solver's loop is not differentiable). The stage is the lowest whose loss-free range holds the
   speed ratio; a sample whose ``lam`` leaves the stage is re-solved in the neighbouring stage.
   ``T_ice`` stays between fuel cut (overrun) and the full-load torque less the parasitic and PTO
   power (:mod:`jaxcvt.sim.engine`).
5. What the machine cannot deliver (full-load torque, the HST pressure branch, the wheel-torque
   branch, an unreachable speed ratio) is cut: the truth keeps the achieved pinion torque, the
   force follows from Eq. (5) with the slip recomputed for it, and ``reduced`` is set. More
   braking than the engine's overrun can give goes to the service brakes (``F_brake``), not
   ``reduced``.

Standing samples (``V_th < V_standstill``) are not solved: geared neutral, ``T_ice = 0``.
The solver runs at ``[sim] solve_rate`` (Hz); below 100 Hz the engine-side quantities are
interpolated linearly to 100 Hz and the force is recomputed from the interpolated pinion torque.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from jaxtyping import Array, Float, Int
from scipy.signal import lfilter
from tqdm import tqdm

from jaxcvt.config import Params
from jaxcvt.hydro.snn import HydroNets, load_nets
from jaxcvt.sim import engine
from jaxcvt.sim.missions import FS, MODES, MissionProfile
from jaxcvt.sim.soil import eta_te, slip_from_force
from jaxcvt.transmission import flags
from jaxcvt.transmission.layout import lossless_member_speed, resolve_stages
from jaxcvt.transmission.model import Model, PointState, make_model, solve_point

__all__ = ["TRUTH_COLUMNS", "TRUTH_UNITS", "ChunkSolver", "ForwardResult", "forward", "stage_ratios"]

#: Columns of the truth file and their units (the vocabulary the preprocessing shares).
TRUTH_UNITS: dict[str, str] = {
    "time": "s",
    "omega_ice": "rad/s",
    "T_ice": "N m",
    "omega_pin": "rad/s",
    "T_pin": "N m",
    "lam": "-",
    "stage": "-",
    "V_th": "m/s",
    "V_grd": "m/s",
    "slip": "-",
    "F_d": "N",
    "F_brake": "N",
    "four_wd": "bool",
    "pto": "bool",
    "P_pto": "W",
    "fuel_rate": "m^3/s",
    "fuel_mass_rate": "kg/s",
    "theta_f": "K",
    "T_g": "N m",
    "T_pct": "percent",
    "T_f_pct": "percent",
    "T_ref": "N m",
    "p": "Pa",
    "eta_total": "-",
    "grade": "-",
    "heading": "rad",
    "mass": "kg",
    "mode": "-",
    "reduced": "bool",
    "limits": "bitmask",
    "converged": "bool",
    "solved": "bool",
}
TRUTH_COLUMNS = tuple(TRUTH_UNITS)

#: Relative pinion-speed and torque tolerances a solved sample must meet (else it is cut and counted).
W_RTOL = 1e-3
#: Below this wheel speed a deceleration is left to the service brakes (m/s).
BRAKE_ONLY_SPEED = 3.0 / 3.6
T_RTOL = 1e-3
_CHUNK = 2048  # samples per jitted call (fixed, so one compile serves every chunk)


@dataclass(frozen=True, eq=False)
class ForwardResult:
    """The simulated truth at 100 Hz (SI); ``columns`` holds every :data:`TRUTH_COLUMNS` entry."""

    name: str
    columns: dict[str, np.ndarray]
    notes: list[str]

    def __len__(self) -> int:
        return int(self.columns["time"].shape[0])

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]

    def to_frame(self) -> pd.DataFrame:
        df = pd.DataFrame({k: self.columns[k] for k in TRUTH_COLUMNS})
        df["mode"] = pd.Categorical.from_codes(self.columns["mode"].astype(int), categories=list(MODES))
        return df


def stage_ratios(params: Params) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Loss-free pinion/engine speed ratio per stage, ``rho = a + b lam``: (a, b, rho_low, rho_high)."""
    a, b, lo, hi = [], [], [], []
    for st in resolve_stages(params):
        r0 = st.k * lossless_member_speed(params, st.member, st.tau, 1.0, 0.0)
        r1 = st.k * lossless_member_speed(params, st.member, st.tau, 1.0, 1.0)
        rs, re = r0 + (r1 - r0) * st.lam_start, r0 + (r1 - r0) * st.lam_end
        a.append(r0)
        b.append(r1 - r0)
        lo.append(min(rs, re))
        hi.append(max(rs, re))
    return np.array(a), np.array(b), np.array(lo), np.array(hi)


def _newton_point(
    model: Model,
    n_iter: int,
    eta_guess: Float[Array, ""],
    b_stage: Float[Array, " K"],
    omega_ice: Float[Array, ""],
    omega_pin_t: Float[Array, ""],
    T_pin_t: Float[Array, ""],
    stage: Int[Array, ""],
    lam0: Float[Array, ""],
    T0: Float[Array, ""],
    T_lo: Float[Array, ""],
    T_hi: Float[Array, ""],
) -> tuple[PointState, Float[Array, ""], Float[Array, ""]]:
    """Find (T_ice, lam) so that the direct solver gives (omega_pin_t, T_pin_t) at ``omega_ice`` (one sample)."""
    slope_w = b_stage[stage] * omega_ice  # d omega_pin / d lam, loss-free
    slope_lf = omega_ice / jnp.maximum(jnp.abs(omega_pin_t), 1e-3) * eta_guess  # d T_pin / d T_ice
    limit_bits = flags.PRESSURE | flags.WHEEL_TORQUE

    def step(carry: tuple, _: None) -> tuple[tuple, None]:
        T, lam, T_prev, lam_prev, Tp_prev, wp_prev, have_prev = carry
        s = solve_point(model, T, omega_ice, lam, stage)
        # secant slopes where the last step gives a usable one, else the loss-free slopes
        dlam = lam - lam_prev
        sec_w = (s.omega_pin - wp_prev) / jnp.where(dlam == 0, 1.0, dlam)
        ok_w = have_prev & (jnp.abs(dlam) > 1e-9) & (sec_w / slope_w > 0.5) & (sec_w / slope_w < 2.0)
        lam_n = lam + (omega_pin_t - s.omega_pin) / jnp.where(ok_w, sec_w, slope_w)
        lam_n = jnp.clip(lam_n, lam - 0.1, lam + 0.1)  # damped: the mode rule may switch near lam = 0
        lam_n = jnp.clip(lam_n, -1.25, 1.25)
        dT = T - T_prev
        sec_T = (s.T_pin - Tp_prev) / jnp.where(dT == 0, 1.0, dT)
        use_sec = have_prev & (jnp.abs(dT) > 1e-3) & (sec_T > 0.3 * slope_lf) & (sec_T < 3.0 * slope_lf)
        T_n = T + (T_pin_t - s.T_pin) / jnp.where(use_sec, sec_T, slope_lf)
        T_n = jnp.clip(T_n, T - step_T, T + step_T)
        limited = (s.limits & limit_bits) != 0
        T_n = jnp.where(limited & (T_n > T), T, T_n)  # the transmission takes no more: do not push
        T_n = jnp.clip(T_n, T_lo, T_hi)
        return (T_n, lam_n, T, lam, s.T_pin, s.omega_pin, jnp.asarray(True)), None

    step_T = 0.5 * (T_hi - T_lo)
    zero = jnp.zeros_like(T0)
    init = (T0, lam0, T0, lam0, zero, zero, jnp.asarray(False))
    (T, lam, *_), _ = jax.lax.scan(step, init, None, length=n_iter)
    return solve_point(model, T, omega_ice, lam, stage), T, lam


@partial(jax.jit, static_argnums=(0,))
def _run_chunk(
    n_iter: int, m: Model, eta_guess: Array, b_stage: Array, *cols: Array
) -> tuple[PointState, Array, Array]:
    """:func:`_newton_point` vmapped over one chunk (module level, so the compile is cached across missions)."""
    f = lambda *c: _newton_point(m, n_iter, eta_guess, b_stage, *c)  # noqa: E731
    return jax.vmap(f)(*cols)


class ChunkSolver:
    """:func:`_run_chunk` over any number of samples, in fixed chunks of ``_CHUNK`` (the last one padded)."""

    def __init__(self, model: Model, n_iter: int, eta_guess: float, b_stage: np.ndarray) -> None:
        self.model = model
        self.n_iter = n_iter
        self.eta_guess = jnp.asarray(eta_guess, model.dtype)
        self.b_stage = jnp.asarray(b_stage, model.dtype)

    def __call__(self, cols: list[np.ndarray], progress: bool, what: str) -> dict[str, np.ndarray]:
        """Solve the samples given column-wise (:func:`_newton_point`'s per-sample arguments)."""
        dt = self.model.dtype
        n = cols[0].shape[0]
        if n == 0:  # nothing moves (an idle mission)
            ints = {"limits": np.int32, "iterations": np.int32, "converged": np.bool_}
            return {k: np.zeros(0, ints.get(k, np.float64)) for k in ("T_ice_cmd", "lam", *PointState._fields)}
        out: dict[str, list[np.ndarray]] = {}
        for start in tqdm(range(0, n, _CHUNK), desc=what, unit="chunk", disable=not progress, leave=False):
            stop = min(start + _CHUNK, n)
            pad = _CHUNK - (stop - start)
            chunk = []
            for c in cols:
                x = c[start:stop]
                if pad:
                    x = np.concatenate([x, np.repeat(x[-1:], pad)])
                chunk.append(jnp.asarray(x, jnp.int32 if c.dtype.kind in "iu" else dt))
            st, T, lam = _run_chunk(self.n_iter, self.model, self.eta_guess, self.b_stage, *chunk)
            got = {"T_ice_cmd": T, "lam": lam, **{k: getattr(st, k) for k in PointState._fields}}
            for k, v in got.items():
                out.setdefault(k, []).append(np.asarray(v)[: stop - start])
        return {
            k: np.concatenate(v).astype(np.float64)
            if k not in ("limits", "iterations", "converged")
            else np.concatenate(v)
            for k, v in out.items()
        }


def _first_order_lag(x: np.ndarray, tau: float, fs: float) -> np.ndarray:
    if tau <= 0 or x.size == 0:
        return x
    alpha = 1.0 - np.exp(-1.0 / (fs * tau))
    y, _ = lfilter([alpha], [1.0, -(1.0 - alpha)], x, zi=[(1.0 - alpha) * x[0]])
    return y


# --------------------------------------------------------------------------- the steps of forward()


@dataclass(frozen=True, eq=False)
class Request:
    """Steps 1-2: what the mission asks of the pinion, per 100 Hz sample (Eq. 5 read backwards)."""

    omega_pin: np.ndarray  # rad/s, from V_th (kinematics)
    eta_dl: np.ndarray  # eta_m^n, n = 2 (2WD) or 3 (4WD)
    moving: np.ndarray  # V_th >= V_standstill: solved
    P_pin: np.ndarray  # W, F_d V_grd / (eta_TE eta_m^n)
    brake_only: np.ndarray  # decelerating at a crawl: the service brakes alone
    T_pin: np.ndarray  # N m, what the solver is asked for (0 where brake_only)


def pinion_request(profile: MissionProfile, params: Params, V_th: np.ndarray, V_grd: np.ndarray) -> Request:
    """Kinematics and Eq. (5) inverted: the pinion speed and torque the mission's force needs."""
    dl = params.driveline
    omega_pin_t = V_th * dl.rear_axle_ratio / dl.rolling_radius_rear
    n_gears = np.where(profile.four_wd, dl.n_gears_4wd, dl.n_gears_2wd)
    eta_dl = dl.eta_m**n_gears
    te = eta_te(profile.slip, profile.four_wd, params, profile.Bn)
    moving = V_th >= params.sim.V_standstill
    P_pin_req = np.where(moving, profile.F_d * V_grd / (te * eta_dl), 0.0)  # Eq. (5) inverted
    T_pin_req = np.where(moving, P_pin_req / np.where(moving, omega_pin_t, 1.0), 0.0)
    # at a crawl the driver stops on the service brakes: near geared neutral the transmission idles
    brake_only = (T_pin_req < 0) & (V_th < BRAKE_ONLY_SPEED)
    T_pin_solve = np.where(brake_only, 0.0, T_pin_req)
    return Request(omega_pin_t, eta_dl, moving, P_pin_req, brake_only, T_pin_solve)


def engine_speed_setpoint(
    profile: MissionProfile, params: Params, req: Request, P_pto: np.ndarray, rho_max: float
) -> np.ndarray:
    """Step 3, the control strategy (docs/sim.md): the engine speed per sample, lagged, never below what the
    top stage (loss-free ratio ``rho_max``) needs for the wheel speed."""
    sim = params.sim
    P_est = np.maximum(req.P_pin, 0.0) / sim.eta_guess + P_pto
    P_share = np.clip(P_est / params.engine.P_max, 0.0, 1.0)
    w_field = sim.omega_field - (sim.omega_field - sim.omega_field_loaded) * P_share
    w_grid = np.linspace(sim.omega_eco_min, sim.omega_eco_max, 201)
    P_eco = sim.eco_torque_fraction * engine.full_load_torque(params, w_grid) * w_grid - engine.parasitic_power(
        params, w_grid
    )
    P_eco = np.maximum.accumulate(P_eco)  # the economy line never asks for less power at a higher speed
    idx = np.searchsorted(P_eco, P_est)
    w_eco = w_grid[np.minimum(idx, w_grid.size - 1)]
    w_idle = np.where(profile.pto, sim.omega_field_loaded, params.engine.low_idle)
    mode = profile.mode
    transport, idle = mode == MODES.index("transport"), mode == MODES.index("idle")
    w_set = np.where(transport, w_eco, np.where(idle, w_idle, w_field))
    w_kin = req.omega_pin / rho_max * 1.01
    omega_ice = np.maximum(_first_order_lag(np.maximum(w_set, w_kin), sim.tau_omega, FS), w_kin)
    return np.minimum(omega_ice, params.engine.high_idle)


@dataclass(frozen=True, eq=False)
class StartPoint:
    """Step 4's inputs per sample: the stage, first guesses and the engine torque's bounds."""

    P_side: np.ndarray  # W, parasitic (Table 4) + PTO power
    stage: np.ndarray  # int32, the lowest stage whose loss-free ratio range holds the speed ratio
    lam0: np.ndarray
    T0: np.ndarray
    T_lo: np.ndarray
    T_hi: np.ndarray


def start_point(
    params: Params,
    req: Request,
    omega_ice: np.ndarray,
    P_pto: np.ndarray,
    ratios: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> StartPoint:
    """Stage and loss-free first guesses; T_ice between fuel cut and full load, on the side of the power flow."""
    sim = params.sim
    a_st, b_st, _lo_st, hi_st = ratios
    P_side = engine.parasitic_power(params, omega_ice) + P_pto
    T_hi = engine.full_load_torque(params, omega_ice) - P_side / omega_ice
    T_lo = -(engine.T_fric(params, omega_ice) + P_side / omega_ice)
    rho = req.omega_pin / omega_ice
    stage = np.minimum(np.searchsorted(hi_st, rho), len(hi_st) - 1).astype(np.int32)
    lam0 = (rho - a_st[stage]) / b_st[stage]
    T_pin_solve = req.T_pin
    T0 = np.where(
        T_pin_solve >= 0,
        T_pin_solve / np.maximum(rho, 1e-9) / sim.eta_guess,
        T_pin_solve / np.maximum(rho, 1e-9) * sim.eta_guess,
    )
    # traction needs engine torque, engine braking needs overrun: keep T_ice on the side of the power flow
    T_lo = np.where(T_pin_solve > 0, 0.0, T_lo)
    T_hi = np.where(T_pin_solve < 0, 0.0, T_hi)
    T0 = np.clip(T0, T_lo, T_hi)
    return StartPoint(P_side, stage, lam0, T0, T_lo, T_hi)


def solve_selected(
    params: Params,
    solver: ChunkSolver,
    sel: np.ndarray,
    req: Request,
    omega_ice: np.ndarray,
    sp: StartPoint,
    *,
    name: str,
    progress: bool,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Step 4: solve the samples ``sel``; a ``lam`` that left its stage is solved again in the neighbouring stage
    (losses move the shift point), twice at most. Returns the solver's columns and the stage of each sample."""

    def run(ix: np.ndarray, stg: np.ndarray, l0: np.ndarray, what: str) -> dict[str, np.ndarray]:
        cols = [omega_ice[ix], req.omega_pin[ix], req.T_pin[ix], stg, l0, sp.T0[ix], sp.T_lo[ix], sp.T_hi[ix]]
        return solver(cols, progress, what)

    res = run(sel, sp.stage[sel], sp.lam0[sel], f"{name}: solving")
    st_sel = sp.stage[sel].copy()
    st_obj = resolve_stages(params)
    lam_start = np.array([s.lam_start for s in st_obj])
    lam_end = np.array([s.lam_end for s in st_obj])
    for _ in range(2):
        ls, le = lam_start[st_sel], lam_end[st_sel]
        beyond_end = (res["lam"] - le) * np.sign(le - ls) > 1e-9
        before_start = (ls - res["lam"]) * np.sign(le - ls) > 1e-9
        new_st = np.where(beyond_end, st_sel + 1, np.where(before_start, st_sel - 1, st_sel))
        retry = (new_st != st_sel) & (new_st >= 0) & (new_st < len(st_obj))
        if not retry.any():
            break
        k = np.nonzero(retry)[0]
        ns = new_st[k].astype(np.int32)
        up = ns > st_sel[k]  # entering the next stage at its start, the previous one at its end
        l0 = lam_start[ns] * np.where(up, 1.0, 0.0) + lam_end[ns] * np.where(up, 0.0, 1.0)
        sub = run(sel[k], ns, l0, f"{name}: re-solving {k.size} near shifts")
        for key in res:
            res[key][k] = sub[key]
        st_sel[k] = ns
    return res, st_sel


def classify_solved(
    res: dict[str, np.ndarray], req: Request, omega_ice: np.ndarray, sel: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 5: accepted, braking (the service brakes take the rest) or cut (``reduced``).

    A cut sample's pinion torque in ``res`` is replaced by what the transmission gave, never more than
    asked (nor the other sign), and never more power than the engine put in. Returns ``(cut, braking,
    w_ok)`` over the solved samples.
    """
    w_t, T_t = req.omega_pin[sel], req.T_pin[sel]
    lam_ok = np.abs(res["lam"]) <= 1.0 + 1e-9
    w_ok = (np.abs(res["omega_pin"] - w_t) <= W_RTOL * np.abs(w_t) + 1e-3) & lam_ok
    T_ok = np.abs(res["T_pin"] - T_t) <= T_RTOL * np.abs(T_t) + 1.0
    # engine braking saturated at fuel cut: the service brakes give the rest (not a reduction)
    braking = (~T_ok & w_ok & (T_t < 0) & (res["T_pin"] <= 0) & (T_t < res["T_pin"])) | (
        req.brake_only[sel] & w_ok & T_ok
    )
    contradicts = (res["limits"] & flags.MODE_MISMATCH) != 0
    cut = (~(T_ok & w_ok) & ~braking) | contradicts
    # near geared neutral the solver can return states whose power directions contradict its loss-free
    # modes (bit 256): they are cut to what the power allows
    P_in = np.maximum(res["T_ice_effective"], 0.0) * omega_ice[sel]
    T_cap = np.where(w_t > 0, P_in / np.maximum(w_t, 1e-9), 0.0)
    T_cut = np.clip(res["T_pin"], np.minimum(T_t, 0.0), np.minimum(np.maximum(T_t, 0.0), T_cap))
    res["T_pin"] = np.where(cut, T_cut, res["T_pin"])
    return cut, braking, w_ok


@dataclass(frozen=True, eq=False)
class Spread:
    """Solved samples back onto the 100 Hz grid: linear between solve samples, or the previous one held."""

    n: int
    sel: np.ndarray  # the solved samples (moving ones of solve_idx)
    solve_idx: np.ndarray  # every sample the solver rate picks
    step: int  # 100 Hz samples per solve sample

    def __call__(self, x_sel: np.ndarray, kind: str = "linear", fill: float = 0.0) -> np.ndarray:
        full = np.full(self.n, fill, dtype=np.float64)
        full[self.sel] = x_sel
        if self.step == 1:
            return full
        known = np.zeros(self.n, bool)
        known[self.solve_idx] = True
        known_idx = np.nonzero(known)[0]
        vals = full[known_idx]
        if kind == "previous":
            pos = np.searchsorted(known_idx, np.arange(self.n), side="right") - 1
            return vals[np.maximum(pos, 0)]
        return np.interp(np.arange(self.n), known_idx, vals)


def solve_samples(n: int, moving: np.ndarray, solve_rate: float) -> tuple[np.ndarray, np.ndarray, int]:
    """The samples the solver runs on at ``solve_rate`` (the last sample always), those of them moving, the step."""
    step = max(1, round(FS / solve_rate))
    solve_idx = np.arange(0, n, step)
    if solve_idx.size and solve_idx[-1] != n - 1:
        solve_idx = np.append(solve_idx, n - 1)
    return solve_idx, solve_idx[moving[solve_idx]], step


def achieved_force(
    profile: MissionProfile,
    params: Params,
    req: Request,
    P_axle: np.ndarray,
    redo: np.ndarray,
    brake_flag: np.ndarray,
    slip: np.ndarray,
    V_grd: np.ndarray,
) -> np.ndarray:
    """Step 7: the force the achieved pinion torque gives (Eq. 5); ``slip`` and ``V_grd`` updated in place.

    Where the force was cut, braked or interpolated (``redo``) the slip is recomputed for it (a fixed
    point: slip(F) -> V_grd -> F = eta_TE P_axle / V_grd); everywhere else the solver met the request within
    its tolerance, and the truth takes Eq. (5) of the solved state, so that force, speeds and pinion
    torque agree exactly.
    """
    four_wd, V_th = profile.four_wd, profile.V_th
    moving = req.moving
    F_d = np.where(moving, profile.F_d, 0.0)
    if redo.any():
        F = F_d[redo].copy()
        for _ in range(8):
            s_new, _ = slip_from_force(F, profile.W_driven[redo], four_wd[redo], params, profile.Bn[redo])
            s_new = np.where(brake_flag[redo], slip[redo], s_new)  # braking: the wheels keep the asked slip
            Vg = V_th[redo] * (1 - s_new)
            F = eta_te(s_new, four_wd[redo], params, profile.Bn[redo]) * P_axle[redo] / np.maximum(Vg, 1e-6)
        slip[redo], V_grd[redo], F_d[redo] = s_new, Vg, F
    keep = moving & ~redo
    te_keep = eta_te(slip[keep], four_wd[keep], params, profile.Bn[keep])
    F_d[keep] = te_keep * P_axle[keep] / np.maximum(V_grd[keep], 1e-6)
    return F_d


@dataclass(frozen=True, eq=False)
class EngineSide:
    """Step 8: the engine's gross and friction torque, the J1939 percentages' inputs, fuel and its temperature."""

    T_fric: np.ndarray
    T_g: np.ndarray
    T_ind: np.ndarray
    fuel_mass_rate: np.ndarray
    theta_f: np.ndarray
    fuel_rate: np.ndarray


def engine_side(params: Params, T_ice: np.ndarray, omega_ice: np.ndarray, P_side: np.ndarray) -> EngineSide:
    """Eq. (4) inverted to the gross torque; the Willans fuel line and the fuel temperature (docs/sim.md)."""
    T_fr = engine.T_fric(params, omega_ice)
    T_g = T_ice + P_side / omega_ice
    T_ind = np.maximum(T_g + T_fr, 0.0)  # fuel cut: no negative indicated torque
    mdot = engine.fuel_mass_rate(params, T_ind, omega_ice)
    w_ref = np.linspace(params.engine.low_idle, params.engine.high_idle, 64)
    T_ref_ind = engine.full_load_torque(params, w_ref) + engine.T_fric(params, w_ref)
    mdot_max = float(np.max(engine.fuel_mass_rate(params, T_ref_ind, w_ref)))
    theta_f = engine.fuel_temperature(params, mdot, FS, mdot_max)
    fuel_rate = engine.fuel_volume_rate(params, mdot, theta_f)
    return EngineSide(T_fr, T_g, T_ind, mdot, theta_f, fuel_rate)


# --------------------------------------------------------------------------- forward


def forward(
    profile: MissionProfile,
    params: Params,
    *,
    nets: HydroNets | None = None,
    dtype: jnp.dtype | None = None,
    progress: bool = False,
) -> ForwardResult:
    """Simulate ``profile`` through the direct solver (module docstring); returns the 100 Hz truth."""
    if dtype is None:
        dtype = jnp.float64 if jax.config.read("jax_enable_x64") else jnp.float32
    sim = params.sim
    nets = nets if nets is not None else load_nets(dtype=dtype)
    model = make_model(params, nets, dtype=dtype)
    ratios = stage_ratios(params)
    a_st, b_st, _lo_st, hi_st = ratios
    notes = list(profile.notes)
    n = len(profile)
    V_th, V_grd, slip = profile.V_th.copy(), profile.V_grd.copy(), profile.slip.copy()
    P_pto = np.where(profile.pto, profile.P_pto, 0.0)

    req = pinion_request(profile, params, V_th, V_grd)
    omega_ice = engine_speed_setpoint(profile, params, req, P_pto, float(hi_st.max()))
    sp = start_point(params, req, omega_ice, P_pto, ratios)
    solve_idx, sel, step = solve_samples(n, req.moving, sim.solve_rate)
    solver = ChunkSolver(model, sim.newton_iter, sim.eta_guess, b_st)
    res, st_sel = solve_selected(params, solver, sel, req, omega_ice, sp, name=profile.name, progress=progress)
    cut, braking, w_ok = classify_solved(res, req, omega_ice, sel)
    if (~w_ok).any():
        notes.append(f"{int((~w_ok).sum())} solved samples: pinion speed not reachable at this engine speed")

    # step 6: back to 100 Hz; standing samples in geared neutral (the first stage's standstill)
    spread = Spread(n, sel, solve_idx, step)
    lam_gn = (0.0 - a_st[0]) / b_st[0]
    T_ice = spread(res["T_ice_effective"])
    T_pin = spread(res["T_pin"])
    lam = spread(res["lam"], fill=lam_gn)
    stage_full = spread(st_sel.astype(np.float64), "previous").astype(np.int32)
    limits = spread(res["limits"].astype(np.float64), "previous").astype(np.int32)
    converged = spread(res["converged"].astype(np.float64), "previous", fill=1.0) > 0.5
    p_hst = spread(res["p"])
    eta_total = spread(res["eta_total"])
    reduced = profile.reduced | (spread(cut.astype(np.float64), "previous") > 0.5)
    brake_flag = spread(braking.astype(np.float64), "previous") > 0.5
    moving = req.moving
    standing = ~moving
    T_ice[standing], T_pin[standing], lam[standing], stage_full[standing] = 0.0, 0.0, lam_gn, 0
    limits[standing], p_hst[standing], eta_total[standing] = 0, 0.0, 0.0
    omega_pin = np.where(standing, 0.0, req.omega_pin)

    P_axle = T_pin * omega_pin * req.eta_dl
    redo = moving & (reduced | brake_flag | (step > 1))
    F_d = achieved_force(profile, params, req, P_axle, redo, brake_flag, slip, V_grd)
    F_brake = np.where(brake_flag & moving, np.maximum(F_d - profile.F_d, 0.0), 0.0)

    eng = engine_side(params, T_ice, omega_ice, sp.P_side)
    T_ref = params.engine_map.T_ref
    n_red = int(reduced.sum())
    if n_red:
        notes.append(f"{n_red} of {n} samples reduced to the machine's limits ({100.0 * n_red / n:.1f} %)")
    cols = {
        "time": profile.time,
        "omega_ice": omega_ice,
        "T_ice": T_ice,
        "omega_pin": omega_pin,
        "T_pin": T_pin,
        "lam": lam,
        "stage": stage_full,
        "V_th": V_th,
        "V_grd": V_grd,
        "slip": slip,
        "F_d": F_d,
        "F_brake": F_brake,
        "four_wd": profile.four_wd,
        "pto": profile.pto,
        "P_pto": P_pto,
        "fuel_rate": eng.fuel_rate,
        "fuel_mass_rate": eng.fuel_mass_rate,
        "theta_f": eng.theta_f,
        "T_g": eng.T_g,
        "T_pct": 100.0 * eng.T_ind / T_ref,
        "T_f_pct": 100.0 * eng.T_fric / T_ref,
        "T_ref": np.full(n, T_ref),
        "p": p_hst,
        "eta_total": eta_total,
        "grade": profile.grade,
        "heading": profile.heading,
        "mass": profile.mass,
        "mode": profile.mode.astype(np.int8),
        "reduced": reduced,
        "limits": limits,
        "converged": converged,
        "solved": moving,
    }
    return ForwardResult(profile.name, cols, notes)
