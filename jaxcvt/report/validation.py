"""The validation report: ``jaxcvt validate`` writes ``DIR/report.html`` beside ``report.md`` and ``report.json``.

Laid out as the seed's section 2.2.1: the error indicators of Table 7 (Med and IQR of e_abs with
their bootstrap intervals), the load-spectrum indicators of Table 8 (NRMSE with its interval, AC,
cycles per minute), the figures of Figs. 4-7 (the same matplotlib figures as the PNG and PDF
files, inline as SVG), the force over time as an interactive plot (model, measurement and ground
speed), what the estimator masked and why, and the provenance. Every headline number carries the
key it has in ``report.json``.

``extra_sections``: callables that add sections to the page and return ``(key, numbers)``, put
into ``report.json`` under ``key`` (their headline numbers are named ``key/...``): the demo adds
its fleet section (:func:`jaxcvt.report.fleet.fleet_section` with ``key_prefix="fleet/"``) and,
once ``jaxcvt calibrate`` exists, its calibration section (:mod:`jaxcvt.report.calibration`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxcvt.report.page import Page, fmt, headline, range_headline
from jaxcvt.report.provenance import Provenance
from jaxcvt.report.sections import add_figures, clean_json, mask_reason_rows, mask_reasons_table, write_json
from jaxcvt.report.timeseries import Panel, Series, time_series

__all__ = ["write_validation_report"]

#: Figures of the validation report in page order (names of :data:`jaxcvt.analysis.report.FIGURE_CAPTIONS`).
STATIC_FIGURES = ("med_iqr", "load_spectra", "force_kde", "error_kde_bisector")


def _ci(key: str, ci: Sequence[float], unit: str, digits: int) -> str:
    return "95 % CI " + range_headline(key, ci, unit, digits)


def write_validation_report(
    result: Any,
    out_dir: str | Path,
    provenance: Provenance,
    *,
    title: str = "drawbar force",
    drawbar: Any = None,
    reason: str | None = None,
    extra_sections: Sequence[Callable[[Page], tuple[str, Any]]] = (),
) -> list[Path]:
    """Write ``report.md``, ``report.json``, the figures and ``report.html`` into ``out_dir``.

    ``result``: the :class:`jaxcvt.analysis.report.ValidationResult`, or None when there was
    nothing to compare (``reason`` says why: then only ``report.json`` and the page are written).
    ``drawbar``: the :class:`jaxcvt.pipeline.DrawbarResult` the estimate came from (mask reasons,
    ground speed over time).
    """
    import matplotlib.pyplot as plt

    from jaxcvt.analysis.report import FIGURE_CAPTIONS, validation_figures, write_report

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = drawbar.summary() if drawbar is not None else {}
    estimate = dict(summary.get("estimate") or {})
    rows = mask_reason_rows(estimate) if estimate else []
    n, n_valid = int(estimate.get("samples", 0) or 0), int(estimate.get("valid", 0) or 0)
    provenance.warn_estimate(n, n_valid, rows, summary.get("prep") or {})
    if reason:
        provenance.warn(f"nothing to compare: {reason}")
    extra = {"provenance": provenance.as_json(), "estimate": clean_json(summary), "mask_reasons": rows}

    page = Page(f"Validation report: {title}", "validation", "modelled against measured drawbar force (seed 2.2.1)")
    written: list[Path] = []
    figs = validation_figures(result, title) if result is not None else {}
    try:
        if result is None:
            s = page.section("Summary", "summary")
            s.note(f"Nothing to show: {reason}.", "empty")
        else:
            _validation_sections(page, result, result.as_json(), figs, FIGURE_CAPTIONS, drawbar)
        if drawbar is not None:
            s = page.section("What the estimator masked", "masks")
            s.p(
                f"{n_valid:,} of {n:,} samples valid; only valid samples are compared. A sample may carry several "
                "flags (docs/estimate.md, 'What is never given a number')."
            )
            mask_reasons_table(s, rows)
        for add in extra_sections:
            key, numbers = add(page)
            extra[key] = numbers
        extra["provenance"] = provenance.as_json()  # after the sections: they may add warnings
        if result is None:
            write_json(out / "report.json", {"nothing_to_show": reason or "no result", **extra})
            written.append(out / "report.json")
        else:
            written += write_report(result, out, title, figures=figs, extra={**extra, "nothing_to_show": None})
    finally:
        for fig in figs.values():
            plt.close(fig)
    page.write(out / "report.html", provenance.html())
    written.append(out / "report.html")
    return written


def _validation_sections(
    page: Page, result: Any, j: dict[str, Any], figs: dict[str, Any], captions: dict[str, str], drawbar: Any
) -> None:
    s = page.section("Error indicators (seed Table 7)", "errors")
    s.kpis(
        [
            ("Med of e_abs", headline("med_N", j["med_N"], "kN", 3), _ci("med_ci_N", j["med_ci_N"], "kN", 3)),
            ("IQR of e_abs", headline("iqr_N", j["iqr_N"], "kN", 3), _ci("iqr_ci_N", j["iqr_ci_N"], "kN", 3)),
            (
                "Med of e%",
                headline("med_rel_pct", j["med_rel_pct"], text=fmt(j["med_rel_pct"], "-", 2) + " %"),
                "Eq. (10)",
            ),
            ("mean measured force", headline("mean_measured_N", j["mean_measured_N"], "kN", 2), ""),
            (
                "mean |dF/dt| measured",
                headline(
                    "mean_abs_rate_measured_N_s",
                    j["mean_abs_rate_measured_N_s"],
                    text=fmt(j["mean_abs_rate_measured_N_s"], "kN", 2, unit_text=False) + " kN/s",
                ),
                "",
            ),
            ("samples compared", headline("samples_compared", j["samples_compared"]), ""),
            ("compared duration", headline("duration_s", j["duration_s"], "time"), "valid estimates"),
        ]
    )
    kn = lambda v: fmt(v, "kN", 3, unit_text=False)  # noqa: E731
    s.table(
        ["Med [kN]", "95 % CI of Med [kN]", "IQR [kN]", "95 % CI of IQR [kN]", "Med e% [%]"],
        [
            [
                kn(j["med_N"]),
                f"[{kn(j['med_ci_N'][0])}, {kn(j['med_ci_N'][1])}]",
                kn(j["iqr_N"]),
                f"[{kn(j['iqr_ci_N'][0])}, {kn(j['iqr_ci_N'][1])}]",
                f"{j['med_rel_pct']:.2f}",
            ]
        ],
        numeric=[True] * 5,
    )
    add_figures(s, {"med_iqr": figs["med_iqr"]}, captions, "validation")

    s = page.section("Load spectra (seed Table 8)", "spectra")
    s.kpis(
        [
            ("NRMSE (Eq. 13)", headline("nrmse", j["nrmse"], "-", 4), _ci("nrmse_ci", j["nrmse_ci"], "-", 4)),
            ("AC (Eq. 14)", headline("ac", j["ac"], "-", 3), "accumulated cycles, model / measured"),
            ("cycles/min, model", headline("cycles_per_min_model", j["cycles_per_min_model"], "-", 1), ""),
            ("cycles/min, measured", headline("cycles_per_min_measured", j["cycles_per_min_measured"], "-", 1), ""),
        ]
    )
    s.p(f"Basis: {j['spectrum_basis']}. Rainflow counting per ASTM E1049-85, cycles under 2 % of the maximum removed.")
    s.table(
        ["NRMSE [-]", "95 % CI of NRMSE [-]", "AC [-]", "n_cy model [cycles/min]", "n_cy measured [cycles/min]"],
        [
            [
                f"{j['nrmse']:.4f}",
                f"[{j['nrmse_ci'][0]:.4f}, {j['nrmse_ci'][1]:.4f}]",
                f"{j['ac']:.3f}",
                f"{j['cycles_per_min_model']:.1f}",
                f"{j['cycles_per_min_measured']:.1f}",
            ]
        ],
        numeric=[True] * 5,
    )
    add_figures(s, {"load_spectra": figs["load_spectra"]}, captions, "validation")

    s = page.section("Force over time", "time")
    ok = result.compared
    panels = [
        Panel(
            "drawbar force",
            [
                Series("measured (Eq. 8, 1 Hz)", result.F_measured, "kN"),
                Series("model (valid)", np.where(ok, result.F_model, np.nan), "kN"),
            ],
        ),
        Panel(
            "error e_abs", [Series("model - measured", np.where(ok, result.F_model - result.F_measured, np.nan), "kN")]
        ),
    ]
    if drawbar is not None and len(drawbar.samples) == len(result.time):
        panels.append(Panel("ground speed", [Series("V_grd", drawbar.samples["V_grd"].to_numpy(np.float64), "km/h")]))
    plot = time_series("validation-ts", result.time, panels)
    fs = 1.0 / float(np.median(np.diff(result.time)))
    s.plot(
        plot,
        "Drag to zoom into a time span; wheel zoom and pan from the toolbar; reset shows the whole record. "
        + (
            f"Each line is the min/max envelope of {plot.bucket_s:.2f} s buckets."
            if plot.bucket_s > 1.5 / fs
            else "Every sample is drawn."
        ),
    )

    s = page.section("Distributions (seed Figs. 4-5)", "distributions")
    add_figures(s, {k: figs[k] for k in ("force_kde", "error_kde_bisector")}, captions, "validation")
