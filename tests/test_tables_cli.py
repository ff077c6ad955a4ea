"""``jaxcvt tables build|check|info`` end to end on a small grid: exit codes, output, sharding, figures."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from jaxcvt.cli import main

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "tables" / "default.toml"


def _small_toml(folder: Path, n: int = 5, **edits: str) -> Path:
    text = DEFAULT.read_text()
    for key, value in {"n_T": str(n), "n_omega": str(n), **edits}.items():
        text, count = re.subn(rf"(?m)^{re.escape(key)}\s*=\s*[^#\n]+", f"{key} = {value} ", text)
        assert count == 1, key
    path = folder / f"small-{n}-{len(edits)}.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("cli")
    toml = _small_toml(folder)
    out = folder / "small.h5"
    assert main(["tables", "build", "--params", str(toml), "--out", str(out), "--no-progress"]) == 0
    return toml, out


def test_build_writes_a_table(built: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    _, out = built
    assert out.is_file()
    with h5py.File(out) as h5:
        assert h5.attrs["format"] == "jaxcvt-tables" and h5["stage1/T_pin"].shape == (5, 5, 201)


def test_check_passes_and_exits_zero(built: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    _, out = built
    assert main(["tables", "check", str(out), "--sample", "200"]) == 0
    text = capsys.readouterr().out
    assert "all checks passed" in text
    for n in range(8):
        assert f"] {n} " in text


def test_check_fails_on_a_planted_violation(built: tuple[Path, Path], tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    _, out = built
    bad = tmp_path / "bad.h5"
    shutil.copy(out, bad)
    with h5py.File(bad, "a") as h5:
        p = h5["stage2/p"][...]
        p[2, 2, 30] = 2 * h5["params"].attrs["p_max"]
        h5["stage2/p"][...] = p
    assert main(["tables", "check", str(bad), "--no-recompute", "--json"]) == 1
    results = {r["number"]: r for r in json.loads(capsys.readouterr().out)}
    assert results[5]["passed"] is False and results[0]["passed"] is True


def test_user_errors_exit_two_without_traceback(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tables", "check", str(tmp_path / "missing.h5")]) == 2
    err = capsys.readouterr().err
    assert "table file not found" in err and "Traceback" not in err
    assert main(["tables", "build", "--params", str(tmp_path / "none.toml"), "--out", str(tmp_path / "x.h5")]) == 2
    assert "parameter file not found" in capsys.readouterr().err
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x89HDF\r\n")
    assert main(["tables", "info", str(junk)]) == 2


def test_info_prints_provenance_and_figures(built: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    toml, out = built
    assert main(["tables", "info", str(out), "--params", str(toml)]) == 0
    text = capsys.readouterr().out
    assert "sha256" in text and "top" in text and "shifts at" in text and "converged" in text
    assert main(["tables", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    speeds = info["figures"]["speeds"]
    # the 5-point speed axis has 1500 rpm (nearest to 1600): 46.9 km/h loss-free at the end of stage 4,
    # a little less with volumetric losses
    top = speeds["1500 rpm"]["top_kmh"]
    assert 44 < top < 47.0
    shifts = speeds["1500 rpm"]["shift_kmh"]
    assert len(shifts) == 3 and 8.5 < shifts[0] < 9.5
    assert 0.999 <= info["figures"]["converged_share"] <= 1.0


def test_info_with_other_params_is_an_error_unless_allowed(
    built: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, out = built
    other = _small_toml(tmp_path, p_max_bar="400")
    assert main(["tables", "info", str(out), "--params", str(other)]) == 2
    assert "built for other parameters" in capsys.readouterr().err
    assert main(["tables", "info", str(out), "--params", str(other), "--allow-mismatch"]) == 0


def test_cpu_devices_build_equals_the_one_device_build(built: tuple[Path, Path], tmp_path: Path) -> None:
    toml, out = built
    out2 = tmp_path / "two.h5"
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "jaxcvt", "tables", "build", "--params", str(toml), "--out", str(out2),
           "--cpu-devices", "2", "--no-progress", "--json"]  # fmt: skip
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads(res.stdout.strip().splitlines()[-1])["n_devices"] == 2
    # Sharding changes how points fall into vmapped batches, hence the vector/remainder code paths:
    # rounding-level differences, so the comparison is relative (float32) rather than bitwise.
    floors = {"omega_pin": 1.0, "T_pin": 1.0, "p": 1e4, "T_ice_effective": 100.0}
    with h5py.File(out) as a, h5py.File(out2) as b:
        for k in range(1, a.attrs["n_stages"] + 1):
            la, lb = a[f"stage{k}/limits"][...], b[f"stage{k}/limits"][...]
            assert np.mean(la == lb) > 0.999
            ok = (la == lb) & ((la & 288) == 0) & (np.abs(a[f"stage{k}/omega_pin"][...]) >= 1.0)  # not standstill
            for name, floor in floors.items():
                x, y = a[f"stage{k}/{name}"][...][ok], b[f"stage{k}/{name}"][...][ok].astype(np.float64)
                rel = np.abs(x - y) / np.maximum(np.maximum(np.abs(x), np.abs(y)), floor)
                assert rel.max() < 1e-4, (k, name, rel.max())
        assert np.mean(a["inverse/stage"][...] == b["inverse/stage"][...]) > 0.999


def test_figures_are_written(built: tuple[Path, Path], tmp_path: Path) -> None:
    from jaxcvt.tables.figures import write_figures

    _, out = built
    paths = write_figures(out, tmp_path / "fig")
    names = sorted(p.name for p in paths)
    assert names == sorted(f"{s}.{e}" for s in ("tpin_matrix", "efficiency_vs_speed", "drawbar_max_power")
                           for e in ("png", "pdf"))  # fmt: skip
    for p in paths:
        head = p.read_bytes()[:8]
        assert head.startswith(b"\x89PNG") or head.startswith(b"%PDF")
        assert p.stat().st_size > 5000
