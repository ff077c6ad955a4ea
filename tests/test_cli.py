"""The ``jaxcvt`` command: every command module loads, user errors are one line, help comes without the library."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from jaxcvt.cli import build_parser, main
from jaxcvt.commands import COMMAND_MODULES


def test_every_command_module_registers():
    parser = build_parser()
    assert parser.epilog is None, parser.epilog  # no command lost to a missing module
    sub = next(a for a in parser._actions if a.dest == "command")
    names = set(sub.choices)
    assert len(names) >= len(COMMAND_MODULES)
    assert {"maps", "nets", "tables", "decode", "simulate", "drawbar", "validate", "map", "live", "replay"} <= names


def test_user_error_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[machine]\nname = 1\n")
    assert main(["maps", "build", "--params", str(bad), "--out", str(tmp_path / "m.h5")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("jaxcvt: error:") and "bad.toml" in err and "\n" not in err


def test_no_command_prints_help(capsys):
    assert main([]) == 1
    assert "COMMAND" in capsys.readouterr().out


# --------------------------------------------------------------------------- a parser that answers at once

#: Top-level modules no parser may import: building ``jaxcvt [COMMAND] --help`` loads none of them
#: (what a parser needs lives in dependency-free modules; handlers import the library).
HEAVY = (
    "jax",
    "jaxlib",
    "numpy",
    "pandas",
    "pyarrow",
    "dask",
    "distributed",
    "matplotlib",
    "scipy",
    "h5py",
    "asammdf",
    "can",
    "cantools",
)


def _command_paths(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every command and sub-command the parser registers, as argument prefixes."""
    paths = [prefix]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                paths += _command_paths(sub, (*prefix, name))
    return paths


COMMAND_PATHS = _command_paths(build_parser())


def _imported_modules(importtime_stderr: str) -> set[str]:
    """Module names from ``python -X importtime`` output ('import time: self | cumulative | name')."""
    names = set()
    for line in importtime_stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            name = line.rsplit("|", 1)[1].strip()
            if name != "imported package":
                names.add(name)
    return names


def test_command_paths_cover_every_registered_command():
    tops = {p[0] for p in COMMAND_PATHS if len(p) == 1}
    assert {"maps", "nets", "tables", "decode", "simulate", "drawbar", "validate", "map", "live", "replay"} <= tops
    assert ("tables", "build") in COMMAND_PATHS and ("nets", "train") in COMMAND_PATHS


@pytest.mark.parametrize("path", COMMAND_PATHS, ids=lambda p: " ".join(p) or "jaxcvt")
def test_help_imports_no_heavy_module(path):
    """``jaxcvt [COMMAND ...] --help`` in a fresh interpreter: help printed, no heavy module imported."""
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "jaxcvt", *path, "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith("usage: jaxcvt" + "".join(f" {p}" for p in path))
    modules = _imported_modules(proc.stderr)
    assert "jaxcvt.cli" in modules  # the output really is -X importtime's
    heavy = sorted(m for m in modules if m.split(".")[0] in HEAVY)
    assert not heavy, f"'jaxcvt {' '.join(path)} --help' imported {heavy[:12]}"


def test_shared_options_parse_with_their_defaults():
    """The shared groups of commands/args.py keep each command's flags and defaults."""
    parse = build_parser().parse_args
    a = parse(["decode", "x.blf", "--out", "o.parquet"])
    assert (a.log, a.params, a.dbc, a.fmt, a.skip_bad, a.causal, a.raw) == (
        Path("x.blf"), None, None, None, False, False, False
    )  # fmt: skip
    a = parse(["drawbar", "x.blf", "--out", "o.parquet", "--dbc", "my.dbc", "--skip-bad", "--causal"])
    assert (a.tables, a.cache, a.allow_mismatch, a.brixius, a.gnss, a.gnss_offset) == (
        None,
        None,
        False,
        False,
        None,
        0,
    )
    assert (a.dbc, a.skip_bad, a.causal) == (Path("my.dbc"), True, True)
    a = parse(["validate", "x.blf", "--from-log", "--out", "d"])
    assert (a.measured, a.from_log, a.bootstrap, a.params) == (None, True, 1000, None)
    a = parse(["live", "--interface", "socketcan", "--channel", "can0"])
    assert (a.interface, a.channel, a.bitrate, a.replay, a.speed, a.settle, a.fmt) == (
        "socketcan", "can0", None, None, 10.0, 2.0, None
    )  # fmt: skip
    a = parse(["replay", "x.blf", "--interface", "virtual", "--channel", "c", "--bitrate", "250000"])
    assert (a.speed, a.bitrate, a.skip_bad) == (1.0, 250000, False)
    a = parse(["map", "logs/", "--out", "d", "--workers", "2"])
    assert (a.inputs, a.workers, a.scheduler, a.tables, a.cache, a.skip_bad) == (["logs/"], 2, None, None, None, False)
    assert not hasattr(a, "allow_mismatch")
    a = parse(["tables", "build"])
    assert (a.params, a.out, a.dtype, a.first_pass_cap, a.json) == (
        Path("tables/default.toml"), "tables/default.h5", "float32", 12, False
    )  # fmt: skip
    a = parse(["simulate", "--mission", "FT1", "--out", "d"])
    assert (a.fmt, a.minutes, a.seed, a.params) == ("blf", None, 0, None)


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["replay", "x.blf", "--channel", "c"], "--interface"),
        (["simulate", "--mission", "XX", "--out", "d"], "--mission"),
        (["tables", "build", "--dtype", "float16"], "--dtype"),
        (["live", "--replay", "x.blf", "--format", "xml"], "--format"),
    ],
)
def test_parse_errors_name_the_flag(argv, flag, capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(argv)
    assert exc.value.code == 2
    assert flag in capsys.readouterr().err


def test_format_help_names_every_format() -> None:
    """``--format``'s help, written out for a parser that must not import NumPy, names what it takes."""
    import re

    from jaxcvt.can.readers import FORMAT_NAMES
    from jaxcvt.commands.args import FORMAT_HELP
    from jaxcvt.exports import TABLE_FORMAT

    named = set(re.findall(r"\b[a-z0-9]+\b", FORMAT_HELP.split(":", 1)[1].split(";")[0]))
    assert named == set(FORMAT_NAMES)
    assert FORMAT_HELP.split(";")[1].split()[0] == TABLE_FORMAT


def test_readme_commands_exist_and_their_flags_parse() -> None:
    """Every command of the README's command table is registered, with the options the table shows."""
    import re
    import shlex

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    table = readme.split("| command | what it does | docs |", 1)[1].split("\n\n", 1)[0]
    usages = [u for row in table.splitlines()[2:] for u in re.findall(r"`(jaxcvt [^`]*)`", row.split("|")[1])]
    assert len(usages) >= 12
    # and the other way round: every command is in the table
    listed = {shlex.split(u)[1] for u in usages}
    assert {p[0] for p in COMMAND_PATHS if len(p) == 1} <= listed
    parser = build_parser()

    def sub_parser(path: tuple[str, ...]) -> argparse.ArgumentParser:
        sub = parser
        for name in path:
            sub = next(a.choices[name] for a in sub._actions if isinstance(a, argparse._SubParsersAction))
        return sub

    for usage in usages:
        words = [w.strip("[]") for w in shlex.split(usage)[1:]]
        if "/" in words:  # "tables build / check / info": each sub-command
            assert all((words[0], w) in COMMAND_PATHS for w in words[1:] if w != "/"), usage
            continue
        path = (words[0], words[1]) if len(words) > 1 and (words[0], words[1]) in COMMAND_PATHS else (words[0],)
        assert path in COMMAND_PATHS, usage
        options = sub_parser(path)._option_string_actions
        missing = [w for w in words if w.startswith("--") and w not in options]
        assert not missing, f"{usage}: {missing}"
