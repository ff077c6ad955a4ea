"""``jaxcvt drawbar LOG``: drawbar force, slip and SFC from a CAN log (seed Eqs. 5-7, 15-16)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from jaxcvt.commands.args import Subparsers, add_estimation
from jaxcvt.errors import JaxcvtError

if TYPE_CHECKING:
    from jaxcvt.pipeline import DrawbarResult

__all__ = ["STREAM_MIN_BYTES", "handler", "print_summary", "register", "run_estimate", "streams"]

#: ``--stream auto`` streams a CAN log larger than this (a whole-log run holds about 30 bytes per frame).
STREAM_MIN_BYTES = 64 << 20


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser("drawbar", help="estimate drawbar force, slip and SFC from a CAN log")
    add_estimation(p)
    p.add_argument("--out", type=Path, required=True, help="Parquet file to write (atomically)")
    p.add_argument(
        "--stream",
        choices=("auto", "on", "off"),
        default="auto",
        help="stream the log through in bounded memory, two passes, rows written in row groups "
        f"(auto: a CAN log over {STREAM_MIN_BYTES >> 20} MiB, not --causal; docs/estimate.md)",
    )
    p.add_argument(
        "--report",
        action="store_true",
        help="also write F.report.html and F.report.json beside the Parquet file F.parquet (docs/reports.md)",
    )
    p.set_defaults(func=handler)


def streams(args: argparse.Namespace) -> bool:
    """Whether ``jaxcvt drawbar`` streams this log (``--stream``; a decoded table or ``--causal`` never does)."""
    mode = getattr(args, "stream", "off")
    if mode == "off" or args.causal or args.columns is not None or not Path(args.log).is_file():
        return False  # a missing log: the whole-log path says what is wrong
    from jaxcvt.exports import is_table

    if is_table(args.log):
        if mode == "on":
            raise JaxcvtError(f"{args.log}: --stream on needs a CAN log; a decoded table is read whole")
        return False
    return mode == "on" or Path(args.log).stat().st_size > STREAM_MIN_BYTES


def run_estimate(args: argparse.Namespace, out: Path | None = None) -> DrawbarResult:
    """Parameters, table and the whole pipeline for one log (the arguments of :func:`add_estimation`).

    ``out``: stream the rows to this Parquet file in bounded memory (:meth:`Pipeline.stream_log`)
    instead of holding them.
    """
    from jaxcvt.config import load_params
    from jaxcvt.pipeline import Pipeline
    from jaxcvt.prep import read_gnss

    params = load_params(args.params)
    pipeline = Pipeline.load(params, args.tables, args.cache, allow_mismatch=args.allow_mismatch, brixius=args.brixius)
    table_path = pipeline.tables_path
    gnss = read_gnss(args.gnss, time_offset=args.gnss_offset) if args.gnss is not None else None
    if out is not None:
        result = pipeline.stream_log(
            args.log,
            out,
            dbc=args.dbc,
            skip_bad=args.skip_bad,
            gnss=gnss,
            four_wd=args.four_wd,
            pto=args.pto,
            progress=sys.stderr.isatty(),
        )
    else:
        result = pipeline.run_log(
            args.log,
            dbc=args.dbc,
            causal=args.causal,
            skip_bad=args.skip_bad,
            gnss=gnss,
            columns=args.columns,
            four_wd=args.four_wd,
            pto=args.pto,
        )
    result.meta["tables"] = str(table_path)
    result.meta["params"] = params.source
    return result


def print_summary(result: DrawbarResult) -> None:
    """Valid samples, force and SFC statistics and flag counts of one log, on stdout."""
    est = result.estimate
    if est["moving"]:
        share = f"{100.0 * est['valid_share_of_moving']:.1f} % of the {est['moving']} moving samples"
    else:
        share = "the tractor never moved: no moving samples"
    print(
        f"{result.meta['log']}: {est['samples']} samples at 100 Hz, {est['valid']} valid ({share}); "
        f"filter: {result.meta.get('filter', '')}"
    )
    for w in est.get("warnings", []):
        print(f"  warning: {w}")
    ignored = result.meta.get("table", {}).get("ignored", [])
    if ignored:
        print(f"  ignored columns (unknown): {', '.join(ignored)}")
    f = result.valid_stats("F_d_kN")
    if f["count"]:
        print(f"  drawbar force: mean {f['mean']:.2f} kN, median {f['median']:.2f} kN, max {f['max']:.2f} kN")
        sfc = result.valid_stats("sfc")  # NaN where the drawbar power is not positive
        if sfc["count"]:
            print(f"  SFC (vehicle, drawbar): median {sfc['median']:.0f} g/kWh over {sfc['count']} samples")
    for name, count in est["flag_counts"].items():
        print(f"  {count:>9d} samples: {name}")


def handler(args: argparse.Namespace) -> int:
    from jaxcvt.estimate import DRAWBAR_UNITS
    from jaxcvt.io import write_parquet_atomic

    try:
        streamed = streams(args)
        result = run_estimate(args, args.out if streamed else None)
    except JaxcvtError as exc:
        if args.report:  # the report still says why there is nothing to show
            from jaxcvt.report.commands import drawbar_report

            print(f"wrote {drawbar_report(args, None, error=str(exc))[0]}")
        raise
    if result.samples is not None:
        write_parquet_atomic(result.samples, args.out, DRAWBAR_UNITS, meta=result.summary())
    print_summary(result)
    print(f"wrote {args.out}")
    if args.report:
        from jaxcvt.report.commands import drawbar_report

        print(f"wrote {drawbar_report(args, result)[0]}")
    return 0
