"""``jaxcvt calibrate``'s bad inputs: a clear error, nothing written; a fit that does not converge exits non-zero
with the best point kept; ``jaxcvt sensitivity`` ranks the parameters (docs/calibrate.md)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jaxcvt.cli import main

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "tables" / "default.toml"


@pytest.fixture(scope="module")
def short_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("calcli")
    small = base / "small.toml"
    text = DEFAULT.read_text()
    for key, value in (("n_T", 41), ("n_omega", 41), ("n_lam_half", 40)):
        text = re.sub(rf"(?m)^{key} = \S+", f"{key} = {value}", text)
    small.write_text(text)
    out = {"small": small, "base": base}
    for mission in ("RT1", "idle"):
        d = base / mission
        assert main(["simulate", "--mission", mission, "--minutes", "0.5", "--seed", "3", "--out", str(d)]) == 0
        out[mission] = d / f"{mission}.blf"
        out[f"{mission}_wft"] = d / f"{mission}.wft.csv"
    return out


def _calibrate(run: dict[str, Path], cache: Path, log: Path, wft: Path, out: Path, *extra: str) -> int:
    argv = ["calibrate", str(log), "--measured", str(wft), "--params", str(run["small"]), "--cache", str(cache)]
    return main([*argv, "--out", str(out), *extra])


@pytest.mark.parametrize(
    ("free", "match"),
    [
        ("hydrostatic.nope", "does not exist or is not calibratable"),
        ("hydrostatic.p_max", "does not exist or is not calibratable"),
        ("hydrostatic.loss_scale.vol,hydrostatic.loss_scale.vol_u1", "both move"),
    ],
)
def test_bad_free_key_is_an_error_and_writes_nothing(short_run, cache_dir, tmp_path, capsys, free, match) -> None:
    out = tmp_path / "cal" / "my.toml"
    rc = _calibrate(short_run, cache_dir, short_run["RT1"], short_run["RT1_wft"], out, "--free", free)
    assert rc != 0 and match in capsys.readouterr().err
    assert not out.parent.exists()


def test_measured_clock_not_overlapping_the_log(short_run, cache_dir, tmp_path, capsys) -> None:
    wft = pd.read_csv(short_run["RT1_wft"])
    wft["time"] = wft["time"] + 1e5
    shifted = tmp_path / "late.wft.csv"
    wft.to_csv(shifted, index=False)
    out = tmp_path / "cal" / "my.toml"
    assert _calibrate(short_run, cache_dir, short_run["RT1"], shifted, out) != 0
    assert "does not overlap the log" in capsys.readouterr().err
    assert not out.parent.exists()


def test_no_valid_samples(short_run, cache_dir, tmp_path, capsys) -> None:
    out = tmp_path / "cal" / "my.toml"
    assert _calibrate(short_run, cache_dir, short_run["idle"], short_run["idle_wft"], out) != 0
    assert "no valid samples" in capsys.readouterr().err
    assert not out.parent.exists()


def test_logs_and_measured_files_must_pair(short_run, cache_dir, tmp_path, capsys) -> None:
    out = tmp_path / "cal" / "my.toml"
    argv = ["calibrate", str(short_run["RT1"]), str(short_run["idle"]), "--measured", str(short_run["RT1_wft"])]
    assert main([*argv, "--params", str(short_run["small"]), "--out", str(out)]) != 0
    assert "one measured file per log" in capsys.readouterr().err
    assert not out.parent.exists()


def test_a_fit_that_does_not_converge_keeps_its_best_point(short_run, cache_dir, tmp_path, capsys) -> None:
    out = tmp_path / "cal" / "my.toml"
    rc = _calibrate(short_run, cache_dir, short_run["RT1"], short_run["RT1_wft"], out, "--max-iter", "1")
    assert rc == 1
    assert "did not converge" in capsys.readouterr().err
    doc = json.loads((out.parent / "calibrate.json").read_text())
    assert doc["converged"] is False and out.is_file()
    assert all(np.isfinite(v["fitted"]) for v in doc["params"].values())


def test_sensitivity_ranks_the_parameters(tmp_path, capsys) -> None:
    out = tmp_path / "sens"
    assert main(["sensitivity", "--out", str(out)]) == 0
    doc = json.loads((out / "sensitivity.json").read_text())
    assert (out / "sensitivity.md").is_file() and (out / "sensitivity.png").is_file()
    names = [p["name"] for p in doc["points"]]
    assert any(n.startswith("field") and "4WD" in n for n in names)
    assert any(n.startswith("transport") and "2WD" in n for n in names)
    deltas = [r["delta_kN"] for r in doc["ranking"]]
    assert deltas == sorted(deltas, reverse=True) and deltas[0] > 0.5
    keys = [r["key"] for r in doc["ranking"]]
    # the mechanical efficiencies matter everywhere; the rolling radius does not where ETC1 gives the pinion speed
    assert "driveline.eta_m" in keys[:6]
    assert "driveline.rolling_radius_rear" not in keys or doc["ranking"][keys.index("driveline.rolling_radius_rear")][
        "delta_kN"
    ] == pytest.approx(0.0, abs=1e-9)
    assert "kN over its range" in capsys.readouterr().out


def test_demo_calibration_step(short_run, cache_dir, tmp_path) -> None:
    """The demo's step 6 on short missions: a before/after on a test mission and a report section with figures."""
    import importlib.util

    from jaxcvt.config import load_params
    from jaxcvt.pipeline import resolve_tables
    from jaxcvt.report.page import Page

    spec = importlib.util.spec_from_file_location("demo", ROOT / "scripts" / "demo.py")
    assert spec is not None and spec.loader is not None
    demo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(demo)
    params = load_params(short_run["small"])
    table = resolve_tables(params, None, cache_dir, progress=False)
    doc, add = demo._calibration(params, table, tmp_path / "calibration", 0.5, 7)
    assert set(doc["test"]) == {"mission", "before", "after", "true"}
    assert (tmp_path / "calibration" / "calibrate_residuals.png").is_file()
    page = Page("demo", "test", "calibration section")
    key, numbers = add(page)
    assert key == "calibration" and numbers["test"]["after"]["samples"] > 0
    html = page.render()
    assert "Calibration on a machine with a known answer" in html and "<svg" in html


def test_chunks_pad_to_few_shapes() -> None:
    """A long fit pads every chunk to one size (one compile); short sessions to a power of two of at least 64."""
    import jax.numpy as jnp

    from jaxcvt.calibrate.diff import CalSample
    from jaxcvt.calibrate.fit import _padded

    def sample(n: int) -> CalSample:
        f = jnp.arange(n, dtype=jnp.float64)
        return CalSample(f, f, f, f, f, f > 1, f > 2, f, jnp.zeros(n, jnp.int32))

    for n, size, want in ((10, 0, 64), (64, 0, 64), (65, 0, 128), (300, 1024, 1024), (1024, 1024, 1024)):
        padded, m = _padded(sample(n), size)
        assert m == n and padded.T_ice.shape == (want,)
        assert float(padded.T_ice[-1]) == n - 1 and float(padded.T_ice[n - 1]) == n - 1  # padded with the last
