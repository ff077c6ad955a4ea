"""``jaxcvt decode LOG --out FILE.parquet``: J1939 signals from a CAN log (raw or preprocessed at 100 Hz)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from jaxcvt.commands.args import (
    Subparsers,
    add_causal,
    add_dbc,
    add_log,
    add_log_format,
    add_params,
    add_skip_bad,
    add_table_inputs,
)

__all__ = ["RAW_UNITS", "handler", "raw_streamed", "register"]


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "decode",
        help="decode a CAN log's J1939 signals (SI units) to Parquet",
        description=(
            "Decode a CAN log with the shipped J1939 DBC (or --dbc). Without --raw: the preprocessed 100 Hz "
            "signals (seed section 2.1.2). With --raw: every decoded value at its own timestamp, long form."
        ),
    )
    add_log(p)
    add_params(p)
    add_dbc(p)
    p.add_argument("--raw", action="store_true", help="long form: time, source_address, pgn, spn, value (SI)")
    add_causal(p)
    add_skip_bad(p)
    add_log_format(p)
    p.add_argument("--out", type=Path, required=True, help="Parquet file to write (atomically)")
    add_table_inputs(p)
    p.set_defaults(func=handler)


#: Columns of ``--raw`` output and their units.
RAW_UNITS = {"time": "s", "source_address": "-", "pgn": "-", "spn": "-", "value": "SI, per SPN (see spn_units)"}


def raw_streamed(args: argparse.Namespace, params: Any) -> int:
    """``--raw`` of a CAN log in bounded memory: each decoded chunk's values, in time order, as Parquet row groups.

    The rows of :meth:`DecodedLog.to_long_frame` (a value that arrives a chunk after a later one, a
    transport-protocol message completed late, stays in its chunk); the summary's gap and PTO lines
    read the few series they name, kept for it.
    """
    import dataclasses

    import numpy as np

    from jaxcvt.can.decode import Decoder
    from jaxcvt.can.j1939 import SPN_AT_LEAST_ONE_PTO_ENGAGED
    from jaxcvt.can.readers import ReadReport, iter_log
    from jaxcvt.can.summary import GAP_SPNS
    from jaxcvt.io import ParquetRowGroupWriter

    report = ReadReport()
    decoder = Decoder(args.dbc, params.can, keep_series=False)
    pgn_of = {s.spn: m.pgn for m in decoder.plan.messages for s in m.signals if s.spn is not None}
    kept_spns = {*GAP_SPNS, SPN_AT_LEAST_ONE_PTO_ENGAGED}
    kept: dict[tuple[int, int], tuple[list[np.ndarray], list[np.ndarray]]] = {}
    values = 0
    with ParquetRowGroupWriter(args.out, tuple(RAW_UNITS), RAW_UNITS, row_group_rows=1 << 20) as writer:
        for frames in iter_log(args.log, fmt=args.fmt, skip_bad=args.skip_bad, report=report):
            new = sorted(decoder.feed(frames).items())
            if not new:
                continue
            time = np.concatenate([t for _, (t, _) in new])
            order = np.argsort(time, kind="stable")
            writer.write(
                {
                    "time": time[order],
                    "source_address": np.concatenate([np.full(t.size, k[1], np.int16) for k, (t, _) in new])[order],
                    "pgn": np.concatenate([np.full(t.size, pgn_of.get(k[0], -1), np.int32) for k, (t, _) in new])[
                        order
                    ],
                    "spn": np.concatenate([np.full(t.size, k[0], np.int32) for k, (t, _) in new])[order],
                    "value": np.concatenate([v for _, (_, v) in new])[order],
                }
            )
            values += int(time.size)
            for k, (t, v) in new:
                if k[0] in kept_spns:
                    slot = kept.setdefault(k, ([], []))
                    slot[0].append(t)
                    slot[1].append(v)
        decoded = decoder.finish()
        for k, (ts, vs) in kept.items():
            if k in decoded.series:
                t, v = np.concatenate(ts), np.concatenate(vs)
                order = np.argsort(t, kind="stable")
                decoded.series[k] = dataclasses.replace(decoded.series[k], time=t[order], value=v[order])
        print(report.summary())
        print(decoded.summary(gap_max=params.prep.gap_max))
        writer.meta = {
            "log": str(args.log),
            "params": params.source,
            "dbc": decoded.plan.source,
            "read": {"frames": report.frames, "damaged": report.damaged},
            "decode": decoded.stats.to_dict(),
            "spn_units": {str(s.spn): s.unit for s in decoded.series.values()},
            "streamed": True,
        }
    print(f"wrote {args.out}: {values} values of {len(decoded.series)} (SPN, source) series")
    return 0


def handler(args: argparse.Namespace) -> int:
    from jaxcvt.can.readers import ReadReport
    from jaxcvt.config import load_params
    from jaxcvt.exports import DecodedTable, open_signals
    from jaxcvt.exports.table import TABLE_FORMAT, TABLE_SUFFIXES
    from jaxcvt.io import write_parquet_atomic

    params = load_params(args.params)
    name = args.log.name.lower().removesuffix(".gz")
    # a log whose suffix no decoded table has (BLF, MF4, ASC, TRC, candump) streams; a CSV or text file
    # may be either and is opened whole, where the table-or-log decision is made
    if args.raw and args.columns is None and args.fmt != TABLE_FORMAT and Path(name).suffix not in TABLE_SUFFIXES:
        return raw_streamed(args, params)
    report = ReadReport()
    decoded = open_signals(
        args.log,
        dbc=args.dbc,
        params=params,
        skip_bad=args.skip_bad,
        fmt=args.fmt,
        report=report,
        progress=sys.stderr.isatty(),
        columns=args.columns,
    )
    if not isinstance(decoded, DecodedTable):
        print(report.summary())
    print(decoded.summary(gap_max=params.prep.gap_max))
    meta: dict[str, Any] = {
        "log": str(args.log),
        "params": params.source,
        "dbc": decoded.plan.source,
        "read": {"frames": report.frames, "damaged": report.damaged},
        "decode": decoded.stats.to_dict(),
    }
    if isinstance(decoded, DecodedTable):
        meta["table"] = decoded.table.to_dict()
    if args.raw:
        df = decoded.to_long_frame()
        spn_units = {str(s.spn): s.unit for s in decoded.series.values()}
        meta["spn_units"] = spn_units
        write_parquet_atomic(df, args.out, RAW_UNITS, meta=meta)
        print(f"wrote {args.out}: {len(df)} values of {len(decoded.series)} (SPN, source) series")
        return 0
    from jaxcvt.prep import PREP_UNITS, preprocess  # only here: --raw needs no preprocessing (nor SciPy)

    df, prep_report = preprocess(decoded, params, causal=args.causal, four_wd=args.four_wd, pto=args.pto)
    print(prep_report.summary())
    meta["prep"] = prep_report.to_dict()
    write_parquet_atomic(df, args.out, PREP_UNITS, meta=meta)
    print(f"wrote {args.out}: {len(df)} samples at {params.prep.fs:g} Hz")
    return 0
