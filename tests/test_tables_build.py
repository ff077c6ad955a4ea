"""Real table builds on small grids: schema (read with plain h5py), the section-7 checks, the
inverse against the forward tables, planted violations, the limit branches, provenance, cache."""

from __future__ import annotations

import re
import shutil
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest
from test_config import ESTIMATION_EDITS, SHAPING_EDITS, edit_key

from jaxcvt.config import Params, load_params_text
from jaxcvt.errors import TableError
from jaxcvt.tables.build import build_or_load_cached, build_tables, table_digest
from jaxcvt.tables.checks import DTYPE_FLOORS, STANDSTILL_OMEGA_PIN, run_checks
from jaxcvt.tables.store import INVERSE_FIELDS, ROOT_ATTRS, STAGE_FIELDS, open_tables, solver_code

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "tables" / "default.toml"
DUAL = ROOT / "tables" / "dual-stage.toml"


def small_text(src: Path, n: int = 9, edits: dict[str, str] | None = None) -> str:
    """The parameter file ``src`` with an n x n (T_ice, omega_ice) grid and optional key edits."""
    text = src.read_text()
    for key, value in {"n_T": str(n), "n_omega": str(n), **(edits or {})}.items():
        text, count = re.subn(rf"(?m)^{re.escape(key)}\s*=\s*[^#\n]+", f"{key} = {value} ", text)
        assert count == 1, f"{key} not found exactly once in {src}"
    return text


def small_params(src: Path, n: int = 9, edits: dict[str, str] | None = None) -> Params:
    return load_params_text(small_text(src, n, edits), f"{src.name} (small grid)")


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    cache: dict[tuple[object, ...], Path] = {}
    folder = tmp_path_factory.mktemp("tables")

    def make(src: Path = DEFAULT, dtype: str = "float32", lossless: bool = False, **edits: str) -> Path:
        key = (src, dtype, lossless, tuple(sorted(edits.items())))
        if key not in cache:
            out = folder / f"{src.stem}-{dtype}-{int(lossless)}-{len(cache)}.h5"
            build_tables(small_params(src, edits=edits), out, dtype=dtype, lossless=lossless, progress=False)
            cache[key] = out
        return cache[key]

    return make


def test_schema_read_with_plain_h5py(build: Callable[..., Path]) -> None:
    path = build()
    params = small_params(DEFAULT)
    with h5py.File(path, "r") as h5:
        a = h5.attrs
        assert set(ROOT_ATTRS) <= set(a)
        assert a["format"] == "jaxcvt-tables" and a["format_version"] == 1
        assert a["params_sha256"] == table_digest(params)
        assert a["params_toml"] == params.text
        assert a["dtype"] == "float32" and not a["lossless"] and a["toll"] == 1e-6 and a["max_iter"] == 100
        assert a["n_stages"] == 4
        nT, nW, nL = 9, 9, 201
        assert h5["axes/T_ice"].shape == (nT,) and h5["axes/T_ice"].attrs["units"] == "N m"
        assert h5["axes/omega_ice"].attrs["units"] == "rad/s"
        assert h5["axes/omega_ice"][0] == pytest.approx(700 * np.pi / 30, rel=1e-6)
        lam = h5["axes/lam"][...]
        assert lam[100] == 0.0 and lam[0] == -1.0 and lam[-1] == 1.0
        for k in range(1, 5):
            g = h5[f"stage{k}"]
            for key in ("member", "tau", "k", "lam_start", "lam_end", "sweep"):
                assert key in g.attrs
            assert g.attrs["sweep"] == ("descending" if g.attrs["lam_start"] > g.attrs["lam_end"] else "ascending")
            for name, spec in STAGE_FIELDS.items():
                ds = g[name]
                assert ds.shape == (nT, nW, nL), name
                assert ds.attrs["units"] == spec.units and len(ds.attrs["description"]) > 5
                assert ds.compression is not None
        assert h5["stage1"].attrs["member"] == "carrier" and np.isnan(h5["stage1"].attrs["tau"])
        assert h5["stage2"].attrs["tau"] == pytest.approx(-0.125)
        assert h5["stage1/converged"].dtype == np.bool_ and h5["stage1/limits"].dtype == np.int32
        inv = h5["inverse"]
        w = inv["omega_pin"][...]
        assert w[0] == 0.0 and np.allclose(np.diff(w), 5 * np.pi / 30, rtol=1e-5)
        for name in INVERSE_FIELDS:
            assert inv[name].shape == (nT, nW, w.size) and "units" in inv[name].attrs
        pa = h5["params"].attrs
        assert pa["p_max"] == 45e6 and pa["D_u1"] == pytest.approx(175e-6) and pa["rear_axle_ratio"] == 18.92
        for key in ("omega_u1_max", "omega_u2_max", "T_wheels_max", "rolling_radius_rear", "tau_I", "tau_OG",
                    "tau_RU2", "D_u2"):  # fmt: skip
            assert key in pa


def test_every_section7_check_passes_on_a_small_default_build(build: Callable[..., Path]) -> None:
    results = run_checks(build(), n_sub=9, n_sample=500)
    assert [r.number for r in results] == list(range(8))
    failed = [f"{r.number} {r.name}: {r.detail}" for r in results if r.passed is not True]
    assert not failed, failed


def test_lossless_float64_table_balances_power(build: Callable[..., Path]) -> None:
    path = build(dtype="float64", lossless=True)
    with h5py.File(path) as h5:
        W = h5["axes/omega_ice"][...][None, :, None]
        worst = 0.0
        for k in range(1, 5):
            g = h5[f"stage{k}"]
            free = ((g["limits"][...] & 15) == 0) & g["converged"][...]
            P_in = g["T_ice_effective"][...] * W
            P_out = g["T_pin"][...] * g["omega_pin"][...]
            rel = np.abs(P_out - P_in) / np.maximum(np.abs(P_in), W)
            worst = max(worst, float(rel[free].max()))
            assert free.mean() > 0.5  # not vacuous: most points are unlimited
            np.testing.assert_allclose(g["eta_total"][...][free & (P_in > 0)], 1.0, rtol=1e-5)
    assert worst <= 1e-5
    results = {r.number: r for r in run_checks(path, recompute=False)}
    assert all(results[n].passed for n in (0, 1, 2, 3, 4, 5, 6)), [r.detail for r in results.values()]


def test_float32_and_float64_tables_agree(build: Callable[..., Path]) -> None:
    with h5py.File(build()) as a, h5py.File(build(dtype="float64")) as b:
        n_cmp = 0
        for k in range(1, 5):
            ga, gb = a[f"stage{k}"], b[f"stage{k}"]
            la, lb = ga["limits"][...], gb["limits"][...]
            # skip points flagged backwards (pinion standstill) or mode-mismatch (256: not physical)
            ok = ga["converged"][...] & gb["converged"][...] & ((la & 288) == 0) & ((lb & 288) == 0)
            assert np.mean(la == lb) > 0.999
            ok &= (la == lb) & (np.abs(gb["omega_pin"][...]) >= STANDSTILL_OMEGA_PIN)
            n_cmp += int(ok.sum())
            drives = np.broadcast_to(a["axes/T_ice"][...][:, None, None] > 0, ok.shape)
            for name, floor in DTYPE_FLOORS.items():
                sel = ok & drives if name == "eta_total" else ok  # as check 7: eta where the engine drives
                x = ga[name][...].astype(np.float64)[sel]
                y = gb[name][...][sel]
                rel = np.abs(x - y) / np.maximum(np.maximum(np.abs(x), np.abs(y)), floor)
                assert rel.max() <= 1e-4, (k, name, rel.max())
        assert n_cmp > 0.95 * 4 * 9 * 9 * 201


def test_inverse_table_inverts_the_forward_tables(build: Callable[..., Path]) -> None:
    with open_tables(build()) as t:
        inv = t.read_inverse()
        w_axis = inv["omega_pin"].astype(np.float64)
        stage = inv["stage"]
        reach = stage > 0
        assert reach.mean() > 0.5
        for name in ("T_pin", "lam", "eta_total", "p"):
            assert np.isnan(inv[name][~reach]).all() and np.isfinite(inv[name][reach]).all()
        assert not inv["converged"][~reach].any() and (inv["limits"][~reach] == 0).all()
        rng = np.random.default_rng(0)
        cells = np.argwhere(reach)
        for iT, iW, iP in cells[rng.choice(len(cells), 400, replace=False)]:
            k = int(stage[iT, iW, iP])
            g = t.stage(k)
            w_row = g["omega_pin"][iT, iW].astype(np.float64)
            T_row = g["T_pin"][iT, iW].astype(np.float64)
            lam_inv = float(inv["lam"][iT, iW, iP])
            # the forward curve evaluated at the inverse's lam gives back the axis speed and the torque
            assert np.interp(lam_inv, t.lam, w_row) == pytest.approx(w_axis[iP], rel=1e-4, abs=1e-3)
            assert np.interp(lam_inv, t.lam, T_row) == pytest.approx(float(inv["T_pin"][iT, iW, iP]), rel=1e-4, abs=0.1)
            sa = t.stage_attrs(k)
            assert min(sa["lam_start"], sa["lam_end"]) <= lam_inv <= max(sa["lam_start"], sa["lam_end"])
        overlap = (inv["limits"] & 64) != 0
        # an overlap node is covered by the next stage too, and the lower one is stored
        for iT, iW, iP in np.argwhere(overlap)[:50]:
            k = int(stage[iT, iW, iP])
            nxt = t.stage(k + 1)["omega_pin"][iT, iW]
            assert nxt.min() <= w_axis[iP] <= nxt.max()


def _plant(src: Path, dst: Path, fn: Callable[[h5py.File], None]) -> Path:
    shutil.copy(src, dst)
    with h5py.File(dst, "a") as h5:
        fn(h5)
    return dst


def _set(h5: h5py.File, name: str, index: tuple[int, int, int], value: float | bool) -> None:
    ds = h5[name]
    a = ds[...]
    a[index] = value
    ds[...] = a


def _power_gain(h5: h5py.File, stage: int, index: tuple[int, int, int], ratio: float) -> None:
    """Set T_pin at one point so that T_pin * omega_pin = ratio * T_ice_effective * omega_ice."""
    g = h5[f"stage{stage}"]
    P_in = float(g["T_ice_effective"][index]) * float(h5["axes/omega_ice"][index[1]])
    _set(h5, f"stage{stage}/T_pin", index, ratio * P_in / float(g["omega_pin"][index]))


@pytest.mark.parametrize(
    ("number", "plant"),
    [
        (0, lambda h5: _set(h5, "stage2/T_u1", (3, 3, 50), np.nan)),
        (3, lambda h5: _set(h5, "stage3/omega_pin", (2, 4, 100), h5["stage3/omega_pin"][2, 4, 102])),
        # a fold flagged (bit 512) where the engine drives: check 3 allows folds only in overrun
        (3, lambda h5: _set(h5, "stage2/limits", (8, 4, 100), h5["stage2/limits"][8, 4, 100] | 512)),
        # check 4 recomputes the efficiency from the torques and speeds: a stored eta_total is not trusted
        (4, lambda h5: _power_gain(h5, 4, (7, 5, 150), 1.02)),
        # more power out than in, in overrun (P_ice < 0: the pinion must put in more than the engine gets)
        (4, lambda h5: _power_gain(h5, 2, (0, 4, 100), 0.98)),
        (5, lambda h5: _set(h5, "stage2/p", (8, 0, 20), 1.001 * h5["params"].attrs["p_max"])),
        (5, lambda h5: _set(h5, "stage3/T_ice_effective", (8, 8, 60), 0.5 * h5["axes/T_ice"][8])),
        (6, lambda h5: _set(h5, "stage1/converged", (4, 4, 4), False)),
    ],
)
def test_checker_catches_a_planted_violation(
    build: Callable[..., Path], tmp_path: Path, number: int, plant: Callable[[h5py.File], None]
) -> None:
    clean = {r.number: r.passed for r in run_checks(build(), recompute=False)}
    assert clean[number] is True
    bad = _plant(build(), tmp_path / "bad.h5", plant)
    results = {r.number: r for r in run_checks(bad, recompute=False)}
    assert results[number].passed is False, results[number].detail


@pytest.mark.parametrize(
    ("number", "plant"),
    [
        # check 1 on a loss-free table: one unlimited point off the power balance by 0.1 %
        (1, lambda h5: _set(h5, "stage2/T_pin", (4, 4, 100), 1.001 * h5["stage2/T_pin"][4, 4, 100])),
        # check 2: stage 1 ends (lam = -1, the first entry of the ascending axis) 0.1 % faster than stage 2 starts
        (2, lambda h5: _set(h5, "stage1/omega_pin", (4, 4, 0), 1.001 * h5["stage1/omega_pin"][4, 4, 0])),
    ],
)
def test_lossfree_checks_catch_a_planted_violation(
    build: Callable[..., Path], tmp_path: Path, number: int, plant: Callable[[h5py.File], None]
) -> None:
    path = build(dtype="float64", lossless=True)
    assert {r.number: r.passed for r in run_checks(path, recompute=False)}[number] is True
    bad = _plant(path, tmp_path / "bad.h5", plant)
    results = {r.number: r for r in run_checks(bad, recompute=False)}
    assert results[number].passed is False, results[number].detail


def test_dtype_check_catches_a_planted_solver_change(build: Callable[..., Path], tmp_path: Path) -> None:
    """Check 7 re-solves a sample in the other dtype: a table whose pinion speeds are 1 % off fails it."""

    def scale(h5: h5py.File) -> None:
        for k in range(1, 5):
            ds = h5[f"stage{k}/omega_pin"]
            ds[...] = 1.01 * ds[...]

    bad = _plant(build(), tmp_path / "bad.h5", scale)
    results = {r.number: r for r in run_checks(bad, n_sub=3, n_sample=200)}
    assert results[7].passed is False, results[7].detail


@pytest.mark.parametrize(
    ("edits", "bit"),
    [
        ({"omega_u1_max_rpm": "1800", "omega_u2_max_rpm": "1800"}, 1),
        ({"omega_u1_max_rpm": "2700", "omega_u2_max_rpm": "1500"}, 2),
        ({"T_wheels_max": "60000"}, 8),
    ],
)
def test_each_limit_branch_acts_is_flagged_and_respected(
    build: Callable[..., Path], edits: dict[str, str], bit: int
) -> None:
    path = build(**edits)
    with h5py.File(path) as h5:
        n_bit = sum(int(np.count_nonzero(h5[f"stage{k}/limits"][...] & bit)) for k in range(1, 5))
    assert n_bit > 0, f"bit {bit} never set with {edits}"
    results = {r.number: r for r in run_checks(path, recompute=False)}
    assert results[5].passed, results[5].detail
    assert results[0].passed and results[6].passed


def test_dual_stage_small_build_passes_the_checks(build: Callable[..., Path]) -> None:
    results = run_checks(build(DUAL), n_sub=9, n_sample=300)
    failed = [f"{r.number} {r.name}: {r.detail}" for r in results if r.passed is not True]
    assert not failed, failed


def test_provenance_of_a_real_table(build: Callable[..., Path]) -> None:
    path = build()
    open_tables(path, small_params(DEFAULT)).close()
    other = small_params(DEFAULT, edits={"p_max_bar": "400"})
    with pytest.raises(TableError, match="built for other parameters"):
        open_tables(path, other)
    open_tables(path, other, allow_mismatch=True).close()
    # estimation-only keys do not invalidate the table: it opens against parameters edited there
    text = small_text(DEFAULT)
    for section, key, value, _attr, _parsed in ESTIMATION_EDITS:
        text = edit_key(text, section, key, value)
    estimation_edited = load_params_text(text, "estimation keys edited")
    assert estimation_edited.estimate != small_params(DEFAULT).estimate
    assert estimation_edited.prep != small_params(DEFAULT).prep and estimation_edited.can != small_params(DEFAULT).can
    open_tables(path, estimation_edited).close()
    # every table-shaping key does
    for section, key, value, _attr, _parsed in SHAPING_EDITS:
        shaped = load_params_text(edit_key(small_text(DEFAULT), section, key, value), f"{section}.{key} edited")
        assert table_digest(shaped) != table_digest(small_params(DEFAULT)), (section, key)
        with pytest.raises(TableError, match="built for other parameters"):
            open_tables(path, shaped)


def test_a_table_of_other_solver_code_is_refused_and_rebuilt(tmp_path: Path) -> None:
    params = small_params(DEFAULT, n=3)
    path = build_or_load_cached(params, tmp_path, lossless=True)
    with h5py.File(path, "r") as h5:
        assert h5.attrs["solver_code"] == solver_code() and solver_code().startswith(h5.attrs["jaxcvt_version"])
    with h5py.File(path, "a") as h5:
        h5.attrs["solver_code"] = "0.0+0000000000000000"
    with pytest.raises(TableError, match="built by other solver code"):
        open_tables(path, params)
    open_tables(path, params, allow_mismatch=True).close()
    again = build_or_load_cached(params, tmp_path, lossless=True)
    assert again == path
    with h5py.File(again, "r") as h5:
        assert h5.attrs["solver_code"] == solver_code()


def test_build_or_load_cached_builds_once(tmp_path: Path) -> None:
    params = small_params(DEFAULT, n=3)
    p1 = build_or_load_cached(params, tmp_path, lossless=True)
    mtime = p1.stat().st_mtime_ns
    p2 = build_or_load_cached(params, tmp_path, lossless=True)
    assert p1 == p2 and p2.stat().st_mtime_ns == mtime
    other = small_params(DEFAULT, n=3, edits={"p_max_bar": "400"})
    p3 = build_or_load_cached(other, tmp_path, lossless=True)
    assert p3 != p1 and p3.is_file()
    p1.write_bytes(b"damaged")
    p4 = build_or_load_cached(params, tmp_path, lossless=True)
    assert p4 == p1
    open_tables(p4, params).close()
