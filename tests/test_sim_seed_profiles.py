"""The simulated missions through the direct solver against the seed's measured profiles (docs/sim.md).

FD2 as Fig. B1b, FT1 as Fig. B1c / Fig. 7b, RT2 as Fig. 4a, the season's mix as Fig. 8, and at most 5 % of
any mission's samples cut to the machine's limits (``reduced``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import gaussian_kde

from jaxcvt.config import load_params
from jaxcvt.hydro.snn import load_nets
from jaxcvt.sim.forward import forward
from jaxcvt.sim.missions import MODES, make_mission

jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def runs(params):
    nets = load_nets(dtype=jnp.float64)
    out = {}
    for name, minutes in (("FD2", None), ("FT1", None), ("RT2", 4.0), ("season", 8.0)):
        prof = make_mission(name, params, minutes=minutes, seed=11)
        out[name] = forward(prof, params, nets=nets, dtype=jnp.float64).columns
    return out


def test_no_mission_is_cut_on_more_than_5_percent(runs):
    for name, c in runs.items():
        assert c["reduced"].mean() <= 0.05, (name, c["reduced"].mean())


def test_drawbar_test_as_fig_b1b(runs):
    c = runs["FD2"]
    pull = c["solved"] & (c["mode"] == MODES.index("field_pass")) & (c["F_d"] > 1e3) & (c["V_th"] * 3.6 > 4.0)
    assert 110e3 <= c["F_d"][pull].max() <= 120e3
    assert c["slip"][pull].max() >= 0.40
    # the engine: torque rising from a few hundred to about 1100-1200 N m, speed drooping from 1950 to 1800 rpm
    T = c["T_ice"][pull]
    assert np.percentile(T, 2) < 300 and 1000 < T.max() < 1300
    rpm = c["omega_ice"][pull] * 30 / np.pi
    assert rpm.max() > 1930 and rpm.min() > 1790


def test_ploughing_as_fig_b1c_and_7b(runs):
    c = runs["FT1"]
    first = c["solved"] & (c["mode"] == MODES.index("field_pass")) & (np.abs(c["V_th"] * 3.6 - 5.0) < 0.2)
    slip = c["slip"][first & (c["F_d"] > 30e3)]
    assert 0.05 <= np.median(slip) <= 0.11
    F = c["F_d"][first & (c["F_d"] > 30e3)] / 1e3
    assert np.percentile(F, 5) >= 55 and np.percentile(F, 95) <= 95  # Fig. 7b: cycles between 55 and 95 kN


def test_road_force_density_peaks_near_7_kn(runs):
    c = runs["RT2"]
    F = c["F_d"][c["solved"] & (c["V_th"] > 1.0)] / 1e3
    grid = np.linspace(0.0, 20.0, 401)
    peak = grid[np.argmax(gaussian_kde(F)(grid))]
    assert 5.5 <= peak <= 8.5 and F.mean() < 8.0  # seed section 3.1: peak near 7 kN, means under 8 kN
