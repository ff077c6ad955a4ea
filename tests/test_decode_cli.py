"""``jaxcvt decode``: raw long form and preprocessed output, units in the Parquet metadata, clean errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from jaxcvt.can.decode import decode_log
from jaxcvt.cli import main


def test_raw_long_form_matches_decoded_series(can_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    log = can_data / "jd5055e-highRPM2.csv"
    out = tmp_path / "raw.parquet"
    assert main(["decode", str(log), "--raw", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "transport: 8 completed (BAM 6, RTS/CTS 2)" in printed
    assert "EEC1   PGN  61444 SA   0: 1530 messages" in printed
    table = pq.read_table(out)
    assert table.column_names == ["time", "source_address", "pgn", "spn", "value"]
    assert table.schema.field("time").metadata[b"unit"] == b"s"
    meta = json.loads(table.schema.metadata[b"jaxcvt"])
    assert meta["spn_units"]["190"] == "rad/s" and meta["spn_units"]["183"] == "m3/s"
    assert meta["decode"]["transport"]["completed_rts"] == 2
    df = table.to_pandas()
    assert df["time"].is_monotonic_increasing
    dec = decode_log(log)
    for (spn, sa), s in dec.series.items():
        rows = df[(df["spn"] == spn) & (df["source_address"] == sa)]
        np.testing.assert_array_equal(rows["time"].to_numpy(), s.time)
        np.testing.assert_array_equal(rows["value"].to_numpy(), s.value)
    assert len(df) == sum(len(s) for s in dec.series.values())
    assert not list(tmp_path.glob(".*.tmp"))  # atomic write left no temporary file


def test_preprocessed_output(can_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "prep.parquet"
    assert main(["decode", str(can_data / "css-idle-engine-100hz.MF4"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "prep:" in printed and "decode: transport: 152 completed" in printed
    table = pq.read_table(out)
    for col in ("time", "omega_ice", "T_ice", "T_ref", "omega_pin", "V_th", "fuel_rate", "segment", "flags"):
        assert col in table.column_names
    assert table.schema.field("omega_ice").metadata[b"unit"] == b"rad/s"
    df = table.to_pandas()
    # the idling engine: about 650 rpm, reference torque 2386 N m
    assert np.nanmedian(df["omega_ice"]) == pytest.approx(650 * np.pi / 30, rel=0.02)
    assert np.nanmax(df["T_ref"]) == 2386.0


def test_user_errors_are_one_line(can_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["decode", str(tmp_path / "missing.blf"), "--raw", "--out", str(tmp_path / "x.parquet")]) == 2
    err = capsys.readouterr().err
    assert "missing.blf" in err and "Traceback" not in err
    bad = tmp_path / "bad.dbc"
    bad.write_text("this is no DBC\n")
    log = can_data / "jd5055e-highRPM2.csv"
    assert main(["decode", str(log), "--raw", "--dbc", str(bad), "--out", str(tmp_path / "y.parquet")]) == 2
    err = capsys.readouterr().err
    assert "bad.dbc" in err and "Traceback" not in err
    assert not (tmp_path / "y.parquet").exists()


def test_causal_flag_reaches_prep(can_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "causal.parquet"
    log = str(can_data / "css-idle-engine-100hz.MF4")
    assert main(["decode", log, "--causal", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "causal" in printed and "zero-phase" not in printed
    meta = json.loads(pq.read_table(out).schema.metadata[b"jaxcvt"])
    assert meta["prep"]["causal"] is True


def test_causal_output_is_causal(can_data: Path, tmp_path: Path) -> None:
    """Every row ``decode --causal`` writes depends on the log up to its time only: the rows of the log's
    first half are the rows of the whole log at those times. The zero-phase output (no ``--causal``)
    is not, which shows the comparison can tell."""
    log = can_data / "jd5055e-highRPM2.csv"
    lines = log.read_bytes().splitlines(keepends=True)
    half = tmp_path / "half.csv"
    half.write_bytes(b"".join(lines[: len(lines) // 2]))
    rows = {}
    for name, path in (("whole", log), ("half", half)):
        for causal in (True, False):
            out = tmp_path / f"{name}-{causal}.parquet"
            assert main(["decode", str(path), "--out", str(out), *(["--causal"] if causal else [])]) == 0
            rows[name, causal] = pq.read_table(out).to_pandas()
    for causal in (True, False):
        whole, first = rows["whole", causal], rows["half", causal]
        both = first.merge(whole, on="time", suffixes=("_half", "_whole"))
        assert len(both) == len(first) > 1000 and len(whole) > 2 * len(first)
        columns = [c for c in first.columns if c != "time" and np.issubdtype(first[c].dtype, np.number)]
        assert {"omega_ice", "T_ice", "V_th", "flags"} <= set(columns)
        differ = {
            c: int((~np.isclose(both[f"{c}_half"], both[f"{c}_whole"], rtol=0, atol=0, equal_nan=True)).sum())
            for c in columns
        }
        if causal:
            assert not any(differ.values()), differ
        else:
            assert differ["omega_ice"] > 100 and differ["T_ice"] > 100, differ
