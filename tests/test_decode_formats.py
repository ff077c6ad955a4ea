"""Every log format, written by python-can's own writer, decodes to the same signals as the frames in memory.

The frames come from the ``can`` benchmark's generator (EEC1, ETC1, EEC3, CCVS1, LFE1, EC1 BAM
transfers and background traffic), so this also checks that the benchmark measures what it says.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxcvt.can.decode import decode_frames, decode_log

# benchmarks/ sits beside the package, not on the test path
_ROOT = str(Path(__file__).resolve().parent.parent)
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)
bench = importlib.import_module("benchmarks.can")


@pytest.fixture(scope="module")
def frames_and_reference() -> tuple:
    frames = bench.synthetic_frames(16000, seed=3)  # 10.7 s: two EC1 BAM transfers
    return frames, decode_frames(frames)


@pytest.mark.parametrize("fmt", ["blf", "asc", "candump", "mf4", "trc", "csv"])
def test_format_decodes_like_memory(fmt: str, tmp_path: Path, frames_and_reference: tuple) -> None:
    frames, ref = frames_and_reference
    path = tmp_path / f"log{bench._SUFFIX[fmt]}"
    bench.write_log(frames, path, fmt)
    dec = decode_log(path)
    assert dec.stats.frames == len(frames)
    assert dec.series.keys() == ref.series.keys()
    for key, s in ref.series.items():
        got = dec.series[key]
        np.testing.assert_array_equal(got.value, s.value, err_msg=f"{fmt} {key}")
        # ASC and TRC count time from the log's start; TRC keeps 0.1 ms, the others microseconds or better
        np.testing.assert_allclose(
            got.time - dec.stats.time_start, s.time - ref.stats.time_start, rtol=0, atol=1e-4, err_msg=f"{fmt} {key}"
        )
    assert dec.stats.tp.completed == ref.stats.tp.completed >= 1
    np.testing.assert_array_equal(dec.get(544).value, np.full(len(dec.get(544)), 2386.0))
