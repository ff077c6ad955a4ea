"""The one pipeline: whole-log runs, the chunk interface, and the files it writes.

The table is a small-grid build of the default machine (built once into the session's table
cache); the log is a short simulated FT1 drawbar test, read back in chunks.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jaxcvt.can.decode import Decoder
from jaxcvt.can.readers import iter_log
from jaxcvt.config import Params, load_params
from jaxcvt.estimate import ESTIMATE_COLUMNS, estimate_columns, estimate_samples
from jaxcvt.exports import open_signals
from jaxcvt.io import write_json_atomic, write_text_atomic
from jaxcvt.pipeline import Pipeline, drawbar_from_log
from jaxcvt.prep import CausalPreprocessor, preprocess, resolve_sources
from jaxcvt.prep.columns import concat_columns, n_rows

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "tables" / "default.toml"


@pytest.fixture(scope="session")
def small_setup(tmp_path_factory: pytest.TempPathFactory, cache_dir: Path) -> tuple[Params, Pipeline, Path]:
    """(params of a 9 x 9 table grid, its pipeline, a simulated BLF log of 45 s)."""
    from jaxcvt.sim.run import simulate

    folder = tmp_path_factory.mktemp("pipeline")
    text = DEFAULT.read_text()
    for key in ("n_T", "n_omega"):
        text, count = re.subn(rf"(?m)^{key}\s*=\s*[^#\n]+", f"{key} = 9 ", text)
        assert count == 1
    toml = folder / "small.toml"
    toml.write_text(text)
    params = load_params(toml)
    pipeline = Pipeline.load(params, None, cache_dir, progress=False)
    sim = simulate("FT1", load_params(DEFAULT), folder / "sim", minutes=0.75, fmt="blf", seed=3)
    return params, pipeline, Path(sim.log)


def _assert_rows_equal(a: dict[str, np.ndarray], b: dict[str, np.ndarray], columns: tuple[str, ...]) -> None:
    assert n_rows(a) == n_rows(b) > 1000
    for c in columns:
        np.testing.assert_allclose(
            np.asarray(a[c], np.float64), np.asarray(b[c], np.float64), rtol=1e-9, atol=0, equal_nan=True, err_msg=c
        )


def test_run_log_equals_the_steps_and_drawbar_from_log(small_setup: tuple[Params, Pipeline, Path]) -> None:
    params, pipeline, log = small_setup
    result = pipeline.run_log(log)
    decoded = open_signals(log, params=params)
    prep_df, _ = preprocess(decoded, params)
    df, summary = estimate_samples(prep_df, pipeline.table, pipeline.consts)
    assert list(result.samples.columns) == list(ESTIMATE_COLUMNS)
    pd.testing.assert_frame_equal(result.samples, df)
    for key in ("samples", "valid", "moving", "flag_counts"):
        assert result.estimate[key] == summary[key]
    assert result.estimate["valid"] > 1000
    again = drawbar_from_log(log, params, pipeline.table)
    pd.testing.assert_frame_equal(again.samples, result.samples)
    # engine SFC is there wherever the engine delivers power, drawbar or not
    sfc_e = result.samples["sfc_engine"].to_numpy()
    power = (result.samples["T_ice"] * result.samples["omega_ice"]).to_numpy() > 0
    assert np.isfinite(sfc_e[power]).mean() > 0.9 and np.isnan(sfc_e[~power]).all()
    assert 150 < np.nanmedian(sfc_e) < 400  # g/kWh of a diesel at work


def test_estimate_columns_is_the_frame_path(small_setup: tuple[Params, Pipeline, Path]) -> None:
    params, pipeline, log = small_setup
    prep_df, _ = preprocess(open_signals(log, params=params), params)
    cols = {c: prep_df[c].to_numpy() for c in prep_df.columns}
    out = estimate_columns(cols, pipeline.table, pipeline.consts)
    df, _ = estimate_samples(prep_df, pipeline.table, pipeline.consts)
    _assert_rows_equal(out, {c: df[c].to_numpy() for c in df.columns}, ESTIMATE_COLUMNS)
    # padded chunks of the streaming path give the same rows
    _assert_rows_equal(pipeline.estimate(cols, padded=True), out, ESTIMATE_COLUMNS)


@pytest.mark.parametrize("chunk_frames", [997, 20_000])
def test_chunk_interface_equals_the_whole_log_causal(
    small_setup: tuple[Params, Pipeline, Path], chunk_frames: int
) -> None:
    """Decoded chunks pushed, rows pulled up to the newest engine-speed sample: the whole log's causal rows."""
    params, pipeline, log = small_setup
    decoded = open_signals(log, params=params)
    whole, _, summary = pipeline.run(decoded, causal=True)
    choice = resolve_sources(decoded, params)
    stream = pipeline.stream(CausalPreprocessor(params, sources=choice.sources, pin_mode=choice.pin_mode))
    decoder = Decoder(None, params.can)
    engine = choice.sources["omega_ice"]
    parts, until = [], -np.inf
    for frames in iter_log(log, chunk_frames=chunk_frames):
        new = decoder.feed(frames)
        stream.push(new)
        if engine in new:
            t, v = new[engine]
            fin = np.isfinite(v)
            if fin.any():
                until = max(until, float(t[fin].max()))
        if np.isfinite(until):
            parts.append(stream.pull(until))
    parts.append(stream.finish())
    rows = concat_columns([p for p in parts if n_rows(p)])
    _assert_rows_equal(rows, whole, ESTIMATE_COLUMNS)
    got = stream.summary(warnings=[])
    for key in ("samples", "valid", "moving", "flag_counts", "unmatched_moving"):
        assert got[key] == summary[key], key


def test_atomic_files_respect_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        p = write_text_atomic(tmp_path / "a.txt", "x")
        assert stat.S_IMODE(p.stat().st_mode) == 0o644
        os.umask(0o077)
        q = write_json_atomic(tmp_path / "b.json", {"a": 1})
        assert stat.S_IMODE(q.stat().st_mode) == 0o600
        os.chmod(p, 0o640)  # a replaced file keeps its mode, as a plain write would
        write_text_atomic(p, "y")
        assert stat.S_IMODE(p.stat().st_mode) == 0o640 and p.read_text() == "y"
    finally:
        os.umask(old)


def test_stream_log_equals_run_log(small_setup: tuple[Params, Pipeline, Path], tmp_path: Path) -> None:
    """Two passes, bounded memory, rows in row groups: the whole-log rows to 1e-6 of range, the same counts."""
    import json

    import pyarrow.parquet as pq

    _, pipeline, log = small_setup
    whole = pipeline.run_log(log)
    out = tmp_path / "streamed.parquet"
    got = pipeline.stream_log(log, out, chunk_frames=3001, block_s=7.0)
    assert got.samples is None and got.meta["streamed"]
    df = pq.read_table(out).to_pandas()
    want = whole.samples
    assert list(df.columns) == list(want.columns) and len(df) == len(want) > 1000
    for c in want.columns:
        a, b = df[c].to_numpy(np.float64), want[c].to_numpy(np.float64)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=c)
        fin = np.isfinite(b)
        if fin.any():
            assert np.max(np.abs(a[fin] - b[fin])) <= 1e-6 * max(np.ptp(b[fin]), 1e-12), c
    for key in ("samples", "valid", "moving", "flag_counts", "unmatched_moving"):
        assert got.estimate[key] == whole.estimate[key], key
    meta = json.loads(pq.read_schema(out).metadata[b"jaxcvt"])
    assert meta["estimate"]["valid"] == whole.estimate["valid"] and meta["units"]["F_d"] == "N"
    assert pq.read_schema(out).field("F_d").metadata[b"unit"] == b"N"
    for column in ("F_d_kN", "sfc"):
        a, b = got.valid_stats(column), whole.valid_stats(column)
        assert a["count"] == b["count"] > 100, column
        for k in ("mean", "median", "max"):
            assert abs(a[k] - b[k]) <= 1e-6 * abs(b[k]), (column, k)
    # the file's median is exact: the streamed file's own values, sorted
    x = df.loc[df["valid"], "F_d_kN"].dropna().to_numpy()
    assert got.valid_stats("F_d_kN")["median"] == float(np.median(x))
    assert not list(tmp_path.glob(".*"))  # no scratch file left


def test_row_group_writer_groups_and_atomicity(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    from jaxcvt.io import ParquetRowGroupWriter

    out = tmp_path / "r.parquet"
    with ParquetRowGroupWriter(out, ("a", "b"), {"a": "s"}, row_group_rows=100) as w:
        for i in range(7):
            w.write({"a": np.arange(45.0) + 45 * i, "b": np.ones(45, bool)})
        w.meta = {"n": 315}
    f = pq.ParquetFile(out)
    assert f.metadata.num_rows == 315 and f.num_row_groups == 4
    np.testing.assert_array_equal(f.read().column("a").to_numpy(), np.arange(315.0))
    with pytest.raises(RuntimeError), ParquetRowGroupWriter(tmp_path / "bad.parquet", ("a",)) as w:
        w.write({"a": np.arange(3.0)})
        raise RuntimeError("stop")
    assert not (tmp_path / "bad.parquet").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["r.parquet"]


def test_drawbar_command_streams(small_setup: tuple[Params, Pipeline, Path], tmp_path: Path) -> None:
    from jaxcvt.cli import main

    params, pipeline, log = small_setup
    toml, tables = str(params.source), str(pipeline.tables_path)
    a, b = tmp_path / "on.parquet", tmp_path / "off.parquet"
    assert main(["drawbar", str(log), "--params", toml, "--tables", tables, "--out", str(a), "--stream", "on"]) == 0
    assert main(["drawbar", str(log), "--params", toml, "--tables", tables, "--out", str(b), "--stream", "off"]) == 0
    import pyarrow.parquet as pq

    ta, tb = pq.read_table(a), pq.read_table(b)
    assert ta.num_rows == tb.num_rows and ta.column_names == tb.column_names
    np.testing.assert_array_equal(ta.column("flags").to_numpy(), tb.column("flags").to_numpy())
