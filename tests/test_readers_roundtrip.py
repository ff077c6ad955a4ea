"""Round trips: frames written by python-can's writers read back identical to python-can's own readers."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import can
import numpy as np
import pytest

from jaxcvt.can.frames import FRAME_COLUMNS, FrameTable
from jaxcvt.can.readers import ReadReport, iter_log, read_log
from jaxcvt.can.readers.reference import from_messages, python_can_frames, random_messages

N = 3000

# (suffix, writer, writer kwargs, what the format can carry)
WRITERS = {
    "blf": (can.BLFWriter, {}, {"fd": True, "remote": True, "errors": True}),
    "asc": (can.ASCWriter, {}, {"fd": True, "remote": True, "errors": True}),
    "log": (can.CanutilsLogWriter, {"channel": "can0"}, {"fd": True, "remote": True, "errors": True}),
    # python-can's TRC writer drops FD, remote and error frames; its CSV has no channel/FD flag
    "trc": (can.TRCWriter, {}, {"fd": False, "remote": False, "errors": False}),
    "csv": (can.CSVWriter, {}, {"fd": False, "remote": True, "errors": True}),
}
FMT = {"blf": "blf", "asc": "asc", "log": "candump", "trc": "trc", "csv": "csv", "mf4": "mf4"}


def _write(path: Path, suffix: str, msgs: list[object]) -> None:
    writer_cls, kwargs, _ = WRITERS[suffix]
    with writer_cls(str(path), **kwargs) as w:
        for m in msgs:
            w.on_message_received(m)


@pytest.fixture(scope="module", params=sorted(WRITERS))
def written(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    suffix = request.param
    msgs = random_messages(N, seed=hash(suffix) % 1000, **WRITERS[suffix][2])
    path = tmp_path_factory.mktemp("rt") / f"frames.{suffix}"
    _write(path, suffix, msgs)
    return suffix, path


def test_round_trip_identical_to_python_can(written: tuple[str, Path]) -> None:
    suffix, path = written
    rep = ReadReport()
    ours = read_log(path, report=rep)
    ref = python_can_frames(path, fmt=FMT[suffix], channel_names=rep.channel_names)
    assert len(ours) == len(ref) >= N * 0.8
    assert not rep.damaged
    assert ours.equals(ref)
    # the generator's mix is really there
    assert ours.is_extended.any() and (~ours.is_extended).any()
    if WRITERS[suffix][2]["fd"]:
        assert ours.is_fd.any() and ours.length.max() == 64
    if WRITERS[suffix][2]["errors"]:
        assert ours.is_error.any()
    if WRITERS[suffix][2]["remote"]:
        assert ours.is_remote.any()


def test_round_trip_gzip(written: tuple[str, Path], tmp_path: Path) -> None:
    suffix, path = written
    gz = tmp_path / (path.name + ".gz")
    with path.open("rb") as f, gzip.open(gz, "wb") as g:
        shutil.copyfileobj(f, g)
    rep = ReadReport()
    ours = read_log(gz, report=rep)
    ref = python_can_frames(gz, fmt=FMT[suffix], channel_names=rep.channel_names)
    assert ours.equals(ref)
    assert ours.equals(read_log(path))


def test_round_trip_in_small_chunks(written: tuple[str, Path]) -> None:
    _, path = written
    chunks = list(iter_log(path, chunk_frames=257))
    assert len(chunks) > 5 and all(len(c) <= 257 for c in chunks)
    assert FrameTable.concat(chunks).equals(read_log(path))


def test_text_readers_across_block_boundaries(written: tuple[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    """Tiny read blocks: lines cut between blocks must join again (and line numbers stay right)."""
    _, path = written
    from jaxcvt.can.readers import _text, blf

    whole = read_log(path)
    monkeypatch.setattr(blf, "BATCH_BYTES", 5000)
    monkeypatch.setattr(_text.iter_text_blocks, "__defaults__", (4093,))
    assert read_log(path).equals(whole)


def test_mf4_round_trip(tmp_path: Path) -> None:
    msgs = random_messages(N, seed=7, fd=False, remote=False, errors=False)
    path = tmp_path / "frames.mf4"
    with can.MF4Writer(str(path)) as w:
        for m in msgs:
            w.on_message_received(m)
    ours = read_log(path)
    ref = python_can_frames(path, fmt="mf4")
    assert len(ours) == N
    assert ours.equals(ref)
    # and the written frames themselves came back
    assert np.allclose(ours.timestamp, [m.timestamp for m in msgs], rtol=0, atol=1e-6)  # type: ignore[attr-defined]
    assert np.array_equal(ours.arbitration_id, [m.arbitration_id for m in msgs])  # type: ignore[attr-defined]


def _candump_default_line(m: can.Message, name: str, with_time: bool) -> str:
    """candump's default text output (lib.c sprint_long_canframe without -x)."""
    ident = f"{m.arbitration_id:08X}" if m.is_extended_id else f"{m.arbitration_id:03X}"
    head = f"({m.timestamp:.6f})  " if with_time else "  "
    if m.is_remote_frame:
        return f"{head}{name}  {ident}   [{m.dlc}]  remote request"
    size = f"[{len(m.data):02d}]" if m.is_fd else f"[{len(m.data)}]"
    body = "  ".join([" ".join(f"{b:02X}" for b in m.data)]) if len(m.data) else ""
    return f"{head}{name}  {ident}  {size}  {body}".rstrip()


@pytest.mark.parametrize("with_time", [True, False])
def test_candump_default_text_matches_the_same_frames_as_dash_l(tmp_path: Path, with_time: bool) -> None:
    msgs = random_messages(N, seed=11, errors=False)
    for m in msgs:
        m.is_rx = True  # type: ignore[attr-defined]  # the default text has no direction
        m.timestamp = float(f"{m.timestamp:.6f}")  # type: ignore[attr-defined]  # and microseconds
    names = {0: "can0", 1: "vcan1"}
    text = tmp_path / "default.log"
    text.write_text(
        "\n".join(_candump_default_line(m, names[m.channel], with_time) for m in msgs) + "\n"  # type: ignore[attr-defined]
    )
    rep = ReadReport()
    ours = read_log(text, report=rep)
    assert rep.channel_names == {0: "can0", 1: "vcan1"}
    ref = from_messages(msgs, fmt="candump", channel_names=rep.channel_names)
    if with_time:
        assert ours.equals(ref)
    else:
        assert np.isnan(ours.timestamp).all()
        assert any("NaN" in n for n in rep.notes)
        assert _without_time(ours).equals(_without_time(ref))


def _without_time(t: FrameTable) -> FrameTable:
    cols = {k: getattr(t, k) for k in FRAME_COLUMNS}
    cols["timestamp"] = np.zeros(len(t))
    return FrameTable(**cols)
