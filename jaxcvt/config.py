"""The parameter file: TOML read into typed, validated, frozen objects in SI units.

Every machine-specific number comes from here. The file is strict:

* an unknown key, a missing key, a wrong type or a value outside its physical range
  raises :class:`~jaxcvt.errors.ConfigError` naming the file and the dotted key;
* a key whose value is not SI carries its unit in its name (``p_max_bar``,
  ``omega_u1_max_rpm``, ``D_u1_cc``); the value is converted to SI once, here, through
  :mod:`jaxcvt.units`, and the attribute drops the suffix (``p_max`` in Pa).

Each section is a frozen dataclass. A field's metadata holds its unit (``unit``), its
inclusive range in the file's unit (``lo``, ``hi``) and a one-line description. A field
without a default is required. A section whose class has a default factory may be left
out of the file.

The table-shaping sections (docs/model.md#solver-semantics: transmission, hydrostatic, limits,
grid, and the driveline ratios the tables store) are hashed by :meth:`Params.tables_digest`
together with the nets' weights; estimation-only sections do not invalidate tables.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from jaxcvt import units
from jaxcvt.errors import ConfigError

__all__ = [
    "DEFAULT_PARAMS_PATH",
    "Can",
    "Driveline",
    "Engine",
    "EngineMap",
    "Estimate",
    "Fuel",
    "Grid",
    "Hydrostatic",
    "Limits",
    "LossScale",
    "Machine",
    "Maps",
    "ModeRules",
    "Params",
    "Parasitic",
    "PowerRegression",
    "Prep",
    "Sim",
    "Stage",
    "Traction",
    "Transmission",
    "UnitLosses",
    "load_params",
    "load_params_text",
    "param",
]

#: The shipped default machine (a T7.315-class tractor; every number sourced or "estimate").
DEFAULT_PARAMS_PATH = Path(__file__).resolve().parent.parent / "tables" / "default.toml"

# Suffix that a TOML key carries for each non-SI unit.
_SUFFIX = {
    "rpm": "rpm",
    "bar": "bar",
    "MPa": "MPa",
    "cc": "cc",
    "km/h": "kmh",
    "l/h": "lph",
    "degC": "degC",
    "kN": "kN",
    "kW": "kW",
    "deg": "deg",
}


def param(
    *,
    unit: str = "",
    lo: float | None = None,
    hi: float | None = None,
    doc: str = "",
    default: Any = dataclasses.MISSING,
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """Declare a parameter-file field: its unit in the file, its inclusive range, a description."""
    meta = {"unit": unit, "lo": lo, "hi": hi, "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return field(default_factory=default_factory, metadata=meta)
    return field(default=default, metadata=meta)


def toml_key(f: dataclasses.Field[Any]) -> str:
    """The key a field has in the TOML file (its name plus the unit suffix, if not SI)."""
    unit = f.metadata.get("unit", "")
    return f"{f.name}_{_SUFFIX[unit]}" if unit in _SUFFIX else f.name


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True, kw_only=True)
class Machine:
    """What the machine is; free text, not used by the physics."""

    name: str = param(doc="human-readable machine name")
    description: str = param(default="", doc="free text: where the numbers come from")


@dataclass(frozen=True, kw_only=True)
class Engine:
    """Engine full-load curve and idle speeds (docs/model.md#engine-estimate)."""

    full_load_speed: tuple[float, ...] = param(unit="rpm", lo=300.0, hi=4000.0, doc="full-load curve speeds")
    full_load_torque: tuple[float, ...] = param(lo=0.0, hi=20000.0, doc="full-load torque at those speeds, N m")
    low_idle: float = param(unit="rpm", lo=300.0, hi=1500.0, doc="low idle speed")
    high_idle: float = param(unit="rpm", lo=1000.0, hi=4000.0, doc="high idle speed")
    P_max: float = param(unit="kW", lo=1.0, hi=2000.0, doc="maximum power")


@dataclass(frozen=True, kw_only=True)
class UnitLosses:
    """Coefficients of the loss model that generates one unit's synthetic efficiency map.

    The map generator in :mod:`jaxcvt.hydro.maps` documents the formulas; these are the
    coefficients (Wilson / McCandlish-Dorey leakage and friction, docs/hydro.md#published-loss-models).
    """

    C_s: float = param(lo=0.0, hi=1e-6, doc="laminar leakage coefficient (-)")
    C_st: float = param(default=0.0, lo=0.0, hi=1.0, doc="turbulent leakage coefficient (-)")
    C_v: float = param(lo=0.0, hi=1e7, doc="viscous friction coefficient (-)")
    C_f: float = param(lo=0.0, hi=0.5, doc="Coulomb friction coefficient (-)")
    C_h: float = param(default=0.0, lo=0.0, hi=1.0, doc="hydrodynamic (speed-squared) loss coefficient (-)")
    T_0: float = param(default=0.0, lo=0.0, hi=1.0, doc="constant drag torque as a fraction of D*p_max/2pi (-)")
    V_r: float = param(default=0.0, lo=0.0, hi=5.0, doc="dead volume over displacement, compressibility (-)")


@dataclass(frozen=True, kw_only=True)
class LossScale:
    """Calibration exponents on the nets' efficiencies: ``eta = eta_net ** k`` (docs/calibrate.md).

    1 is the nets as trained; above 1 the unit loses more (``eta ** 1.6`` of a leakier pump), below
    1 less. They shape the tables like every hydrostatic key and exist so that a machine can be
    fitted to an instrumented session (``jaxcvt calibrate``).
    """

    vol_u1: float = param(default=1.0, lo=0.3, hi=3.0, doc="exponent on U1's volumetric efficiency (leakage)")
    mec_u1: float = param(default=1.0, lo=0.3, hi=3.0, doc="exponent on U1's hydromechanical efficiency")
    vol_u2: float = param(default=1.0, lo=0.3, hi=3.0, doc="exponent on U2's volumetric efficiency (leakage)")
    mec_u2: float = param(default=1.0, lo=0.3, hi=3.0, doc="exponent on U2's hydromechanical efficiency")

    def as_tuple(self) -> tuple[float, float, float, float]:
        """In the order of the nets (vol_u1, mec_u1, vol_u2, mec_u2)."""
        return (self.vol_u1, self.mec_u1, self.vol_u2, self.mec_u2)


@dataclass(frozen=True, kw_only=True)
class Hydrostatic:
    """The hydrostatic unit pair U1 (variable) and U2 (fixed), their limits and map domains."""

    D_u1: float = param(unit="cc", lo=1.0, hi=2000.0, doc="U1 full-stroke displacement per revolution")
    D_u2: float = param(unit="cc", lo=1.0, hi=2000.0, doc="U2 displacement per revolution")
    omega_u1_max: float = param(unit="rpm", lo=100.0, hi=10000.0, doc="U1 maximum speed")
    omega_u2_max: float = param(unit="rpm", lo=100.0, hi=10000.0, doc="U2 maximum speed")
    p_max: float = param(unit="bar", lo=10.0, hi=1000.0, doc="maximum HST pressure difference")
    p_map_min: float = param(unit="bar", lo=0.0, hi=500.0, doc="lowest pressure of the efficiency maps")
    x_map_min: float = param(lo=0.0, hi=1.0, doc="lowest displacement fraction of U1's map")
    speed_map_min_fraction: float = param(lo=0.0, hi=1.0, doc="lowest map speed over the unit's maximum")
    eta_map_floor: float = param(lo=0.0, hi=1.0, doc="map values below this are clipped to it and counted")
    mu_oil: float = param(lo=1e-4, hi=1.0, doc="oil dynamic viscosity, Pa s")
    beta_oil: float = param(lo=1e8, hi=1e10, doc="oil bulk modulus, Pa")
    n_map: int = param(default=100, lo=4, hi=1000, doc="points per map axis")
    u1_losses: UnitLosses = param(doc="loss-model coefficients of U1 (pump side)")
    u2_losses: UnitLosses = param(doc="loss-model coefficients of U2 (motor side)")
    loss_scale: LossScale = param(default_factory=LossScale, doc="calibration exponents on the nets' outputs")


@dataclass(frozen=True, kw_only=True)
class Stage:
    """One planetary output stage (docs/model.md#why-four-stages).

    ``member`` is ``"carrier"`` or ``"sun"``; a sun output carries its own Willis ratio
    ``tau = (w_r - w_c)/(w_m - w_c)``. ``k`` is the clutch-path ratio ``w_pin / w_member``:
    given for the first stage; for later stages it is derived from synchronism at load
    time by :mod:`jaxcvt.transmission` unless given (a given value that breaks synchronism
    is an error there).
    """

    member: Literal["carrier", "sun"] = param(doc="output member of the planetary set")
    lam_start: float = param(lo=-1.0, hi=1.0, doc="swash position at the start of the stage's sweep")
    lam_end: float = param(lo=-1.0, hi=1.0, doc="swash position at the end of the sweep")
    tau: float = param(default=math.nan, lo=-100.0, hi=100.0, doc="Willis ratio of a sun output (-)")
    k: float = param(default=math.nan, lo=-100.0, hi=100.0, doc="clutch-path ratio w_pin/w_member (-)")


@dataclass(frozen=True, kw_only=True)
class Transmission:
    """Ordinary gear, planetary set and stages of the IHMCVT (seed Appendix A)."""

    tau_OG: float = param(lo=-10.0, hi=10.0, doc="OG speed ratio w_u1/w_ice (A.1)")
    eta_OG: float = param(lo=0.5, hi=1.0, doc="OG mechanical efficiency (A.4)")
    tau_I: float = param(lo=-10.0, hi=10.0, doc="Willis ratio of ring and first sun (A.2)")
    tau_RU2: float = param(lo=-10.0, hi=10.0, doc="U2 speed over ring speed")
    eta_gw: float = param(lo=0.5, hi=1.0, doc="planetary mesh efficiency (A.10, A.11)")
    planetary_losses: Literal["carrier-frame", "seed-literal"] = param(
        default="carrier-frame", doc="mesh-loss bookkeeping (docs/model.md, section 2)"
    )
    stages: tuple[Stage, ...] = param(doc="output stages in shift order")


@dataclass(frozen=True, kw_only=True)
class Driveline:
    """Pinion to wheels (seed Eq. 5)."""

    rear_axle_ratio: float = param(lo=1.0, hi=200.0, doc="pinion speed over rear wheel speed")
    rolling_radius_rear: float = param(lo=0.2, hi=3.0, doc="rear rolling radius, m")
    eta_m: float = param(lo=0.5, hi=1.0, doc="efficiency of one gear ratio, pinion to axles")
    n_gears_2wd: int = param(lo=0, hi=10, doc="gear ratios from pinion to the driven axles in 2WD")
    n_gears_4wd: int = param(lo=0, hi=10, doc="gear ratios from pinion to the driven axles in 4WD")


@dataclass(frozen=True, kw_only=True)
class Limits:
    """Limits of the seed's secondary feedback branches (Fig. A3) besides the HST's own."""

    T_wheels_max: float = param(lo=1.0, hi=1e7, doc="maximum traction torque at the wheels, N m")


@dataclass(frozen=True, kw_only=True)
class Grid:
    """The (T_ice, omega_ice, lam) grid of the tables and the solver's stopping rule."""

    T_ice_min: float = param(lo=-5000.0, hi=0.0, doc="lowest engine torque, N m (overrun below zero)")
    T_ice_max: float = param(lo=1.0, hi=20000.0, doc="highest engine torque, N m")
    n_T: int = param(lo=2, hi=10001, doc="engine-torque points")
    omega_ice_min: float = param(unit="rpm", lo=100.0, hi=5000.0, doc="lowest engine speed")
    omega_ice_max: float = param(unit="rpm", lo=200.0, hi=6000.0, doc="highest engine speed")
    n_omega: int = param(lo=2, hi=10001, doc="engine-speed points")
    n_lam_half: int = param(lo=1, hi=5000, doc="lam = (i - n)/n for i = 0..2n (n = 100 gives 201 points)")
    omega_pin_step: float = param(unit="rpm", lo=0.01, hi=1000.0, doc="spacing of the inverse table's axis")
    toll: float = param(lo=1e-14, hi=1e-2, doc="stopping tolerance: sum of relative changes")
    max_iter: int = param(lo=1, hi=100000, doc="iteration cap")
    batch_size: int = param(default=4096, lo=1, hi=10_000_000, doc="points per vmapped chunk")


@dataclass(frozen=True, kw_only=True)
class Prep:
    """CAN-signal preprocessing (seed section 2.1.2; :mod:`jaxcvt.prep`, docs/prep.md). Estimation only."""

    fs: float = param(lo=1.0, hi=10000.0, doc="output sample rate, Hz (seed: 100 Hz, the WFT rate)")
    cutoff: float = param(lo=0.001, hi=1000.0, doc="Butterworth low-pass cutoff, Hz (seed: 1 Hz)")
    filter_order: int = param(lo=1, hi=12, doc="Butterworth filter order (seed: 4)")
    gap_max: float = param(unit="s", lo=0.001, hi=3600.0, doc="a longer gap between samples splits the record")
    slow_hold_max: float = param(unit="s", lo=0.001, hi=86400.0, doc="how long the fuel temperature is held")
    interp_continuous: Literal["cubic", "pchip", "linear"] = param(
        default="cubic", doc="offline interpolation of continuous signals (seed: spline)"
    )
    causal_lag: float = param(
        unit="s", lo=0.0, hi=10.0, doc="causal resampling: 0 zero-order hold; > 0 linear interpolation at t - lag"
    )
    omega_ice_min: float = param(unit="rpm", lo=0.0, hi=1000.0, doc="below this engine speed Eq. (4) is NaN")
    V_th_min: float = param(unit="km/h", lo=0.0, hi=50.0, doc="below this wheel speed the slip (Eq. 7) is NaN")
    v_th_source: Literal["ccvs1", "wbsd"] = param(doc="V_th: CCVS1 SPN 84 or ISOBUS WBSD SPN 1862")
    v_grd_source: Literal["gbsd", "vds", "gnss"] = param(doc="V_grd: GBSD SPN 1859, VDS SPN 517 or a GNSS sidecar")
    omega_pin_source: Literal["auto", "etc1", "wheel"] = param(
        doc="pinion speed: ETC1 SPN 191, derived from V_th, or auto (ETC1 where the log has it)"
    )


@dataclass(frozen=True, kw_only=True)
class PowerRegression:
    """One parasitic power absorption of Eq. (3): P = beta_0 + beta_1 (omega_ice - mu)/sigma (seed Table 4)."""

    beta_0: float = param(lo=-1e6, hi=1e6, doc="intercept, W")
    beta_1: float = param(lo=-1e6, hi=1e6, doc="slope per standard deviation of engine speed, W")
    mu_omega: float = param(unit="rad/s", lo=0.0, hi=1000.0, doc="mean engine speed of the regression data")
    sigma_omega: float = param(unit="rad/s", lo=1e-6, hi=1000.0, doc="standard deviation of that engine speed")


@dataclass(frozen=True, kw_only=True)
class Parasitic:
    """Power absorbed between flywheel and transmission (seed Eq. 3-4, Table 4). Estimation only."""

    precharge: PowerRegression = param(doc="hydraulic pre-charge pumps P_p")
    lube: PowerRegression = param(doc="lube circuit P_l")
    cooling: PowerRegression = param(doc="cooling circuit P_c")


@dataclass(frozen=True, kw_only=True)
class Fuel:
    """Diesel density over temperature, seed Eq. (16) and Table 6 (Safarov et al., B0 2016 sample).

    theta_f in K. The seed lists d2 and d3 in kg m^-3 K^-1; physically they are kg m^-3 K^-2 and K^-3.
    """

    d0: float = param(lo=-1e5, hi=1e5, doc="kg m^-3")
    d1: float = param(lo=-1e3, hi=1e3, doc="kg m^-3 K^-1")
    d2: float = param(lo=-1e1, hi=1e1, doc="kg m^-3 K^-2 (the seed's unit is a typo)")
    d3: float = param(lo=-1e-1, hi=1e-1, doc="kg m^-3 K^-3 (the seed's unit is a typo)")


@dataclass(frozen=True, kw_only=True)
class Estimate:
    """Masking thresholds of the drawbar estimate (seed section 2.1.4)."""

    V_grd_min: float = param(unit="km/h", lo=0.0, hi=20.0, doc="below this ground speed Eq. (5) is not evaluated")
    slip_fit_min: float = param(lo=-1.0, hi=1.0, doc="lowest slip of the traction fit's range (flag outside)")
    slip_fit_max: float = param(lo=0.0, hi=1.0, doc="highest slip of the traction fit's range (flag outside)")


@dataclass(frozen=True, kw_only=True)
class Can:
    """CAN decoding (:mod:`jaxcvt.can.decode`, docs/can.md): which source address feeds each signal, TP caps.

    Several ECUs may send the same PGN; their samples are kept apart, and these keys say which source a
    signal is taken from by default. -1 means: the source with the most valid samples of that signal (reported).
    """

    engine_source: int = param(default=0, lo=-1, hi=253, doc="source of EEC1, EEC3, EC1, LFE1, ET1, fuel temp")
    transmission_source: int = param(default=3, lo=-1, hi=253, doc="source of ETC1 (transmission)")
    vehicle_source: int = param(default=-1, lo=-1, hi=253, doc="source of CCVS1, WBSD, GBSD, VDS, CM3, PTODE")
    tp_max_sessions: int = param(default=64, lo=1, hi=65536, doc="transport-protocol sessions open at once")
    tp_max_open_bytes: int = param(
        default=114240, lo=9, hi=1 << 30, doc="announced bytes of all open transport sessions together"
    )


@dataclass(frozen=True, kw_only=True)
class Traction:
    """Wheel-soil traction: seed Eq. (6) coefficients, Brixius mobility, road rolling resistance and slip.

    Eq. (6) ``eta_TE = E exp(F s) + G exp(H s)`` (4WD); Brixius / ASABE D497 with mobility number
    ``Bn`` (docs/estimate.md#traction-efficiency). The simulator (:mod:`jaxcvt.sim`) also takes the field slip-force
    relation from Brixius' net traction, and the road slip and rolling resistance from here.
    Estimation only (not in the tables).
    """

    E: float = param(lo=-10.0, hi=10.0, doc="Eq. (6) coefficient E (-)")
    F: float = param(lo=-1000.0, hi=1000.0, doc="Eq. (6) coefficient F (-)")
    G: float = param(lo=-10.0, hi=10.0, doc="Eq. (6) coefficient G (-)")
    H: float = param(lo=-1000.0, hi=1000.0, doc="Eq. (6) coefficient H (-)")
    Bn: float = param(lo=1.0, hi=500.0, doc="Brixius mobility number of the field soil (-)")
    c_rr_road: float = param(lo=0.0, hi=0.5, doc="rolling resistance coefficient on asphalt (-)")
    k_slip_road: float = param(lo=0.1, hi=1000.0, doc="road slip stiffness: net traction ratio per unit slip (-)")


@dataclass(frozen=True, kw_only=True)
class EngineMap:
    """The simulator's engine: reference and friction torque, fuel map, fuel temperature (all estimates).

    Indicated torque ``T_ind = T_brake + T_fric(omega)``, ``T_fric = T_fric_0 + T_fric_2 omega^2``;
    fuel mass rate ``T_ind omega / (eta_ind(omega) LHV)`` with
    ``eta_ind = eta_ind_max - eta_ind_curv (omega - omega_eta_opt)^2`` (a Willans line, docs/sim.md).
    Only :mod:`jaxcvt.sim` reads it.
    """

    T_ref: float = param(lo=1.0, hi=64255.0, doc="engine reference torque sent in EC1 (SPN 544), N m")
    T_fric_0: float = param(lo=0.0, hi=2000.0, doc="friction torque at zero speed, N m")
    T_fric_2: float = param(lo=0.0, hi=1.0, doc="friction torque per speed squared, N m s^2")
    eta_ind_max: float = param(lo=0.05, hi=0.7, doc="best indicated efficiency (-)")
    omega_eta_opt: float = param(unit="rpm", lo=300.0, hi=4000.0, doc="engine speed of the best indicated efficiency")
    eta_ind_curv: float = param(lo=0.0, hi=1e-3, doc="indicated-efficiency drop per (rad/s)^2 off the best speed")
    LHV: float = param(lo=1e7, hi=1e8, doc="fuel lower heating value, J/kg")
    theta_amb: float = param(unit="degC", lo=-40.0, hi=60.0, doc="ambient (and cold-start fuel) temperature")
    dtheta_idle: float = param(lo=0.0, hi=150.0, doc="steady fuel temperature rise at idle, K")
    dtheta_full: float = param(lo=0.0, hi=150.0, doc="steady fuel temperature rise at full fuel rate, K")
    tau_theta: float = param(unit="s", lo=1.0, hi=1e5, doc="time constant of the fuel temperature")


@dataclass(frozen=True, kw_only=True)
class Sim:
    """Synthetic missions: control strategy, vehicle resistances, noise and log timing (:mod:`jaxcvt.sim`)."""

    omega_field: float = param(unit="rpm", lo=500.0, hi=4000.0, doc="field engine speed at light load")
    omega_field_loaded: float = param(unit="rpm", lo=500.0, hi=4000.0, doc="field engine speed at full power")
    omega_eco_min: float = param(unit="rpm", lo=500.0, hi=4000.0, doc="lowest engine speed of the economy line")
    omega_eco_max: float = param(unit="rpm", lo=500.0, hi=4000.0, doc="highest engine speed of the economy line")
    eco_torque_fraction: float = param(lo=0.1, hi=1.0, doc="economy line: share of the full-load torque used")
    tau_omega: float = param(unit="s", lo=0.0, hi=10.0, doc="time constant of the engine-speed set point")
    eta_guess: float = param(lo=0.1, hi=1.0, doc="transmission efficiency assumed before the first solve")
    newton_iter: int = param(lo=1, hi=100, doc="Newton iterations on (T_ice, lam) per sample")
    solve_rate: float = param(lo=1.0, hi=100.0, doc="rate at which the solver runs, Hz (interpolated to 100 Hz)")
    V_standstill: float = param(unit="km/h", lo=0.0, hi=5.0, doc="below this wheel speed the vehicle stands")
    rot_mass_factor: float = param(lo=0.0, hi=1.0, doc="rotating inertia as a share of the mass (-)")
    CdA: float = param(lo=0.0, hi=50.0, doc="drag area, m^2")
    rho_air: float = param(lo=0.5, hi=2.0, doc="air density, kg m^-3")
    soil: Literal["eq6", "brixius"] = param(doc="'true' traction efficiency of the field: Eq. (6) or Brixius")
    wft_noise: float = param(lo=0.0, hi=1e5, doc="white noise of each wheel force transducer channel, N (1 sigma)")
    jitter: float = param(unit="s", lo=0.0, hi=0.01, doc="timing jitter of periodic CAN frames (1 sigma)")
    background_rate: float = param(lo=0.0, hi=10000.0, doc="total bus load with --background, frames/s")


@dataclass(frozen=True, kw_only=True)
class ModeRules:
    """Operating-mode classifier rules (:mod:`jaxcvt.analysis.modes`, docs/fleet.md). Estimation only.

    Speeds and durations are the same for every tractor; what depends on the machine is relative:
    engine load as a share of the log's observed maximum power, drawbar power as a share of the
    parameter file's rated power.
    """

    V_stop: float = param(default=1.0, unit="km/h", lo=0.0, hi=10.0, doc="below this ground speed the tractor stands")
    V_transport: float = param(
        default=14.0, unit="km/h", lo=1.0, hi=60.0, doc="at or above this ground speed the tractor is in transport"
    )
    V_field_max: float = param(
        default=25.0, unit="km/h", lo=1.0, hi=60.0, doc="fastest straight run between two U-turns taken as a pass"
    )
    V_heading_min: float = param(
        default=2.0, unit="km/h", lo=0.0, hi=20.0, doc="below this speed a GNSS course over ground is not used"
    )
    turn_rate: float = param(
        default=0.06, unit="rad/s", lo=0.0, hi=10.0, doc="heading rate above which a slow tractor is turning"
    )
    turn_window: float = param(
        default=5.0, unit="s", lo=0.0, hi=60.0, doc="the heading rate is the heading change over this centred window"
    )
    uturn_angle: float = param(
        default=120.0, unit="deg", lo=10.0, hi=360.0, doc="a turn through at least this angle is a U-turn"
    )
    turn_angle_min: float = param(
        default=30.0, unit="deg", lo=0.0, hi=360.0, doc="a turning stretch through less is heading noise"
    )
    smooth: float = param(
        default=3.0, unit="s", lo=0.0, hi=60.0, doc="centred moving-median window of speed, load and force"
    )
    load_work: float = param(
        default=0.40, lo=0.0, hi=1.0, doc="engine power share (of the log's observed maximum) of a working pass"
    )
    load_quantile: float = param(
        default=0.99, lo=0.5, hi=1.0, doc="quantile of the engine power taken as the log's observed maximum"
    )
    drawbar_work: float = param(
        default=0.12, lo=0.0, hi=1.0, doc="drawbar power share (of the rated power [engine] P_max) of a pass"
    )
    slip_work: float = param(
        default=0.06, lo=0.0, hi=1.0, doc="slip above the log's light-load slip that marks a drawbar pull"
    )
    work_min: float = param(
        default=10.0, unit="s", lo=0.0, hi=3600.0, doc="a loaded stretch shorter than this is no pass on its own"
    )
    headland_max: float = param(
        default=90.0, unit="s", lo=0.0, hi=3600.0, doc="longest headland (turn, implement lifted) next to one pass"
    )
    headland_between_max: float = param(
        default=300.0, unit="s", lo=0.0, hi=36000.0, doc="longest slow stretch between two passes taken as headland"
    )
    lifted_max: float = param(
        default=20.0, unit="s", lo=0.0, hi=3600.0, doc="straight light run after a pass still taken as headland"
    )
    stop_bridge: float = param(
        default=30.0,
        unit="s",
        lo=0.0,
        hi=3600.0,
        doc="a shorter stop inside one mode (traffic, a pause in a pass) keeps that mode",
    )
    fill_max: float = param(
        default=10.0,
        unit="s",
        lo=0.0,
        hi=3600.0,
        doc="a sample without a ground speed, or a short dip inside a pass, takes its neighbours' label",
    )


@dataclass(frozen=True, kw_only=True)
class Maps:
    """Fleet maps (:mod:`jaxcvt.analysis.maps`, docs/fleet.md): fixed bin edges and fixed-point units.

    Edges are ``linspace(0, max, n + 1)``; fixed edges make per-file partials add up exactly.
    SFC stays in g/kWh (the unit of the samples' ``sfc`` column); sums are integers of
    ``sfc_quantum_gkwh``. Estimation only (not in the tables).
    """

    F_d_max: float = param(default=150.0, unit="kN", lo=1.0, hi=1000.0, doc="upper force edge of the maps")
    n_F: int = param(default=100, lo=2, hi=2000, doc="force bins of the frequency and SFC maps")
    V_grd_max: float = param(default=60.0, unit="km/h", lo=1.0, hi=200.0, doc="upper speed edge of the maps")
    n_V: int = param(default=100, lo=2, hi=2000, doc="speed bins of the frequency and SFC maps")
    mode_F_d_max: float = param(default=150.0, unit="kN", lo=1.0, hi=1000.0, doc="upper force edge, mode grid")
    mode_n_F: int = param(default=60, lo=2, hi=2000, doc="force bins of the mode grid")
    mode_V_grd_max: float = param(default=60.0, unit="km/h", lo=1.0, hi=200.0, doc="upper speed edge, mode grid")
    mode_n_V: int = param(default=60, lo=2, hi=2000, doc="speed bins of the mode grid")
    sfc_quantum_gkwh: float = param(default=0.001, lo=1e-6, hi=10.0, doc="g/kWh per integer unit of the SFC sums")
    sfc_map_max_gkwh: float = param(
        default=5000.0, lo=1.0, hi=1e6, doc="vehicle SFC above this (g/kWh) is counted, not summed into the mean map"
    )
    sfc_hist_max_gkwh: float = param(default=1000.0, lo=1.0, hi=1e5, doc="upper edge of the SFC histograms, g/kWh")
    n_sfc_hist: int = param(default=500, lo=2, hi=100000, doc="bins of the engine and vehicle SFC histograms")
    modes: ModeRules = param(default_factory=ModeRules, doc="operating-mode classifier thresholds")


# --------------------------------------------------------------------------- top level


@dataclass(frozen=True, kw_only=True)
class Params:
    """A whole parameter set, SI inside. Build with :func:`load_params`."""

    machine: Machine
    engine: Engine
    hydrostatic: Hydrostatic
    transmission: Transmission
    driveline: Driveline
    limits: Limits
    grid: Grid
    prep: Prep
    parasitic: Parasitic
    fuel: Fuel
    estimate: Estimate
    traction: Traction
    engine_map: EngineMap
    sim: Sim
    can: Can = param(default_factory=Can, doc="CAN decoding: source addresses, transport-protocol caps")
    maps: Maps = param(default_factory=Maps, doc="fleet maps: bin edges, fixed-point units, mode rules")
    source: str = param(default="<string>", doc="file the parameters came from")
    text: str = param(default="", doc="the full parameter file text")
    raw: Mapping[str, Any] = param(default_factory=dict, doc="the parsed TOML as read")

    #: Sections that shape the tables (docs/model.md#solver-semantics, docs/tables.md#provenance).
    TABLE_SECTIONS: typing.ClassVar[tuple[str, ...]] = (
        "transmission",
        "hydrostatic",
        "limits",
        "grid",
        "driveline",
    )

    def tables_digest(self, extra: bytes = b"") -> str:
        """SHA-256 of the table-shaping sections and ``extra`` (the nets' weights).

        The sections are hashed as resolved (SI values, every default filled in, canonical JSON), not
        as written: a file that leaves a defaulted key or section out and one that writes its default
        give the same hash, and so the same table.
        """
        shaping = {name: dataclasses.asdict(getattr(self, name)) for name in self.TABLE_SECTIONS}
        h = hashlib.sha256(json.dumps(shaping, sort_keys=True, default=str).encode())
        h.update(extra)
        return h.hexdigest()

    @property
    def text_sha256(self) -> str:
        return hashlib.sha256(self.text.encode()).hexdigest()


_NON_PARAM_FIELDS = {"source", "text", "raw"}


def _check_scalar(value: Any, tp: Any, f: dataclasses.Field[Any], where: str, src: str) -> Any:
    unit = f.metadata.get("unit", "")
    lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
    origin = get_origin(tp)
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise ConfigError(f"{src}: key '{where}' must be one of {list(choices)}, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{src}: key '{where}' must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{src}: key '{where}' must be a string, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{src}: key '{where}' must be an integer, got {value!r}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{src}: key '{where}' must be a number, got {value!r}")
        value = float(value)
        if math.isnan(value):
            raise ConfigError(f"{src}: key '{where}' is NaN; give a number or leave the key out")
    else:  # pragma: no cover - a programming error in a section class
        raise TypeError(f"unsupported parameter type {tp!r} for {where}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        u = f" {unit}" if unit else ""
        raise ConfigError(
            f"{src}: key '{where}' = {value}{u} is outside its physical range [{lo}, {hi}]{u}"
            f" ({f.metadata.get('doc', '')}); fix the value"
        )
    return units.from_unit(value, unit) if unit else value


def _build(cls: type, table: Any, where: str, src: str) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"{src}: '{where}' must be a table ([{where}]), got {type(table).__name__}")
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    known: set[str] = set()
    for f in dataclasses.fields(cls):
        if f.name in _NON_PARAM_FIELDS:
            continue
        key = toml_key(f)
        known.add(key)
        dotted = f"{where}.{key}" if where else key
        tp = hints[f.name]
        if key not in table:
            has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
            if has_default:
                continue
            unit = f.metadata.get("unit", "")
            hint = f" (in {unit})" if unit else ""
            raise ConfigError(f"{src}: missing key '{dotted}'{hint}: {f.metadata.get('doc', '')}; add it to the file")
        kwargs[f.name] = _convert(table[key], tp, f, dotted, src)
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(
            f"{src}: unknown key(s) {', '.join(repr(f'{where}.{k}' if where else k) for k in unknown)}; "
            f"known keys here: {', '.join(sorted(known))}"
        )
    return cls(**kwargs)


def _convert(value: Any, tp: Any, f: dataclasses.Field[Any], where: str, src: str) -> Any:
    origin = get_origin(tp)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _build(tp, value, where, src)
    if origin is tuple:
        (item_tp, _ellipsis) = get_args(tp)
        if not isinstance(value, list):
            raise ConfigError(f"{src}: key '{where}' must be an array, got {value!r}")
        if not value:
            raise ConfigError(f"{src}: key '{where}' must not be empty")
        return tuple(_convert(v, item_tp, f, f"{where}[{i}]", src) for i, v in enumerate(value))
    if origin in (types.UnionType, typing.Union):  # pragma: no cover - not used by the sections yet
        raise TypeError(f"unions are not supported for {where}")
    return _check_scalar(value, tp, f, where, src)


def load_params_text(text: str, source: str = "<string>") -> Params:
    """Parse and validate parameter-file ``text``; ``source`` names it in errors."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    params = _build(Params, raw, "", source)
    return dataclasses.replace(params, source=source, text=text, raw=raw)


def load_params(path: str | Path | None = None) -> Params:
    """Read a parameter file (default: ``tables/default.toml``)."""
    p = Path(path) if path is not None else DEFAULT_PARAMS_PATH
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: parameter file not found; pass --params with an existing TOML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read the parameter file: {exc}") from None
    return load_params_text(text, str(p))
