"""Readers suite: jaxcvt's log readers against python-can's readers, frames per second per format.

Random frames (classic CAN, 11/29-bit ids, 0-8 bytes) are written with python-can's own writers;
each file is read by ``jaxcvt.can.readers.read_log`` (best of two) and by python-can's
``LogReader`` (on the first ``baseline_frames`` frames, to bound the time). Reading only: the
``can`` suite measures reading plus decoding. Both wall time and this process's CPU time are
taken: on a shared machine the CPU-time ratio (``speedup_cpu``) is the steadier one; CPU time
counts both of the BLF reader's inflating threads.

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

from benchmarks._common import machine

FORMATS = {"blf": "BLFWriter", "asc": "ASCWriter", "log": "CanutilsLogWriter", "trc": "TRCWriter", "csv": "CSVWriter"}


def _write(path: Path, writer_name: str, msgs: list[Any]) -> None:
    import can

    kwargs = {"channel": "can0"} if writer_name == "CanutilsLogWriter" else {}
    with getattr(can, writer_name)(str(path), **kwargs) as w:
        for m in msgs:
            w.on_message_received(m)


def _python_can_rates(path: Path, limit: int) -> tuple[float, float]:
    """python-can's frames per wall second and per CPU second."""
    import can

    reader = can.LogReader(str(path))
    t0, c0 = time.perf_counter(), time.process_time()
    n = sum(1 for _ in itertools.islice(reader, limit))
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    reader.stop()
    return n / dt, n / dc


def _ours(path: Path) -> tuple[int, float, float]:
    """Frames, best wall seconds and best CPU seconds of two reads."""
    from jaxcvt.can.readers import read_log

    frames, wall, cpu = 0, float("inf"), float("inf")
    for _ in range(2):
        t0, c0 = time.perf_counter(), time.process_time()
        frames = len(read_log(path))
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return frames, wall, cpu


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
            read_log(path)  # warm: imports, page cache
            frames, wall, cpu = _ours(path)
            base_wall, base_cpu = _python_can_rates(path, baseline_frames)
            out["formats"][suffix] = {
                "frames": frames,
                "file_mb": round(path.stat().st_size / 1e6, 1),
                "seconds": round(wall, 3),
                "frames_per_s": round(frames / wall),
                "baseline_frames_per_s": round(base_wall),
                "speedup": round(frames / wall / base_wall, 2),
                "frames_per_cpu_s": round(frames / cpu),
                "baseline_frames_per_cpu_s": round(base_cpu),
                "speedup_cpu": round(frames / cpu / base_cpu, 2),
            }
    out["baseline"] = "python-can LogReader, one Message per frame"
    out["ratio"] = {k: v["speedup"] for k, v in out["formats"].items()}
    return out


if __name__ == "__main__":
    result = run(quick="--quick" in sys.argv)
    result["machine"] = machine()
    print(json.dumps(result, indent=2))
