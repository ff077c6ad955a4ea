"""Benchmark ``ingest``: peak memory and throughput of streamed ingest on a 10-hour log (docs/can.md, "Memory").

The long log: the simulator's one-hour ``day`` mission with background traffic (``jaxcvt simulate
--mission day --minutes 60 --background``, about 1,500 frames/s), laid end to end ten times with
its timestamps shifted by an hour each (54 M frames, a 10-hour BLF), written once into
``$JAXCVT_BENCH_DATA`` (default ``~/.cache/jaxcvt/bench``), never into the repository. The tiles
are written by python-can's ``BLFWriter`` (its file header, containers and compression) with the
CAN_MESSAGE objects packed by NumPy instead of one ``Message`` at a time.

Each figure runs one command in a fresh interpreter and reads that process's peak resident set
(``VmHWM``):

* ``drawbar_10h_*``: ``jaxcvt drawbar LOG10H --stream on`` (bounded memory, two passes);
* ``decode_raw_10h_*``: ``jaxcvt decode LOG10H --raw`` (streamed to Parquet row groups);
* ``baseline_*``: ``jaxcvt drawbar LOG1H --stream off``, the whole-log path on the one-hour log
  (its memory grows with the log); ``streamed_1h_*`` the streamed path on the same hour;
* ``ratio``: the whole-log path's peak RSS on one hour over the streamed path's on ten hours.

``frames_per_s``: frames of the log over the command's wall time (both passes for drawbar).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

GOAL_PEAK_RSS_MB = 1024.0
HOURS = 10


def data_dir() -> Path:
    d = Path(os.environ.get("JAXCVT_BENCH_DATA") or Path.home() / ".cache" / "jaxcvt" / "bench")
    d.mkdir(parents=True, exist_ok=True)
    return d


def hour_log(folder: Path) -> Path:
    """The simulator's one-hour day with background traffic (made once)."""
    log = folder / "day60" / "day.blf"
    if not log.is_file():
        from jaxcvt.config import load_params
        from jaxcvt.sim.run import simulate

        simulate("day", load_params(None), folder / "day60", minutes=60, fmt="blf", seed=7, background=True)
    return log


def _pack_can_messages(t_rel_ns: np.ndarray, ids: np.ndarray, data: np.ndarray, ext: np.ndarray) -> bytes:
    """BLF CAN_MESSAGE objects (object header v1, 1 ns clock), as python-can's BLFWriter packs them."""
    obj = np.dtype(
        [
            ("sig", "S4"),
            ("header_size", "<u2"),
            ("header_version", "<u2"),
            ("obj_size", "<u4"),
            ("obj_type", "<u4"),
            ("flags", "<u4"),
            ("client", "<u2"),
            ("version", "<u2"),
            ("ts", "<u8"),
            ("channel", "<u2"),
            ("msg_flags", "u1"),
            ("dlc", "u1"),
            ("id", "<u4"),
            ("data", "u1", (8,)),
        ]
    )
    out = np.zeros(t_rel_ns.size, dtype=obj)
    out["sig"] = b"LOBJ"
    out["header_size"] = 32
    out["header_version"] = 1
    out["obj_size"] = 48
    out["obj_type"] = 1  # CAN_MESSAGE
    out["flags"] = 2  # TIME_ONE_NANS
    out["ts"] = t_rel_ns
    out["channel"] = 1
    out["dlc"] = 8
    out["id"] = ids.astype(np.uint32) | np.where(ext, np.uint32(0x80000000), np.uint32(0))
    out["data"] = data[:, :8]
    return out.tobytes()


def tile_log(src: Path, dst: Path, copies: int, period_s: float = 3600.0) -> Path:
    """``copies`` of ``src`` end to end, each shifted by ``period_s``, as one BLF (made once)."""
    if dst.is_file():
        return dst
    import can

    from jaxcvt.can.readers import iter_log

    tmp = dst.with_name(f".{dst.name}.tmp")
    writer = can.BLFWriter(str(tmp))
    step = writer.max_container_size // 48
    start: float | None = None
    try:
        for k in range(copies):
            for frames in iter_log(src, chunk_frames=1 << 20):
                t = frames.timestamp + k * period_s
                if start is None:
                    start = int(float(t[0]) * 1000) / 1000  # BLFWriter's own start, to the millisecond
                    writer.start_timestamp = start
                ns = ((t - start) * 1e9).astype(np.uint64)
                for a in range(0, len(frames), step):
                    b = min(a + step, len(frames))
                    blob = _pack_can_messages(
                        ns[a:b], frames.arbitration_id[a:b], frames.data[a:b], frames.is_extended[a:b]
                    )
                    writer._buffer.append(blob)  # the writer's own buffer: containers as it makes them
                    writer._buffer_size += len(blob)
                    writer.object_count += b - a
                    if writer._buffer_size >= writer.max_container_size:
                        writer._flush()
                writer.stop_timestamp = float(t[-1])
    finally:
        writer.stop()
    os.replace(tmp, dst)
    return dst


def measure(argv: list[str]) -> dict[str, Any]:
    """Run ``jaxcvt ARGV`` in a fresh interpreter: wall time and its peak RSS (MiB).

    The peak is the child's ``VmHWM`` (its own address space's high-water mark): ``ru_maxrss``
    survives ``fork`` and ``exec`` on Linux, so a child would report this process's peak when larger.
    """
    code = (
        "import sys\nfrom jaxcvt.cli import main\nrc = main(sys.argv[1:])\n"
        "hwm = next(l for l in open('/proc/self/status') if l.startswith('VmHWM'))\n"
        "print('PEAK_RSS_KB', hwm.split()[1], file=sys.stderr)\nsys.exit(rc)\n"
    )
    env = {**os.environ, "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu")}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"jaxcvt {' '.join(argv)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    kb = [int(line.split()[1]) for line in proc.stderr.splitlines() if line.startswith("PEAK_RSS_KB")]
    return {"wall_s": wall, "peak_rss_mb": kb[-1] / 1024.0}


def _frames(log: Path) -> int:
    from jaxcvt.can.readers import iter_log

    return sum(len(f) for f in iter_log(log, chunk_frames=1 << 20))


def run(quick: bool = False) -> dict[str, Any]:
    folder = data_dir()
    one = hour_log(folder)
    hours = 2 if quick else HOURS
    long = tile_log(one, folder / f"day{hours}h.blf", hours)
    from jaxcvt.config import load_params
    from jaxcvt.pipeline import default_cache_dir, resolve_tables

    tables = str(resolve_tables(load_params(None), None, default_cache_dir()))
    n_one, n_long = _frames(one), _frames(long)
    out = folder / "out"
    out.mkdir(exist_ok=True)
    common = ["--tables", tables]
    figures: dict[str, Any] = {"log_hours": hours, "log_frames": n_long, "log_bytes": long.stat().st_size}
    runs = {
        "drawbar_10h": ["drawbar", str(long), "--out", str(out / "long.parquet"), "--stream", "on", *common],
        "decode_raw_10h": ["decode", str(long), "--raw", "--out", str(out / "long-raw.parquet")],
        "streamed_1h": ["drawbar", str(one), "--out", str(out / "one-s.parquet"), "--stream", "on", *common],
        "baseline": ["drawbar", str(one), "--out", str(out / "one.parquet"), "--stream", "off", *common],
    }
    for name, argv in runs.items():
        m = measure(argv)
        frames = n_long if name.endswith("10h") else n_one
        figures[f"{name}_peak_rss_mb"] = m["peak_rss_mb"]
        figures[f"{name}_wall_s"] = m["wall_s"]
        figures[f"{name}_frames_per_s"] = frames / m["wall_s"]
    figures["baseline"] = "jaxcvt drawbar --stream off (whole log in memory) on the one-hour log"
    figures["ratio"] = figures["baseline_peak_rss_mb"] / figures["drawbar_10h_peak_rss_mb"]
    figures["goal_peak_rss_mb"] = GOAL_PEAK_RSS_MB
    peaks = (figures["drawbar_10h_peak_rss_mb"], figures["decode_raw_10h_peak_rss_mb"])
    figures["meets_goals"] = bool(max(peaks) <= GOAL_PEAK_RSS_MB)
    figures["drawbar_10h_parquet_bytes"] = (out / "long.parquet").stat().st_size
    return figures
