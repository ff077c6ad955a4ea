"""``jaxcvt tables build|check|info``: build the HDF5 transmission tables, check and describe them."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from jaxcvt.commands.args import Subparsers, add_json, add_no_progress, add_params
from jaxcvt.errors import SolverError, TableError
from jaxcvt.tables.dtypes import DEFAULT_TABLE_DTYPE, TABLE_DTYPES

__all__ = ["register"]


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser("tables", help="build, check and describe the transmission tables (HDF5)")
    sub = p.add_subparsers(dest="tables_command", metavar="ACTION")

    def usage(args: argparse.Namespace) -> int:  # 'jaxcvt tables' without an action
        p.print_help()
        return 1

    p.set_defaults(func=usage)

    b = sub.add_parser("build", help="solve the grid of a parameter file and write the table file")
    add_params(b, default=Path("tables/default.toml"), help="parameter file (default: %(default)s)")
    b.add_argument("--out", default="tables/default.h5", help="table file to write (default: %(default)s)")
    b.add_argument(
        "--dtype", choices=TABLE_DTYPES, default=DEFAULT_TABLE_DTYPE, help="float type (default %(default)s)"
    )
    b.add_argument("--lossless", action="store_true", help="every efficiency 1: the physics check")
    b.add_argument("--cpu-devices", type=int, default=None, metavar="N", help="split the CPU into N JAX devices")
    b.add_argument("--nets", default=None, metavar="DIR", help="folder of the four net files (default: committed)")
    b.add_argument(
        "--first-pass-cap",
        type=int,
        default=12,
        metavar="N",
        help="first-pass iteration cap of the two-pass scheme (the solver's lane pool runs one pass, without it)",
    )
    add_no_progress(b)
    add_json(b, help="print the build report as JSON")
    b.set_defaults(func=_build)

    c = sub.add_parser("check", help="run the physical checks of docs/model.md; non-zero exit on failure")
    c.add_argument("file", help="table file")
    c.add_argument("--no-recompute", action="store_true", help="skip the loss-free and float64 companion solves")
    c.add_argument("--sample", type=int, default=2000, metavar="N", help="points per stage for the dtype check")
    add_json(c, help="print the results as JSON")
    c.set_defaults(func=_check)

    i = sub.add_parser("info", help="provenance and derived figures (top and shift speeds, limits, flags)")
    i.add_argument("file", help="table file")
    add_params(i, help="verify the table was built from this parameter file")
    i.add_argument("--allow-mismatch", action="store_true", help="with --params: report a mismatch, do not fail")
    add_json(i, help="print as JSON")
    i.set_defaults(func=_info)


def _build(args: argparse.Namespace) -> int:
    if args.cpu_devices is not None:
        if args.cpu_devices < 1:
            raise SolverError(f"--cpu-devices {args.cpu_devices}: give a positive number of devices")
        from jaxcvt.tables.engine import configure_cpu_devices

        os.environ.setdefault("JAX_PLATFORMS", "cpu")
        configure_cpu_devices(args.cpu_devices)
    from jaxcvt.config import load_params
    from jaxcvt.tables.build import build_tables

    params = load_params(args.params)
    report = build_tables(
        params,
        Path(args.out),
        dtype=args.dtype,
        lossless=args.lossless,
        nets_dir=args.nets,
        first_pass_max_iter=args.first_pass_cap,
        progress=not args.no_progress,
    )
    d = report.as_dict()
    if args.json:
        print(json.dumps(d))
    else:
        print(
            f"wrote {d['path']}: {d['n_points']} points in {d['build_s']:.1f} s (solve {d['solve_s']:.1f} s,"
            f" {d['points_per_s'] / 1e6:.2f} M points/s incl. {d['compile_s']:.1f} s compile, {d['n_devices']}"
            f" device(s)); {d['converged_share'] * 100:.4f} % converged"
        )
    return 0


def _check(args: argparse.Namespace) -> int:
    from jaxcvt.tables.checks import format_report, run_checks

    results = run_checks(args.file, recompute=not args.no_recompute, n_sample=args.sample)
    if args.json:
        print(
            json.dumps([{"number": r.number, "name": r.name, "passed": r.passed, "detail": r.detail} for r in results])
        )
    else:
        print(format_report(args.file, results))
    return 1 if any(r.passed is False for r in results) else 0


def _info(args: argparse.Namespace) -> int:
    from jaxcvt.config import load_params
    from jaxcvt.tables.info import format_info, table_info
    from jaxcvt.tables.store import open_tables

    if args.params is not None:
        params = load_params(args.params)
        try:
            open_tables(args.file, params).close()
        except TableError as exc:
            if not args.allow_mismatch:
                raise
            print(f"warning: {exc}", file=sys.stderr)
    info = table_info(args.file)
    print(json.dumps(info, default=str) if args.json else format_info(info))
    return 0
