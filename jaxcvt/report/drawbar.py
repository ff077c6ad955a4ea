"""The report of one log: ``jaxcvt drawbar LOG --out F.parquet --report`` writes ``F.report.html`` and ``.json``.

It shows what the log says about the tractor: drawbar force, slip, vehicle SFC and ground speed
over time (interactive), the force-speed map of the log (the fleet's Fig. 9 and Fig. 10 on the
same ``[maps]`` edges, from :func:`jaxcvt.analysis.maps.aggregate_samples`), every mask reason
with its count, and the engine and vehicle SFC distributions (1st-99th percentile ranges as the
fleet's, :func:`jaxcvt.analysis.maps.sfc_range`). A log with no sample or no valid sample still
gets its report, saying why there is nothing to show.

Headline keys of ``F.report.json`` (SI: N, m/s, W, J, s, kg/J for SFC; ``-`` for shares):
``samples``, ``valid``, ``valid_share_of_moving``, ``duration_s``, ``valid_duration_s``,
``force_mean_N``, ``force_median_N``, ``force_p95_N``, ``force_max_N``, ``speed_mean_moving_m_s``,
``slip_median``, ``drawbar_work_J``, ``drawbar_power_mean_W``, ``sfc_vehicle_median_kg_J``,
``sfc_vehicle_range_kg_J``, ``sfc_engine_median_kg_J``, ``sfc_engine_range_kg_J``,
``mask_reasons`` (list of bit, reason, samples, share, masks), ``nothing_to_show`` (null or why),
and ``estimate`` (the pipeline's summary) and ``provenance``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from jaxcvt import units
from jaxcvt.analysis.maps import aggregate_samples, map_edges, sfc_range
from jaxcvt.analysis.modes import MODE_NAMES
from jaxcvt.report.page import Page, fmt, headline, range_headline
from jaxcvt.report.provenance import Provenance
from jaxcvt.report.sections import add_figures, clean_json, mask_reason_rows, mask_reasons_table, write_json
from jaxcvt.report.timeseries import Panel, Series, time_series

__all__ = ["drawbar_report_data", "drawbar_report_paths", "write_drawbar_report"]


def drawbar_report_paths(parquet: str | Path) -> tuple[Path, Path]:
    """``F.report.html`` and ``F.report.json`` beside ``F.parquet``."""
    p = Path(parquet)
    stem = p.with_suffix("") if p.suffix else p
    return stem.with_name(stem.name + ".report.html"), stem.with_name(stem.name + ".report.json")


def _finite(x: np.ndarray) -> np.ndarray:
    return x[np.isfinite(x)]


def _stat(x: np.ndarray, fn: Any) -> float:
    x = _finite(x)
    return float(fn(x)) if x.size else float("nan")


def _aggregate(samples: pd.DataFrame, params: Any) -> Any:
    n = len(samples)
    nan = np.full(n, np.nan)
    col = lambda c: samples[c].to_numpy(np.float64) if c in samples else nan  # noqa: E731
    edges = map_edges(params.maps)
    agg = aggregate_samples(
        col("F_d"),
        col("V_grd"),
        col("sfc"),
        col("sfc_engine"),
        samples["valid"].to_numpy(bool) if "valid" in samples else np.zeros(n, bool),
        np.full(n, MODE_NAMES.index("undetected"), np.int64),
        edges,
        1.0 / params.prep.fs,
    )
    return agg, edges


def drawbar_report_data(samples: pd.DataFrame, estimate: dict[str, Any], params: Any) -> tuple[dict[str, Any], Any]:
    """The headline numbers (see the module docstring) and the log's integer aggregate (for the maps)."""
    n = len(samples)
    dt = 1.0 / params.prep.fs
    valid = samples["valid"].to_numpy(bool) if n else np.zeros(0, bool)
    F = np.where(valid, samples["F_d"].to_numpy(np.float64), np.nan) if n else np.zeros(0)
    V = samples["V_grd"].to_numpy(np.float64) if n else np.zeros(0)
    moving = np.isfinite(V) & (params.estimate.V_grd_min <= V)
    P = np.where(valid, samples["P_drawbar"].to_numpy(np.float64), np.nan) if n else np.zeros(0)
    slip = np.where(valid, samples["slip"].to_numpy(np.float64), np.nan) if n else np.zeros(0)
    agg, edges = _aggregate(samples, params)
    to_si = lambda v: float(units.from_unit(v, "g/kWh"))  # noqa: E731
    has_engine = "sfc_engine" in samples
    sfc_v = samples["sfc"].to_numpy(np.float64) if n else np.zeros(0)
    sfc_v = sfc_v[valid & np.isfinite(sfc_v) & (sfc_v > 0)] if n else sfc_v
    sfc_e = samples["sfc_engine"].to_numpy(np.float64) if has_engine else np.zeros(0)
    sfc_e = sfc_e[np.isfinite(sfc_e) & (sfc_e > 0)]
    rng_v = sfc_range(agg.sfc_vehicle_hist, edges.sfc_hist)
    rng_e = sfc_range(agg.sfc_engine_hist, edges.sfc_hist)
    nothing = None
    if n == 0:
        nothing = "the log gave no sample after preprocessing"
    elif not valid.any():
        rows = [r for r in mask_reason_rows(estimate) if r["masks"]]
        top = "; ".join(f"{r['reason']} ({r['samples']:,})" for r in rows[:3])
        nothing = f"every one of the {n:,} samples is masked" + (f": {top}" if top else "")
    t = samples["time"].to_numpy(np.float64) if n else np.zeros(0)
    data: dict[str, Any] = {
        "kind": "drawbar",
        "samples": int(n),
        "valid": int(valid.sum()),
        "valid_share_of_moving": float(valid[moving].mean()) if moving.any() else float("nan"),
        "duration_s": float(t[-1] - t[0] + dt) if n else 0.0,
        "valid_duration_s": float(valid.sum() * dt),
        "force_mean_N": _stat(F, np.mean),
        "force_median_N": _stat(F, np.median),
        "force_p95_N": _stat(F, lambda x: np.percentile(x, 95)),
        "force_max_N": _stat(F, np.max),
        "speed_mean_moving_m_s": _stat(V[moving], np.mean) if n else float("nan"),
        "slip_median": _stat(slip, np.median),
        "drawbar_work_J": float(np.nansum(P) * dt) if n else 0.0,
        "drawbar_power_mean_W": _stat(P, np.mean),
        "sfc_vehicle_median_kg_J": to_si(np.median(sfc_v)) if sfc_v.size else float("nan"),
        "sfc_vehicle_range_kg_J": [to_si(rng_v[0]), to_si(rng_v[1])],
        "sfc_engine_median_kg_J": to_si(np.median(sfc_e)) if sfc_e.size else float("nan"),
        "sfc_engine_range_kg_J": [to_si(rng_e[0]), to_si(rng_e[1])],
        "sfc_engine_available": has_engine,
        "map_counters": dict(agg.counters),
        "mask_reasons": mask_reason_rows(estimate),
        "nothing_to_show": nothing,
    }
    return data, (agg, edges)


def write_drawbar_report(
    samples: pd.DataFrame | None,
    summary: dict[str, Any],
    params: Any,
    parquet: str | Path,
    provenance: Provenance,
    *,
    error: str | None = None,
) -> list[Path]:
    """Write ``F.report.html`` and ``F.report.json`` beside ``parquet`` (see the module docstring).

    ``summary`` is :meth:`jaxcvt.pipeline.DrawbarResult.summary`; ``error``: the estimate failed
    (``samples`` is None) and the report says why.
    """
    html_path, json_path = drawbar_report_paths(parquet)
    if samples is None:
        samples = pd.DataFrame({c: np.zeros(0) for c in ("time", "F_d", "V_grd", "slip", "sfc", "P_drawbar")})
        samples["valid"] = np.zeros(0, bool)
    estimate = dict(summary.get("estimate") or {})
    data, (agg, edges) = drawbar_report_data(samples, estimate, params)
    if error is not None:
        data["nothing_to_show"] = error
    log = str(summary.get("log", ""))
    provenance.warn_estimate(data["samples"], data["valid"], data["mask_reasons"], summary.get("prep") or {})
    if not data["sfc_engine_available"]:
        provenance.warn("engine SFC is not in this estimate's output (no sfc_engine column): its distribution is empty")
    if data["nothing_to_show"]:
        provenance.warn(f"nothing to show: {data['nothing_to_show']}")

    page = Page(
        f"Drawbar report: {Path(log).name or 'log'}", "drawbar", f"{log} · {fmt(data['duration_s'] / 60, '-', 1)} min"
    )
    _summary_section(page, data)
    _time_section(page, samples, data, params)
    _map_section(page, data, agg, edges)
    _masks_section(page, data)
    _sfc_section(page, data, agg, edges)
    doc = {**data, "log": log, "estimate": clean_json(summary), "provenance": provenance.as_json()}
    write_json(json_path, doc)
    page.write(html_path, provenance.html())
    return [html_path, json_path]


def _summary_section(page: Page, data: dict[str, Any]) -> None:
    """The headline figures of the log."""
    s = page.section("Summary", "summary")
    if data["nothing_to_show"]:
        s.note(f"Nothing to show: {data['nothing_to_show']}.", "empty")
    s.kpis(
        [
            ("samples (100 Hz)", headline("samples", data["samples"]), ""),
            ("valid samples", headline("valid", data["valid"]), ""),
            (
                "valid share of moving",
                headline("valid_share_of_moving", data["valid_share_of_moving"], "percent", 1),
                "",
            ),
            ("duration", headline("duration_s", data["duration_s"], "time"), ""),
            ("mean drawbar force", headline("force_mean_N", data["force_mean_N"], "kN", 2), "valid samples"),
            ("median drawbar force", headline("force_median_N", data["force_median_N"], "kN", 2), ""),
            ("95th percentile force", headline("force_p95_N", data["force_p95_N"], "kN", 2), ""),
            ("max drawbar force", headline("force_max_N", data["force_max_N"], "kN", 2), ""),
            ("mean speed (moving)", headline("speed_mean_moving_m_s", data["speed_mean_moving_m_s"], "km/h", 2), ""),
            ("median slip", headline("slip_median", data["slip_median"], "percent", 1), "Eq. (7)"),
            ("drawbar work", headline("drawbar_work_J", data["drawbar_work_J"], "kWh", 2), "valid samples"),
            ("mean drawbar power", headline("drawbar_power_mean_W", data["drawbar_power_mean_W"], "kW", 1), ""),
            (
                "median vehicle SFC",
                headline("sfc_vehicle_median_kg_J", data["sfc_vehicle_median_kg_J"], "g/kWh", 0),
                "1st-99th: " + range_headline("sfc_vehicle_range_kg_J", data["sfc_vehicle_range_kg_J"], "g/kWh", 0),
            ),
            (
                "median engine SFC",
                headline("sfc_engine_median_kg_J", data["sfc_engine_median_kg_J"], "g/kWh", 0),
                "1st-99th: " + range_headline("sfc_engine_range_kg_J", data["sfc_engine_range_kg_J"], "g/kWh", 0),
            ),
        ]
    )


class _ColumnOrNaN:
    """A column of the samples as float64, NaN where the estimate has no such column."""

    def __init__(self, samples: pd.DataFrame) -> None:
        self.samples = samples

    def __call__(self, column: str) -> np.ndarray:
        if column in self.samples:
            return self.samples[column].to_numpy(np.float64)
        return np.full(len(self.samples), np.nan)


def _time_section(page: Page, samples: pd.DataFrame, data: dict[str, Any], params: Any) -> None:
    """Force, slip, vehicle SFC and speed over time (interactive)."""
    s = page.section("Over time", "time")
    n = data["samples"]
    if n:
        t = samples["time"].to_numpy(np.float64)
        ok = samples["valid"].to_numpy(bool)
        g = _ColumnOrNaN(samples)
        panels = [
            Panel("drawbar force", [Series("F_d (valid)", np.where(ok, g("F_d"), np.nan), "kN")]),
            Panel("slip", [Series("slip, Eq. (7)", g("slip"), "percent")]),
            Panel(
                "vehicle SFC",
                [Series("SFC, Eq. (15)", units.from_unit(np.where(ok, g("sfc"), np.nan), "g/kWh"), "g/kWh")],
            ),
            Panel("speed", [Series("V_grd", g("V_grd"), "km/h"), Series("V_th", g("V_th"), "km/h")]),
        ]
        plot = time_series("drawbar-ts", t, panels)
        s.plot(
            plot,
            "Drag to zoom into a time span; wheel zoom and pan from the toolbar; reset returns to the whole log. "
            + (
                f"Each line is the min/max envelope of {plot.bucket_s:.2f} s buckets."
                if plot.bucket_s > 1.5 / params.prep.fs
                else "Every sample is drawn."
            )
            + " Masked samples are gaps.",
        )
    else:
        s.note("No sample to draw: " + str(data["nothing_to_show"]) + ".", "empty")


def _map_section(page: Page, data: dict[str, Any], agg: Any, edges: Any) -> None:
    """The force-speed map of the log (Figs. 9 and 10 on the fleet's edges) and what lies outside it."""
    import matplotlib.pyplot as plt

    from jaxcvt.analysis.fleet_figures import FIGURE_CAPTIONS, fig9_frequency, fig10_sfc

    s = page.section("Force-speed map", "map")
    figs = {
        "fig9_frequency": fig9_frequency(
            agg.force_speed_counts, edges.force, edges.speed, "working points of this log"
        ),
        "fig10_sfc": fig10_sfc(agg.mean_sfc(edges.sfc_quantum_gkwh), edges.force, edges.speed),
    }
    c = data["map_counters"]
    outside = c.get("force_below", 0) + c.get("force_above", 0) + c.get("speed_above", 0) + c.get("speed_below", 0)
    s.p(
        f"{int(agg.force_speed_counts.sum()):,} valid samples in the map; {outside:,} valid samples outside its edges "
        f"(force below 0: {c.get('force_below', 0):,}, above the top edge: {c.get('force_above', 0):,}, "
        f"speed above the top edge: {c.get('speed_above', 0):,})."
    )
    try:
        add_figures(s, figs, FIGURE_CAPTIONS, "drawbar")
    finally:
        for f in figs.values():
            plt.close(f)


def _masks_section(page: Page, data: dict[str, Any]) -> None:
    """Every mask reason with its count."""
    s = page.section("Mask reasons", "masks")
    s.p(
        "Every flag that occurred, with the number of samples that carry it (a sample may carry several). "
        "Masked samples have no force and no SFC (docs/estimate.md, 'What is never given a number')."
    )
    mask_reasons_table(s, data["mask_reasons"])


def _sfc_section(page: Page, data: dict[str, Any], agg: Any, edges: Any) -> None:
    """The engine and vehicle SFC distributions."""
    import matplotlib.pyplot as plt

    from jaxcvt.analysis.fleet_figures import FIGURE_CAPTIONS, sfc_distributions

    s = page.section("SFC distributions", "sfc")
    ranges = {
        "engine": tuple(units.to_unit(v, "g/kWh") for v in data["sfc_engine_range_kg_J"]),
        "vehicle": tuple(units.to_unit(v, "g/kWh") for v in data["sfc_vehicle_range_kg_J"]),
    }
    fig = sfc_distributions(agg.sfc_engine_hist, agg.sfc_vehicle_hist, edges.sfc_hist, ranges)
    try:
        add_figures(s, {"sfc_distributions": fig}, FIGURE_CAPTIONS, "drawbar")
    finally:
        plt.close(fig)
