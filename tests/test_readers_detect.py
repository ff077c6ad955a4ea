"""Format by content: real and written logs under names that do not say their format, through the
library and the command line; errors a command-line user sees name the flags (``--format``,
``--skip-bad``), never the Python keywords."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import can
import pytest

from jaxcvt.can.readers import FORMAT_NAMES, READERS, ReadReport, detect_format, read_log
from jaxcvt.can.readers.reference import random_messages
from jaxcvt.cli import main
from jaxcvt.errors import LogFormatError
from jaxcvt.exports import TABLE_SIGNATURE, open_signals

REAL = {
    "css-asammdf-basics.MF4": "mf4",
    "css-engine-off-ec1-28byte.MF4": "mf4",
    "css-idle-engine-100hz.MF4": "mf4",
    "jd5055e-highRPM2.csv": "j1939csv",
}
WRITTEN = {
    "blf": (can.BLFWriter, {}),
    "asc": (can.ASCWriter, {}),
    "candump": (can.CanutilsLogWriter, {"channel": "can0"}),
    "trc": (can.TRCWriter, {}),
    "csv": (can.CSVWriter, {}),
}
SUFFIXES = {"blf": ".blf", "asc": ".asc", "candump": ".log", "trc": ".trc", "csv": ".csv"}
# names that say nothing about the format
VAGUE = ("capture.txt", "capture.log", "capture.csv", "capture", "capture.dat", "capture.txt.gz")


def _copy(src: Path, dst: Path) -> Path:
    if dst.name.endswith(".gz"):
        dst.write_bytes(gzip.compress(src.read_bytes()))
    else:
        shutil.copy(src, dst)
    return dst


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("written")
    msgs = random_messages(300, seed=3, fd=False, remote=False, errors=False)
    out = {}
    for fmt, (writer, kw) in WRITTEN.items():
        path = d / f"log{SUFFIXES[fmt]}"
        with writer(str(path), **kw) as w:
            for m in msgs:
                w.on_message_received(m)
        out[fmt] = path
    return out


@pytest.mark.parametrize("name", sorted(REAL))
def test_real_logs_under_vague_names(can_data: Path, tmp_path: Path, name: str) -> None:
    whole = read_log(can_data / name)
    for vague in ("drive.txt", "drive.log", "drive", "drive.bin") + (("drive.txt.gz",) if REAL[name] != "mf4" else ()):
        path = _copy(can_data / name, tmp_path / vague)
        assert detect_format(path) == REAL[name], vague
        assert read_log(path).equals(whole)


@pytest.mark.parametrize("fmt", sorted(WRITTEN))
def test_written_logs_under_vague_names(written: dict[str, Path], tmp_path: Path, fmt: str) -> None:
    rep = ReadReport()
    whole = read_log(written[fmt], report=rep)
    assert len(whole) == 300
    for vague in VAGUE:
        path = _copy(written[fmt], tmp_path / vague)
        assert detect_format(path) == fmt, vague
        assert read_log(path).equals(whole), vague


def test_candump_default_text_by_content(tmp_path: Path) -> None:
    """candump's default layout, with (-t) and without a timestamp, has no header: its line shape decides."""
    with_t = tmp_path / "with_t.txt"
    with_t.write_text("(1436509052.249713)  can0  0CF00400   [8]  F1 7D 7D 00 00 FF FF FF\n")
    no_t = tmp_path / "no_t.txt"
    no_t.write_text("  can0  123   [2]  01 02\n")
    for path in (with_t, no_t):
        assert detect_format(path) == "candump"
        assert len(read_log(path)) == 1


def test_every_signature_is_its_own(written: dict[str, Path], can_data: Path) -> None:
    """Each file matches its own reader's signature and no earlier one (the detection order holds)."""
    files = {**written, "mf4": can_data / "css-idle-engine-100hz.MF4", "j1939csv": can_data / "jd5055e-highRPM2.csv"}
    for fmt, path in files.items():
        head = path.read_bytes()[:4096]
        assert [r.name for r in READERS if r.looks_like(head)][:1] == [fmt]


def test_unrecognisable_file_lists_what_was_tried(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    junk = tmp_path / "junk.txt"
    junk.write_text("hello, this is no CAN log\n")
    with pytest.raises(LogFormatError) as exc:
        read_log(junk)
    text = str(exc.value)
    assert "junk.txt" in text and all(r.signature in text for r in READERS) and "fmt=" in text
    assert TABLE_SIGNATURE not in text  # the CAN readers alone know nothing of decoded tables
    # what the commands try (a decoded table first, then every log format): all of it is listed
    with pytest.raises(LogFormatError) as exc:
        open_signals(junk)
    assert TABLE_SIGNATURE in str(exc.value) and all(r.signature in str(exc.value) for r in READERS)
    assert main(["decode", str(junk), "--raw", "--out", str(tmp_path / "x.parquet")]) == 2
    err = capsys.readouterr().err
    assert "--format" in err and "fmt=" not in err and "BLF (LOGG signature)" in err and TABLE_SIGNATURE in err
    # an unknown --format: named as the flag, with every name it takes (a decoded table's too)
    assert main(["decode", str(junk), "--format", "xml", "--raw", "--out", str(tmp_path / "x.parquet")]) == 2
    err = capsys.readouterr().err
    assert "unknown --format 'xml'" in err and "fmt=" not in err
    assert all(name in err for name in FORMAT_NAMES) and err.rstrip().endswith(", table")


def test_command_line_errors_name_the_flags(
    written: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = str(tmp_path / "x.parquet")
    # a damaged line: the message offers --skip-bad, not skip_bad=True
    bad = tmp_path / "bad.log"
    lines = written["candump"].read_text().splitlines()
    bad.write_text("\n".join([*lines[:5], "garbage here", *lines[5:]]) + "\n")
    assert main(["decode", str(bad), "--raw", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "line 6" in err and "--skip-bad" in err and "skip_bad" not in err
    assert main(["decode", str(bad), "--raw", "--skip-bad", "--out", out]) == 0
    capsys.readouterr()
    # a BLF named .asc: the message says what it looks like and offers --format blf
    wrong = _copy(written["blf"], tmp_path / "really_blf.asc")
    assert main(["decode", str(wrong), "--raw", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "looks like a blf log" in err and "--format blf" in err and "fmt=" not in err
    assert main(["decode", str(wrong), "--format", "blf", "--raw", "--out", out]) == 0
    capsys.readouterr()


def test_a_directory_is_not_a_log(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(LogFormatError, match="is a directory"):
        read_log(tmp_path)
    assert main(["decode", str(tmp_path), "--raw", "--out", str(tmp_path / "x.parquet")]) == 2
    assert "is a directory" in capsys.readouterr().err


@pytest.mark.parametrize("size", [3000, 30000])
def test_truncated_mf4_reports_cleanly(can_data: Path, tmp_path: Path, size: int, capfd: pytest.CaptureFixture) -> None:
    """asammdf's own __del__ and finalisation tracebacks never reach the user: only the error."""
    cut = tmp_path / "cut.mf4"
    cut.write_bytes((can_data / "css-asammdf-basics.MF4").read_bytes()[:size])
    assert main(["decode", str(cut), "--raw", "--out", str(tmp_path / "x.parquet")]) == 2
    captured = capfd.readouterr()
    assert "not a readable MF4" in captured.err
    assert "Traceback" not in captured.err + captured.out and "Exception ignored" not in captured.err
