"""The calibration parameters of the parameter file (docs/calibrate.md#the-calibration-parameters).

``[hydrostatic.loss_scale]`` is optional, defaults to 1 and is hashed as resolved: the default file, the
file without the section and a file that writes other defaults explicitly give one hash; at the defaults
the solver reproduces the golden points (checked here point by point with the direct solver, without a
table build); a scale acts as ``eta = eta_net ** k`` on the converged efficiencies.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcvt.config import load_params, load_params_text
from jaxcvt.errors import ConfigError
from jaxcvt.hydro.snn import load_nets, snn_eval
from jaxcvt.transmission.model import make_model, scale_efficiency, solve_point

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "tables" / "default.toml"
GOLDEN = ROOT / "tables" / "golden.csv"
SECTION = re.compile(r"\[hydrostatic\.loss_scale\]\n(#[^\n]*\n)*((vol|mec)_u[12] = [^\n]*\n)+")


def _without_section(text: str) -> str:
    out, n = SECTION.subn("", text)
    assert n == 1
    return out


def test_loss_scale_defaults_and_hash_as_resolved() -> None:
    p = load_params(DEFAULT)
    assert p.hydrostatic.loss_scale.as_tuple() == (1.0, 1.0, 1.0, 1.0)
    q = load_params_text(_without_section(p.text), "no-section.toml")
    assert q.hydrostatic.loss_scale == p.hydrostatic.loss_scale
    assert q.tables_digest(b"nets") == p.tables_digest(b"nets")
    # a defaulted key written out, or an integer where the default is a float: the same resolved value
    r = load_params_text(p.text.replace("batch_size = 4096 ", "", 1).replace("vol_u1 = 1.0", "vol_u1 = 1"), "r.toml")
    assert r.grid.batch_size == 4096 and r.tables_digest(b"nets") == p.tables_digest(b"nets")
    moved = load_params_text(p.text.replace("vol_u1 = 1.0", "vol_u1 = 1.6"), "moved.toml")
    assert moved.hydrostatic.loss_scale.vol_u1 == 1.6
    assert moved.tables_digest(b"nets") != p.tables_digest(b"nets")


@pytest.mark.parametrize(("value", "match"), [("0.2", "outside its physical range"), ('"big"', "must be a number")])
def test_loss_scale_range_and_type(value: str, match: str) -> None:
    text = DEFAULT.read_text().replace("mec_u2 = 1.0", f"mec_u2 = {value}")
    with pytest.raises(ConfigError, match=rf"hydrostatic\.loss_scale\.mec_u2.*{match}|{match}.*mec_u2"):
        load_params_text(text, "bad.toml")


def test_scale_efficiency_is_exact_at_one_and_differentiable() -> None:
    eta = jnp.asarray([0.5, 0.93, 1.0], jnp.float64)
    assert np.array_equal(np.asarray(scale_efficiency(eta, 1.0)), np.asarray(eta))
    np.testing.assert_allclose(scale_efficiency(eta, 1.6), np.asarray(eta) ** 1.6, rtol=1e-14)
    d = jax.vmap(jax.grad(lambda k, e: scale_efficiency(e, k)), in_axes=(None, 0))(jnp.asarray(1.0), eta)
    np.testing.assert_allclose(d, np.asarray(eta) * np.log(np.asarray(eta)), rtol=1e-14, atol=1e-300)


def _golden_rows(n: int) -> list[dict[str, str]]:
    body = [line for line in GOLDEN.read_text().splitlines() if not line.startswith("#")]
    rows = [r for r in csv.DictReader(body) if r["converged"] == "1"]
    return rows[:: max(1, len(rows) // n)][:n]


def test_defaults_reproduce_the_golden_points_with_the_direct_solver() -> None:
    """At the defaults the loss scale changes nothing: 40 golden points solved directly, float32."""
    params = load_params(DEFAULT)
    model = make_model(params, load_nets(), dtype=jnp.float32)
    rows = _golden_rows(40)
    args = [jnp.asarray([float(r[c]) for r in rows], jnp.float32) for c in ("T_ice", "omega_ice", "lam")]
    stage = jnp.asarray([int(r["stage"]) - 1 for r in rows], jnp.int32)
    out = jax.jit(jax.vmap(solve_point, in_axes=(None, 0, 0, 0, 0)))(model, *args, stage)
    for name, floor in (("omega_pin", 1.0), ("T_pin", 1.0), ("p", 1e4), ("eta_vol_u1", 1e-3), ("eta_mec_u2", 1e-3)):
        want = np.asarray([float(r[name]) for r in rows])
        got = np.asarray(getattr(out, name), dtype=np.float64)
        rel = np.abs(got - want) / np.maximum(np.maximum(np.abs(want), np.abs(got)), floor)
        assert rel.max() <= 1e-4, (name, rel.max())
    assert np.array_equal(np.asarray(out.limits), [int(r["limits"]) for r in rows])


def test_loss_scale_acts_on_the_converged_efficiencies() -> None:
    """With vol_u1 = 1.6 and mec_u2 = 1.3 the converged eta are the nets' values at the state, to those powers."""
    text = DEFAULT.read_text().replace("vol_u1 = 1.0", "vol_u1 = 1.6").replace("mec_u2 = 1.0", "mec_u2 = 1.3")
    params = load_params_text(text, "scaled.toml")
    nets = load_nets(dtype=jnp.float64)
    model = make_model(params, nets, dtype=jnp.float64)._replace(toll=jnp.asarray(1e-13))
    base = make_model(load_params(DEFAULT), nets, dtype=jnp.float64)._replace(toll=jnp.asarray(1e-13))
    s = solve_point(model, 600.0, 160.0, -0.4, 0)
    s0 = solve_point(base, 600.0, 160.0, -0.4, 0)
    assert bool(s.converged) and int(s.limits) & 0xEF == 0
    x1 = jnp.stack([jnp.abs(s.p), 0.4, jnp.abs(s.omega_u1)])
    x2 = jnp.stack([jnp.abs(s.p), jnp.abs(s.omega_u2)])
    np.testing.assert_allclose(s.eta_vol_u1, snn_eval(nets.eta_vol_u1, x1)[0] ** 1.6, rtol=1e-9)
    np.testing.assert_allclose(s.eta_mec_u1, snn_eval(nets.eta_mec_u1, x1)[0], rtol=1e-9)
    np.testing.assert_allclose(s.eta_mec_u2, snn_eval(nets.eta_mec_u2, x2)[0] ** 1.3, rtol=1e-9)
    # more leakage in U1 lowers the pinion speed at the same swash, more friction in U2 the torque
    assert float(s.omega_pin) != float(s0.omega_pin) and float(s.eta_total) < float(s0.eta_total)


def test_known_answer_machine_edits_the_default_file_or_says_why() -> None:
    """The experiment's "true" machine: every edit lands exactly once, else a clear error (never the default
    machine silently passing for the true one)."""
    from jaxcvt.calibrate.space import KNOWN_ANSWER_EDITS, coarse_grid_text, known_answer_text
    from jaxcvt.config import DEFAULT_PARAMS_PATH, load_params_text
    from jaxcvt.errors import ConfigError

    text = DEFAULT_PARAMS_PATH.read_text()
    true = load_params_text(known_answer_text(text), "true")
    assert true.transmission.eta_gw == 0.955
    assert all(new in known_answer_text(text) for _, new in KNOWN_ANSWER_EDITS)
    with pytest.raises(ConfigError, match=r"eta_gw = 0\.97"):
        known_answer_text(text.replace("eta_gw = 0.97 ", "eta_gw = 0.96 "))
    assert load_params_text(coarse_grid_text(text), "coarse").grid.n_T == 41
    with pytest.raises(ConfigError, match="n_T"):
        coarse_grid_text(text.replace("n_T = ", "# n_T = "))
