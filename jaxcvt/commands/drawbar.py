"""``jaxcvt drawbar LOG``: drawbar force, slip and SFC from a CAN log (seed Eqs. 5-7, 15-16)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from jaxcvt.commands.args import Subparsers, add_estimation
from jaxcvt.errors import JaxcvtError

if TYPE_CHECKING:
    from jaxcvt.pipeline import DrawbarResult

__all__ = ["handler", "print_summary", "register", "run_estimate"]


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser("drawbar", help="estimate drawbar force, slip and SFC from a CAN log")
    add_estimation(p)
    p.add_argument("--out", type=Path, required=True, help="Parquet file to write (atomically)")
    p.add_argument(
        "--report",
        action="store_true",
        help="also write F.report.html and F.report.json beside the Parquet file F.parquet (docs/reports.md)",
    )
    p.set_defaults(func=handler)


def run_estimate(args: argparse.Namespace) -> DrawbarResult:
    """Parameters, table and the whole pipeline for one log (the arguments of :func:`add_estimation`)."""
    from jaxcvt.config import load_params
    from jaxcvt.pipeline import Pipeline
    from jaxcvt.prep import read_gnss

    params = load_params(args.params)
    pipeline = Pipeline.load(params, args.tables, args.cache, allow_mismatch=args.allow_mismatch, brixius=args.brixius)
    table_path = pipeline.tables_path
    gnss = read_gnss(args.gnss, time_offset=args.gnss_offset) if args.gnss is not None else None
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
    df = result.samples
    valid = df["valid"].to_numpy()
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
    if valid.any():
        f = df.loc[valid, "F_d_kN"]
        print(f"  drawbar force: mean {f.mean():.2f} kN, median {f.median():.2f} kN, max {f.max():.2f} kN")
        sfc = df.loc[valid, "sfc"].dropna()  # NaN where the drawbar power is not positive
        if len(sfc):
            print(f"  SFC (vehicle, drawbar): median {sfc.median():.0f} g/kWh over {len(sfc)} samples")
    for name, count in est["flag_counts"].items():
        print(f"  {count:>9d} samples: {name}")


def handler(args: argparse.Namespace) -> int:
    from jaxcvt.estimate import DRAWBAR_UNITS
    from jaxcvt.io import write_parquet_atomic

    try:
        result = run_estimate(args)
    except JaxcvtError as exc:
        if args.report:  # the report still says why there is nothing to show
            from jaxcvt.report.commands import drawbar_report

            print(f"wrote {drawbar_report(args, None, error=str(exc))[0]}")
        raise
    write_parquet_atomic(result.samples, args.out, DRAWBAR_UNITS, meta=result.summary())
    print_summary(result)
    print(f"wrote {args.out}")
    if args.report:
        from jaxcvt.report.commands import drawbar_report

        print(f"wrote {drawbar_report(args, result)[0]}")
    return 0
