"""Fuzzing the parsers: random bytes and mutated valid logs either parse or raise LogFormatError."""

from __future__ import annotations

import gzip
import tempfile
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxcvt.can.frames import FrameTable
from jaxcvt.can.readers import ReadReport, read_log
from jaxcvt.can.readers.reference import random_messages
from jaxcvt.errors import LogFormatError

# asammdf's MDF4.__del__ fails on an object whose constructor failed (a garbage MF4): its own
# unraisable AttributeError, not ours; the reader turns the constructor's error into LogFormatError.
pytestmark = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")

WRITERS = {
    "blf": (can.BLFWriter, {}),
    "asc": (can.ASCWriter, {}),
    "log": (can.CanutilsLogWriter, {"channel": "can0"}),
    "trc": (can.TRCWriter, {}),
    "csv": (can.CSVWriter, {}),
}
SUFFIXES = [*WRITERS, "mf4"]
FUZZ = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def _valid(suffix: str) -> bytes:
    msgs = random_messages(
        60, seed=1, fd=suffix in ("blf", "asc", "log"), remote=suffix != "trc", errors=suffix != "trc"
    )
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"v.{suffix}"
        if suffix == "mf4":
            msgs = random_messages(60, seed=1, fd=False, remote=False, errors=False)
            with can.MF4Writer(str(path)) as w:
                for m in msgs:
                    w.on_message_received(m)
        else:
            writer, kw = WRITERS[suffix]
            with writer(str(path), **kw) as w:
                for m in msgs:
                    w.on_message_received(m)
        return path.read_bytes()


VALID = {s: _valid(s) for s in SUFFIXES}
J1939 = b",time,pgn,priority,source,destination,data,description\n" + b"".join(
    f"{i},{i * 10}.0,{[61444, 65265, 60416, 59904][i % 4]},{3 + i % 4},{i % 5},255,"
    f"{' '.join(f'{(i * 7 + k) % 256:02X}' for k in range(8 - i % 3))} ,Unknown\n".encode()
    for i in range(40)
)


def _read_both(path: Path) -> None:
    """Strict and lenient reading: a FrameTable or LogFormatError, nothing else."""
    for skip in (False, True):
        rep = ReadReport()
        try:
            table = read_log(path, skip_bad=skip, report=rep)
        except LogFormatError as exc:
            assert str(path) in str(exc) or "empty" in str(exc)
            continue
        assert isinstance(table, FrameTable)
        assert rep.frames == len(table)
        if len(table) > 1 and skip:
            assert np.all(np.diff(table.timestamp[~np.isnan(table.timestamp)]) >= 0)


def _mutate(data: bytes, ops: list[tuple[int, int, int, int]]) -> bytes:
    buf = bytearray(data)
    for kind, pos, length, value in ops:
        if not buf:
            break
        p = pos % len(buf)
        if kind == 0:  # flip one byte
            buf[p] ^= (value % 255) + 1
        elif kind == 1:  # delete a range
            del buf[p : p + length]
        elif kind == 2:  # duplicate a range
            buf[p:p] = buf[p : p + length]
        elif kind == 3:  # truncate
            del buf[p:]
        else:  # overwrite with one byte value
            buf[p : p + length] = bytes([value % 256]) * len(buf[p : p + length])
    return bytes(buf)


MUTATIONS = st.lists(
    st.tuples(st.integers(0, 4), st.integers(0, 1 << 20), st.integers(1, 64), st.integers(0, 255)),
    min_size=1,
    max_size=6,
)


@pytest.mark.parametrize("suffix", [*SUFFIXES, "j1939.csv"])
@FUZZ
@given(blob=st.binary(max_size=2000))
def test_random_bytes(tmp_path: Path, suffix: str, blob: bytes) -> None:
    path = tmp_path / f"random.{suffix}"
    path.write_bytes(blob)
    _read_both(path)


@pytest.mark.parametrize("suffix", [*SUFFIXES, "j1939.csv"])
@FUZZ
@given(ops=MUTATIONS)
def test_mutated_valid_logs(tmp_path: Path, suffix: str, ops: list[tuple[int, int, int, int]]) -> None:
    data = J1939 if suffix == "j1939.csv" else VALID[suffix]
    path = tmp_path / f"mutated.{suffix}"
    path.write_bytes(_mutate(data, ops))
    _read_both(path)


@pytest.mark.parametrize("suffix", ["blf", "log", "asc"])
@FUZZ
@given(ops=MUTATIONS)
def test_mutated_gzip_logs(tmp_path: Path, suffix: str, ops: list[tuple[int, int, int, int]]) -> None:
    path = tmp_path / f"mutated.{suffix}.gz"
    path.write_bytes(_mutate(gzip.compress(VALID[suffix]), ops))
    _read_both(path)


def test_unmutated_inputs_parse(tmp_path: Path) -> None:
    """The fuzzers' starting points are valid logs (so the mutations start from something real)."""
    for suffix in SUFFIXES:
        path = tmp_path / f"valid.{suffix}"
        path.write_bytes(VALID[suffix])
        assert len(read_log(path)) >= 40
    path = tmp_path / "valid.csv"
    path.write_bytes(J1939)
    assert len(read_log(path)) == 40
