"""Unit tests of the table machinery on synthetic data: grid, engine, inverse, HDF5 store."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any, NamedTuple

import h5py
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

from jaxcvt.config import load_params
from jaxcvt.errors import TableError
from jaxcvt.tables.engine import GridSolver, iter_stage_blocks
from jaxcvt.tables.grid import grid_axes, lam_axis, omega_pin_axis
from jaxcvt.tables.inverse import NOT_MONOTONE, STAGE_OVERLAP, combine_stages, fold_bits, fold_mask, invert_stage
from jaxcvt.tables.store import INVERSE_FIELDS, STAGE_FIELDS, TableWriter, open_tables, solver_code

ROOT = Path(__file__).resolve().parent.parent


# --------------------------------------------------------------------------- grid


def test_lam_axis_hits_zero_and_ends_exactly_in_float32() -> None:
    lam = lam_axis(100)
    assert lam.size == 201
    lam32 = lam.astype(np.float32)
    assert lam32[0] == -1.0 and lam32[100] == 0.0 and lam32[200] == 1.0
    assert np.all(np.diff(lam) > 0)
    np.testing.assert_array_equal(lam[::-1], -lam)  # symmetric: the same |lam| in both sweeps


def test_default_grid_axes_are_si() -> None:
    ax = grid_axes(load_params().grid)
    assert ax.shape == (161, 161, 201)
    assert ax.T_ice[0] == -200.0 and ax.T_ice[-1] == 1400.0
    assert ax.omega_ice[0] == pytest.approx(700 * 2 * np.pi / 60)
    assert ax.omega_ice[-1] == pytest.approx(2300 * 2 * np.pi / 60)


def test_omega_pin_axis_stays_inside_range() -> None:
    ax = omega_pin_axis(10.26, 0.5)
    assert ax[0] == 0.0 and ax[-1] == 10.0 and np.allclose(np.diff(ax), 0.5)
    with pytest.raises(ValueError):
        omega_pin_axis(-1.0, 0.5)


# --------------------------------------------------------------------------- engine


class _Cube(NamedTuple):
    x: Any
    iterations: Any
    converged: Any
    limits: Any


def _cube_root_point(model: Any, T: Any, W: Any, L: Any, S: Any, *, max_iter: int | None = None) -> _Cube:
    """Newton iteration for the cube root of a point-dependent number: iteration counts vary 3..40."""
    a = model["scale"] * (T * T + W + 10.0 * L * L + S) + 1.0
    cap = 100 if max_iter is None else max_iter

    def cond(c: tuple[Any, Any, Any]) -> Any:
        return (~c[2]) & (c[0] < cap)

    def body(c: tuple[Any, Any, Any]) -> tuple[Any, Any, Any]:
        i, x, _ = c
        xn = x - (x * x * x - a) / (3.0 * x * x)
        return i + 1, xn, jnp.abs(xn - x) <= 1e-6 * jnp.abs(xn)

    i, x, done = lax.while_loop(cond, body, (jnp.int32(0), jnp.ones_like(a), jnp.zeros_like(a, dtype=bool)))
    return _Cube(x, i, done, jnp.where(done, 0, 128).astype(jnp.int32))


def _points(n: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(1)
    T = rng.uniform(0, 300, n).astype(np.float32)
    W = rng.uniform(0, 100, n).astype(np.float32)
    L = rng.uniform(-1, 1, n).astype(np.float32)
    S = rng.integers(0, 3, n).astype(np.int32)
    return T, W, L, S


def test_two_pass_equals_single_pass_exactly() -> None:
    model = {"scale": jnp.float32(10.0)}
    T, W, L, S = _points(4096)
    one = GridSolver(model, _cube_root_point, batch_size=256, max_iter=100, first_pass_max_iter=None)
    two = GridSolver(model, _cube_root_point, batch_size=256, max_iter=100, first_pass_max_iter=12)
    r1 = one.solve(T, W, L, S)
    r2 = two.solve(T, W, L, S)
    assert two.stats.n_second_pass > 0, "the synthetic problem must need a second pass"
    assert one.stats.n_second_pass == 0
    assert r1["converged"].all() and r2["converged"].all()
    for name in r1:
        np.testing.assert_array_equal(r1[name], r2[name], err_msg=name)
    assert r2["iterations"].max() > 12
    expect = np.cbrt(10.0 * (T.astype(np.float64) ** 2 + W + 10 * L.astype(np.float64) ** 2 + S) + 1.0)
    np.testing.assert_allclose(r2["x"], expect, rtol=2e-6)


def test_unconverged_points_are_flagged_not_hidden() -> None:
    model = {"scale": jnp.float32(10.0)}
    T, W, L, S = _points(512)
    solver = GridSolver(model, _cube_root_point, batch_size=128, max_iter=8, first_pass_max_iter=4)
    r = solver.solve(T, W, L, S)
    assert (~r["converged"]).any()
    np.testing.assert_array_equal(r["limits"] == 128, ~r["converged"])
    assert r["iterations"][~r["converged"]].max() == 8


class _Echo(NamedTuple):
    code: Any
    iterations: Any
    converged: Any
    limits: Any


def _echo_point(model: Any, T: Any, W: Any, L: Any, S: Any, *, max_iter: int | None = None) -> _Echo:
    return _Echo(T + 10.0 * W + 100.0 * L + 1000.0 * S, jnp.int32(1), jnp.bool_(True), jnp.int32(0))


def _random_points(n: int) -> tuple[np.ndarray, ...]:
    axes = grid_axes(load_params().grid)
    rng = np.random.default_rng(3)
    T = axes.T_ice[rng.integers(0, axes.T_ice.size, n)].astype(np.float32)
    W = axes.omega_ice[rng.integers(0, axes.omega_ice.size, n)].astype(np.float32)
    L = axes.lam[rng.integers(0, axes.lam.size, n)].astype(np.float32)
    return T, W, L, rng.integers(0, 4, n).astype(np.int32)


def test_lane_pool_equals_vmapped_solve_point_exactly() -> None:
    """The pool refills lanes as points stop; every point must still follow exactly its own loop."""
    import jax

    from jaxcvt.hydro.snn import load_nets
    from jaxcvt.transmission.model import STEPPER, make_model, solve_point

    model = make_model(load_params(), load_nets(dtype=jnp.float32), dtype=jnp.float32)
    T, W, L, S = _random_points(3001)
    solver = GridSolver(model, STEPPER, batch_size=256, max_iter=100)
    got = solver.solve(T, W, L, S)
    want = jax.jit(jax.vmap(solve_point, in_axes=(None, 0, 0, 0, 0)))(model, T, W, L, S)._asdict()
    assert set(got) == set(want)
    for name, v in want.items():
        np.testing.assert_array_equal(got[name], np.asarray(v), err_msg=name)
    assert solver.stats.n_second_pass == 0 and got["iterations"].max() > 12
    assert 0.0 < solver.stats.point_iterations <= solver.stats.lane_steps


def test_float32_carry_holds_no_64_bit_arrays() -> None:
    """The session runs with x64 on: the float32 solve must still carry only float32, int32 and bool."""
    import jax

    from jaxcvt.hydro.snn import load_nets
    from jaxcvt.transmission.model import make_model, point_init

    model = make_model(load_params(), load_nets(dtype=jnp.float32), dtype=jnp.float32)
    T, W, L, S = _random_points(8)
    loop = jax.vmap(point_init, in_axes=(None, 0, 0, 0, 0))(model, T, W, L, S)
    assert {str(a.dtype) for a in jax.tree.leaves(loop)} == {"float32", "int32", "bool"}


def test_blocks_land_on_the_table_layout() -> None:
    """lam-major solve order, padding and the transposition back to (T, W, lam) rows."""
    T = np.arange(7, dtype=np.float64)
    W = np.arange(5, dtype=np.float64) * 0.1
    lam = lam_axis(3)
    solver = GridSolver({}, _echo_point, batch_size=16, max_iter=1)
    got = {}
    for blk in iter_stage_blocks(solver, T, W, lam, [0, 2], dtype=np.float64, block_points=2 * 5 * 7):
        assert blk.fields["code"].shape[1:] == (5, 7)
        got.setdefault(blk.stage, []).append((blk.t0, blk.fields["code"]))
    assert sorted(got) == [1, 3]
    for stage, parts in got.items():
        full = np.concatenate([p for _, p in sorted(parts, key=lambda x: x[0])], axis=0)
        expect = T[:, None, None] + 10 * W[None, :, None] + 100 * lam[None, None, :] + 1000 * (stage - 1)
        np.testing.assert_allclose(full, expect)


def test_sharded_solve_over_two_cpu_devices_equals_one_device() -> None:
    script = textwrap.dedent(
        """
        import numpy as np, jax, jax.numpy as jnp
        from jaxcvt.tables.engine import GridSolver, configure_cpu_devices
        configure_cpu_devices(2)
        import test_tables_units as t
        assert len(jax.devices()) == 2
        T, W, L, S = t._points(2048)
        m = {"scale": jnp.float32(10.0)}
        a = GridSolver(m, t._cube_root_point, batch_size=128, max_iter=100).solve(T, W, L, S)
        b = GridSolver(m, t._cube_root_point, batch_size=128, max_iter=100, devices=jax.devices()[:1]).solve(T, W, L, S)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
        print("OK", len(jax.devices()))
        """
    )
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": f"{ROOT}{os.pathsep}{ROOT / 'tests'}"}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OK 2" in out.stdout


# --------------------------------------------------------------------------- inverse


def test_fold_mask_marks_every_point_of_a_dip_and_nothing_else() -> None:
    w = np.array([[1.0, 2.0, 3.0, 2.5, 2.8, 3.5, 4.0], [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]])
    free = np.ones_like(w, dtype=bool)
    fold = fold_mask(w, free)
    # 3.0 is reached again after the dip, 2.5 and 2.8 lie below the earlier peak; 3.5 climbs past it
    np.testing.assert_array_equal(fold[0], [False, False, True, True, True, False, False])
    assert not fold[1].any()
    # a limited point takes no part (neither flagged nor compared)
    free[0, 3] = False
    np.testing.assert_array_equal(fold_mask(w, free)[0], [False, False, True, False, True, False, False])
    # fold_bits reads the block on the ascending lam axis, in the stage's sweep order
    lim = np.zeros((1, 2, 7), np.int32)
    lim[0, 0, 3] = 4  # pressure limit
    block = {"omega_pin": w[None, :, ::-1], "limits": lim[..., ::-1], "converged": np.ones((1, 2, 7), bool)}
    bits = fold_bits(block, descending=True)[..., ::-1]
    np.testing.assert_array_equal((bits[0, 0] & NOT_MONOTONE) != 0, [False, False, True, False, True, False, False])
    assert bits[0, 0, 3] == 4 and not (bits[0, 1] & NOT_MONOTONE).any()


def test_inverse_of_monotone_curves_recovers_lam() -> None:
    lam = np.linspace(-1, 1, 41)
    a = np.array([1.0, 2.0, 3.0])[:, None]
    # omega_pin = a * (lam + 1.2)^2 : strictly increasing, nonlinear
    w = a * (lam[None, :] + 1.2) ** 2
    fields = {"T_pin": 100 * w, "eta_total": 0.5 + 0 * w, "p": -w, "converged": np.ones_like(w, bool),
              "limits": np.zeros(w.shape, np.int32)}  # fmt: skip
    targets = np.linspace(0, 15, 301)
    r = invert_stage(w, fields, lam, targets)
    for row in range(3):
        cov = r["covered"][row]
        lo, hi = w[row, 0], w[row, -1]
        np.testing.assert_array_equal(cov, (targets >= lo) & (targets <= hi))
        exact = np.sqrt(targets[cov] / a[row, 0]) - 1.2
        # linear interpolation between nodes 0.05 apart of a smooth curve
        assert np.max(np.abs(r["lam"][row][cov] - exact)) < 2e-3
        np.testing.assert_allclose(r["T_pin"][row][cov], 100 * targets[cov], rtol=1e-12)
        assert np.isnan(r["lam"][row][~cov]).all() and np.isnan(r["T_pin"][row][~cov]).all()
        assert not r["converged"][row][~cov].any()


def test_inverse_flags_are_or_of_bracket_and_exact_at_nodes() -> None:
    lam = np.array([0.0, 1.0, 2.0])
    w = np.array([[0.0, 1.0, 2.0]])
    lim = np.array([[0, 4, 0]], np.int32)
    conv = np.array([[True, True, False]])
    fields = {"T_pin": w, "eta_total": w, "p": w, "converged": conv, "limits": lim}
    r = invert_stage(w, fields, lam, np.array([0.0, 0.5, 1.0, 1.5, 2.0]))
    assert r["limits"].tolist() == [[0, 4, 4, 4, 0]]
    assert r["converged"].tolist() == [[True, True, True, False, False]]


def test_overlap_keeps_lower_stage_sets_bit_and_nan_unreachable() -> None:
    lam = np.linspace(0, 1, 11)
    targets = np.arange(0, 31, dtype=np.float64)
    s1 = 10.0 + 10.0 * lam  # 10..20
    s2 = 18.0 + 10.0 * lam  # 18..28: overlaps 18..20
    per = []
    for w, tp in ((s1, 1.0), (s2, 2.0)):
        w2 = w[None, :]
        f = {"T_pin": tp + 0 * w2, "eta_total": 0 * w2 + 0.9, "p": 0 * w2, "converged": np.ones_like(w2, bool),
             "limits": np.zeros(w2.shape, np.int32)}  # fmt: skip
        per.append(invert_stage(w2, f, lam, targets))
    out = combine_stages(per)
    stage = out["stage"][0]
    assert set(INVERSE_FIELDS) <= set(out)
    assert (stage[:10] == 0).all() and np.isnan(out["T_pin"][0, :10]).all() and np.isnan(out["lam"][0, :10]).all()
    assert (stage[10:21] == 1).all() and (out["T_pin"][0, 10:21] == 1.0).all()
    assert (stage[21:29] == 2).all() and (out["T_pin"][0, 21:29] == 2.0).all()
    assert (stage[29:] == 0).all()
    overlap = (out["limits"][0] & STAGE_OVERLAP) != 0
    np.testing.assert_array_equal(np.flatnonzero(overlap), np.arange(18, 21))


def test_inverse_ignores_nan_points_and_handles_a_dip() -> None:
    lam = np.linspace(0, 1, 6)
    w = np.array([[np.nan, 1.0, 2.0, 1.5, 3.0, 4.0]])
    f = {"T_pin": w * 10, "eta_total": w, "p": w, "converged": np.ones_like(w, bool), "limits": np.zeros((1, 6), int)}
    r = invert_stage(w, f, lam, np.array([0.5, 1.0, 2.5, 4.0]))
    assert r["covered"].tolist() == [[False, True, True, True]]
    assert np.isfinite(r["T_pin"][0, 1:]).all()
    assert r["lam"][0, 3] == pytest.approx(1.0)


# --------------------------------------------------------------------------- store


def _write_synthetic(path: Path, *, commit: bool = True) -> TableWriter:
    T, W, lam = np.linspace(-100, 1000, 4), np.linspace(80, 240, 3), lam_axis(2)
    root = {"format": "jaxcvt-tables", "format_version": np.int32(1), "jaxcvt_version": "test", "params_toml": "x=1",
            "params_sha256": "ab" * 32, "dtype": "float32", "toll": 1e-6, "max_iter": np.int32(100),
            "lossless": False, "created_utc": "2026-01-01T00:00:00Z", "solver_code": solver_code()}  # fmt: skip
    stage_attrs = [{"member": "carrier", "tau": np.nan, "k": 0.5, "lam_start": 1.0, "lam_end": -1.0,
                    "sweep": "descending", "index": 0}]  # fmt: skip
    w = TableWriter(path, T_ice=T, omega_ice=W, lam=lam, float_dtype=np.float32, root_attrs=root,
                    params_attrs={"p_max": 4.5e7}, stage_attrs=stage_attrs)  # fmt: skip
    shape = (4, 3, 5)
    block = {n: (np.ones(shape) if s.kind == "float" else np.zeros(shape)) for n, s in STAGE_FIELDS.items()}
    w.write_stage_block(1, 0, block)
    w.create_inverse(np.array([0.0, 1.0]), {})
    w.write_inverse_block(0, {n: np.zeros((4, 3, 2)) for n in INVERSE_FIELDS})
    if commit:
        w.commit()
    return w


def test_writer_is_atomic_and_reader_validates(tmp_path: Path) -> None:
    path = tmp_path / "t.h5"
    with _write_synthetic(path, commit=False) as w:
        assert not path.exists() and w.tmp.exists()
    assert not path.exists() and not w.tmp.exists(), "an uncommitted table leaves nothing behind"
    _write_synthetic(path)
    assert path.exists() and not list(tmp_path.glob(".*tmp*"))
    with open_tables(path) as t:
        assert t.shape == (4, 3, 5) and t.n_stages == 1
        assert t.stage_attrs(1)["sweep"] == "descending"
        assert set(t.read_inverse()) == {*INVERSE_FIELDS, "omega_pin"}
    with h5py.File(path) as h5:
        for name, spec in STAGE_FIELDS.items():
            ds = h5["stage1"][name]
            assert ds.attrs["units"] == spec.units and ds.attrs["description"]
            assert ds.compression == "gzip"


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda h5: h5.attrs.__setitem__("format", "other"), "not a jaxcvt table"),
        (lambda h5: h5.attrs.__setitem__("format_version", 99), "format_version 99"),
        (lambda h5: h5.attrs.__delitem__("toll"), "root attribute"),
        (lambda h5: h5["stage1"].__delitem__("T_pin"), "/stage1/T_pin"),
        (lambda h5: h5["inverse"].__delitem__("lam"), "/inverse/lam"),
    ],
)
def test_reader_rejects_damaged_files(tmp_path: Path, damage: Any, message: str) -> None:
    path = tmp_path / "t.h5"
    _write_synthetic(path)
    with h5py.File(path, "a") as h5:
        damage(h5)
    with pytest.raises(TableError, match=message):
        open_tables(path)


def test_reader_errors_for_missing_and_non_hdf5(tmp_path: Path) -> None:
    with pytest.raises(TableError, match="not found"):
        open_tables(tmp_path / "none.h5")
    junk = tmp_path / "junk.h5"
    junk.write_text("not hdf5")
    with pytest.raises(TableError, match="not a readable HDF5"):
        open_tables(junk)


def test_provenance_mismatch_is_an_error_unless_allowed(tmp_path: Path) -> None:
    path = tmp_path / "t.h5"
    _write_synthetic(path)  # params_sha256 = "abab..." matches no real parameter set
    params = load_params()
    with pytest.raises(TableError, match="built for other parameters"):
        open_tables(path, params)
    open_tables(path, params, allow_mismatch=True).close()
    open_tables(path, params, digest="ab" * 32).close()
