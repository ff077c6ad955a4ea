"""Synthetic tractor missions modelled on the seed's validation tests (Tables 2-3, Appendix B).

A mission is a seeded 100 Hz time series of what the tractor is asked to do: theoretical
(wheel) speed ``V_th``, ground speed ``V_grd``, ``slip``, net traction force ``F_d`` (the
seed's drawbar force: the sum of the wheel forces of Eq. 8), grade, mass, 2WD/4WD, PTO,
heading and operating mode. :mod:`jaxcvt.sim.forward` then finds the engine and
transmission state that delivers it and cuts what the machine cannot deliver (``reduced``).

Missions (``MISSIONS``):

* ``RT1``-``RT3``: road transport, 2WD, a 7.1 km route (farm yard, town at 30 km/h with stops,
  open road at 40-50 km/h), masses of Table 2. Net traction = inertia + rolling resistance +
  grade + air drag; decelerations beyond what the engine brakes go to the service brakes
  (``F_brake``, not part of ``F_d``: the wheel force transducers of the simulation see the
  drivetrain only, docs/sim.md).
* ``FD1``-``FD3``: drawbar tests, 4WD, V_th held at 5 km/h while a braking tractor raises the load
  towards 120 kN; slip grows and V_grd falls (Appendix B); rope oscillation on top.
* ``FT1`` ploughing at 5/6/7/8 km/h and ``FT2`` subsoiling at 5/6/7 km/h, 4WD, with headland turns
  between the passes; draft from ASABE D497 forms with implement oscillations.
* ``idle`` (standing, PTO engaged for part of it), ``headland`` (repeated headland turns between
  short passes) and ``day`` (idle, transport out, field work, a stationary PTO job, transport back).

Where ``minutes`` is given, the mission's segments are scaled to that length (RT drives its
route back and forth and is cut).
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from jaxtyping import Bool, Float, Int
from scipy import signal

from jaxcvt import units
from jaxcvt.config import Params
from jaxcvt.errors import JaxcvtError
from jaxcvt.sim.catalog import MISSIONS
from jaxcvt.sim.soil import brixius_net_traction, eta_te, net_traction_peaks, slip_from_force
from jaxcvt.transmission.summary import pinion_torque_at_pressure_limit

__all__ = [
    "FS",
    "MISSIONS",
    "MODES",
    "SETUPS",
    "MissionProfile",
    "Setup",
    "make_mission",
]

#: Sample rate of missions and truth files (the seed's WFT rate, section 2.1.1).
FS = 100.0
#: Operating modes (seed section 2.2.2), stored as their index in ``mode``.
MODES = ("field_pass", "headland", "transport", "idle")
G_ACC = 9.80665

#: Mobility numbers (Brixius, ASABE D497) of the seed's field tests, from the seed's own figures
#: (docs/sim.md, "Soil"); every other mission uses ``[traction] Bn``. Estimates.
BN_DRAWBAR = 17.0  # FD2, 19,370 kg: about 50 % slip near 118 kN (Fig. B1b: V_grd 5 -> 2.2 km/h, 120 kN)
BN_TILLAGE = 40.0  # FT1, 16,270 kg + 25 % of the draft: 5-11 % slip at 55-95 kN (Fig. B1c, Fig. 7b)
#: The CVT's engine-load limit (estimate): in the field the ratio controller lowers V_th where the rim
#: power would pass this share of P_max (docs/model.md: 79-81 % of the gross power reaches the wheels at
#: maximum power through a 2WD driveline; one more eta_m in 4WD, parasitic power and the governor's droop).
RIM_POWER_SHARE = 0.72
#: Rim force the pressure branch allows, as a share of its loss-free value (mesh and unit losses).
PRESSURE_FORCE_SHARE = 0.95
#: The operator's depth setting (estimate): a pass's mean draft at most this share of what the load limit
#: allows at the pass speed (the load limit then takes the implement's peaks).
DEPTH_SHARE = 0.85
#: Time constant of the load limit's speed correction (s, estimate: a ratio controller's second or two).
LOAD_LIMIT_TAU = 1.5


@dataclass(frozen=True)
class Setup:
    """Tractor setting of one test (seed Table 2)."""

    mass: float  # static mass, kg
    rear_share: float  # rear axle share of the static mass
    ballast_front: float  # kg
    ballast_rear: float  # kg
    tyre_front_kPa: float
    tyre_rear_kPa: float


#: Seed Table 2 (FT ballast includes the mounted implement).
SETUPS: dict[str, Setup] = {
    "RT1": Setup(11570, 0.60, 0, 0, 100, 100),
    "RT2": Setup(15500, 0.65, 800, 3130, 100, 100),
    "RT3": Setup(19370, 0.60, 3100, 4700, 100, 100),
    "FD1": Setup(15500, 0.65, 800, 3130, 100, 100),
    "FD2": Setup(19370, 0.60, 3100, 4700, 100, 100),
    "FD3": Setup(19370, 0.50, 5060, 2740, 100, 100),
    "FT1": Setup(16270, 0.60, 1950, 2750, 110, 120),
    "FT2": Setup(16270, 0.60, 1950, 2850, 110, 120),
}


@dataclass(frozen=True)
class Implement:
    """Draft of a tillage tool, ASABE D497 form ``D = F_i (A + C v^2) * width_units * depth_cm``.

    ``F_i`` is calibrated (estimate) so that the seed's tillage means (74-94 kN, section 3.1) are
    reached where the machine allows; D497's own fine-soil factor is 1.0.
    """

    A: float  # N per unit per cm
    C: float  # N per unit per cm per (km/h)^2
    units: float  # metres of width (plough) or tools (subsoiler)
    depth_cm: float
    F_i: float
    sigma_rel: float  # relative std of the draft oscillation
    load_transfer: float  # share of the draft added to the driven-axle weight (mounted tool)

    def draft(self, V_kmh: Float[np.ndarray, " n"]) -> Float[np.ndarray, " n"]:
        return self.F_i * (self.A + self.C * V_kmh**2) * self.units * self.depth_cm


#: Maschio Unico XL plough: 2.0 m, 0.25 m (seed section 2.1.1); D497 mouldboard A = 652, C = 5.1. F_i = 1.9:
#: 74.5 kN at 5.1 km/h, the middle of Fig. 7b's 55-95 kN at the V_th of Fig. B1c.
PLOUGH = Implement(A=652.0, C=5.1, units=2.0, depth_cm=25.0, F_i=1.9, sigma_rel=0.08, load_transfer=0.25)
#: Maschio Artiglio subsoiler: 7 anchors, 0.50 m (seed section 2.1.1); D497 subsoiler A = 226, C = 1.8.
SUBSOILER = Implement(A=226.0, C=1.8, units=7.0, depth_cm=50.0, F_i=0.85, sigma_rel=0.07, load_transfer=0.25)
#: The subsoiler at 30 cm: the season's light, slow field work (seed section 3.2: a speed peak near 2 km/h).
SUBSOILER_SHALLOW = dataclasses.replace(SUBSOILER, depth_cm=30.0)


@dataclass(frozen=True, eq=False)
class MissionProfile:
    """What the tractor is asked to do, at 100 Hz (SI). ``reduced`` starts as the traction-peak cut."""

    name: str
    time: Float[np.ndarray, " n"]
    V_th: Float[np.ndarray, " n"]
    V_grd: Float[np.ndarray, " n"]
    slip: Float[np.ndarray, " n"]
    F_d: Float[np.ndarray, " n"]
    F_brake: Float[np.ndarray, " n"]
    grade: Float[np.ndarray, " n"]
    mass: Float[np.ndarray, " n"]
    W_driven: Float[np.ndarray, " n"]
    four_wd: Bool[np.ndarray, " n"]
    pto: Bool[np.ndarray, " n"]
    P_pto: Float[np.ndarray, " n"]
    heading: Float[np.ndarray, " n"]
    mode: Int[np.ndarray, " n"]
    reduced: Bool[np.ndarray, " n"]
    Bn: Float[np.ndarray, " n"]  # the soil's mobility number per sample (docs/sim.md, "Soil")
    setup: Setup
    seed: int
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.time.shape[0])

    @property
    def mode_names(self) -> np.ndarray:
        return np.asarray(MODES, dtype=object)[self.mode]


# --------------------------------------------------------------------------- building blocks


def _noise(rng: np.random.Generator, n: int, f_lo: float, f_hi: float) -> Float[np.ndarray, " n"]:
    """Unit-variance band-limited Gaussian noise (2nd-order Butterworth band, zero phase)."""
    if n < 64:
        return np.zeros(n)
    pad = 400
    white = rng.standard_normal(n + 2 * pad)
    nyq = FS / 2
    if f_lo > 0:
        sos = signal.butter(2, [f_lo / nyq, f_hi / nyq], btype="band", output="sos")
    else:
        sos = signal.butter(2, f_hi / nyq, btype="low", output="sos")
    x = signal.sosfiltfilt(sos, white)[pad:-pad]
    sd = x.std()
    return x / sd if sd > 0 else x


def _ramp(n: int, start: float, end: float) -> Float[np.ndarray, " n"]:
    """Smooth (cosine) transition over ``n`` samples."""
    if n <= 0:
        return np.zeros(0)
    u = np.linspace(0.0, 1.0, n)
    return start + (end - start) * 0.5 * (1 - np.cos(np.pi * u))


@dataclass
class _Seg:
    """A piece of mission: per-sample arrays, later concatenated."""

    V: np.ndarray  # V_th (field) or V_grd (transport), m/s
    F_draft: np.ndarray  # implement / braking-tractor draft, N
    mode: int
    four_wd: bool
    pto: np.ndarray
    P_pto: np.ndarray
    heading: np.ndarray
    grade: np.ndarray
    load_transfer: float = 0.0
    speed_is_ground: bool = False  # transport speeds are ground speeds
    brake_decel: np.ndarray | None = None  # transport: deceleration the driver asks for (m/s^2)
    Bn: float | None = None  # the soil's mobility number; None: [traction] Bn
    load_limit: bool = False  # field work under the CVT's engine-load limit (RIM_POWER_SHARE)


def _const(n: int, v: float) -> np.ndarray:
    return np.full(n, float(v))


def rim_force_cap(params: Params, V_th: Float[np.ndarray, " n"]) -> Float[np.ndarray, " n"]:
    """Rim force (N, 4WD: ``eta_m^3``) the load limit and the pressure branch leave at wheel speed ``V_th`` (m/s)."""
    dl = params.driveline
    T_pin_p = pinion_torque_at_pressure_limit(params, 0.5, 0)  # loss-free, stage 1
    F_p = PRESSURE_FORCE_SHARE * T_pin_p * dl.rear_axle_ratio / dl.rolling_radius_rear * dl.eta_m**dl.n_gears_4wd
    V = np.maximum(np.asarray(V_th, dtype=np.float64), 0.1)
    return np.minimum(RIM_POWER_SHARE * params.engine.P_max / V, F_p)


def sustainable_draft(params: Params, V_kmh: float, W_static: float, load_transfer: float, Bn: float) -> float:
    """Drawbar force (N) the load limit allows at wheel speed ``V_kmh`` in 4WD on soil ``Bn`` (Eq. 5 read
    backwards: ``F_d = F_rim eta_TE(s) / (1 - s)``, the slip a fixed point of the force)."""
    V = units.kmh_to_m_s(V_kmh)
    F_rim = float(rim_force_cap(params, np.array([V]))[0])
    F = 0.5 * F_rim
    one, bn = np.ones(1, bool), np.array([Bn])
    for _ in range(40):
        s, _ = slip_from_force(np.array([F]), np.array([W_static + load_transfer * F]), one, params, bn)
        F = F_rim * float(eta_te(s, one, params, bn)[0]) / (1.0 - float(s[0]))
    return F


def _field_pass(
    rng: np.random.Generator,
    imp: Implement,
    V_kmh: float,
    seconds: float,
    V0: float,
    heading: float,
    params: Params,
    mass: float,
    Bn: float,
) -> _Seg:
    """One tillage pass: V_th set point with a 4 s ramp, draft entering over 4 s, oscillating (D497).

    The operator sets the depth so that the mean draft stays under ``DEPTH_SHARE`` of what the machine's load
    limit allows at the pass speed (D497's draft is the ceiling): a 230 kW tractor cannot plough 2 m at 25 cm at
    8 km/h (docs/sim.md).
    """
    n = max(int(seconds * FS), int(8 * FS))
    V_set = units.kmh_to_m_s(V_kmh)
    n_r = min(int(4 * FS), n // 3)
    V = np.concatenate([_ramp(n_r, V0, V_set), _const(n - n_r, V_set)])
    V = V * (1 + 0.004 * _noise(rng, n, 0.0, 0.3))  # the CVT holds wheel speed closely
    cap = DEPTH_SHARE * sustainable_draft(params, V_kmh, mass * G_ACC, imp.load_transfer, Bn)
    base = np.minimum(imp.draft(units.m_s_to_kmh(V)), cap)
    osc = imp.sigma_rel * (0.8 * _noise(rng, n, 0.08, 1.2) + 0.6 * _noise(rng, n, 0.0, 0.02))
    entry = np.concatenate([_ramp(n_r, 0.0, 1.0), np.ones(n - n_r)])
    F = base * (1 + osc) * entry
    return _Seg(
        V,
        np.maximum(F, 0.0),
        0,
        True,
        np.zeros(n, bool),
        np.zeros(n),
        _const(n, heading),
        _const(n, 0.0),
        imp.load_transfer,
        Bn=Bn,
        load_limit=True,
    )


def _headland(
    rng: np.random.Generator, seconds: float, V_in: float, V_out: float, heading: float, Bn: float | None = None
) -> _Seg:
    """Implement lifted, slow down to about 5 km/h, turn by 180 degrees, speed up."""
    n = max(int(seconds * FS), int(6 * FS))
    V_turn = units.kmh_to_m_s(4.5 + 0.5 * rng.random())
    a, b = n // 3, n - 2 * (n // 3)
    V = np.concatenate([_ramp(a, V_in, V_turn), _const(b, V_turn), _ramp(a, V_turn, V_out)])
    head = heading + _ramp(n, 0.0, np.pi)
    return _Seg(V, np.zeros(n), 1, True, np.zeros(n, bool), np.zeros(n), head, _const(n, 0.0), Bn=Bn)


def _idle(seconds: float, heading: float, pto_kW: float = 0.0, four_wd: bool = False) -> _Seg:
    n = max(int(seconds * FS), 1)
    pto = pto_kW > 0
    return _Seg(
        np.zeros(n),
        np.zeros(n),
        3,
        four_wd,
        np.full(n, pto),
        _const(n, pto_kW * 1e3),
        _const(n, heading),
        _const(n, 0.0),
    )


def _drawbar_rep(rng: np.random.Generator, setup: Setup, ramp_s: float, heading: float) -> list[_Seg]:
    """One drawbar-test repetition (Appendix B, Fig. B1b): V_th 5 km/h while the braking tractor loads the
    tractor until its slip nears 50 %, then stop.

    The test is driven by the slip, as the steady-state procedure of the seed's [12] is: the slip follows a
    rising path to 42-48 % with slow surges (3 %), below the soil's peak (about 51 % at ``BN_DRAWBAR``) and
    inside Eq. (6)'s domain, and the force is what Brixius' net traction gives there (``F = NT(s) W``, W the
    driven weight plus 10 % of the pull), with the rope's 0.5-1.5 Hz oscillation (1.5 kN + 3 %) on top, held
    under the soil's peak. Near the peak the force flattens and the slip swings, as in Fig. B1b.
    """
    V_set = units.kmh_to_m_s(5.0)
    n_acc, n_ramp, n_stop = int(4 * FS), int(ramp_s * FS), int(2 * FS)
    V = np.concatenate([_ramp(n_acc, 0.0, V_set), _const(n_ramp, V_set), _ramp(n_stop, V_set, 0.0)])
    n = V.size
    s_top = 0.42 + 0.06 * rng.random()
    rise = np.concatenate([np.zeros(n_acc), np.linspace(0, 1, n_ramp) ** 1.6, np.linspace(1, 0, n_stop) ** 2])
    s_path = 0.01 + (s_top - 0.01) * rise
    s_path = s_path * (1 + 0.03 * _noise(rng, n, 0.02, 0.3))  # slow surges
    s_peak, nt_peak = (float(x) for x in net_traction_peaks(np.asarray(BN_DRAWBAR)))
    s_path = np.clip(s_path, 0.0, min(s_peak - 0.01, 0.49))  # inside Eq. (6)'s domain (slip up to 0.5)
    nt = np.maximum(brixius_net_traction(s_path, BN_DRAWBAR), 0.0)
    W = setup.mass * G_ACC
    F = nt * W / (1.0 - 0.10 * nt)  # W_driven includes 10 % of the pull
    # braking tractor and rope: 0.5-1.5 Hz on the force, never above the soil's peak (the slip then swings)
    F = F + (1.5e3 + 0.03 * F) * _noise(rng, n, 0.5, 1.5)
    F = np.clip(F, 0.0, 0.999 * nt_peak * W / (1.0 - 0.10 * nt_peak))
    F[:n_acc] *= np.linspace(0, 1, n_acc)
    pull = _Seg(
        V,
        F,
        0,
        True,
        np.zeros(n, bool),
        np.zeros(n),
        _const(n, heading),
        _const(n, 0.0),
        0.10,
        Bn=BN_DRAWBAR,
        load_limit=True,
    )
    return [pull, _idle(12.0, heading, four_wd=True)]


#: The 7.1 km town route of seed section 2.1.1 (Fig. 1): (length m, speed limit km/h, stop at end).
ROUTE: tuple[tuple[float, float, bool], ...] = (
    (200.0, 15.0, True),  # farm yard to the road
    (600.0, 30.0, True),  # town
    (600.0, 30.0, True),
    (2500.0, 48.0, True),  # open road
    (800.0, 30.0, True),  # next village
    (1800.0, 44.0, False),
    (600.0, 20.0, True),  # field access
)


def _route_speed(rng: np.random.Generator, mass: float, params: Params, reverse: bool) -> tuple[np.ndarray, float]:
    """Ground speed along the route at 100 Hz: accel/brake limited forward-backward pass, stops with dwell."""
    legs = list(reversed(ROUTE)) if reverse else list(ROUTE)
    dx = 0.5
    P_acc = 0.55 * params.engine.P_max  # power a driver uses to accelerate: leaves margin for losses and rolling
    a_max, b_max = 0.8, 1.0
    pieces: list[np.ndarray] = []
    total_len = 0.0
    for length, v_lim_kmh, stop in legs:
        nx = int(length / dx)
        v_lim = units.kmh_to_m_s(v_lim_kmh * (0.95 + 0.05 * rng.random()))
        vmax = np.full(nx + 1, v_lim)
        vmax[0] = 0.0
        if stop:
            vmax[-1] = 0.0
        v = vmax.copy()
        for i in range(1, nx + 1):  # acceleration limited by traction power and a comfort cap
            a = min(a_max, P_acc / (mass * max(v[i - 1], 0.5)))
            v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * a * dx))
        for i in range(nx - 1, -1, -1):  # braking
            v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * b_max * dx))
        v_mid = 0.5 * (v[1:] + v[:-1])
        t_leg = np.concatenate([[0.0], np.cumsum(dx / np.maximum(v_mid, 0.05))])
        n_t = int(t_leg[-1] * FS)
        tt = np.arange(n_t) / FS
        pieces.append(np.interp(tt, t_leg, v))
        if stop:
            pieces.append(np.zeros(int((4 + 10 * rng.random()) * FS)))
        total_len += length
    V = np.concatenate(pieces)
    V = np.maximum(V * (1 + 0.01 * _noise(rng, V.size, 0.0, 0.15)), 0.0)
    return V, total_len


def _transport(rng: np.random.Generator, setup: Setup, params: Params, reverse: bool, heading0: float) -> _Seg:
    V, _ = _route_speed(rng, setup.mass, params, reverse)
    n = V.size
    # heading: right-angle turns at the stops, slow bends elsewhere
    heading = heading0 + 0.3 * np.cumsum(_noise(rng, n, 0.0, 0.01)) / FS * 0.05
    stopped = V < 0.05
    turns = np.cumsum(np.diff(stopped.astype(int), prepend=0) == -1) * (np.pi / 2)
    heading = np.mod(heading + turns * np.where(rng.random() < 0.5, 1, -1), 2 * np.pi)
    grade = 0.0007 + 0.008 * _noise(rng, n, 0.0, 0.005)  # seed: 0.07 % mean gradient; bridges and dips
    # road unevenness and tyre hop: a small force fluctuation while rolling (seed: RT force rates ~3 kN/s)
    F_road = 0.007 * setup.mass * G_ACC * _noise(rng, n, 0.2, 1.5) * np.minimum(V / 2.0, 1.0)
    return _Seg(V, F_road, 2, False, np.zeros(n, bool), np.zeros(n), heading, grade, 0.0, True)


# --------------------------------------------------------------------------- missions


def _fit(segs: list[_Seg], minutes: float | None) -> list[_Seg]:
    """Cut the concatenated segments to ``minutes`` (segments are built long enough beforehand)."""
    if minutes is None:
        return segs
    n_keep = round(minutes * 60 * FS)
    out, have = [], 0
    for s in segs:
        if have >= n_keep:
            break
        take = min(s.V.size, n_keep - have)
        if take < s.V.size:
            cut = slice(0, take)
            cut_arrays: dict[str, Any] = {
                f.name: getattr(s, f.name)[cut]
                for f in dataclasses.fields(s)
                if isinstance(getattr(s, f.name), np.ndarray) and getattr(s, f.name).shape[:1] == s.V.shape
            }
            s = dataclasses.replace(s, **cut_arrays)
        out.append(s)
        have += take
    return out


def _scale(minutes: float | None, nominal_min: float) -> float:
    return 1.0 if minutes is None else max(minutes / nominal_min, 0.05)


def _rt(name: str) -> Callable[[np.random.Generator, Params, float | None], list[_Seg]]:
    def build(rng: np.random.Generator, params: Params, minutes: float | None) -> list[_Seg]:
        segs = [_transport(rng, SETUPS[name], params, False, 0.3)]
        length = segs[0].V.size
        while minutes is not None and length < minutes * 60 * FS:
            segs.append(_transport(rng, SETUPS[name], params, len(segs) % 2 == 1, 0.3 + np.pi))
            length += segs[-1].V.size
        return _fit(segs, minutes)

    return build


def _fd(name: str) -> Callable[[np.random.Generator, Params, float | None], list[_Seg]]:
    def build(rng: np.random.Generator, params: Params, minutes: float | None) -> list[_Seg]:
        segs: list[_Seg] = [_idle(5.0, 0.0, four_wd=True)]
        reps = 3 if minutes is None else max(1, int(np.ceil(minutes * 60 / 63.0)))
        for _ in range(reps):
            segs += _drawbar_rep(rng, SETUPS[name], 45.0, 0.0)
        return _fit(segs, minutes)

    return build


def _ft(name: str, imp: Implement, speeds: tuple[float, ...], pass_s: float) -> Callable[..., list[_Seg]]:
    def build(rng: np.random.Generator, params: Params, minutes: float | None) -> list[_Seg]:
        nominal = (len(speeds) * (pass_s + 25.0) + 5.0) / 60.0
        k = _scale(minutes, nominal)
        segs: list[_Seg] = [_idle(5.0 * min(k, 1.0), 0.0, four_wd=True)]
        heading, V_prev = 0.0, 0.0
        rounds = 1 if minutes is None else max(1, int(np.ceil(k)))
        k_pass = k / rounds
        mass = SETUPS[name].mass
        for _ in range(rounds):
            for i, v in enumerate(speeds):
                segs.append(_field_pass(rng, imp, v, pass_s * k_pass, V_prev, heading, params, mass, BN_TILLAGE))
                V_prev = units.kmh_to_m_s(v)
                V_next = units.kmh_to_m_s(speeds[(i + 1) % len(speeds)])
                segs.append(_headland(rng, 25.0 * min(k_pass, 1.0), V_prev, V_next, heading, BN_TILLAGE))
                heading = float(np.mod(heading + np.pi, 2 * np.pi))
                V_prev = V_next
        return _fit(segs, minutes)

    return build


def _idle_mission(rng: np.random.Generator, params: Params, minutes: float | None) -> list[_Seg]:
    total = 5.0 if minutes is None else minutes
    a = total * 60 * 0.4
    return _fit([_idle(a, 0.0), _idle(total * 60 * 0.35, 0.0, pto_kW=6.0), _idle(total * 60 * 0.25 + 1, 0.0)], minutes)


def _headland_mission(rng: np.random.Generator, params: Params, minutes: float | None) -> list[_Seg]:
    total = 4.0 if minutes is None else minutes
    segs: list[_Seg] = []
    heading, V = 0.0, 0.0
    while sum(s.V.size for s in segs) < total * 60 * FS:
        v = 6.0 + rng.random()
        segs.append(_field_pass(rng, PLOUGH, v, 15.0, V, heading, params, SETUPS["FT1"].mass, BN_TILLAGE))
        V = units.kmh_to_m_s(v)
        segs.append(_headland(rng, 22.0 + 6 * rng.random(), V, V, heading, BN_TILLAGE))
        heading = float(np.mod(heading + np.pi, 2 * np.pi))
    return _fit(segs, total)


def _day(rng: np.random.Generator, params: Params, minutes: float | None) -> list[_Seg]:
    """A mixed working day (20 min nominal): idle, transport, ploughing with headlands, PTO job, back, idle."""
    k = _scale(minutes, 20.0)
    setup = SETUPS["FT1"]
    segs: list[_Seg] = [_idle(60 * k, 0.0)]
    out = _transport(rng, setup, params, False, 0.3)
    segs.append(_fit([out], 5.0 * k)[0])
    segs.append(_idle(10.0, 0.3, four_wd=True))
    heading, V = 0.0, 0.0
    t_field, speeds = 0.0, (6.0, 7.0, 6.5, 5.5)
    i = 0
    while t_field < 8.0 * 60 * k:
        v = speeds[i % len(speeds)]
        p = _field_pass(rng, PLOUGH, v, 60.0 * min(k, 1.0) + 10, V, heading, params, setup.mass, BN_TILLAGE)
        V = units.kmh_to_m_s(v)
        h = _headland(rng, 25.0 * min(k, 1.0) + 5, V, units.kmh_to_m_s(speeds[(i + 1) % 4]), heading, BN_TILLAGE)
        segs += [p, h]
        V = units.kmh_to_m_s(speeds[(i + 1) % 4])
        heading = float(np.mod(heading + np.pi, 2 * np.pi))
        t_field += (p.V.size + h.V.size) / FS
        i += 1
    segs.append(_idle(2.0 * 60 * k, heading, pto_kW=25.0, four_wd=True))  # stationary PTO job (a pump)
    back = _transport(rng, setup, params, True, heading)
    segs.append(_fit([back], 3.0 * k)[0])
    segs.append(_idle(60 * k, heading))
    return _fit(segs, minutes)


#: The season's field jobs (implement, V_th set point km/h, share of the pass time); estimates after seed
#: section 3.2 (Fig. 9: the most frequent point near 7 km/h, heavy ploughing and tillage, a second speed peak
#: near 2 km/h for lighter work).
SEASON_JOBS: tuple[tuple[Implement, float, float], ...] = (
    (PLOUGH, 7.0, 0.30),
    (PLOUGH, 6.5, 0.15),
    (PLOUGH, 7.5, 0.10),
    (SUBSOILER, 5.0, 0.20),
    (SUBSOILER_SHALLOW, 2.5, 0.25),
)
#: Seed Fig. 8's split of the year's classified time: field passes, headland turns, transport.
SEASON_SHARES = {"field_pass": 0.546, "headland": 0.159, "transport": 0.295}


def _transport_for(
    rng: np.random.Generator, setup: Setup, params: Params, seconds: float, reverse: bool, heading: float
) -> list[_Seg]:
    """Road transport (the RT route, repeated as needed) cut to ``seconds``."""
    segs = [_transport(rng, setup, params, reverse, heading)]
    while sum(x.V.size for x in segs) < seconds * FS:
        segs.append(_transport(rng, setup, params, not reverse if len(segs) % 2 else reverse, heading))
    return _fit(segs, seconds / 60.0)


def _season(rng: np.random.Generator, params: Params, minutes: float | None) -> list[_Seg]:
    """A year of the seed's tractor in miniature (60 min nominal; section 3.2, Fig. 8-9): transport out,
    field jobs of :data:`SEASON_JOBS` with headland turns between the passes, transport back, in the time
    shares of :data:`SEASON_SHARES`; a minute of idling at each end (the seed's shares leave standing out)."""
    total = 60.0 * 60.0 if minutes is None else minutes * 60.0
    setup = SETUPS["FT1"]
    t_idle = min(60.0, 0.02 * total)
    work = total - 2 * t_idle
    t_road = SEASON_SHARES["transport"] * work / 2
    t_pass = SEASON_SHARES["field_pass"] * work
    head_per_pass = SEASON_SHARES["headland"] / SEASON_SHARES["field_pass"]
    segs: list[_Seg] = [_idle(t_idle, 0.3)]
    segs += _transport_for(rng, setup, params, t_road, False, 0.3)
    weights = np.array([w for _, _, w in SEASON_JOBS])
    job_time = np.zeros(len(SEASON_JOBS))
    heading, V, done = 0.0, 0.0, 0.0
    while done < t_pass - 1.0:
        j = int(np.argmin(job_time / weights))  # the job furthest below its share goes next
        imp, v, _ = SEASON_JOBS[j]
        length = min(100.0 * (0.8 + 0.4 * rng.random()), max(t_pass - done, 8.0))
        p = _field_pass(rng, imp, v, length, V, heading, params, setup.mass, BN_TILLAGE)
        V = units.kmh_to_m_s(v)
        V_next = units.kmh_to_m_s(SEASON_JOBS[0][1])
        h = _headland(rng, head_per_pass * p.V.size / FS, V, V_next, heading, BN_TILLAGE)
        segs += [p, h]
        done += p.V.size / FS
        job_time[j] += p.V.size / FS
        heading = float(np.mod(heading + np.pi, 2 * np.pi))
        V = V_next
    segs += _transport_for(rng, setup, params, t_road, True, heading)
    segs.append(_idle(t_idle + 2.0, heading))  # rounding of the pieces: the cut below takes the last idle
    return _fit(segs, minutes)


_BUILDERS: dict[str, tuple[Callable[..., list[_Seg]], str]] = {
    "RT1": (_rt("RT1"), "RT1"),
    "RT2": (_rt("RT2"), "RT2"),
    "RT3": (_rt("RT3"), "RT3"),
    "FD1": (_fd("FD1"), "FD1"),
    "FD2": (_fd("FD2"), "FD2"),
    "FD3": (_fd("FD3"), "FD3"),
    "FT1": (_ft("FT1", PLOUGH, (5.0, 6.0, 7.0, 8.0), 90.0), "FT1"),
    "FT2": (_ft("FT2", SUBSOILER, (5.0, 6.0, 7.0), 90.0), "FT2"),
    "idle": (_idle_mission, "RT1"),
    "headland": (_headland_mission, "FT1"),
    "day": (_day, "FT1"),
    "season": (_season, "FT1"),
}


def make_mission(name: str, params: Params, *, minutes: float | None = None, seed: int = 0) -> MissionProfile:
    """Build mission ``name`` (see :data:`MISSIONS`), seeded; ``minutes`` cuts or scales it."""
    if name not in MISSIONS or name not in _BUILDERS:
        raise JaxcvtError(f"unknown mission {name!r}; choose one of {', '.join(MISSIONS)}")
    if minutes is not None and not (0 < minutes <= 24 * 60):
        raise JaxcvtError(f"--minutes must be in (0, 1440], got {minutes}")
    builder, setup_name = _BUILDERS[name]
    setup = SETUPS[setup_name]
    rng = np.random.default_rng([seed, zlib.crc32(name.encode())])  # missions differ for one seed
    segs = builder(rng, params, minutes)
    cat = lambda attr: np.concatenate([getattr(s, attr) for s in segs])  # noqa: E731
    rep = lambda f: np.concatenate([np.full(s.V.size, f(s)) for s in segs])  # noqa: E731
    V = cat("V")
    F_draft = cat("F_draft")
    grade = cat("grade")
    mode = rep(lambda s: s.mode).astype(np.int8)
    four_wd = rep(lambda s: s.four_wd).astype(bool)
    ground = rep(lambda s: s.speed_is_ground).astype(bool)
    load_transfer = rep(lambda s: s.load_transfer)
    Bn = rep(lambda s: params.traction.Bn if s.Bn is None else s.Bn).astype(np.float64)
    load_limit = rep(lambda s: s.load_limit).astype(bool) & ~ground
    n = V.size
    time = np.arange(n) / FS
    mass = np.full(n, float(setup.mass))
    theta = np.arctan(grade)
    sim = params.sim
    W = mass * G_ACC * np.cos(theta)
    road = mode == MODES.index("transport")
    W_driven = np.where(four_wd, W + load_transfer * F_draft, setup.rear_share * W)

    def forces(V: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Net traction the speed ``V`` asks for, its slip and where it passes the soil's peak."""
        acc = np.gradient(V, 1.0 / FS)  # central differences, smoothed over 0.2 s
        acc = np.convolve(acc, np.ones(20) / 20, mode="same")
        F_inertia = (1 + sim.rot_mass_factor) * mass * acc
        F_grade = mass * G_ACC * np.sin(theta)
        F_roll = np.where(road, params.traction.c_rr_road * W, 0.0)  # field: rolling resistance is inside eta_TE
        F_air = 0.5 * sim.rho_air * sim.CdA * V**2
        F_req = F_draft + F_inertia + F_grade + F_roll + F_air
        slip, over = slip_from_force(F_req, W_driven, four_wd, params, Bn)
        return F_req, slip, over

    F_req, slip, over = forces(V)
    notes: list[str] = []
    if load_limit.any():
        # the CVT's engine-load limit: V_th lowered where the rim force (Eq. 5: F_rim = F_d (1 - s) / eta_TE)
        # times V_th would pass RIM_POWER_SHARE of P_max; the controller sees the force through a lag
        F_rim = np.maximum(F_req, 0.0) * (1 - slip) / eta_te(slip, four_wd, params, Bn)
        alpha = 1.0 - np.exp(-1.0 / (FS * LOAD_LIMIT_TAU))
        F_seen = signal.lfilter([alpha], [1.0, -(1.0 - alpha)], F_rim, zi=[(1.0 - alpha) * F_rim[0]])[0]
        V_cap = RIM_POWER_SHARE * params.engine.P_max / np.maximum(F_seen, 1.0)
        lowered = load_limit & (V_cap < V)
        if lowered.any():
            V = np.where(lowered, V_cap, V)
            F_req, slip, over = forces(V)
            notes.append(f"{int(lowered.sum())} field samples: V_th lowered by the engine-load limit")
    reduced = over.copy()
    if over.any():
        _, nt_peak = net_traction_peaks(Bn)
        F_req = np.where(over, nt_peak * W_driven, F_req)
        notes.append(f"{int(over.sum())} samples asked for more than the soil's peak net traction; force cut to it")
    standing = V <= 0.0
    slip = np.where(standing, 0.0, slip)
    V_th = np.where(ground, V / np.maximum(1 - slip, 1e-6), V)
    V_grd = np.where(ground, V, V * (1 - slip))
    F_req = np.where(standing, 0.0, F_req)
    return MissionProfile(
        name=name,
        time=time,
        V_th=V_th,
        V_grd=V_grd,
        slip=slip,
        F_d=F_req,
        F_brake=np.zeros(n),
        grade=grade,
        mass=mass,
        W_driven=W_driven,
        four_wd=four_wd,
        pto=cat("pto").astype(bool),
        P_pto=cat("P_pto"),
        heading=np.mod(cat("heading"), 2 * np.pi),
        mode=mode,
        reduced=reduced,
        Bn=Bn,
        setup=setup,
        seed=seed,
        notes=notes,
    )
