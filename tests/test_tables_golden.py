"""The full default table, rebuilt on CPU as CI does, against the committed golden points; the full
default and dual-stage tables held to every section-7 check and to the design figures.

One build per parameter file per test session: the tables live in a cache folder shared by the
pytest-xdist workers of the session (``build_or_load_cached`` takes a file lock), keyed by the
parameter hash; a fresh session builds afresh.
"""

from __future__ import annotations

import csv
import functools
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from jaxcvt.config import load_params
from jaxcvt.tables.build import build_or_load_cached
from jaxcvt.tables.checks import run_checks
from jaxcvt.tables.info import table_info
from jaxcvt.tables.inverse import combine_stages, invert_block, invert_stage
from jaxcvt.tables.store import INVERSE_FIELDS, open_tables
from jaxcvt.transmission.flags import NOT_MONOTONE

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "tables" / "default.toml"
DUAL = ROOT / "tables" / "dual-stage.toml"
GOLDEN = ROOT / "tables" / "golden.csv"
#: Comparison floors of the golden test: 1e-4 relative to max(|expected|, |got|, floor).
FLOORS = {"omega_pin": 1.0, "T_pin": 1.0, "omega_u1": 1e-2, "omega_u2": 1e-2, "T_u1": 1.0, "T_u2": 1.0, "p": 1e4,
          "eta_vol_u1": 1e-3, "eta_mec_u1": 1e-3, "eta_vol_u2": 1e-3, "eta_mec_u2": 1e-3, "eta_total": 0.1,
          "T_ice_effective": 100.0}  # fmt: skip


# cache_dir and default_table are the session fixtures of tests/conftest.py (one build per session)


@pytest.fixture(scope="session")
def dual_table(cache_dir: Path) -> Path:
    return build_or_load_cached(load_params(DUAL), cache_dir)


def _read_golden() -> tuple[dict[str, str], list[dict[str, str]]]:
    meta: dict[str, str] = {}
    lines = GOLDEN.read_text().splitlines()
    body = []
    for line in lines:
        if line.startswith("#"):
            if "=" in line:
                key, value = line[1:].split("=", 1)
                meta[key.strip()] = value.strip()
        else:
            body.append(line)
    return meta, list(csv.DictReader(body))


def test_default_table_reproduces_the_golden_points(default_table: Path) -> None:
    meta, rows = _read_golden()
    assert len(rows) >= 450
    with open_tables(default_table, load_params(DEFAULT)) as t:
        assert meta["params_sha256"] == t.attrs["params_sha256"], (
            "tables/golden.csv was generated for other parameters or nets; regenerate it with scripts/make_golden.py"
        )
        stages = {int(r["stage"]) for r in rows}
        assert stages == set(range(1, t.n_stages + 1))
        cache = {k: {n: t.stage(k)[n][...] for n in (*FLOORS, "converged", "limits")} for k in stages}
        worst = dict.fromkeys(FLOORS, 0.0)
        for r in rows:
            k, iT, iW, iL = int(r["stage"]), int(r["i_T"]), int(r["i_omega"]), int(r["i_lam"])
            assert t.T_ice[iT] == float(r["T_ice"]) and t.omega_ice[iW] == float(r["omega_ice"])
            assert t.lam[iL] == float(r["lam"])
            f = cache[k]
            assert bool(f["converged"][iT, iW, iL]) == bool(int(r["converged"]))
            assert int(f["limits"][iT, iW, iL]) == int(r["limits"]), r
            for name, floor in FLOORS.items():
                want, got = float(r[name]), float(f[name][iT, iW, iL])
                rel = abs(got - want) / max(abs(want), abs(got), floor)
                worst[name] = max(worst[name], rel)
        assert max(worst.values()) <= 1e-4, worst


@functools.cache
def _check_results(table: Path) -> dict[int, Any]:
    """The table checks of a table, run once for every test that looks at them."""
    return {r.number: r for r in run_checks(table)}


def _assert_checks(table: Path) -> None:
    results = _check_results(table)
    failed = [f"{r.number} {r.name}: {r.detail}" for r in results.values() if r.passed is not True]
    assert not failed, failed
    # light overrun near geared neutral (docs/model.md): the folds of omega_pin carry bit 512, only in
    # overrun, in stage 1, on at most 0.01 % of the grid; outside them every unlimited pair increases
    r3 = results[3].figures
    assert r3["violations"] == 0 and r3["fold_driving"] == 0 and r3["fold_share"] <= 1e-4, results[3].detail
    assert all(w.split(" at ")[1].startswith("stage 1:") for w in r3["fold_where"]), results[3].detail


def test_inverse_of_the_build_is_the_stage_by_stage_rules_bit_for_bit(default_table: Path) -> None:
    """invert_block (what the build runs) against combine_stages(invert_stage) on the full default
    table's stage data, rows of 8 as the build reads them: every light-overrun block (bit 512 cells,
    the first lam along the sweep kept) and a spread of the others; the stored /inverse is its result."""
    with open_tables(default_table, load_params(DEFAULT)) as t:
        targets = t.h5["inverse"]["omega_pin"][...]
        nT = t.T_ice.size
        starts = sorted({*range(0, nT, 8 * 4), *(t0 for t0 in range(0, nT, 8) if t.T_ice[t0] < 0)})
        n_fold_cells = 0
        for t0 in starts:
            stages = []
            for k in range(1, t.n_stages + 1):
                g = t.stage(k)
                blk = {n: g[n][t0 : t0 + 8] for n in ("omega_pin", "T_pin", "eta_total", "p", "converged", "limits")}
                lam = t.lam
                if t.stage_attrs(k)["sweep"] == "descending":
                    blk = {n: v[..., ::-1] for n, v in blk.items()}
                    lam = lam[::-1]
                stages.append((blk["omega_pin"], blk, lam))
            old = combine_stages([invert_stage(w, f, lam, targets) for w, f, lam in stages])
            new = invert_block(stages, targets)
            assert set(new) == set(old) == set(INVERSE_FIELDS)
            for name in INVERSE_FIELDS:
                assert new[name].dtype == old[name].dtype and new[name].shape == old[name].shape, name
                assert new[name].tobytes() == old[name].tobytes(), (name, t0)
                stored = t.h5["inverse"][name][t0 : t0 + 8]
                np.testing.assert_array_equal(stored, new[name].astype(stored.dtype), err_msg=f"{name} rows {t0}+")
            n_fold_cells += int(np.count_nonzero(new["limits"] & NOT_MONOTONE))
        assert n_fold_cells > 0  # the light-overrun folds were among the blocks compared


def test_full_default_table_passes_every_check(default_table: Path) -> None:
    _assert_checks(default_table)


def test_full_default_table_passes_check_3(default_table: Path) -> None:
    assert _check_results(default_table)[3].passed is True


def test_full_default_table_meets_the_design_figures(default_table: Path) -> None:
    fig = table_info(default_table)["figures"]
    assert fig["grid"]["points"] == 161 * 161 * 201 * 4
    speeds = fig["speeds"]
    assert speeds["1600 rpm"]["top_kmh"] == pytest.approx(50.0, rel=0.02)
    for rpm in ("1100 rpm", "1600 rpm", "1900 rpm"):
        assert 6.5 <= speeds[rpm]["shift_kmh"][0] <= 12.5
    assert fig["limits"]["stage1_T_pin_at_pressure_limit_kN_m"] >= 7.349  # 135 kN at the rims (docs/model.md)
    assert fig["converged_share"] >= 0.999
    assert fig["flag_shares"]["PRESSURE"] > 0.0


def test_full_dual_stage_table_passes_every_check(dual_table: Path) -> None:
    with open_tables(dual_table, load_params(DUAL)) as t:
        assert t.n_stages == 2
    _assert_checks(dual_table)


def test_golden_points_agree_with_the_reference_solver() -> None:
    """A fifth of the golden points against the plain-Python float64 reference solver, not a previous build:
    a solver change that moved the table and the golden file together would still be caught here."""
    import jax.numpy as jnp

    from jaxcvt.hydro.snn import load_nets
    from jaxcvt.tables.checks import DTYPE_FLOORS, DTYPE_RTOL, STANDSTILL_OMEGA_PIN
    from jaxcvt.transmission.flags import LIMIT_BITS
    from jaxcvt.transmission.reference import numpy_nets, solve_point_reference

    params = load_params(DEFAULT)
    nets = numpy_nets(load_nets(dtype=jnp.float64))
    _, rows = _read_golden()
    n_cmp = 0
    worst = dict.fromkeys(DTYPE_FLOORS, 0.0)
    for r in rows[::5]:
        T_ice = float(r["T_ice"])
        ref = solve_point_reference(params, nets, T_ice, float(r["omega_ice"]), float(r["lam"]), int(r["stage"]) - 1)
        assert (int(r["limits"]) & LIMIT_BITS) == (int(ref["limits"]) & LIMIT_BITS), (r, ref)
        # compared as check 7 compares float32 with float64: converged in both, away from the standstill
        if not (int(r["converged"]) and ref["converged"]) or abs(float(r["omega_pin"])) < STANDSTILL_OMEGA_PIN:
            continue
        n_cmp += 1
        for name, floor in DTYPE_FLOORS.items():
            if name == "eta_total" and T_ice <= 0.0:
                continue  # in overrun eta_total divides by the few N m the pressure limit leaves
            a, b = float(r[name]), float(ref[name])
            worst[name] = max(worst[name], abs(a - b) / max(abs(a), abs(b), floor))
    assert n_cmp >= 80
    assert max(worst.values()) <= DTYPE_RTOL, worst


def test_golden_file_is_well_formed() -> None:
    meta, rows = _read_golden()
    assert {"params_sha256", "dtype"} <= set(meta) and meta["dtype"] == "float32"
    for r in rows:
        assert np.isfinite([float(r[n]) for n in FLOORS]).all()
