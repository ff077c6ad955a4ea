"""Missions: seeded, the right drive/PTO/mode states, kinematics consistent with the slip model."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from jaxcvt.config import load_params
from jaxcvt.errors import JaxcvtError
from jaxcvt.sim.missions import BN_TILLAGE, FS, MISSIONS, MODES, SEASON_SHARES, SETUPS, make_mission
from jaxcvt.sim.soil import brixius_net_traction, net_traction_peak, slip_from_force


@pytest.fixture(scope="module")
def params():
    return load_params()


def test_every_mission_builds_and_is_seeded(params):
    for name in MISSIONS:
        a = make_mission(name, params, minutes=1.0, seed=4)
        b = make_mission(name, params, minutes=1.0, seed=4)
        assert len(a) == int(60 * FS), name
        assert np.array_equal(a.time, np.arange(len(a)) / FS)
        for col in ("V_th", "V_grd", "F_d", "slip", "heading", "grade"):
            assert np.array_equal(getattr(a, col), getattr(b, col)), (name, col)
        assert np.all(np.isfinite(a.F_d)) and np.all(a.V_th >= 0) and np.all(a.V_grd >= 0)
    c = make_mission("FT1", params, minutes=1.0, seed=5)
    assert not np.array_equal(c.F_d, make_mission("FT1", params, minutes=1.0, seed=4).F_d)


def test_drive_pto_and_modes_per_mission(params):
    for name in ("RT1", "RT2", "RT3"):
        m = make_mission(name, params, minutes=3.0, seed=1)
        assert not m.four_wd.any() and not m.pto.any()
        assert set(np.unique(m.mode)) == {MODES.index("transport")}
        assert m.mass[0] == SETUPS[name].mass
        assert m.V_th.max() * 3.6 > 25.0  # the route leaves town
    for name in ("FD1", "FD2", "FD3", "FT1", "FT2", "headland"):
        m = make_mission(name, params, minutes=3.0, seed=1)
        assert m.four_wd.all() and not m.pto.any(), name
    idle = make_mission("idle", params, minutes=2.0, seed=1)
    assert np.all(idle.V_th == 0) and 0.2 < idle.pto.mean() < 0.5
    day = make_mission("day", params, seed=1)
    assert set(np.unique(day.mode)) == set(range(len(MODES)))
    assert day.four_wd.any() and (~day.four_wd).any() and day.pto.any()
    assert not (day.pto & (day.V_th > 0)).any()  # the PTO job is stationary
    assert 19.0 < len(day) / FS / 60 < 22.0


def test_ft_passes_at_the_seed_speeds(params):
    m = make_mission("FT1", params, seed=2)
    passes = m.mode == MODES.index("field_pass")
    speeds = np.round(m.V_th[passes] * 3.6)
    for v in (5, 6, 7, 8):
        assert np.mean(speeds == v) > 0.15
    m2 = make_mission("FT2", params, seed=2)
    s2 = np.round(m2.V_th[m2.mode == 0] * 3.6)
    assert set(np.unique(s2[s2 > 0])) >= {5.0, 6.0, 7.0}


def test_slip_and_speeds_follow_the_soil_model(params):
    m = make_mission("FT2", params, minutes=3.0, seed=3)
    moving = m.V_th > 0
    np.testing.assert_allclose(m.V_grd[moving], m.V_th[moving] * (1 - m.slip[moving]), rtol=1e-12)
    field = moving & m.four_wd & ~m.reduced & (m.F_d > 0)
    assert np.all(m.Bn[m.mode == 0] == BN_TILLAGE)  # the ploughed field's soil (docs/sim.md, "Soil")
    nt = brixius_net_traction(m.slip[field], m.Bn[field])
    np.testing.assert_allclose(nt * m.W_driven[field], m.F_d[field], rtol=1e-6, atol=1.0)
    # field passes: the seed's slip band (5-11 % in Appendix B; heavier subsoiling a little above)
    fp = m.mode == 0
    assert 0.04 < np.median(m.slip[fp & moving]) < 0.16
    road = make_mission("RT2", params, minutes=3.0, seed=3)
    assert np.abs(road.slip).max() < 0.05  # seed: road slip below 0.02 (peaks at hard acceleration)


def test_slip_from_force_inverts_brixius_and_flags_the_peak(params):
    Bn = params.traction.Bn
    s_peak, nt_peak = net_traction_peak(Bn)
    s = np.linspace(0.0, s_peak * 0.999, 50)
    W = np.full(s.size, 150e3)
    F = brixius_net_traction(s, Bn) * W
    got, over = slip_from_force(F, W, np.ones(s.size, bool), params)
    np.testing.assert_allclose(got, s, atol=1e-9)
    assert not over.any()
    got, over = slip_from_force(np.array([1.05 * nt_peak * 150e3]), np.array([150e3]), np.array([True]), params)
    assert over[0] and got[0] == pytest.approx(s_peak, abs=1e-6)  # NT is flat at its peak
    # 2WD road: linear slip stiffness
    got, over = slip_from_force(np.array([3000.0]), np.array([100e3]), np.array([False]), params)
    assert got[0] == pytest.approx(0.03 / params.traction.k_slip_road) and not over[0]


def test_bad_requests_are_clear_errors(params):
    with pytest.raises(JaxcvtError, match="unknown mission 'RT9'"):
        make_mission("RT9", params)
    with pytest.raises(JaxcvtError, match="--minutes"):
        make_mission("RT1", params, minutes=-1)


def test_catalog_loads_nothing_heavy_and_the_package_exports_resolve():
    """``jaxcvt simulate --help`` reads the catalog: it must not load numpy, JAX, pandas or python-can."""
    heavy = "('numpy', 'jax', 'pandas', 'can')"
    code = f"import sys, jaxcvt.sim.catalog; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    import jaxcvt.sim as sim

    assert all(getattr(sim, name) is not None for name in sim.__all__)
    assert sim.MISSIONS is MISSIONS
    with pytest.raises(AttributeError, match="no attribute 'forward_typo'"):
        _ = sim.forward_typo


def test_drawbar_tests_pull_towards_half_slip_at_the_fd_ballast(params):
    """Fig. B1b: V_th held near 5 km/h, the slip rising towards 50 % as FD2's pull (19,370 kg) nears 110-120 kN."""
    m = make_mission("FD2", params, seed=0)
    assert SETUPS["FD2"].mass == 19370 and SETUPS["FD2"].mass > 16800  # above the permissible mass (Table 1)
    pulling = (m.mode == MODES.index("field_pass")) & (m.F_d > 1e3)
    assert 110e3 <= m.F_d[pulling].max() <= 120e3
    assert 0.40 <= m.slip[pulling].max() <= 0.52
    top = pulling & (m.F_d > 0.95 * m.F_d[pulling].max())
    assert np.all(m.V_th[top] * 3.6 >= 4.3) and np.all(m.V_th[top] * 3.6 <= 5.0 + 1e-9)  # held, the load limit trims
    assert m.V_grd[top].min() * 3.6 < 3.0  # the ground speed falls (Fig. B1b: to about 2.2 km/h)
    assert m.reduced.mean() < 0.01  # the slip path stays under the soil's peak (the load limit adds inertia)


def test_season_follows_the_seeds_mode_mix(params):
    m = make_mission("season", params, minutes=20.0, seed=1)
    assert len(m) == int(20 * 60 * FS)
    moving_modes = m.mode != MODES.index("idle")
    for name, share in SEASON_SHARES.items():
        got = np.mean(m.mode[moving_modes] == MODES.index(name))
        assert got == pytest.approx(share, abs=0.02), name
    passes = m.mode == MODES.index("field_pass")
    v = m.V_th[passes] * 3.6
    assert np.mean(np.abs(v - 7.0) < 0.6) > 0.4  # the most frequent field speed near 7 km/h (Fig. 9)
    assert np.mean(v < 3.5) > 0.1  # and lighter, slower work (the KDE's second peak near 2 km/h)
    assert not m.pto.any()
