"""CAN log to drawbar force: decode, preprocess, look up, estimate (seed sections 2.1.2-2.1.4).

The one path every front end uses (``jaxcvt drawbar``, ``jaxcvt validate``, the fleet batch,
the live estimator's offline twin), so they cannot drift apart.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import pandas as pd

from jaxcvt.config import Params
from jaxcvt.estimate import InverseTable, constants_from_params, estimate_samples, inverse_from_tables

__all__ = ["DrawbarResult", "default_cache_dir", "drawbar_from_log", "estimation_table", "resolve_tables"]


def default_cache_dir() -> Path:
    """Where tables built on demand are kept: ``$JAXCVT_CACHE`` or ``~/.cache/jaxcvt/tables``."""
    env = os.environ.get("JAXCVT_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "jaxcvt" / "tables"


def resolve_tables(
    params: Params, tables: str | Path | None = None, cache_dir: str | Path | None = None, progress: bool = True
) -> Path:
    """The table file to use: ``tables`` if given, else the cached table for ``params`` (built when missing)."""
    if tables is not None:
        return Path(tables)
    from jaxcvt.tables.build import build_or_load_cached

    return build_or_load_cached(params, cache_dir or default_cache_dir(), progress=progress)


def estimation_table(
    path: str | Path, params: Params, *, allow_mismatch: bool = False, dtype: jnp.dtype = jnp.float32
) -> InverseTable:
    """Open a table file (its provenance checked against ``params``) and load its inverse table."""
    from jaxcvt.tables.store import open_tables

    with open_tables(path, params, allow_mismatch=allow_mismatch) as t:
        return inverse_from_tables(t, dtype=dtype)


@dataclass
class DrawbarResult:
    """The estimate of one log and what each stage reported."""

    samples: pd.DataFrame
    decode: Any
    prep: Any
    estimate: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        stats = self.decode
        return {
            **self.meta,
            "frames": getattr(stats, "frames", None),
            "prep": self.prep.to_dict() if hasattr(self.prep, "to_dict") else self.prep,
            "estimate": self.estimate,
        }


def drawbar_from_log(
    log: str | Path,
    params: Params,
    table: InverseTable,
    *,
    dbc: Any = None,
    causal: bool = False,
    skip_bad: bool = False,
    gnss: Any = None,
    brixius: bool = False,
    fmt: str | None = None,
) -> DrawbarResult:
    """Decode ``log``, preprocess it at 100 Hz, and estimate drawbar force, slip and SFC per sample."""
    from jaxcvt.can.decode import decode_log
    from jaxcvt.prep import preprocess

    decoded = decode_log(log, dbc=dbc, params=params, skip_bad=skip_bad, fmt=fmt)
    prep_df, prep_report = preprocess(decoded, params, causal=causal, gnss=gnss)
    df, est_summary = estimate_samples(prep_df, table, constants_from_params(params, brixius=brixius))
    meta = {"log": str(log), "causal": causal, "traction_model": "brixius" if brixius else "eq6-fit"}
    return DrawbarResult(df, decoded.stats, prep_report, est_summary, meta)
