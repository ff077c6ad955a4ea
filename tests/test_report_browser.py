"""Every report kind in a real browser: headless Chromium (Debian's), driven by playwright.

For each report: no console error, no request but the file itself, every figure drawn with a
size, the headline numbers in the page equal to those in the report's JSON, a zoom on the
time series changes its x-range, no horizontal overflow at 390 px; desktop and phone
screenshots are saved in the test's temporary folder.

Without Chromium (or playwright) the tests skip with the install line; with ``CI=true`` they fail.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest
import report_fixtures as rf

from jaxcvt.report.browser import INSTALL_HINT, chromium_path
from jaxcvt.report.page import json_value


@pytest.fixture(scope="module")
def browser():
    missing = None
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing = "the playwright package is not installed (pip install -e '.[dev]')"
    if missing is None and chromium_path() is None:
        missing = f"no Chromium at /usr/bin/chromium; install it with: {INSTALL_HINT}"
    if missing is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"browser tests cannot run in CI: {missing}")
        pytest.skip(f"browser tests need a browser: {missing}")
    from jaxcvt.report.browser import launch

    with launch() as b:
        yield b


def _same(page_value: str, json_val) -> bool:
    if isinstance(json_val, bool):
        return page_value == ("true" if json_val else "false")
    v = float(page_value)
    if json_val is None:
        return False
    j = float(json_val)
    if math.isnan(j):
        return math.isnan(v)
    return v == j


def check_report(browser, html: Path, report_json: Path, shots: Path, *, plots: tuple[str, ...] = ()) -> dict:
    """The checks of the module docstring; returns the report's JSON."""
    from jaxcvt.report.browser import open_report, zoom_time_series

    doc = json.loads(report_json.read_text())
    shots.mkdir(parents=True, exist_ok=True)
    desk = open_report(
        browser, html, width=1280, height=900, screenshot=shots / f"{html.stem}-desktop.png", keep_open=True
    )
    try:
        assert desk.console_errors == [], desk.console_errors
        assert desk.page_errors == [], desk.page_errors
        assert desk.requests == [html.resolve().as_uri()], desk.requests
        assert desk.figures, "the page has no figure"
        for f in desk.figures:
            assert f["width"] > 0 and f["height"] > 0, f
            if f["kind"] == "static":
                assert f["svg"] and f["svg"][0] > 0 and f["svg"][1] > 0, f
            else:
                assert f["canvases"] > 0, f
        assert {f["name"] for f in desk.figures if f["kind"] == "plot"} == set(plots)
        assert desk.headlines, "no headline number"
        for key, value, _text in desk.headlines:
            assert _same(value, json_value(doc, key)), (key, value, json_value(doc, key))
        for name in plots:
            (a0, a1), (b0, b1) = zoom_time_series(desk.page, name)
            assert (b0, b1) != (a0, a1) and b1 - b0 < a1 - a0, ((a0, a1), (b0, b1))
    finally:
        desk.page.close()
    phone = open_report(browser, html, width=390, height=844, screenshot=shots / f"{html.stem}-phone.png")
    assert phone.console_errors == [] and phone.page_errors == []
    assert phone.scroll_width <= 390, f"the page is {phone.scroll_width} px wide at 390 px"
    return doc


def test_validation_report(browser, tmp_path):
    from types import SimpleNamespace

    from jaxcvt.report import write_validation_report
    from jaxcvt.report.testing import synthetic_drawbar

    result = rf.validation_result()
    samples, summary = synthetic_drawbar(len(result.time) / 100.0 / 3600.0)
    # what the report reads of the pipeline's result: its samples, summary() and meta
    drawbar = SimpleNamespace(samples=samples, summary=lambda: summary, meta={"log": "synthetic.blf"})
    paths = write_validation_report(
        result, tmp_path / "val", rf.provenance("validation"), title="synthetic", drawbar=drawbar
    )
    assert {p.name for p in paths} >= {"report.html", "report.json", "report.md", "load_spectra.png"}
    doc = check_report(
        browser,
        tmp_path / "val" / "report.html",
        tmp_path / "val" / "report.json",
        tmp_path / "shots",
        plots=("validation-ts",),
    )
    assert doc["med_N"] == pytest.approx(400.0, abs=150.0)
    html = (tmp_path / "val" / "report.html").read_text()
    for fig in ("med_iqr", "load_spectra", "force_kde", "error_kde_bisector"):
        assert f'data-figure="{fig}"' in html


def test_validation_report_with_nothing_to_compare(browser, tmp_path):
    from jaxcvt.report import write_validation_report

    reason = "validate: only 3 samples are valid in both the estimate and the measurement"
    write_validation_report(None, tmp_path / "val", rf.provenance("validation"), reason=reason)
    doc = json.loads((tmp_path / "val" / "report.json").read_text())
    assert doc["nothing_to_show"] == reason
    html = (tmp_path / "val" / "report.html").read_text()
    assert "Nothing to show" in html and "only 3 samples" in html
    from jaxcvt.report.browser import open_report

    got = open_report(browser, tmp_path / "val" / "report.html", width=390, screenshot=tmp_path / "empty-phone.png")
    assert got.console_errors == [] and got.requests == [(tmp_path / "val" / "report.html").resolve().as_uri()]
    assert got.scroll_width <= 390


def test_drawbar_report(browser, tmp_path):
    from jaxcvt.config import load_params
    from jaxcvt.report import write_drawbar_report
    from jaxcvt.report.testing import synthetic_drawbar

    samples, summary = synthetic_drawbar(0.25)
    html, js = write_drawbar_report(
        samples, summary, load_params(None), tmp_path / "day.parquet", rf.provenance("drawbar")
    )
    assert (html.name, js.name) == ("day.report.html", "day.report.json")
    doc = check_report(browser, html, js, tmp_path / "shots", plots=("drawbar-ts",))
    assert doc["valid"] == int(samples["valid"].sum()) and doc["nothing_to_show"] is None
    reasons = {r["reason"]: r["samples"] for r in doc["mask_reasons"]}
    assert reasons == summary["estimate"]["flag_counts"]
    text = html.read_text()
    for fig in ("fig9_frequency", "fig10_sfc", "sfc_distributions"):
        assert f'data-figure="{fig}"' in text


@pytest.mark.parametrize("case", ["all_masked", "empty"])
def test_drawbar_report_with_nothing_to_show(browser, tmp_path, case):
    from jaxcvt.config import load_params
    from jaxcvt.report import write_drawbar_report
    from jaxcvt.report.testing import synthetic_drawbar

    if case == "all_masked":
        samples, summary = synthetic_drawbar(0.02, all_masked=True)
        error, plots = None, ("drawbar-ts",)
    else:
        samples, summary, error, plots = None, {"log": "empty.blf"}, "empty.blf: no CAN frames in the file", ()
    html, js = write_drawbar_report(
        samples, summary, load_params(None), tmp_path / "x.parquet", rf.provenance("drawbar"), error=error
    )
    doc = check_report(browser, html, js, tmp_path / "shots", plots=plots)
    assert doc["valid"] == 0
    why = doc["nothing_to_show"]
    assert why and (("masked" in why) if case == "all_masked" else ("no CAN frames" in why))
    assert "Nothing to show" in html.read_text()


def test_fleet_report_shows_bad_files(browser, tmp_path):
    from jaxcvt.report import write_fleet_report

    out = rf.fleet_folder(tmp_path / "fleet")
    write_fleet_report(out, rf.provenance("fleet"))
    doc = check_report(browser, out / "report.html", out / "report.json", tmp_path / "shots")
    assert doc["files"] == 3 and doc["files_failed"] == 1 and doc["files_truncated"] == 1
    assert [b["status"] for b in doc["bad_files"]] == ["failed", "truncated"]
    html = (out / "report.html").read_text()
    assert "broken.blf" in html and "no LOGG signature" in html
    for fig in ("fig8_modes", "fig9_frequency", "fig10_sfc", "force_lost", "sfc_distributions"):
        assert f'data-figure="{fig}"' in html
    assert set(doc["machines"]) == {"T7-0012", "T7-0013"}


def test_fleet_report_with_no_usable_file(browser, tmp_path):
    from jaxcvt.report import write_fleet_report

    out = rf.fleet_folder(tmp_path / "fleet", usable=False)
    write_fleet_report(out, rf.provenance("fleet"))
    doc = json.loads((out / "report.json").read_text())
    assert doc["files_failed"] == 3 and doc["nothing_to_show"]
    from jaxcvt.report.browser import open_report

    got = open_report(browser, out / "report.html", width=390, screenshot=tmp_path / "fleet-empty-phone.png")
    assert got.console_errors == [] and got.scroll_width <= 390
    for key, value, _ in got.headlines:
        assert _same(value, json_value(doc, key))


def test_cli_drawbar_and_map_reports(browser, tmp_path, default_table, monkeypatch):
    """``jaxcvt drawbar --report`` and ``jaxcvt map`` on a simulated log and a broken one, then in the browser."""
    from jaxcvt.cli import main

    monkeypatch.setenv("JAXCVT_CACHE", str(Path(default_table).parent))
    sim = tmp_path / "fleet" / "T7-0001"
    assert main(["simulate", "--mission", "FT1", "--minutes", "0.5", "--seed", "4", "--out", str(sim)]) == 0
    (sim / "broken.blf").write_bytes(b"LOGG" + b"\0" * 40)
    out = tmp_path / "drawbar.parquet"
    assert main(["drawbar", str(sim / "FT1.blf"), "--tables", str(default_table), "--out", str(out), "--report"]) == 0
    doc = check_report(
        browser,
        tmp_path / "drawbar.report.html",
        tmp_path / "drawbar.report.json",
        tmp_path / "shots",
        plots=("drawbar-ts",),
    )
    assert doc["valid"] > 0 and doc["provenance"]["inputs"][0]["path"].endswith("FT1.blf")
    assert doc["provenance"]["table"]["params_sha256"]
    rc = main(
        [
            "drawbar",
            str(sim / "broken.blf"),
            "--tables",
            str(default_table),
            "--out",
            str(tmp_path / "b.parquet"),
            "--report",
        ]
    )
    assert rc != 0
    bad = json.loads((tmp_path / "b.report.json").read_text())
    assert bad["nothing_to_show"] and "broken.blf" in bad["nothing_to_show"]
    maps = tmp_path / "maps"
    rc = main(
        [
            "map",
            str(tmp_path / "fleet"),
            "--out",
            str(maps),
            "--tables",
            str(default_table),
            "--workers",
            "1",
            "--no-progress",
        ]
    )
    assert rc == 3
    doc = check_report(browser, maps / "report.html", maps / "report.json", tmp_path / "shots")
    assert doc["files_failed"] == 1 and "broken.blf" in doc["bad_files"][0]["file"]


def test_cli_calibration_report(browser, tmp_path, cache_dir):
    """``jaxcvt calibrate`` on a short simulated pull: its report.html beside my.toml, every headline from
    report.json (each session's Med and IQR before and after, the parameters' prior and fitted values)."""
    import re

    from jaxcvt.cli import main

    text = (Path(__file__).resolve().parent.parent / "tables" / "default.toml").read_text()
    for key, value in (("n_T", 41), ("n_omega", 41), ("n_lam_half", 40)):
        text = re.sub(rf"(?m)^{key} = \S+", f"{key} = {value}", text)
    small = tmp_path / "small.toml"
    small.write_text(text)
    sim = tmp_path / "RT1"
    assert main(["simulate", "--mission", "RT1", "--minutes", "0.5", "--seed", "3", "--out", str(sim)]) == 0
    out = tmp_path / "cal" / "my.toml"
    argv = ["calibrate", str(sim / "RT1.blf"), "--measured", str(sim / "RT1.wft.csv"), "--params", str(small)]
    rc = main([*argv, "--cache", str(cache_dir), "--out", str(out)])
    assert rc == 0
    doc = check_report(browser, out.parent / "report.html", out.parent / "report.json", tmp_path / "shots")
    html = (out.parent / "report.html").read_text()
    for when in ("before", "after"):
        for stat in ("med", "iqr"):
            assert f'data-key="files/0/{when}/{stat}_N"' in html
    assert set(doc["parameters"]) == set(doc["params"]) and doc["params"]
