"""Pieces several reports share: figures as SVG sections, mask reasons, table-check warnings, JSON output."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from jaxcvt.io import write_text_atomic
from jaxcvt.report.page import Section, esc, fmt, headline
from jaxcvt.report.svg import figure_svg

__all__ = [
    "add_figures",
    "clean_json",
    "mask_reason_rows",
    "mask_reasons_table",
    "table_check_warnings",
    "write_json",
]


def add_figures(section: Section, figures: Mapping[str, Any], captions: Mapping[str, str], prefix: str) -> None:
    """Each matplotlib figure of ``figures`` as an inline SVG in ``section`` (in order), with its caption."""
    for name, fig in figures.items():
        section.figure(figure_svg(fig, f"{prefix}-{name}"), captions.get(name, name), name)


def mask_reason_rows(estimate: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The estimate's flag counts as rows: bit, reason, samples, share of all samples, whether it masks."""
    from jaxcvt.estimate import ESTIMATE_FLAG_NAMES, INVALID_FLAGS

    n = int(estimate.get("samples", 0) or 0)
    bit_of = {name: bit for bit, name in ESTIMATE_FLAG_NAMES.items()}
    rows = []
    for name, count in sorted((estimate.get("flag_counts") or {}).items(), key=lambda kv: -int(kv[1])):
        bit = bit_of.get(name, 0)
        rows.append(
            {
                "bit": bit,
                "reason": name,
                "samples": int(count),
                "share": int(count) / n if n else float("nan"),
                "masks": bool(bit & INVALID_FLAGS),
            }
        )
    return rows


def mask_reasons_table(section: Section, rows: list[dict[str, Any]], key: str = "mask_reasons") -> None:
    """The mask-reason table; each count is a headline number (``mask_reasons/<i>/samples``)."""
    if not rows:
        section.p("No sample carries a flag.")
        return
    section.table(
        ["bit", "reason", "samples", "share", "masks the sample"],
        [
            [
                str(r["bit"]),
                esc(r["reason"]),
                headline(f"{key}/{i}/samples", r["samples"]),
                fmt(r["share"], "percent", 2),
                "yes" if r["masks"] else "no (informational)",
            ]
            for i, r in enumerate(rows)
        ],
        numeric=[True, False, True, True, False],
        raw=True,
    )


def table_check_warnings(results: Any) -> list[str]:
    """One warning per failed physical check of the table (:func:`jaxcvt.tables.checks.run_checks` results)."""
    out = []
    for r in results or []:
        if getattr(r, "passed", None) is False:
            out.append(f"table check {r.number} ({r.name}) failed: {r.detail}")
    return out


def clean_json(obj: Any) -> Any:
    """Plain JSON types (NumPy scalars and arrays to Python; tuples to lists); NaN stays NaN."""
    import numpy as np

    if isinstance(obj, Mapping):
        return {str(k): clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean_json(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating | float):
        return float(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | Path, doc: Mapping[str, Any]) -> Path:
    """Write a report's JSON atomically (NaN written as ``NaN``, as Python's json reads it back)."""
    return write_text_atomic(path, json.dumps(clean_json(doc), indent=2, allow_nan=True) + "\n")
