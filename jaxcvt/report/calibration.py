"""The hook for ``jaxcvt calibrate``'s report: its JSON and its figures in, a page section (or a page) out.

``jaxcvt calibrate`` (jaxcvt/commands/calibrate.py) writes its own JSON (``DIR/calibrate.json``,
docs/calibrate.md) and matplotlib figures, then calls::

    from jaxcvt.report import Provenance, write_calibration_report

    prov = Provenance.from_params("calibration", params)
    prov.add_input(log, "log")
    write_calibration_report(out_dir, calibration_json, figures, prov,
                             headlines=[("files/0/before/med_N", "Med before", "kN", 2),
                                        ("files/0/after/med_N", "Med after", "kN", 2)],
                             captions={"calibrate_residuals": "force error before and after the fit"})

which writes ``DIR/report.html`` and ``DIR/report.json`` (its JSON plus ``provenance``). The
same section goes into another page with :func:`calibration_section` (the demo's combined
report). ``headlines``: ``(key, label, unit, digits)`` of numbers in the JSON (``a/b`` for
nested keys; SI values, shown in ``unit``). When the JSON has ``parameters`` as
``{name: {"before": x, "after": y, "unit": u}}`` (SI values, display unit), the section shows
the before/after table; every number in it is a headline (``parameters/<name>/before``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from jaxcvt.report.page import Page, esc, fmt, headline, json_value
from jaxcvt.report.provenance import Provenance
from jaxcvt.report.sections import add_figures, write_json

__all__ = ["calibration_section", "write_calibration_report"]


def calibration_section(
    page: Page,
    result: Mapping[str, Any],
    figures: Mapping[str, Any],
    *,
    headlines: Sequence[tuple[str, str, str, int]] = (),
    captions: Mapping[str, str] | None = None,
    heading: str = "Calibration",
    key_prefix: str = "",
) -> None:
    """Add the calibration section to ``page`` (see the module docstring); the caller closes ``figures``.

    ``key_prefix``: where ``result`` sits in the page's JSON (``calibration/`` when the demo nests it).
    """
    s = page.section(heading, "calibration")
    if headlines:
        s.kpis(
            (label, headline(key_prefix + key, json_value(result, key), unit, digits), "")
            for key, label, unit, digits in headlines
        )
    params = result.get("parameters")
    if isinstance(params, Mapping) and params:
        rows = []
        for name, v in params.items():
            unit = str(v.get("unit", "-"))
            rows.append(
                [
                    f"<code>{esc(name)}</code>",
                    headline(f"{key_prefix}parameters/{name}/before", v.get("before"), unit, 4),
                    headline(f"{key_prefix}parameters/{name}/after", v.get("after"), unit, 4),
                    fmt(float(v.get("after")) - float(v.get("before")), unit, 4)
                    if v.get("before") is not None and v.get("after") is not None
                    else "n/a",
                ]
            )
        s.table(["parameter", "before", "after", "change"], rows, numeric=[False, True, True, True], raw=True)
    add_figures(s, figures, captions or {}, "calibration")


def write_calibration_report(
    out_dir: str | Path,
    result: Mapping[str, Any],
    figures: Mapping[str, Any],
    provenance: Provenance,
    *,
    headlines: Sequence[tuple[str, str, str, int]] = (),
    captions: Mapping[str, str] | None = None,
    title: str = "Calibration report",
) -> list[Path]:
    """Write ``DIR/report.html`` and ``DIR/report.json`` for a calibration run (see the module docstring)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    page = Page(title, "calibration", "the model fitted to this tractor's measurements")
    calibration_section(page, result, figures, headlines=headlines, captions=captions)
    write_json(out / "report.json", {**result, "provenance": provenance.as_json()})
    page.write(out / "report.html", provenance.html())
    return [out / "report.html", out / "report.json"]
