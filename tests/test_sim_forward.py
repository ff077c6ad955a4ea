"""Forward model through the direct solver: power consistency, the solver's own chain, engine bounds, J1939 raw."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import signal

from jaxcvt.config import load_params
from jaxcvt.estimate import traction_efficiency
from jaxcvt.hydro.snn import load_nets
from jaxcvt.sim import engine, missions
from jaxcvt.sim.forward import TRUTH_COLUMNS, forward
from jaxcvt.sim.missions import MODES, make_mission
from jaxcvt.transmission.model import make_model, solve_point


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def nets():
    return load_nets(dtype=jnp.float64)


@pytest.fixture(scope="module")
def runs(params, nets):
    """Short missions of each kind, solved once for the module (float64)."""
    out = {}
    for name, minutes in (("FT1", 2.0), ("RT2", 2.0), ("FD2", 1.2)):
        prof = make_mission(name, params, minutes=minutes, seed=7)
        out[name] = (prof, forward(prof, params, nets=nets))
    return out


def test_truth_has_every_column_and_no_nan(runs):
    for prof, res in runs.values():
        df = res.to_frame()
        assert list(df.columns) == list(TRUTH_COLUMNS)
        numeric = df.drop(columns=["mode"])
        assert not numeric.isna().any().any()
        assert len(df) == len(prof)
        assert set(df["mode"].astype(str)) <= set(MODES)


def test_power_chain_is_eq5_and_drawbar_below_engine_power(params, runs):
    dl = params.driveline
    tr = params.traction
    for name, (_, res) in runs.items():
        c = res.columns
        mov = c["solved"]
        n = np.where(c["four_wd"], dl.n_gears_4wd, dl.n_gears_2wd)
        te = np.where(c["four_wd"], np.asarray(traction_efficiency(c["slip"], tr.E, tr.F, tr.G, tr.H)), 1.0)
        P_axle = c["T_pin"] * c["omega_pin"] * dl.eta_m**n
        # Eq. (5) forwards: F_d V_grd = eta_TE eta_m^n T_pin omega_pin, at every moving sample
        np.testing.assert_allclose(c["F_d"][mov] * c["V_grd"][mov], te[mov] * P_axle[mov], rtol=1e-9, atol=1e-6)
        P_draw = c["F_d"] * c["V_grd"]
        P_eng = c["T_ice"] * c["omega_ice"]
        traction = mov & (P_draw > 0)
        assert np.all(P_draw[traction] <= P_eng[traction] + 1.0), name
        # the pinion never gets more power than the engine gave the transmission
        assert np.all(c["T_pin"][traction] * c["omega_pin"][traction] <= P_eng[traction] * (1 + 1e-6) + 1.0)


def test_truth_is_what_the_direct_solver_gives(params, runs, nets):
    """Re-solve a sample of truth points with solve_point: same pinion torque, same speed (efficiency chain)."""
    model = make_model(params, nets, dtype=jnp.float64)
    f = jax.jit(jax.vmap(lambda T, w, lam, st: solve_point(model, T, w, lam, st)))
    rng = np.random.default_rng(0)
    for name, (_, res) in runs.items():
        c = res.columns
        ok = c["solved"] & ~c["reduced"]
        idx = rng.choice(np.nonzero(ok)[0], size=min(300, int(ok.sum())), replace=False)
        st = f(c["T_ice"][idx], c["omega_ice"][idx], c["lam"][idx], c["stage"][idx].astype(np.int32))
        np.testing.assert_allclose(np.asarray(st.T_pin), c["T_pin"][idx], rtol=1e-9, atol=1e-6, err_msg=name)
        np.testing.assert_allclose(np.asarray(st.omega_pin), c["omega_pin"][idx], rtol=1.5e-3, atol=1e-3)
        np.testing.assert_allclose(np.asarray(st.eta_total), c["eta_total"][idx], rtol=1e-9, atol=1e-9)


def _check_delivered_or_cut(prof, res, name: str) -> int:
    c = res.columns
    ok = c["solved"] & ~c["reduced"] & (c["F_brake"] == 0)
    assert ok.sum() > 0.3 * c["solved"].sum(), name
    # within the solver tolerance (1e-3 of the pinion torque, or 1 N m)
    np.testing.assert_allclose(c["F_d"][ok], prof.F_d[ok], rtol=1.5e-3, atol=60.0, err_msg=name)
    red = c["solved"] & c["reduced"] & (prof.F_d > 0)
    assert np.all(c["F_d"][red] <= prof.F_d[red] + 1.0), name  # what was cut was cut down, never up
    return int(red.sum())


def test_unreduced_samples_deliver_the_mission_and_reduced_ones_hit_a_limit(params, runs, nets, monkeypatch):
    for name, (prof, res) in runs.items():
        _check_delivered_or_cut(prof, res, name)
        assert res.columns["reduced"].mean() <= 0.05, name  # the missions fit the default machine (docs/sim.md)
    # a mission meant to overload the machine: FT1 with D497's full draft (no depth setting, no load limit)
    monkeypatch.setattr(missions, "DEPTH_SHARE", 10.0)
    monkeypatch.setattr(missions, "RIM_POWER_SHARE", 10.0)
    heavy = make_mission("FT1", params, minutes=2.0, seed=7)
    res = forward(heavy, params, nets=nets)
    assert _check_delivered_or_cut(heavy, res, "FT1, full D497 draft") > 100
    c = res.columns
    fast = c["solved"] & (c["V_th"] > 7.8 / 3.6) & (c["mode"] == 0)
    assert c["reduced"][fast].mean() > 0.5  # ploughing 2 m x 25 cm at 8 km/h asks for more than 230 kW can give


def test_engine_strategy_and_bounds(params, runs):
    sim = params.sim
    seen = {}
    for name, (_, res) in runs.items():
        c = res.columns
        w = c["omega_ice"]
        T_fl = engine.full_load_torque(params, w)
        assert np.all(c["T_g"] <= T_fl + 1e-6), name
        assert np.all(c["T_pct"] >= 0) and np.all(c["T_pct"] <= 125.0)
        settled = np.abs(np.gradient(w, 0.01)) < 1.0  # the lagged set point has arrived (rad/s^2)
        loaded_field = c["solved"] & (c["mode"] == 0) & (c["T_ice"] > 100) & settled
        assert np.all(w[loaded_field] <= sim.omega_field + 1e-9), name
        assert np.all(w[loaded_field] >= sim.omega_field_loaded - 1e-9), name
        road = c["solved"] & (c["mode"] == MODES.index("transport"))
        assert np.all(w[road] >= sim.omega_eco_min - 1e-9) and np.all(w[road] <= sim.omega_eco_max + 1e-9), name
        seen[name] = (int(loaded_field.sum()), int(road.sum()))
    # the bounds above were checked on samples: loaded field work in FT1 and FD2, transport in RT2
    assert seen["FT1"][0] > 1000 and seen["FD2"][0] > 1000 and seen["RT2"][1] > 5000


def test_j1939_raw_quantities_invert_by_eqs_1_to_4(params, runs):
    """The preprocessing's Eqs. (1)-(4) with Table 4 give back T_ice (+ PTO power) from the raw quantities."""
    for _, res in runs.values():
        c = res.columns
        w = c["omega_ice"]
        T_g = c["T_ref"] * (c["T_pct"] - c["T_f_pct"]) / 100.0  # Eq. (1)
        P_g = T_g * w  # Eq. (2)
        P_par = 0.0
        for reg in (params.parasitic.precharge, params.parasitic.lube, params.parasitic.cooling):
            P_par = P_par + reg.beta_0 + reg.beta_1 * (w - reg.mu_omega) / reg.sigma_omega  # Eq. (3)
        T_ice = (P_g - P_par) / w  # Eq. (4)
        np.testing.assert_allclose(T_ice, c["T_ice"] + c["P_pto"] / w, rtol=1e-9, atol=1e-6)


def test_fuel_map_and_temperature_are_plausible(params, runs):
    _, res = runs["FT1"]
    c = res.columns
    assert np.all(c["fuel_rate"] >= 0) and np.all(np.isfinite(c["theta_f"]))
    np.testing.assert_array_equal(c["fuel_rate"] > 0, c["T_pct"] > 0)  # fuel cut exactly when overrunning
    assert np.all(np.diff(c["theta_f"][c["time"] < 60]) >= -1e-9)  # warming from a cold start under load
    P = c["T_g"] * c["omega_ice"]
    heavy = P > 150e3
    bsfc = c["fuel_mass_rate"][heavy] / P[heavy] * 3.6e9  # g/kWh
    assert bsfc.min() > 180 and bsfc.max() < 260  # seed section 3.2: engine SFC 160-310 g/kWh


def test_mission_statistics_resemble_the_seed(params, runs):
    sos = signal.butter(4, 1.0 / 50.0, output="sos")  # seed: 4th-order Butterworth, 1 Hz, zero phase
    _, res = runs["RT2"]
    c = res.columns
    # 2 minutes from the farm yard weigh the accelerations more than the route does: the seed's "under 8 kN"
    # (section 3.1) is held on 4 minutes in tests/test_sim_seed_profiles.py
    assert np.mean(c["F_d"][c["solved"]]) < 11e3
    _, res = runs["FT1"]
    c = res.columns
    fp = c["mode"] == 0
    assert 50e3 < np.mean(c["F_d"][fp]) < 90e3  # seed: field means 74-94 kN; the machine here allows less at 6-8
    rate = np.abs(np.gradient(signal.sosfiltfilt(sos, c["F_d"]), 0.01))[fp].mean()
    assert 4e3 < rate < 12e3  # seed: 6-8.8 kN/s in the field
    _prof, res = runs["FD2"]
    c = res.columns
    assert 95e3 < c["F_d"].max() < 125e3  # seed: towards 120 kN (the soil's peak, docs/sim.md "Soil")
    top = c["F_d"] > 0.95 * c["F_d"].max()
    assert c["slip"][top].max() > 0.3 and c["reduced"][top].mean() < 0.2  # slip runs away; the machine holds
    pull = c["solved"] & (c["mode"] == 0) & (c["V_th"] > 4.9 / 3.6)
    assert np.corrcoef(c["F_d"][pull], c["V_grd"][pull])[0, 1] < -0.5  # ground speed falls as the load rises


def test_lower_solve_rate_interpolates_consistently(params):
    p10 = dataclasses.replace(params, sim=dataclasses.replace(params.sim, solve_rate=10.0))
    prof = make_mission("FT1", params, minutes=0.5, seed=11)
    a = forward(prof, params)
    b = forward(prof, p10)
    mov = a["solved"]
    assert np.median(np.abs(a["T_ice"][mov] - b["T_ice"][mov])) < 15.0
    dl = params.driveline
    te = np.asarray(
        traction_efficiency(b["slip"], params.traction.E, params.traction.F, params.traction.G, params.traction.H)
    )
    P_axle = b["T_pin"] * b["omega_pin"] * dl.eta_m**dl.n_gears_4wd
    np.testing.assert_allclose((b["F_d"] * b["V_grd"])[mov], (te * P_axle)[mov], rtol=1e-6, atol=1.0)


def test_float32_forward_works(params):
    prof = make_mission("FT1", params, minutes=0.3, seed=12)
    a = forward(prof, params, dtype=jnp.float64)
    b = forward(prof, params, dtype=jnp.float32)
    mov = a["solved"] & ~a["reduced"] & ~b["reduced"]
    assert mov.sum() > 0.5 * a["solved"].sum()
    np.testing.assert_allclose(b["T_ice"][mov], a["T_ice"][mov], rtol=2e-3, atol=2.0)


def test_brixius_soil_option(params):
    """soil = 'brixius': the axle power follows Brixius' TE instead of Eq. (6) (a 'wrong' model for the estimator)."""
    from jaxcvt.estimate import brixius_traction_efficiency

    pb = dataclasses.replace(params, sim=dataclasses.replace(params.sim, soil="brixius"))
    prof = make_mission("FT1", params, minutes=0.4, seed=13)
    a, b = forward(prof, params), forward(prof, pb)
    mov = b["solved"] & b["four_wd"]
    # the mission's own soil (a field mission carries its mobility number per sample, docs/sim.md "Soil")
    te = np.asarray(brixius_traction_efficiency(b["slip"], prof.Bn))
    P_axle = b["T_pin"] * b["omega_pin"] * params.driveline.eta_m**params.driveline.n_gears_4wd
    np.testing.assert_allclose((b["F_d"] * b["V_grd"])[mov], (te * P_axle)[mov], rtol=1e-9, atol=1e-6)
    ok = mov & ~a["reduced"] & ~b["reduced"] & (a["F_d"] > 20e3)
    assert ok.sum() > 100
    assert not np.allclose(a["T_pin"][ok], b["T_pin"][ok], rtol=1e-3)  # same force, another pinion torque
