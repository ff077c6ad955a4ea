"""``jaxcvt decode LOG --out FILE.parquet``: J1939 signals from a CAN log (raw or preprocessed at 100 Hz)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["handler", "register"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "decode",
        help="decode a CAN log's J1939 signals (SI units) to Parquet",
        description=(
            "Decode a CAN log with the shipped J1939 DBC (or --dbc). Without --raw: the preprocessed 100 Hz "
            "signals (seed section 2.1.2). With --raw: every decoded value at its own timestamp, long form."
        ),
    )
    p.add_argument("log", type=Path, help="CAN log (BLF, ASC, MF4, TRC, candump, CSV, J1939 CSV; .gz too)")
    p.add_argument("--params", type=Path, default=None, help="parameter file (default: tables/default.toml)")
    p.add_argument("--dbc", type=Path, default=None, help="a user DBC instead of the shipped j1939_drawbar.dbc")
    p.add_argument("--raw", action="store_true", help="long form: time, source_address, pgn, spn, value (SI)")
    p.add_argument("--causal", action="store_true", help="causal (streaming) preprocessing instead of zero-phase")
    p.add_argument("--skip-bad", action="store_true", help="count and skip damaged parts of the log")
    p.add_argument("--format", dest="fmt", default=None, help="log format, if the file name does not say it")
    p.add_argument("--out", type=Path, required=True, help="Parquet file to write (atomically)")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    from jaxcvt.can.decode import decode_log
    from jaxcvt.can.readers import ReadReport
    from jaxcvt.config import load_params
    from jaxcvt.io import write_parquet_atomic

    params = load_params(args.params)
    report = ReadReport()
    decoded = decode_log(
        args.log,
        dbc=args.dbc,
        params=params,
        skip_bad=args.skip_bad,
        fmt=args.fmt,
        report=report,
        progress=sys.stderr.isatty(),
    )
    print(report.summary())
    print(decoded.summary(gap_max=params.prep.gap_max))
    meta: dict[str, Any] = {
        "log": str(args.log),
        "params": params.source,
        "dbc": decoded.plan.source,
        "read": {"frames": report.frames, "damaged": report.damaged},
        "decode": decoded.stats.to_dict(),
    }
    if args.raw:
        df = decoded.to_long_frame()
        spn_units = {str(s.spn): s.unit for s in decoded.series.values()}
        meta["spn_units"] = spn_units
        units = {
            "time": "s",
            "source_address": "-",
            "pgn": "-",
            "spn": "-",
            "value": "SI, per SPN (see spn_units)",
        }
        write_parquet_atomic(df, args.out, units, meta=meta)
        print(f"wrote {args.out}: {len(df)} values of {len(decoded.series)} (SPN, source) series")
        return 0
    from jaxcvt.prep import PREP_UNITS, preprocess

    df, prep_report = preprocess(decoded, params, causal=args.causal)
    print(prep_report.summary())
    meta["prep"] = prep_report.to_dict()
    write_parquet_atomic(df, args.out, PREP_UNITS, meta=meta)
    print(f"wrote {args.out}: {len(df)} samples at {params.prep.fs:g} Hz")
    return 0
