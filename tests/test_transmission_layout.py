"""Stage layout, synchronism and the default machine's design figures (docs/model.md#worked-default; check 2)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcvt import units
from jaxcvt.config import Params, load_params, load_params_text
from jaxcvt.errors import ConfigError
from jaxcvt.transmission import make_model, resolve_stages, shift_speeds, solve_point, top_speed
from jaxcvt.transmission.checks import shift_mismatches
from jaxcvt.transmission.dualstage import dual_stage_text
from jaxcvt.transmission.model import PointState
from jaxcvt.transmission.summary import ground_speed, lossless_pinion_speed, pinion_torque_at_pressure_limit

jax.config.update("jax_enable_x64", True)

ROOT = Path(__file__).resolve().parent.parent
DUAL_TOML = ROOT / "tables" / "dual-stage.toml"
RPM = units.rpm_to_rad_s
_solve = jax.jit(solve_point)


def _with_stage_key(text: str, stage_number: int, line: str) -> str:
    """Insert ``line`` into the ``stage_number``-th (1-based) [[transmission.stages]] table of ``text``."""
    marker = "[[transmission.stages]]\n"
    parts = text.split(marker)
    parts[stage_number] = line + "\n" + parts[stage_number]
    return marker.join(parts)


def test_default_clutch_ratios_follow_from_synchronism(default_toml: Path) -> None:
    st = resolve_stages(load_params(default_toml))
    assert [s.member for s in st] == ["carrier", "sun", "sun", "sun"]
    assert st[0].k == 0.5
    assert st[1].k == pytest.approx(1.0 / 6.0, rel=1e-12)  # docs/model.md#worked-default
    assert st[2].k == pytest.approx(17.0 / 12.0, rel=1e-12)  # "Exactly: k_3 = 17/12"
    assert st[3].k == pytest.approx(0.91573, abs=2e-5)  # the table rounds k and tau_4
    assert math.isnan(st[0].tau)


@pytest.mark.parametrize("toml", ["default", "dual"])
def test_shifts_are_synchronous_at_solver_level(toml: str, default_toml: Path) -> None:
    """Check 2: loss-free, the pinion speed at the end of stage k equals that at the start of k+1 (1e-6)."""
    params = load_params(default_toml if toml == "default" else DUAL_TOML)
    assert max(shift_mismatches(params)) < 1e-12
    stages = resolve_stages(params)
    model = make_model(params, None, dtype=jnp.float64, lossless=True)
    for a, b in itertools.pairwise(stages):
        for rpm in (700.0, 1600.0, 2300.0):
            end = _solve(model, 300.0, RPM(rpm), a.lam_end, a.index)
            start = _solve(model, 300.0, RPM(rpm), b.lam_start, b.index)
            w_end, w_start = float(end.omega_pin), float(start.omega_pin)
            assert abs(w_end - w_start) <= 1e-6 * abs(w_end), (a.index, rpm, w_end, w_start)


def test_given_k_that_breaks_synchronism_names_the_key(default_toml: Path) -> None:
    text = default_toml.read_text()
    bad = _with_stage_key(text, 2, "k = 0.1667")
    with pytest.raises(ConfigError, match=r"transmission\.stages\[1\]\.k.*synchronous value is 0\.1666"):
        resolve_stages(load_params_text(bad, "bad.toml"))
    good = _with_stage_key(text, 2, "k = 0.16666666666666666")
    assert resolve_stages(load_params_text(good, "good.toml"))[1].k == pytest.approx(1 / 6, rel=1e-15)


def test_layout_errors_name_the_key(default_toml: Path) -> None:
    text = default_toml.read_text()
    no_tau = text.replace("tau = -0.125 ", "# tau removed ", 1)
    with pytest.raises(ConfigError, match=r"transmission\.stages\[1\]\.tau"):
        resolve_stages(load_params_text(no_tau, "x.toml"))
    parts = text.split("[[transmission.stages]]\n")
    parts[2] = parts[2].replace("lam_start = -1.0", "lam_start = -0.5", 1)
    with pytest.raises(ConfigError, match=r"transmission\.stages\[1\]\.lam_start"):
        resolve_stages(load_params_text("[[transmission.stages]]\n".join(parts), "x.toml"))


def test_dual_stage_file_is_the_seed_layout_with_default_sections(default_toml: Path) -> None:
    dual = load_params(DUAL_TOML)
    st = resolve_stages(dual)
    assert [s.member for s in st] == ["carrier", "sun"]
    assert st[1].tau == 0.1
    assert st[1].k == pytest.approx(-1.0 / 3.0, rel=1e-12)
    default = load_params(default_toml)
    for section in set(default.raw) - {"machine", "transmission"}:
        assert dual.raw.get(section) == default.raw[section], (
            f"[{section}] of dual-stage.toml differs from default.toml: run python -m jaxcvt.transmission.dualstage"
        )
    assert load_params_text(dual_stage_text(default_toml.read_text()), "generated").raw == dual.raw
    # spread 5 in the sun stage: 10 -> 50 km/h at 1600 rpm
    v_shift, v_top = shift_speeds(dual, RPM(1600))[0], top_speed(dual, RPM(1600))
    assert v_top / v_shift == pytest.approx(5.0, rel=1e-12)
    assert units.m_s_to_kmh(v_top) == pytest.approx(50.0, abs=0.1)


# ---------------------------------------------------------------- the default machine's design (item 8)


def test_top_speed_50_kmh_at_1600_rpm(default_toml: Path) -> None:
    v = units.m_s_to_kmh(top_speed(load_params(default_toml), RPM(1600.0)))
    assert v == pytest.approx(50.0, abs=0.05)


def test_first_shift_inside_band_from_1100_to_1900_rpm(default_toml: Path) -> None:
    params = load_params(default_toml)
    for rpm in (1100.0, 1600.0, 1900.0):
        v = units.m_s_to_kmh(shift_speeds(params, RPM(rpm))[0])
        assert 6.5 <= v <= 12.5, (rpm, v)


def test_hst_power_share_within_half(default_toml: Path) -> None:
    """Loss-free share of engine power through the HST, from the solver: -T_u2*omega_u2 / (T_ice*omega_ice)."""
    params = load_params(default_toml)
    stages = resolve_stages(params)
    lam1 = (np.arange(201) - 100) / 100.0
    K = len(stages)
    lam = np.tile(lam1, K)
    stage = np.repeat(np.arange(K), lam1.size).astype(np.int32)
    model = make_model(params, None, dtype=jnp.float64, lossless=True)
    T_ice, w_ice = 100.0, RPM(1600.0)  # far below every limit
    fn = jax.jit(jax.vmap(solve_point, in_axes=(None, None, None, 0, 0)))
    out = fn(model, T_ice, w_ice, jnp.asarray(lam), jnp.asarray(stage))
    limited = (np.asarray(out.limits) & 15) != 0
    phi = -np.asarray(out.T_u2) * np.asarray(out.omega_u2) / (T_ice * w_ice)
    later = stage > 0
    assert not np.any(limited[later])
    assert np.max(np.abs(phi[later])) <= 0.5 + 1e-9
    # stage 1 above half its shift speed (lam = +1 is geared neutral: phi -> -inf there)
    w_shift = lossless_pinion_speed(params, w_ice, stages[0].lam_end, 0)
    first = (stage == 0) & (np.asarray(out.omega_pin) >= 0.5 * w_shift)
    assert np.count_nonzero(first) >= 50
    assert not np.any(limited[first])
    assert np.max(np.abs(phi[first])) <= 0.5 + 1e-9
    # the formula of docs/model.md#why-four-stages at the first shift: phi = 1 - w_mech / w_out
    w_mech = lossless_pinion_speed(params, w_ice, 0.0, 0)
    at_shift = (stage == 0) & (lam == stages[0].lam_end)
    assert phi[at_shift][0] == pytest.approx(1.0 - w_mech / w_shift, rel=1e-9)
    assert phi[at_shift][0] == pytest.approx(0.5, rel=1e-9)


def test_units_inside_their_speed_limits_over_the_grid(default_toml: Path) -> None:
    params = load_params(default_toml)
    hy, g = params.hydrostatic, params.grid
    for st in resolve_stages(params):
        for lam in (st.lam_start, st.lam_end, 0.5 * (st.lam_start + st.lam_end)):
            w_u2 = abs(lam) * hy.D_u1 / hy.D_u2 * abs(params.transmission.tau_OG) * g.omega_ice_max
            assert w_u2 <= hy.omega_u2_max
    assert abs(params.transmission.tau_OG) * g.omega_ice_max <= hy.omega_u1_max
    # catalogue: 145 cc in the 450-bar series; the limits chosen are below the 125 cc A4VG's 2850 rpm
    assert hy.omega_u1_max <= RPM(2850.0) and hy.omega_u2_max <= RPM(2850.0)


def _full_load_points(params: Params, rpm: float, v_kmh: np.ndarray, stage: int = 0) -> tuple[PointState, float]:
    """Solve (with the committed nets) the net full-load engine torque at ``rpm`` for the loss-free lam of ``v_kmh``."""
    from jaxcvt.hydro.snn import load_nets
    from jaxcvt.prep import parasitic_power

    eng, par, dl = params.engine, params.parasitic, params.driveline
    w = RPM(rpm)
    T_fl = float(np.interp(w, np.asarray(eng.full_load_speed), np.asarray(eng.full_load_torque)))
    P_par = sum(float(parasitic_power(w, r)) for r in (par.precharge, par.lube, par.cooling))
    st = resolve_stages(params)[stage]
    w0 = lossless_pinion_speed(params, w, st.lam_start, stage)
    w1 = lossless_pinion_speed(params, w, st.lam_end, stage)
    w_pin = units.kmh_to_m_s(v_kmh) / dl.rolling_radius_rear * dl.rear_axle_ratio
    lam = st.lam_start + (st.lam_end - st.lam_start) * (w_pin - w0) / (w1 - w0)  # linear in lam (A.2)
    model = make_model(params, load_nets(dtype=jnp.float64), dtype=jnp.float64)
    solve = jax.jit(jax.vmap(solve_point, in_axes=(None, 0, 0, 0, 0)))
    n = lam.size
    out = solve(model, jnp.full(n, T_fl - P_par / w), jnp.full(n, w), jnp.asarray(lam), jnp.full(n, stage, jnp.int32))
    return out, T_fl * w


def test_rim_force_at_the_pressure_limit_covers_the_seeds_heaviest_pulls(default_toml: Path) -> None:
    """>= 135 kN at the rims below 5 km/h at full load (120 kN at the drawbar at 40-55 % slip, docs/model.md)."""
    params = load_params(default_toml)
    dl = params.driveline
    rim = lambda T_pin: T_pin * dl.rear_axle_ratio / dl.rolling_radius_rear * dl.eta_m**3  # noqa: E731
    assert rim(pinion_torque_at_pressure_limit(params, 0.5, 0)) >= 135e3  # loss-free
    v_kmh = np.array([0.5, 1.0, 2.0, 3.0, 4.0, 4.5])
    out, _ = _full_load_points(params, 1800.0, v_kmh)
    F = rim(np.asarray(out.T_pin))
    v = units.m_s_to_kmh(np.asarray(ground_speed(params, np.asarray(out.omega_pin))))
    assert np.all(np.asarray(out.converged)) and np.all(v < 5.0), v
    assert np.all(F >= 135e3), F
    bits = np.asarray(out.limits)
    assert np.all(bits[:-1] & 4) and not np.any(bits & 8)  # the pressure branch acts, the wheel-torque one never
    # the wheel-torque limit sits above what p_max allows: it never cuts the pull
    T_wheels = np.asarray(out.T_pin) * dl.rear_axle_ratio * dl.eta_m ** min(dl.n_gears_2wd, dl.n_gears_4wd)
    assert np.all(T_wheels < params.limits.T_wheels_max)


def test_wheel_power_share_at_maximum_power_from_6_to_12_kmh(default_toml: Path) -> None:
    """76-85 % of the engine's gross power on the wheels at max power (1800 rpm), 2WD driveline, 6-12 km/h."""
    params = load_params(default_toml)
    dl = params.driveline
    v_kmh = np.linspace(6.0, 12.5, 14)
    shares, speeds = [], []
    for stage in (0, 1):
        sel = v_kmh[v_kmh < 11.2] if stage == 0 else v_kmh[v_kmh > 11.3]  # first shift at 1800 rpm: 11.25 km/h
        out, P_gross = _full_load_points(params, 1800.0, sel, stage)
        assert not np.any(np.asarray(out.limits) & (4 | 8 | 128))
        shares.append(np.asarray(out.T_pin) * np.asarray(out.omega_pin) * dl.eta_m**dl.n_gears_2wd / P_gross)
        speeds.append(units.m_s_to_kmh(np.asarray(ground_speed(params, np.asarray(out.omega_pin)))))
    v = np.concatenate(speeds)
    inside = (v >= 6.0) & (v <= 12.0)  # losses move the solved speed 2-3 % below the loss-free one
    share = np.concatenate(shares)[inside]
    assert share.size >= 12
    assert np.all((share >= 0.76) & (share <= 0.85)), share
