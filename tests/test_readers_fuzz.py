"""Fuzzing the parsers: random bytes and mutated valid logs either parse or raise LogFormatError."""

from __future__ import annotations

import gzip
import logging
import tempfile
import zlib
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxcvt.can.frames import FrameTable
from jaxcvt.can.readers import ReadReport, read_log
from jaxcvt.can.readers.blf import ObjectWalker
from jaxcvt.can.readers.reference import from_messages, random_messages
from jaxcvt.errors import LogFormatError

# asammdf's MDF4.__del__ fails on an object whose constructor failed (a garbage MF4); the reader
# silences that and reports the constructor's error: an unraisable error here fails the test.
pytestmark = pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")

logging.getLogger("can.io.trc").setLevel(logging.ERROR)  # python-can logs every line it cannot parse

WRITERS = {
    "blf": (can.BLFWriter, {}),
    "asc": (can.ASCWriter, {}),
    "log": (can.CanutilsLogWriter, {"channel": "can0"}),
    "trc": (can.TRCWriter, {}),
    "csv": (can.CSVWriter, {}),
}
SUFFIXES = [*WRITERS, "mf4"]
#: Formats python-can reads from any whole-record prefix (the fuzz checks the frames kept before the damage).
PREFIX_CHECKED = ["blf", "asc", "log", "trc", "csv", "j1939.csv"]
FMT = {"blf": "blf", "asc": "asc", "log": "candump", "trc": "trc", "csv": "csv"}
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


def _read_both(path: Path) -> tuple[FrameTable | None, ReadReport]:
    """Strict and lenient reading: a FrameTable or LogFormatError, nothing else; the lenient table (or None)."""
    lenient, lenient_rep = None, ReadReport()
    for skip in (False, True):
        rep = ReadReport()
        try:
            table = read_log(path, skip_bad=skip, report=rep)
        except LogFormatError as exc:
            assert str(path) in str(exc) or "empty" in str(exc)
            continue
        assert isinstance(table, FrameTable)
        assert rep.frames == len(table)
        # what is read never runs backwards in time
        assert np.all(np.diff(table.timestamp[~np.isnan(table.timestamp)]) >= 0)
        if skip:
            lenient, lenient_rep = table, rep
    return lenient, lenient_rep


HEADER_WORDS = (b";", b"date", b"base", b"internal", b"//", b"begin", b"timestamp,", b",time,")


def _first_frame_line(data: bytes) -> int:
    """Byte offset of a valid text log's first frame line (after its header)."""
    pos = 0
    for line in data.split(b"\n"):
        text = line.strip().lower()
        if text and not text.startswith(HEADER_WORDS) and b"start of measurement" not in text:
            return pos
        pos += len(line) + 1
    return pos


def _intact_frames(suffix: str, data: bytes, changed_at: int, names: dict[int, str]) -> FrameTable:
    """python-can's frames of the part of a valid log before byte ``changed_at``: its whole lines (text)
    or its whole top-level containers (BLF), itself a valid log (the prefix a damaged file must keep)."""
    if suffix == "blf":
        if changed_at < 144:
            return FrameTable.empty()  # the file header is damaged: no frame is owed
        pos, end = 144, 144
        while pos + 16 <= len(data):
            size = int.from_bytes(data[pos + 8 : pos + 12], "little")
            if pos + size > changed_at:
                break
            pos += size + size % 4
            end = pos
        prefix = data[:end]
    else:
        if changed_at <= _first_frame_line(data):
            return FrameTable.empty()  # the header is damaged: no frame is owed
        prefix = data[: data.rfind(b"\n", 0, changed_at) + 1]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"prefix.{suffix}"
        path.write_bytes(prefix)
        if suffix == "j1939.csv":  # no library reads it: the prefix as a valid log of its own is the reference
            return read_log(path)
        reader = can.LogReader(str(path))
        try:
            return from_messages(list(reader), fmt=FMT[suffix], channel_names=names)
        finally:
            reader.stop()


def _assert_prefix_kept(suffix: str, data: bytes, mutated: bytes, read: tuple[FrameTable | None, ReadReport]) -> None:
    """The frames before the first damaged byte are read exactly as python-can reads them."""
    changed_at = next((i for i, (a, b) in enumerate(zip(data, mutated, strict=False)) if a != b), len(mutated))
    if changed_at == len(data) == len(mutated):
        return  # the mutations cancelled out: nothing is damaged
    table, rep = read
    intact = _intact_frames(suffix, data, min(changed_at, len(mutated)), rep.channel_names)
    assert table is not None or len(intact) == 0
    got = table if table is not None else FrameTable.empty()
    assert len(got) >= len(intact)
    assert got.take(slice(0, len(intact))).equals(intact)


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
    mutated = _mutate(data, ops)
    path.write_bytes(mutated)
    read = _read_both(path)
    if suffix != "mf4":  # asammdf reads no prefix of a damaged MF4: only "parse or raise" is checked there
        _assert_prefix_kept(suffix, data, mutated, read)


@pytest.mark.parametrize("suffix", PREFIX_CHECKED)
@FUZZ
@given(cut=st.integers(0, 1 << 20))
def test_truncated_valid_logs_keep_their_prefix(tmp_path: Path, suffix: str, cut: int) -> None:
    data = J1939 if suffix == "j1939.csv" else VALID[suffix]
    cut %= len(data) + 1
    path = tmp_path / f"cut.{suffix}"
    path.write_bytes(data[:cut])
    read = _read_both(path)
    if cut > 0:
        _assert_prefix_kept(suffix, data, data[:cut], read)


@pytest.mark.parametrize("suffix", ["blf", "log", "asc"])
@FUZZ
@given(ops=MUTATIONS)
def test_mutated_gzip_logs(tmp_path: Path, suffix: str, ops: list[tuple[int, int, int, int]]) -> None:
    """A damaged gzip stream keeps the frames of what it decompresses to before the damage."""
    path = tmp_path / f"mutated.{suffix}.gz"
    blob = _mutate(gzip.compress(VALID[suffix]), ops)
    path.write_bytes(blob)
    read = _read_both(path)
    _assert_prefix_kept(suffix, VALID[suffix], _inflated_before_damage(blob), read)


def _inflated_before_damage(blob: bytes) -> bytes:
    """What a (multi-member) gzip stream decompresses to before its first damaged byte, fed byte by byte."""
    out = bytearray()
    z = zlib.decompressobj(wbits=31)
    for byte in blob:
        if z.eof:  # another member follows (or garbage, which fails as a member's header)
            z = zlib.decompressobj(wbits=31)
        try:
            out += z.decompress(bytes([byte]))
        except zlib.error:
            break
    return bytes(out)


def test_unmutated_inputs_parse(tmp_path: Path) -> None:
    """The fuzzers' starting points are valid logs (so the mutations start from something real)."""
    for suffix in SUFFIXES:
        path = tmp_path / f"valid.{suffix}"
        path.write_bytes(VALID[suffix])
        assert len(read_log(path)) >= 40
    path = tmp_path / "valid.csv"
    path.write_bytes(J1939)
    assert len(read_log(path)) == 40


def _blf_objects() -> bytes:
    """The decompressed object stream of the valid BLF (what the walker sees)."""
    data, pos, out = VALID["blf"], 144, []
    while pos + 32 <= len(data):
        size = int.from_bytes(data[pos + 8 : pos + 12], "little")
        body = data[pos + 16 : pos + size]
        out.append(zlib.decompress(body[16:]) if int.from_bytes(body[:2], "little") == 2 else body[16:])
        pos += size + size % 4
    return b"".join(out)


BLF_OBJECTS = _blf_objects()


@FUZZ
@given(ops=MUTATIONS)
def test_blf_run_walk_equals_the_candidate_chain(ops: list[tuple[int, int, int, int]]) -> None:
    """The fast walk over runs of equal objects finds exactly the candidate chain's objects, tail and breaks."""
    buf = np.frombuffer(_mutate(BLF_OBJECTS, ops), np.uint8)
    fast, fast_tail, fast_breaks = ObjectWalker().chain(buf)
    ref, ref_tail, ref_breaks = ObjectWalker().chain_candidates(buf)
    assert fast_tail == ref_tail and fast_breaks == ref_breaks
    assert np.array_equal(fast[fast < fast_tail], ref[ref < ref_tail])
