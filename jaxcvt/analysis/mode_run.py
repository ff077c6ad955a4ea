"""``jaxcvt modes``: operating modes of decoded tables or CAN logs, scored against hand labels when given.

For each input: its decoded signals (:func:`jaxcvt.exports.open_signals`), the classifier's
inputs (:func:`jaxcvt.analysis.modes.mode_inputs`; with ``estimate`` also the drawbar estimate
of the parameter file's machine), the modes (:func:`jaxcvt.analysis.modes.classify`). Written
to ``out`` (each atomically):

* ``modes.parquet``: one row per sample: ``file``, ``time`` (s), ``mode`` (one of
  :data:`~jaxcvt.analysis.modes.MODE_NAMES`), ``label`` (the hand label mapped to a mode name,
  null where unlabelled; only with labels), ``V_grd`` (m/s), ``load`` (engine power share);
* ``modes.json``: ``seconds_per_mode`` and, with labels, ``agreement`` (share of the labelled
  time), ``agreement_moving`` (over samples whose label is not idle), ``per_label``,
  ``confusion`` (label -> mode -> seconds); the same per file under ``files``;
* ``report.md`` (the confusion matrix in words and numbers) and ``modes.png`` (timeline), unless
  figures are switched off.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from jaxcvt.analysis.modes import (
    IDLE,
    MODE_NAMES,
    ModeReport,
    agreement,
    classify,
    mode_inputs,
    sample_weights,
)
from jaxcvt.errors import JaxcvtError
from jaxcvt.exports import DecodedTable, open_signals
from jaxcvt.io import atomic_path, write_json_atomic, write_parquet_atomic, write_text_atomic
from jaxcvt.prep.offline import SPARSE_RATE_HZ

__all__ = ["MODES_UNITS", "ModesResult", "parse_label_map", "run_modes"]

#: Columns of ``modes.parquet`` and their units.
MODES_UNITS = {
    "file": "-",
    "time": "s",
    "mode": "one of " + ", ".join(MODE_NAMES),
    "label": "hand label mapped to a mode name (null: unlabelled)",
    "V_grd": "m/s",
    "load": "share of the log's observed maximum engine power",
}
#: Label values that mean "no label here" (besides empty cells).
_UNLABELLED = ("none", "ignore", "unlabelled", "unknown")


def parse_label_map(text: str | None) -> dict[str, str]:
    """``'W=field_pass,T=headland'`` -> ``{'W': 'field_pass', 'T': 'headland'}``; errors name ``--label-map``."""
    out: dict[str, str] = {}
    if not text:
        return out
    for item in text.split(","):
        if not item.strip():
            continue
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or not key:
            raise JaxcvtError(f"--label-map: {item!r} is not LABEL=MODE (e.g. W=field_pass)")
        if value not in MODE_NAMES and value not in _UNLABELLED:
            raise JaxcvtError(
                f"--label-map: {key}={value}: the mode must be one of {', '.join(MODE_NAMES)} "
                f"(or {'/'.join(_UNLABELLED)} for samples to leave out)"
            )
        out[key] = value
    return out


def _label_indices(labels: np.ndarray, label_map: Mapping[str, str], source: str) -> tuple[np.ndarray, np.ndarray]:
    """Hand labels -> (mode index or -1, mode name or None); an unknown label is an error naming it."""
    idx = np.full(labels.shape, -1, np.int64)
    names = np.full(labels.shape, None, dtype=object)
    unknown: set[str] = set()
    for i, raw in enumerate(labels):
        if raw is None:
            continue
        text = str(raw).strip()
        if text.endswith(".0") and text[:-2].lstrip("-").isdigit():
            text = text[:-2]  # integer codes read through a float column (one with empty cells)
        value = label_map.get(text, text)
        if value in _UNLABELLED:
            continue
        if value not in MODE_NAMES:
            unknown.add(str(raw))
            continue
        idx[i] = MODE_NAMES.index(value)
        names[i] = value
    if unknown:
        raise JaxcvtError(
            f"{source}: label(s) {sorted(unknown)[:10]} are not mode names; map them with --label-map "
            f"(e.g. --label-map {','.join(f'{u}=field_pass' for u in sorted(unknown)[:2])})"
        )
    return idx, names


@dataclass
class FileModes:
    """One input's modes."""

    file: str
    frame: pd.DataFrame
    report: ModeReport
    weights: np.ndarray
    label_idx: np.ndarray | None
    score: dict[str, Any] | None
    notes: list[str] = field(default_factory=list)
    table: dict[str, Any] | None = None
    input_rate_hz: float = math.nan
    filter: str = ""


@dataclass
class ModesResult:
    """What :func:`run_modes` wrote and found."""

    out: Path
    files: list[FileModes]
    summary: dict[str, Any]
    written: list[Path]


def _modes_of(
    path: Path,
    params: Any,
    *,
    labels: str | None,
    label_map: Mapping[str, str],
    columns: Any,
    four_wd: str | None,
    pto: str | None,
    dbc: Any,
    skip_bad: bool,
    estimate: Callable[[Any], tuple[pd.DataFrame, list[str], str]] | None,
) -> FileModes:
    decoded = open_signals(path, params=params, dbc=dbc, skip_bad=skip_bad, columns=columns, labels=labels)
    notes: list[str] = []
    prep_filter = ""
    if estimate is not None:
        df, est_notes, prep_filter = estimate(decoded)
        notes += est_notes
        inp = mode_inputs(
            decoded,
            params,
            time=df["time"].to_numpy(np.float64),
            V=df["V_grd"].to_numpy(np.float64),
            F_d=df["F_d"].to_numpy(np.float64),
            four_wd=four_wd,
            pto=pto,
        )
    else:
        # a table is classified at its own rows; a CAN log at its ground-speed samples (at most 10 Hz)
        t = decoded.times if isinstance(decoded, DecodedTable) else None
        try:
            inp = mode_inputs(decoded, params, time=t, four_wd=four_wd, pto=pto)
        except ValueError as exc:
            raise JaxcvtError(f"{path}: {exc}") from None
    mode, rep = classify(inp, params.maps.modes)
    w = sample_weights(inp.time, inp.gap)
    frame = pd.DataFrame(
        {
            "file": np.full(len(inp), str(path), dtype=object),
            "time": inp.time,
            "mode": pd.Categorical.from_codes(mode.astype(np.int64), categories=list(MODE_NAMES)),
            "V_grd": inp.V,
            "load": inp.load if inp.load is not None else np.full(len(inp), np.nan),
        }
    )
    label_idx = None
    score = None
    if labels is not None:
        if not isinstance(decoded, DecodedTable) or decoded.labels is None:
            raise JaxcvtError(f"{path}: --labels needs a decoded table with a {labels!r} column")
        raw = decoded.labels
        if estimate is not None:  # labels are per row: carry the row's label to the estimate's grid
            rows = np.clip(np.searchsorted(decoded.times, inp.time, side="right") - 1, 0, raw.size - 1)
            raw = raw[rows]
        label_idx, names = _label_indices(raw, label_map, str(path))
        frame.insert(3, "label", pd.Categorical(names, categories=list(MODE_NAMES)))
        score = agreement(mode, label_idx, w)
    if inp.load is None:
        frame = frame.drop(columns=["load"])
    table = decoded.table.to_dict() if isinstance(decoded, DecodedTable) else None
    d = np.diff(inp.time)
    rate = 1.0 / float(np.median(d[d > 0])) if (d > 0).any() else math.nan
    filt = prep_filter or (
        f"skipped (input {rate:.3g} Hz)"
        if rate < SPARSE_RATE_HZ
        else "none (the classifier reads the signals as sampled; its medians smooth them)"
    )
    return FileModes(str(path), frame, rep, w, label_idx, score, notes + rep.notes, table, rate, filt)


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:.1f} %"


def _markdown(result: ModesResult, params: Any, labels: str | None) -> str:
    s = result.summary
    lines = [
        "# Operating modes",
        "",
        f"Parameter file: `{params.source}` (machine: {params.machine.name}); rules `[maps.modes]` "
        "(docs/fleet.md, 'Operating modes').",
        "",
        "| file | samples | hours | " + " | ".join(MODE_NAMES) + " |",
        "|---|---|---|" + "---|" * len(MODE_NAMES),
    ]
    for f in result.files:
        secs = f.report.seconds_per_mode
        total = sum(secs.values()) or 1.0
        lines.append(
            f"| {Path(f.file).name} | {f.report.samples} | {total / 3600:.2f} | "
            + " | ".join(f"{100 * secs[m] / total:.1f} %" for m in MODE_NAMES)
            + " |"
        )
    if labels is not None:
        lines += [
            "",
            f"## Agreement with the hand labels (column `{labels}`)",
            "",
            f"Agreement: **{_pct(s['agreement'])}** of {s['labelled_seconds']:.0f} labelled seconds; "
            f"on the moving part (label not idle): **{_pct(s['agreement_moving'])}**.",
            "",
            "Confusion matrix, seconds (rows: label, columns: mode the classifier gave):",
            "",
            "| label \\ mode | " + " | ".join(MODE_NAMES) + " | recall |",
            "|---|" + "---|" * (len(MODE_NAMES) + 1),
        ]
        for lab, row in s["confusion"].items():
            lines.append(
                f"| {lab} | "
                + " | ".join(f"{row[m]:.0f}" for m in MODE_NAMES)
                + f" | {_pct(s['per_label'].get(lab, math.nan))} |"
            )
        if len(result.files) > 1:
            lines += ["", "| file | agreement | moving |", "|---|---|---|"]
            for f in result.files:
                if f.score is not None:
                    lines.append(
                        f"| {Path(f.file).name} | {_pct(f.score['agreement'])} | {_pct(f.score['agreement_moving'])} |"
                    )
    lines += ["", "## Inputs", ""]
    for f in result.files:
        lines.append(
            f"**{Path(f.file).name}** ({f.input_rate_hz:.3g} Hz, filter: {f.filter}): "
            + "; ".join(f"{k}: {v}" for k, v in f.report.sources.items())
        )
        lines.append(
            f"U-turns {f.report.uturns}, light passes (by the U-turn pattern) {f.report.light_passes}, "
            f"stops kept in their mode {f.report.stops_bridged} samples, filled {f.report.filled}, "
            f"undetected {f.report.per_mode.get('undetected', 0)} samples."
        )
        lines.extend(f"- {n}" for n in f.notes)
        if f.table and f.table.get("ignored"):
            lines.append(f"- ignored columns (unknown): {', '.join(f.table['ignored'])}")
        lines.append("")
    return "\n".join(lines) + "\n"


def _figure(result: ModesResult, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = ["#2e7d32", "#f9a825", "#1565c0", "#9e9e9e", "#d32f2f"]
    n = len(result.files)
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.6 * n), squeeze=False)
    for ax, f in zip(axes[:, 0], result.files, strict=True):
        t = f.frame["time"].to_numpy()
        t = (t - t[0]) / 60.0 if t.size else t
        codes = f.frame["mode"].cat.codes.to_numpy()
        ax.plot(t, f.frame["V_grd"].to_numpy() * 3.6, color="k", lw=0.6, label="ground speed, km/h")
        for i, name in enumerate(MODE_NAMES):
            sel = codes == i
            if sel.any():
                ax.fill_between(t, 0, -4, where=sel, color=colors[i], step="post", label=name)
        if "label" in f.frame:
            lab = f.frame["label"].cat.codes.to_numpy()
            for i in range(len(MODE_NAMES)):
                sel = lab == i
                if sel.any():
                    ax.fill_between(t, -5, -9, where=sel, color=colors[i], step="post")
            ax.text(0, -7, " labels", va="center", fontsize=7)
        ax.text(0, -2, " modes", va="center", fontsize=7)
        ax.set_title(Path(f.file).name, fontsize=9)
        ax.set_xlabel("time, min")
        ax.set_ylabel("km/h")
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=6)
    fig.tight_layout()
    path = out / "modes.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path


def run_modes(
    inputs: Sequence[str | Path],
    out: str | Path,
    params: Any,
    *,
    labels: str | None = None,
    label_map: str | Mapping[str, str] | None = None,
    columns: Any = None,
    four_wd: str | None = None,
    pto: str | None = None,
    dbc: Any = None,
    skip_bad: bool = False,
    estimate: Callable[[Any], tuple[pd.DataFrame, list[str], str]] | None = None,
    figures: bool = True,
) -> ModesResult:
    """Classify every input and write ``out/modes.parquet``, ``modes.json``, ``report.md`` (module docstring).

    ``estimate``: a function from decoded signals to the drawbar estimate frame (``time``,
    ``V_grd``, ``F_d``), notes and the preprocessing's filter; None classifies without it.
    """
    out = Path(out)
    lm = parse_label_map(label_map) if isinstance(label_map, str) or label_map is None else dict(label_map)
    if lm and labels is None:
        raise JaxcvtError("--label-map needs --labels COLUMN (the column holding the hand labels)")
    files = [
        _modes_of(
            Path(p),
            params,
            labels=labels,
            label_map=lm,
            columns=columns,
            four_wd=four_wd,
            pto=pto,
            dbc=dbc,
            skip_bad=skip_bad,
            estimate=estimate,
        )
        for p in inputs
    ]
    if not files:
        raise JaxcvtError("no inputs given")
    frame = pd.concat([f.frame for f in files], ignore_index=True)
    frame["mode"] = pd.Categorical(frame["mode"].astype(str), categories=list(MODE_NAMES))
    if "label" in frame:
        frame["label"] = pd.Categorical(frame["label"].astype(object), categories=list(MODE_NAMES))
    weights = np.concatenate([f.weights for f in files])
    codes = frame["mode"].cat.codes.to_numpy().astype(np.int64)
    secs = np.bincount(codes, weights=weights, minlength=len(MODE_NAMES))
    summary: dict[str, Any] = {
        "seconds_per_mode": {m: float(secs[i]) for i, m in enumerate(MODE_NAMES)},
        "samples": len(frame),
        "params": params.source,
        "machine": params.machine.name,
        "rules": {k: getattr(params.maps.modes, k) for k in params.maps.modes.__dataclass_fields__},
        "files": [
            {
                "file": f.file,
                "samples": f.report.samples,
                "input_rate_hz": f.input_rate_hz,
                "filter": f.filter,
                "seconds_per_mode": f.report.seconds_per_mode,
                "modes": f.report.to_dict(),
                "notes": f.notes,
                **({"table": f.table} if f.table else {}),
                **(f.score or {}),
            }
            for f in files
        ],
    }
    if labels is not None:
        lab = np.concatenate([f.label_idx for f in files if f.label_idx is not None])
        summary.update(agreement(codes, lab, weights))
        summary["labels_column"] = labels
        summary["label_map"] = lm
        moving = (lab >= 0) & (lab != IDLE)
        summary["moving_labelled_seconds"] = float(weights[moving].sum())
    written = [
        write_parquet_atomic(frame, out / "modes.parquet", MODES_UNITS, meta={"params": params.source}),
        write_json_atomic(out / "modes.json", summary),
    ]
    result = ModesResult(out, files, summary, written)
    written.append(write_text_atomic(out / "report.md", _markdown(result, params, labels)))
    if figures:
        written.append(_figure(result, out))
    return result
