"""The ``jaxcvt`` command: every command module loads, user errors are one line."""

from __future__ import annotations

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
