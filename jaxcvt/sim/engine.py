"""The simulator's engine: full-load limit, parasitic losses, J1939 torque quantities, fuel map, fuel temperature.

All estimates (``[engine_map]``, docs/sim.md); the manufacturer's maps are not public.

* Gross (brake) torque at the flywheel ``T_g = T_ice + (P_p + P_l + P_c + P_pto)/omega``: the
  transmission's input torque ``T_ice`` plus the seed's parasitic absorptions (Eq. 3, Table 4,
  ``[parasitic]``) and the PTO. This inverts the seed's Eq. (4) exactly.
* The full-load curve ``[engine]`` bounds ``T_g``; fuel cut (overrun) gives indicated torque 0,
  i.e. ``T_g = -T_fric``.
* J1939 (seed Eq. 1): actual percent torque ``T_pct = 100 (T_g + T_fric)/T_ref`` (the indicated
  torque, SPN 513) and nominal friction percent torque ``T_f = 100 T_fric/T_ref`` (SPN 514), so that
  ``T_g = T_ref (T_pct - T_f)/100``.
* Fuel: a Willans line, mass rate ``(T_g + T_fric) omega / (eta_ind(omega) LHV)``; volume rate
  through the seed's density polynomial (Eq. 16, ``[fuel]``) at the fuel temperature.
* Fuel temperature: first-order lag towards ``theta_amb + dtheta_idle + (dtheta_full -
  dtheta_idle) * mdot/mdot_max``.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float
from scipy.signal import lfilter

from jaxcvt.config import Params
from jaxcvt.estimate import fuel_density

__all__ = [
    "T_fric",
    "T_gross_max",
    "eta_indicated",
    "fuel_mass_rate",
    "fuel_temperature",
    "fuel_volume_rate",
    "full_load_torque",
    "parasitic_power",
]


def full_load_torque(params: Params, omega_ice: Float[np.ndarray, "*n"]) -> Float[np.ndarray, "*n"]:
    """Full-load gross torque (N m) at ``omega_ice`` (linear in the ``[engine]`` table; 0 outside it)."""
    e = params.engine
    return np.interp(omega_ice, np.asarray(e.full_load_speed), np.asarray(e.full_load_torque), left=0.0, right=0.0)


def T_gross_max(params: Params, omega_ice: Float[np.ndarray, "*n"]) -> Float[np.ndarray, "*n"]:
    """Alias of :func:`full_load_torque` (the bound on the gross torque)."""
    return full_load_torque(params, omega_ice)


def parasitic_power(params: Params, omega_ice: Float[np.ndarray, "*n"]) -> Float[np.ndarray, "*n"]:
    """``P_p + P_l + P_c`` of seed Eq. (3) with the ``[parasitic]`` coefficients (Table 4), W."""
    total = np.zeros_like(np.asarray(omega_ice, dtype=np.float64))
    for reg in (params.parasitic.precharge, params.parasitic.lube, params.parasitic.cooling):
        total = total + reg.beta_0 + reg.beta_1 * (omega_ice - reg.mu_omega) / reg.sigma_omega
    return total


def T_fric(params: Params, omega_ice: Float[np.ndarray, "*n"]) -> Float[np.ndarray, "*n"]:
    """Engine friction torque ``T_fric_0 + T_fric_2 omega^2`` (N m), sent as SPN 514."""
    em = params.engine_map
    return em.T_fric_0 + em.T_fric_2 * np.asarray(omega_ice) ** 2


def eta_indicated(params: Params, omega_ice: Float[np.ndarray, "*n"]) -> Float[np.ndarray, "*n"]:
    """Indicated efficiency of the Willans line, quadratic in speed around its best speed."""
    em = params.engine_map
    return em.eta_ind_max - em.eta_ind_curv * (np.asarray(omega_ice) - em.omega_eta_opt) ** 2


def fuel_mass_rate(
    params: Params, T_ind: Float[np.ndarray, " n"], omega_ice: Float[np.ndarray, " n"]
) -> Float[np.ndarray, " n"]:
    """Fuel mass rate (kg/s) for indicated torque ``T_ind`` (0 at fuel cut)."""
    P_ind = np.maximum(T_ind, 0.0) * omega_ice
    return P_ind / (eta_indicated(params, omega_ice) * params.engine_map.LHV)


def fuel_temperature(
    params: Params, mdot: Float[np.ndarray, " n"], fs: float, mdot_max: float
) -> Float[np.ndarray, " n"]:
    """Fuel temperature (K): exact first-order lag (``tau_theta``) from ambient towards the load's steady value."""
    em = params.engine_map
    share = np.clip(mdot / mdot_max, 0.0, 1.0) if mdot_max > 0 else np.zeros_like(mdot)
    target = em.theta_amb + em.dtheta_idle + (em.dtheta_full - em.dtheta_idle) * share
    alpha = 1.0 - np.exp(-1.0 / (fs * em.tau_theta))
    # y[k] = (1 - alpha) y[k-1] + alpha x[k], starting from ambient (a cold start)
    out, _ = lfilter([alpha], [1.0, -(1.0 - alpha)], target, zi=[(1.0 - alpha) * em.theta_amb])
    return out


def fuel_volume_rate(params: Params, mdot: Float[np.ndarray, " n"], theta_f: Float[np.ndarray, " n"]) -> np.ndarray:
    """Fuel volume rate (m^3/s) through the seed's density polynomial Eq. (16) at ``theta_f`` (K)."""
    f = params.fuel
    rho = np.asarray(fuel_density(np.asarray(theta_f), np.asarray([f.d0, f.d1, f.d2, f.d3])), dtype=np.float64)
    return mdot / rho
