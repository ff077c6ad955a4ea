"""Decoded tables through prep, the estimate, validate and the fleet map: sparse input, missing EC1/4WD/PTO,
GNSS speed, and a log that does not look like the parameter file's machine."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from jaxcvt.config import load_params
from jaxcvt.exports import read_table
from jaxcvt.prep import Flag, preprocess
from jaxcvt.sim import export_days as synth

PARAMS = load_params()
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "can"
if not SHARED.is_dir():
    SHARED = Path("/work/shared/data/can")


@pytest.fixture(scope="module")
def day_1hz(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 12-minute synthetic day at 1 Hz without EC1, ETC1, 4WD and PTO state (GNSS speed, wheel speed)."""
    path = tmp_path_factory.mktemp("day") / "day.csv"
    synth.export_frame(synth.working_day(PARAMS, 5, minutes=12), "bus.message.signal", seed=5).to_csv(path, index=False)
    return path


def test_sparse_input_is_held_not_filtered_again(day_1hz: Path) -> None:
    tab = read_table(day_1hz, params=PARAMS)
    df, rep = preprocess(tab, PARAMS)
    assert rep.filter == "skipped (input 1 Hz)" and rep.gap_max_s == pytest.approx(2.5)
    assert rep.unfiltered_runs == 0 and "not low-passed again" in " ".join(rep.warnings)
    assert rep.segments == 1  # 1 s steps are no gaps: max(gap_max, 2.5 / R)
    # zero-order hold: every 100 Hz row holds the last 1 Hz sample exactly
    s = tab.get(190, -1)
    t = df["time"].to_numpy()
    i = np.searchsorted(s.time, t, side="right") - 1
    np.testing.assert_array_equal(df["omega_ice"].to_numpy(), s.value[i])
    assert "filter: skipped (input 1 Hz)" in rep.summary()


def test_no_ec1_gnss_speed_and_stated_states(day_1hz: Path) -> None:
    tab = read_table(day_1hz, params=PARAMS)
    df, rep = preprocess(tab, PARAMS, four_wd="on", pto="off")
    assert (df["T_ref"] == PARAMS.engine_map.T_ref).all()
    assert any("no EC1" in w and "[engine_map] T_ref" in w for w in rep.warnings)
    assert rep.sources["V_grd"].startswith("SPN 517") and any("V_grd from SPN 517" in d for d in rep.derived)
    assert df["four_wd"].all() and not df["pto"].any()
    fl = df["flags"].to_numpy()
    assert not (fl & int(Flag.FOUR_WD_UNKNOWN)).any() and not (fl & int(Flag.PTO_UNKNOWN)).any()
    assert any("--four-wd on" in d for d in rep.derived)
    _, unknown = preprocess(tab, PARAMS)
    assert unknown.flag_counts["FOUR_WD_UNKNOWN"] == unknown.samples  # no state, nothing stated: unknown, counted


def test_a_state_the_log_sends_wins_over_the_flag(tmp_path: Path) -> None:
    frame = synth.export_frame(synth.working_day(PARAMS, 6, minutes=8), "bus.message.signal", seed=6, drop=("EC1",))
    frame.to_csv(tmp_path / "x.csv", index=False)
    df, rep = preprocess(read_table(tmp_path / "x.csv", params=PARAMS), PARAMS, four_wd="off")
    assert df["four_wd"].any() and any("--four-wd off not used" in w for w in rep.warnings)


def _other_machine_export(tmp_path: Path) -> Path:
    """A log of a tractor with another final drive (axle ratio 40, 0.75 m tyres), at 10 Hz with EC1 and ETC1."""
    other = dataclasses.replace(
        PARAMS, driveline=dataclasses.replace(PARAMS.driveline, rear_axle_ratio=40.0, rolling_radius_rear=0.75)
    )
    path = tmp_path / "other.csv.gz"
    day = synth.working_day(other, 5, minutes=10)
    frame = synth.export_frame(day, "bus.message.signal", seed=5, rate_hz=10, drop=("CM3", "PTODE"))
    frame.to_csv(path, index=False)
    return path


def test_drawbar_says_when_the_log_is_not_the_modelled_machine(
    tmp_path: Path, day_1hz: Path, default_table: Path, capsys: pytest.CaptureFixture
) -> None:
    from jaxcvt.cli import main

    out = tmp_path / "same.parquet"
    assert main(["drawbar", str(day_1hz), "--out", str(out), "--tables", str(default_table), "--pto", "off"]) == 0
    text = capsys.readouterr().out
    assert "filter: skipped (input 1 Hz)" in text and "no EC1" in text and "may not come from" not in text
    saved = json.loads(pq.read_schema(out).metadata[b"jaxcvt"])
    assert saved["filter"] == "skipped (input 1 Hz)" and saved["estimate"]["unmatched_share_of_moving"] < 0.2
    other = _other_machine_export(tmp_path)
    assert main(["drawbar", str(other), "--out", str(tmp_path / "o.parquet"), "--tables", str(default_table)]) == 0
    text = capsys.readouterr().out
    assert "the log may not come from the machine of the parameter file" in text and PARAMS.machine.name in text
    jd = SHARED / "jd5055e-highRPM2.csv"
    assert main(["drawbar", str(jd), "--out", str(tmp_path / "jd.parquet"), "--tables", str(default_table)]) == 0
    text = capsys.readouterr().out
    assert "no moving samples" in text and "nan %" not in text


def test_validate_low_passes_the_measurement_to_half_the_input_rate() -> None:
    from jaxcvt.analysis.report import validate

    fs = 100.0
    t = np.arange(0, 300, 1 / fs)
    slow = 40e3 + 5e3 * np.sin(2 * np.pi * 0.05 * t)
    fast = 4e3 * np.sin(2 * np.pi * 0.8 * t)  # above 0.5 Hz: not in a 1 Hz input's estimate
    drawbar = pd.DataFrame({"time": t, "F_d": slow, "valid": np.ones(t.size, bool), "four_wd": np.zeros(t.size, bool)})
    half = (slow + fast) / 2
    wft = pd.DataFrame({"time": t, "F_x_FL": 0 * t, "F_x_FR": 0 * t, "F_x_RL": half, "F_x_RR": half})
    sparse = validate(drawbar, wft, n_boot=20, input_rate_hz=1.0)
    dense = validate(drawbar, wft, n_boot=20)
    mid = slice(2000, -2000)
    assert np.abs(sparse.F_measured[mid] - slow[mid]).max() < 0.1 * np.abs(dense.F_measured[mid] - slow[mid]).max()
    assert sparse.meta["warnings"] and "0.5 Hz" in sparse.meta["warnings"][0] and not dense.meta["warnings"]


def test_fleet_maps_a_decoded_table(tmp_path: Path, day_1hz: Path, default_table: Path) -> None:
    from jaxcvt.fleet import discover_logs, run_fleet

    logs = tmp_path / "logs" / "tractor_t"
    logs.mkdir(parents=True)
    (logs / "day.csv").write_bytes(day_1hz.read_bytes())
    pd.read_csv(day_1hz).to_parquet(logs / "day2.parquet")
    (logs / "notes.csv").write_text("a,b\n1,2\n")  # neither a CAN log nor a table: not picked up
    found = [p.name for p, _, _ in discover_logs([str(tmp_path / "logs")])]
    assert found == ["day.csv", "day2.parquet"]
    res = run_fleet(
        [str(logs / "day.csv")],
        tmp_path / "out",
        tables=default_table,
        figures=False,
        progress=False,
        echo=lambda s: None,
        pto="off",
    )
    row = res.rows[0]
    assert row["status"] == "ok", row["error"]
    assert int(row["valid_samples"]) > 0 and "no EC1" in row["notes"]


def test_modes_with_the_drawbar_estimate(tmp_path: Path, default_table: Path) -> None:
    """`jaxcvt modes --estimate`: the classifier also reads the drawbar power, and the estimate's words carry over."""
    from jaxcvt.cli import main

    other = _other_machine_export(tmp_path)
    out = tmp_path / "m"
    args = ["modes", str(other), "--out", str(out), "--estimate", "--tables", str(default_table), "--no-figures"]
    assert main([*args, "--labels", "label", "--label-map", synth.label_map()]) == 0
    j = json.loads((out / "modes.json").read_text())
    f = j["files"][0]
    assert "drawbar" in f["modes"]["sources"] and f["filter"].startswith("Butterworth")
    assert any("may not come from the machine of the parameter file" in n for n in f["notes"])
    assert j["agreement"] > 0.85  # the model's force on another machine is off; speed, load and heading still hold


def test_the_parser_offers_the_states_prep_accepts() -> None:
    """``--four-wd`` / ``--pto`` offer exactly what preprocessing accepts (one tuple, ``jaxcvt.states``)."""
    import argparse

    from jaxcvt.commands.args import add_table_inputs
    from jaxcvt.prep.offline import STATE_CHOICES

    parser = argparse.ArgumentParser(exit_on_error=False)
    add_table_inputs(parser)
    for value in STATE_CHOICES:
        args = parser.parse_args(["--four-wd", value, "--pto", value])
        assert (args.four_wd, args.pto) == (value, value)
    with pytest.raises(argparse.ArgumentError, match="invalid choice"):
        parser.parse_args(["--four-wd", "sometimes"])
