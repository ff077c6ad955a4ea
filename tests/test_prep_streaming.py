"""The streamed zero-phase preprocessing equals the whole-log one (docs/prep.md, "Streaming").

A log is read in chunks of frames, decoded with the transport-protocol state carried, pushed into
the :class:`StreamingPreprocessor` and pulled block by block; its rows must equal those of
:func:`preprocess` over the whole decoded log to 1e-6 of each signal's range, with the same
flags, segments and counts. Chunk boundaries fall inside transport-protocol sessions (odd chunk
sizes), block boundaries inside runs, and a gap cuts the log into two segments.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from jaxcvt.can.decode import Decoder, decode_frames
from jaxcvt.can.frames import FrameTable
from jaxcvt.can.readers import iter_log
from jaxcvt.config import Params, load_params
from jaxcvt.prep import PREP_COLUMNS, preprocess_columns
from jaxcvt.prep.columns import Columns, concat_columns, n_rows
from jaxcvt.prep.streaming import RateCensus, StreamCensus, open_stream

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "tables" / "default.toml"


@pytest.fixture(scope="module")
def params() -> Params:
    return load_params(DEFAULT)


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from jaxcvt.sim.run import simulate

    sim = simulate(
        "FT1", load_params(DEFAULT), tmp_path_factory.mktemp("stream") / "sim", minutes=1.5, fmt="blf", seed=5
    )
    return Path(sim.log)


def _chunks(log: Path, size: int, cut: tuple[float, float] | None = None) -> Iterator[FrameTable]:
    """The log's frames in chunks of ``size``; ``cut``: seconds after the start to leave out (a gap)."""
    t0 = None
    for frames in iter_log(log, chunk_frames=size):
        if cut is not None:
            t0 = float(frames.timestamp[0]) if t0 is None else t0
            rel = frames.timestamp - t0
            frames = frames.take(np.flatnonzero((rel < cut[0]) | (rel >= cut[1])))
        if len(frames):
            yield frames


def stream_rows(chunks: list[FrameTable], params: Params, block_s: float, **kw: str | None) -> tuple[Columns, object]:
    """Two passes over ``chunks``: the census, then decode -> push -> pull block by block."""
    census = StreamCensus()
    dec = Decoder(None, params.can)
    for frames in chunks:
        census.add(dec.feed(frames))
    census.name({k: s.name for k, s in dec.finish().series.items()})
    pre = open_stream(census, params, block_s=block_s, **kw)
    dec = Decoder(None, params.can)
    parts = []
    for frames in chunks:
        for (spn, sa), (t, v) in dec.feed(frames).items():
            pre.push(spn, sa, t, v)
        parts.append(pre.pull_columns(float(frames.timestamp.max())))
    parts.append(pre.finish_columns())
    return concat_columns([p for p in parts if n_rows(p)]), pre.report


def assert_same_rows(got: Columns, want: Columns, tol: float = 1e-6) -> None:
    """Equal grids, flags and segments; every float column within ``tol`` of its range."""
    assert n_rows(got) == n_rows(want) > 0
    np.testing.assert_array_equal(got["time"], want["time"])
    for c in PREP_COLUMNS:
        a, b = np.asarray(got[c]), np.asarray(want[c])
        if b.dtype.kind != "f":
            np.testing.assert_array_equal(a, b, err_msg=c)
            continue
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=f"{c}: NaN pattern")
        fin = np.isfinite(b)
        if fin.any():
            scale = max(float(np.ptp(b[fin])), 1e-12)
            assert float(np.max(np.abs(a[fin] - b[fin]))) <= tol * scale, c


@pytest.mark.parametrize(("chunk_frames", "block_s"), [(997, 7.0), (4096, 20.0), (50_000, 300.0)])
def test_streamed_equals_whole_log(sim_log: Path, params: Params, chunk_frames: int, block_s: float) -> None:
    chunks = list(_chunks(sim_log, chunk_frames, cut=(40.0, 43.5)))
    want, want_rep = preprocess_columns(decode_frames(chunks, None, params.can), params)
    got, rep = stream_rows(chunks, params, block_s)
    assert_same_rows(got, want)
    assert want_rep.segments == 2 and rep.segments == 2  # the cut is a gap longer than gap_max
    for key in ("samples", "segments", "gaps", "unfiltered_runs", "usable_samples", "flag_counts", "nan_counts"):
        assert getattr(rep, key) == getattr(want_rep, key), key
    assert rep.input_samples == want_rep.input_samples
    assert rep.input_duplicates == want_rep.input_duplicates
    assert rep.sources == want_rep.sources and rep.derived == want_rep.derived and rep.missing == want_rep.missing
    assert rep.late_samples == 0
    assert abs(rep.input_rate_hz - want_rep.input_rate_hz) < 1e-3


def test_stated_states_and_missing_ec1_as_the_whole_log(sim_log: Path, params: Params) -> None:
    """No EC1, no transfer case, no PTO state in the log: the parameter file's T_ref and --four-wd/--pto."""
    from jaxcvt.can.j1939 import PGN_CM3, PGN_EC1, PGN_PTODE, PGN_TP_CM, PGN_TP_DT

    # CM3 carries the transfer case selector (SPN 2796); EC1 may come whole or by transport protocol
    drop = [PGN_EC1, PGN_PTODE, PGN_CM3, PGN_TP_CM, PGN_TP_DT]
    chunks = []
    for frames in _chunks(sim_log, 3001):
        pgn = (frames.arbitration_id >> 8) & 0x3FFFF
        pgn = np.where(((pgn >> 8) & 0xFF) < 240, pgn & 0x3FF00, pgn)
        chunks.append(frames.take(np.flatnonzero(~np.isin(pgn, drop))))
    decoded = decode_frames(chunks, None, params.can)
    want, want_rep = preprocess_columns(decoded, params, four_wd="on", pto="off")
    got, rep = stream_rows(chunks, params, 11.0, four_wd="on", pto="off")
    assert_same_rows(got, want)
    assert rep.warnings == want_rep.warnings and rep.derived == want_rep.derived
    assert any("T_ref" in w for w in rep.warnings)


def test_rate_census_median_is_numpys() -> None:
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.choice([0.01, 0.0101, 0.0099, 0.02], size=5001))
    rc = RateCensus()
    for part in np.array_split(t, 7):
        rc.add((190, 0), part)
    want = 1.0 / float(np.median(np.diff(t)))
    assert abs(rc.rate_hz((190, 0)) - want) < 1e-6 * want


@pytest.mark.parametrize(
    "name",
    ["css-idle-engine-100hz.MF4", "css-asammdf-basics.MF4", "css-engine-off-ec1-28byte.MF4", "jd5055e-highRPM2.csv"],
)
def test_real_logs_streamed_equal_whole_log(can_data: Path, params: Params, name: str) -> None:
    """Real logs (MF4 at 100 Hz, EC1 by transport protocol, a John Deere CSV): other clocks and message mixes."""
    chunks = list(_chunks(can_data / name, 2999))
    want, want_rep = preprocess_columns(decode_frames(chunks, None, params.can), params)
    got, rep = stream_rows(chunks, params, 9.0)
    assert_same_rows(got, want)
    assert rep.samples == want_rep.samples and rep.flag_counts == want_rep.flag_counts
    assert rep.sources == want_rep.sources and rep.unfiltered_runs == want_rep.unfiltered_runs


def _assert_raw_streams(log: Path, out: Path) -> None:
    import pyarrow.parquet as pq

    from jaxcvt.can.decode import decode_log
    from jaxcvt.cli import main

    assert main(["decode", str(log), "--raw", "--out", str(out)]) == 0
    got = pq.read_table(out).to_pandas()
    want = decode_log(log).to_long_frame()
    assert len(got) == len(want) > 1000
    for c in want.columns:
        np.testing.assert_array_equal(got[c].to_numpy(), want[c].to_numpy(), err_msg=c)
    assert pq.read_schema(out).field("time").metadata[b"unit"] == b"s"


def test_decode_raw_streams_the_whole_log_rows(sim_log: Path, tmp_path: Path) -> None:
    """``jaxcvt decode --raw`` of a CAN log streams row groups; its rows are the whole log's long frame."""
    _assert_raw_streams(sim_log, tmp_path / "raw.parquet")


def test_decode_raw_streams_a_real_log(can_data: Path, tmp_path: Path) -> None:
    """The same on a real MF4 whose EC1 comes by transport protocol."""
    _assert_raw_streams(can_data / "css-engine-off-ec1-28byte.MF4", tmp_path / "raw.parquet")
