"""Loss-free derived figures of a parameter set and the SI attributes of the tables' ``/params`` group."""

from __future__ import annotations

from jaxcvt.config import Params
from jaxcvt.errors import SolverError
from jaxcvt.transmission.layout import lossless_member_speed, resolve_stages
from jaxcvt.transmission.model import model_summary

__all__ = [
    "ground_speed",
    "lossless_pinion_speed",
    "lossless_torque_ratio",
    "model_summary",
    "pinion_torque_at_pressure_limit",
    "shift_speeds",
    "top_speed",
]


def lossless_pinion_speed(params: Params, omega_ice: float, lam: float, stage: int) -> float:
    """Loss-free pinion speed [rad/s] of stage ``stage`` (0-based) at ``omega_ice`` [rad/s] and ``lam``."""
    stages = resolve_stages(params)
    if not 0 <= stage < len(stages):
        raise SolverError(f"stage index {stage} outside 0..{len(stages) - 1}")
    st = stages[stage]
    return st.k * lossless_member_speed(params, st.member, st.tau, omega_ice, lam)


def ground_speed(params: Params, omega_pin: float) -> float:
    """Theoretical ground speed [m/s] at pinion speed ``omega_pin`` (no slip, seed Eq. 5 kinematics)."""
    dl = params.driveline
    return omega_pin / dl.rear_axle_ratio * dl.rolling_radius_rear


def shift_speeds(params: Params, omega_ice: float) -> list[float]:
    """Loss-free ground speeds [m/s] at each shift (end of stage j = start of stage j+1), in order."""
    stages = resolve_stages(params)
    return [ground_speed(params, lossless_pinion_speed(params, omega_ice, s.lam_end, s.index)) for s in stages[:-1]]


def top_speed(params: Params, omega_ice: float) -> float:
    """Loss-free ground speed [m/s] at the end of the last stage."""
    last = resolve_stages(params)[-1]
    return ground_speed(params, lossless_pinion_speed(params, omega_ice, last.lam_end, last.index))


def lossless_torque_ratio(params: Params, lam: float, stage: int) -> float:
    """Loss-free T_pin / T_ice of a stage at ``lam`` (the inverse of the speed ratio; inf at geared neutral)."""
    w = lossless_pinion_speed(params, 1.0, lam, stage)
    return float("inf") if w == 0.0 else 1.0 / w


def pinion_torque_at_pressure_limit(params: Params, lam: float, stage: int) -> float:
    """Loss-free pinion torque [N m] that |p| = p_max allows at ``lam`` (A.5-A.8, carrier-frame R = A.5/A.6)."""
    stages = resolve_stages(params)
    st = stages[stage]
    tr, hy = params.transmission, params.hydrostatic
    R = tr.tau_I if st.is_carrier else tr.tau_I * (st.tau - 1.0) / (st.tau - tr.tau_I)
    T_u2 = hy.p_max * hy.D_u2 / (2.0 * 3.141592653589793)  # |T_u2| at p_max, A.8 loss-free
    return abs(tr.tau_RU2 * (R - 1.0) / st.k * T_u2)
