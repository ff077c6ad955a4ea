"""Argument groups shared by the sub-commands, each defined once.

Building a parser must not load the library: this module and every command module import only the
standard library and jaxcvt's dependency-free constant modules (``jaxcvt.sim.catalog``,
``jaxcvt.tables.dtypes``, ``jaxcvt.states``), so that ``jaxcvt --help`` and ``jaxcvt COMMAND --help`` answer at once.
``tests/test_cli.py`` runs every registered command's ``--help`` in a fresh interpreter and fails if
JAX, pandas, Dask, matplotlib, SciPy, h5py, asammdf, python-can or NumPy got imported. Handlers
import what they call inside the handler.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TypeAlias

from jaxcvt.states import STATE_CHOICES

__all__ = [
    "BUS_INTERFACE_HELP",
    "FORMAT_HELP",
    "LOG_HELP",
    "PARAMS_HELP",
    "SKIP_BAD_HELP",
    "STATE_CHOICES",
    "Subparsers",
    "add_brixius",
    "add_bus",
    "add_causal",
    "add_dbc",
    "add_estimation",
    "add_json",
    "add_log",
    "add_log_format",
    "add_no_progress",
    "add_params",
    "add_skip_bad",
    "add_table_inputs",
    "add_tables",
]

#: What ``register(subparsers)`` of a command module receives (``ArgumentParser.add_subparsers()``).
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"
#: A parser or an argument group of one: both take ``add_argument``.
Target: TypeAlias = "argparse.ArgumentParser | argparse._ArgumentGroup"

LOG_HELP = "CAN log (BLF, ASC, MF4, TRC, candump, CSV, J1939 CSV; .gz too) or decoded table (CSV, Parquet)"
#: The names ``--format`` takes: the readers' ``FORMAT_NAMES`` and ``table`` (``jaxcvt.exports.TABLE_FORMAT``),
#: written out because the parser must not import NumPy (``tests/test_cli.py`` checks that they agree).
FORMAT_HELP = (
    "log format, if the file name does not say it: blf, mf4, j1939csv, csv, trc, asc, candump; "
    "table for a decoded table"
)
PARAMS_HELP = "parameter file (default: tables/default.toml)"
SKIP_BAD_HELP = "count and skip damaged parts of the log"
BUS_INTERFACE_HELP = "python-can interface: socketcan, pcan, kvaser, vector, slcan, virtual, ..."


def add_log(p: Target, help: str = LOG_HELP) -> None:
    """The positional ``log``: one CAN log."""
    p.add_argument("log", type=Path, help=help)


def add_log_format(p: Target) -> None:
    """``--format`` of an input log (``args.fmt``), for a file whose name does not say it."""
    p.add_argument("--format", dest="fmt", default=None, help=FORMAT_HELP)


def add_params(p: Target, *, default: Path | None = None, help: str = PARAMS_HELP) -> None:
    """``--params FILE``: the machine's parameter file (``None``: the library's default file)."""
    p.add_argument("--params", type=Path, default=default, help=help)


def add_tables(p: Target, *, allow_mismatch: bool = True) -> None:
    """``--tables``, ``--cache`` (and ``--allow-mismatch``): which transmission table to estimate with."""
    p.add_argument(
        "--tables",
        type=Path,
        default=None,
        help="table file (default: the cached table for the parameters, built when missing)",
    )
    p.add_argument("--cache", type=Path, default=None, help="table cache folder (default: $JAXCVT_CACHE)")
    if allow_mismatch:
        p.add_argument(
            "--allow-mismatch",
            action="store_true",
            help="use a table built for other parameters (its provenance is still printed)",
        )


def add_dbc(p: Target) -> None:
    """``--dbc FILE``: a user DBC instead of the shipped one."""
    p.add_argument(
        "--dbc", type=Path, default=None, help="a user DBC instead of the shipped J1939 one (j1939_drawbar.dbc)"
    )


def add_skip_bad(p: Target, help: str = SKIP_BAD_HELP) -> None:
    """``--skip-bad``: count and skip damaged records instead of failing."""
    p.add_argument("--skip-bad", action="store_true", help=help)


def add_causal(p: Target) -> None:
    """``--causal``: the streaming preprocessing of the live path instead of the zero-phase one."""
    p.add_argument(
        "--causal",
        action="store_true",
        help="causal (streaming) preprocessing as the live path does, instead of zero-phase",
    )


def add_brixius(p: Target) -> None:
    """``--brixius``: Brixius traction efficiency instead of the Eq. (6) fit."""
    p.add_argument("--brixius", action="store_true", help="Brixius traction efficiency instead of the Eq. (6) fit")


def add_bus(p: Target, *, required: bool) -> None:
    """``--interface``, ``--channel``, ``--bitrate``: a python-can bus (``jaxcvt live``, ``jaxcvt replay``)."""
    p.add_argument("--interface", required=required, default=None, help=BUS_INTERFACE_HELP)
    p.add_argument("--channel", required=required, default=None, help="interface channel (can0, PCAN_USBBUS1, 0, ...)")
    p.add_argument("--bitrate", type=int, default=None, help="bit/s, for adapters that set it (J1939: 250000)")


def add_json(p: Target, help: str = "print JSON instead of text") -> None:
    """``--json``: machine-readable output on stdout."""
    p.add_argument("--json", action="store_true", help=help)


def add_no_progress(p: Target) -> None:
    """``--no-progress``: no progress bar."""
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_table_inputs(p: Target) -> None:
    """``--columns``, ``--four-wd``, ``--pto``: what a decoded table (or a log) needs said about itself."""
    p.add_argument(
        "--columns",
        type=Path,
        default=None,
        help="decoded tables: TOML mapping of column names to SPNs or channels (docs/formats.md)",
    )
    p.add_argument(
        "--four-wd",
        choices=STATE_CHOICES,
        default=None,
        help="4WD state where the log has no transfer case state (default: from the log, else unknown)",
    )
    p.add_argument(
        "--pto",
        choices=STATE_CHOICES,
        default=None,
        help="PTO state where the log has no SPN 3948 (default: from the log, else unknown)",
    )


def add_estimation(p: Target) -> None:
    """Everything a command that estimates from one log takes (``jaxcvt drawbar``, ``jaxcvt validate``)."""
    add_log(p)
    add_params(p)
    add_tables(p)
    add_dbc(p)
    add_causal(p)
    add_skip_bad(p)
    add_brixius(p)
    p.add_argument(
        "--gnss",
        type=Path,
        default=None,
        help="GNSS sidecar (speed CSV or NMEA 0183) for V_grd, when [prep] ground_speed_source says gnss",
    )
    p.add_argument(
        "--gnss-offset",
        type=float,
        default=0.0,
        help="seconds added to the sidecar's times to put them on the log's clock",
    )
    add_table_inputs(p)
