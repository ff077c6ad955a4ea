"""Synthetic efficiency maps: plausible shapes, floor counting, HDF5 schema, bad input."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import h5py
import numpy as np
import pytest

from jaxcvt.cli import main
from jaxcvt.config import Params, load_params, load_params_text
from jaxcvt.errors import ConfigError, MapsError
from jaxcvt.hydro.maps import MAP_SCHEMA, HydroMaps, build_maps, read_maps, u1_efficiency, u2_efficiency, write_maps


@pytest.fixture(scope="module")
def params(default_toml: Path) -> Params:
    return load_params(default_toml)


@pytest.fixture(scope="module")
def maps(params: Params) -> HydroMaps:
    return build_maps(params)


def test_axes_follow_the_parameter_file(maps: HydroMaps, params: Params) -> None:
    h = params.hydrostatic
    assert maps.u1_eta_vol.shape == (100, 100, 100) and maps.u2_eta_mec.shape == (100, 100)
    assert maps.u1_p[0] == pytest.approx(2e6) and maps.u1_p[-1] == pytest.approx(h.p_max)
    assert maps.u1_x[0] == pytest.approx(0.1) and maps.u1_x[-1] == 1.0
    assert maps.u1_omega[0] == pytest.approx(0.1 * h.omega_u1_max) and maps.u1_omega[-1] == pytest.approx(
        h.omega_u1_max
    )
    assert maps.u2_omega[-1] == pytest.approx(h.omega_u2_max)


def test_peak_total_efficiency_at_full_stroke_mid_pressure(maps: HydroMaps) -> None:
    total = maps.u1_eta_vol * maps.u1_eta_mec
    i_p, i_x, _ = np.unravel_index(np.argmax(total), total.shape)
    assert 0.88 <= total.max() <= 0.93
    assert i_x == total.shape[1] - 1  # full stroke
    assert 0.25 * maps.u1_p.size < i_p < 0.75 * maps.u1_p.size  # mid pressure
    total2 = maps.u2_eta_vol * maps.u2_eta_mec
    assert 0.88 <= total2.max() <= 0.93


def _raw(maps: HydroMaps, params: Params) -> tuple[np.ndarray, ...]:
    h = params.hydrostatic
    P, X, W = np.meshgrid(maps.u1_p, maps.u1_x, maps.u1_omega, indexing="ij")
    ev1, em1 = u1_efficiency(h, P, X, W)
    P2, W2 = np.meshgrid(maps.u2_p, maps.u2_omega, indexing="ij")
    ev2, em2 = u2_efficiency(h, P2, W2)
    return ev1, em1, ev2, em2


def test_shape_rules(maps: HydroMaps, params: Params) -> None:
    ev1, em1, ev2, em2 = _raw(maps, params)
    # volumetric efficiency falls with pressure and rises with speed (unclipped model, every cell)
    assert np.all(np.diff(ev1, axis=0) < 0) and np.all(np.diff(ev1, axis=2) > 0)
    assert np.all(np.diff(ev2, axis=0) < 0) and np.all(np.diff(ev2, axis=1) > 0)
    # hydromechanical efficiency falls towards low pressure and low displacement
    assert np.all(np.diff(em1, axis=0) > 0) and np.all(np.diff(em1, axis=1) > 0)
    assert np.all(np.diff(em2, axis=0) > 0)
    # and the low-pressure, low-displacement corner is much worse than full stroke at mid pressure
    assert maps.u1_eta_mec[0, 0].max() < maps.u1_eta_mec[50, -1].min() - 0.2


def test_floor_clips_and_counts(maps: HydroMaps, params: Params) -> None:
    floor = params.hydrostatic.eta_map_floor
    raw = dict(zip(("u1/eta_vol", "u1/eta_mec", "u2/eta_vol", "u2/eta_mec"), _raw(maps, params), strict=True))
    assert sum(maps.clipped.values()) > 0  # the default domain has unusable corners
    for key, r in raw.items():
        clipped = getattr(maps, key.replace("/", "_"))
        assert maps.clipped[key] == int(np.count_nonzero(r < floor))
        np.testing.assert_array_equal(clipped, np.maximum(r, floor))
        assert clipped.min() >= floor
    # a higher floor clips more, and exactly the cells below it
    hst = dataclasses.replace(params.hydrostatic, eta_map_floor=0.8)
    higher = build_maps(dataclasses.replace(params, hydrostatic=hst))
    assert higher.clipped["u1/eta_mec"] == int(np.count_nonzero(raw["u1/eta_mec"] < 0.8))
    assert higher.clipped["u1/eta_mec"] > maps.clipped["u1/eta_mec"]


def test_maps_cli_writes_the_schema(tmp_path: Path, capsys: pytest.CaptureFixture[str], maps: HydroMaps) -> None:
    out = tmp_path / "sub" / "maps.h5"
    assert main(["maps", "build", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "substitute" in printed and f"{maps.clipped['u1/eta_mec']} of 1000000" in printed
    with h5py.File(out, "r") as f:
        for key, unit in MAP_SCHEMA.items():
            assert f[key].attrs["units"] == unit
        assert f["u1/eta_vol"].shape == (100, 100, 100) and f["u2/eta_mec"].shape == (100, 100)
        np.testing.assert_array_equal(f["u1/eta_mec"][()], maps.u1_eta_mec)
        assert len(f.attrs["params_sha256"]) == 64 and "jaxcvt_version" in f.attrs
        assert f["u1/eta_mec"].attrs["clipped_to_floor"] == maps.clipped["u1/eta_mec"]
    assert list(out.parent.iterdir()) == [out]  # the temporary file was renamed, none left behind
    back = read_maps(out)
    np.testing.assert_array_equal(back.u2_eta_vol, maps.u2_eta_vol)
    assert back.clipped == maps.clipped


def test_read_maps_rejects_bad_files(tmp_path: Path, maps: HydroMaps) -> None:
    with pytest.raises(MapsError, match="not found"):
        read_maps(tmp_path / "none.h5")
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(MapsError, match="not a readable HDF5"):
        read_maps(tmp_path / "junk.h5")
    good = write_maps(maps, tmp_path / "good.h5")
    with h5py.File(good, "a") as f:
        del f["u2/omega"]
    with pytest.raises(MapsError, match="'/u2/omega' missing"):
        read_maps(good)
    bad = write_maps(maps, tmp_path / "bad.h5")
    with h5py.File(bad, "a") as f:
        f["u1/eta_vol"][3, 4, 5] = 1.5
    with pytest.raises(MapsError, match=r"first at cell \(3, 4, 5\)"):
        read_maps(bad)


def test_parameter_errors_name_the_key(default_toml: Path) -> None:
    text = default_toml.read_text(encoding="utf-8")
    bad = text.replace("C_f = 0.035", "C_f = 0.9", 1)
    with pytest.raises(ConfigError, match=r"hydrostatic\.u1_losses\.C_f"):
        load_params_text(bad, "bad.toml")
    zero_p = load_params_text(text.replace("p_map_min_bar = 20", "p_map_min_bar = 0", 1), "zero.toml")
    with pytest.raises(MapsError, match=r"zero\.toml: hydrostatic\.p_map_min_bar"):
        build_maps(zero_p)
    assert main(["maps", "build", "--params", str(default_toml.parent / "missing.toml"), "--out", "x.h5"]) == 2
