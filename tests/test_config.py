"""The parameter file: typed, validated, errors naming the key and the file."""

from __future__ import annotations

import math
import re

import pytest

from jaxcvt import units
from jaxcvt.config import load_params, load_params_text
from jaxcvt.errors import ConfigError


def test_default_loads_in_si(default_toml):
    p = load_params(default_toml)
    assert p.hydrostatic.p_max == pytest.approx(45e6)
    assert p.hydrostatic.D_u1 == pytest.approx(175e-6)
    assert p.hydrostatic.omega_u1_max == pytest.approx(2700 * 2 * math.pi / 60)
    assert p.engine.P_max == pytest.approx(230e3)
    assert len(p.transmission.stages) == 4
    assert p.transmission.stages[0].member == "carrier"
    assert math.isnan(p.transmission.stages[1].k)
    assert p.source.endswith("default.toml")
    assert "[grid]" in p.text


def test_every_number_has_a_source_or_estimate(default_toml):
    """Each numeric assignment in the default carries 'source:' or 'estimate' on its line or its comment block."""
    lines = default_toml.read_text().splitlines()
    block_comment = ""
    for i, line in enumerate(lines, 1):
        s = line.strip()
        if s.startswith("#"):
            block_comment += s
            continue
        if not s:
            block_comment = ""
            continue
        if s.startswith("["):
            block_comment = ""
            continue
        key, _, value = s.partition("=")
        if re.match(r"\s*[\[\-0-9.]", value.split("#")[0]):
            comment = line.split("#", 1)[1] if "#" in line else ""
            assert "source" in comment or "estimate" in comment or "estimate" in block_comment, (
                f"default.toml line {i}: {key.strip()} has no source or 'estimate'"
            )


def _mutate(default_toml, old: str, new: str) -> str:
    text = default_toml.read_text()
    assert old in text
    return text.replace(old, new, 1)


def test_unknown_key_named(default_toml):
    text = _mutate(default_toml, "p_max_bar = 450", "p_max_bar = 450\np_maximum_bar = 450")
    with pytest.raises(ConfigError, match=r"my.toml.*unknown key.*'hydrostatic\.p_maximum_bar'"):
        load_params_text(text, "my.toml")


def test_missing_key_named(default_toml):
    text = _mutate(default_toml, "p_max_bar = 450", "")
    with pytest.raises(ConfigError, match=r"my.toml.*missing key 'hydrostatic\.p_max_bar'"):
        load_params_text(text, "my.toml")


def test_out_of_range_named(default_toml):
    text = _mutate(default_toml, "eta_OG = 0.97", "eta_OG = 1.2")
    with pytest.raises(ConfigError, match=r"my.toml.*'transmission\.eta_OG' = 1\.2.*outside"):
        load_params_text(text, "my.toml")


def test_wrong_type_named(default_toml):
    text = _mutate(default_toml, "n_T = 161", 'n_T = "many"')
    with pytest.raises(ConfigError, match=r"'grid\.n_T' must be an integer"):
        load_params_text(text, "my.toml")


def test_bad_choice_and_stage_key(default_toml):
    text = _mutate(default_toml, 'member = "carrier"', 'member = "ring"')
    with pytest.raises(ConfigError, match=r"transmission\.stages\[0\]\.member"):
        load_params_text(text, "my.toml")


def test_not_toml_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        load_params_text("[x\n", "bad.toml")
    with pytest.raises(ConfigError, match="not found"):
        load_params(tmp_path / "nope.toml")


def edit_key(text: str, section: str, key: str, value: str) -> str:
    """``text`` with ``key`` of the TOML table ``[section]`` set to ``value`` (the key must be there once)."""
    lines = text.splitlines(keepends=True)
    start = lines.index(f"[{section}]\n")
    for i in range(start + 1, len(lines)):
        if lines[i].startswith("["):
            break
        if re.match(rf"{re.escape(key)}\s*=", lines[i]):
            comment = lines[i].split("#", 1)[1] if "#" in lines[i] else "\n"
            lines[i] = f"{key} = {value}  #{comment}"
            return "".join(lines)
    raise AssertionError(f"key {key!r} not in [{section}]")


#: Estimation-only keys (section, key, new value, attribute path, parsed value): they must not change the hash.
ESTIMATION_EDITS = [
    ("machine", "name", '"another tractor"', "machine.name", "another tractor"),
    ("estimate", "V_grd_min_kmh", "0.8", "estimate.V_grd_min", 0.8 / 3.6),
    ("estimate", "slip_fit_max", "0.35", "estimate.slip_fit_max", 0.35),
    ("prep", "cutoff", "2.0", "prep.cutoff", 2.0),
    ("prep", "v_grd_source", '"vds"', "prep.v_grd_source", "vds"),
    ("can", "engine_source", "17", "can.engine_source", 17),
    ("can", "tp_max_sessions", "8", "can.tp_max_sessions", 8),
    ("traction", "Bn", "45.0", "traction.Bn", 45.0),
]
#: Table-shaping keys: each must change the hash.
SHAPING_EDITS = [
    ("hydrostatic", "p_max_bar", "420", "hydrostatic.p_max", 420e5),
    ("hydrostatic", "D_u2_cc", "150", "hydrostatic.D_u2", 150e-6),
    ("transmission", "eta_gw", "0.96", "transmission.eta_gw", 0.96),
    ("driveline", "rear_axle_ratio", "19.5", "driveline.rear_axle_ratio", 19.5),
    ("limits", "T_wheels_max", "110000", "limits.T_wheels_max", 110000.0),
    ("grid", "n_T", "101", "grid.n_T", 101),
    ("grid", "toll", "1e-7", "grid.toll", 1e-7),
]


def _attr(params: object, dotted: str) -> object:
    for part in dotted.split("."):
        params = getattr(params, part)
    return params


@pytest.mark.parametrize(("section", "key", "value", "attr", "parsed"), ESTIMATION_EDITS)
def test_digest_ignores_estimation_keys(default_toml, section, key, value, attr, parsed):
    p = load_params(default_toml)
    q = load_params_text(edit_key(p.text, section, key, value), "edited.toml")
    assert _attr(q, attr) == pytest.approx(parsed) and _attr(q, attr) != _attr(p, attr)  # the edit took
    assert p.tables_digest(b"nets") == q.tables_digest(b"nets")


@pytest.mark.parametrize(("section", "key", "value", "attr", "parsed"), SHAPING_EDITS)
def test_digest_changes_with_table_shaping_keys(default_toml, section, key, value, attr, parsed):
    p = load_params(default_toml)
    q = load_params_text(edit_key(p.text, section, key, value), "edited.toml")
    assert _attr(q, attr) == pytest.approx(parsed) and _attr(q, attr) != _attr(p, attr)
    assert p.tables_digest(b"nets") != q.tables_digest(b"nets")


def test_digest_changes_with_the_nets_and_a_stage(default_toml):
    p = load_params(default_toml)
    assert p.tables_digest(b"nets-a") != p.tables_digest(b"nets-b")
    q = load_params_text(p.text.replace("tau = -0.125", "tau = -0.13", 1), "edited.toml")
    assert q.transmission.stages[1].tau == -0.13
    assert p.tables_digest() != q.tables_digest()


def test_units_round_trip():
    for unit in ("rpm", "km/h", "bar", "cc", "l/h", "degC", "kN", "percent"):
        assert units.to_unit(units.from_unit(123.25, unit), unit) == pytest.approx(123.25)
    assert units.rpm_to_rad_s(60.0) == pytest.approx(2 * math.pi)
    assert units.kmh_to_m_s(36.0) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="unknown unit"):
        units.from_unit(1.0, "furlong")
