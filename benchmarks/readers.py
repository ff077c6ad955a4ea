"""Readers suite: jaxcvt's log readers against python-can's readers, frames per second per format.

Random frames (classic CAN, 11/29-bit ids, 0-8 bytes) are written with python-can's own writers;
each file is read by ``jaxcvt.can.readers.read_log`` (best of two) and by python-can's
``LogReader`` (on the first ``baseline_frames`` frames, to bound the time). Reading only: the
``can`` suite measures reading plus decoding.

Run: ``python -m benchmarks.readers [--quick]`` (one JSON object).
"""

from __future__ import annotations

import itertools
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks._common import best_of, machine

FORMATS = {"blf": "BLFWriter", "asc": "ASCWriter", "log": "CanutilsLogWriter", "trc": "TRCWriter", "csv": "CSVWriter"}


def _write(path: Path, writer_name: str, msgs: list[Any]) -> None:
    import can

    kwargs = {"channel": "can0"} if writer_name == "CanutilsLogWriter" else {}
    with getattr(can, writer_name)(str(path), **kwargs) as w:
        for m in msgs:
            w.on_message_received(m)


def _python_can_rate(path: Path, limit: int) -> float:
    import can

    reader = can.LogReader(str(path))
    t0 = time.perf_counter()
    n = sum(1 for _ in itertools.islice(reader, limit))
    dt = time.perf_counter() - t0
    reader.stop()
    return n / dt


def run(quick: bool = False) -> dict[str, Any]:
    from jaxcvt.can.readers import read_log
    from jaxcvt.can.readers.reference import random_messages

    n = 100_000 if quick else 1_000_000
    n_mf4 = 50_000 if quick else 300_000
    baseline_frames = 50_000 if quick else 200_000
    msgs = random_messages(n, seed=0, fd=False, remote=False, errors=False)
    out: dict[str, Any] = {"frames": n, "baseline_frames": baseline_frames, "formats": {}}
    with tempfile.TemporaryDirectory() as d:
        files = {}
        for suffix, writer in FORMATS.items():
            files[suffix] = Path(d) / f"bench.{suffix}"
            _write(files[suffix], writer, msgs)
        files["mf4"] = Path(d) / "bench.mf4"
        _write(files["mf4"], "MF4Writer", msgs[:n_mf4])
        for suffix, path in files.items():
            frames = len(read_log(path))
            ours = best_of(lambda p=path: read_log(p), repeat=2)
            base = _python_can_rate(path, baseline_frames)
            rate = frames / ours
            out["formats"][suffix] = {
                "frames": frames,
                "file_mb": round(path.stat().st_size / 1e6, 1),
                "seconds": round(ours, 3),
                "frames_per_s": round(rate),
                "baseline_frames_per_s": round(base),
                "speedup": round(rate / base, 2),
            }
    out["baseline"] = "python-can LogReader, one Message per frame"
    out["ratio"] = {k: v["speedup"] for k, v in out["formats"].items()}
    return out


if __name__ == "__main__":
    result = run(quick="--quick" in sys.argv)
    result["machine"] = machine()
    print(json.dumps(result, indent=2))
