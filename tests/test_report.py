"""The HTML reports without a browser: envelope, number formatting, SVG inlining, provenance, JSON keys."""

from __future__ import annotations

import hashlib
import json
import re
from html.parser import HTMLParser

import numpy as np
import pytest
import report_fixtures as rf

from jaxcvt.report.page import Page, fmt, headline, json_value, si_repr
from jaxcvt.report.timeseries import envelope


class _Headlines(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.found: list[tuple[str, str]] = []
        self.scripts_with_src: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "data-key" in a:
            self.found.append((a["data-key"], a["data-value"]))
        if tag in ("script", "img", "link", "iframe") and (a.get("src") or a.get("href")):
            self.scripts_with_src.append(a.get("src") or a.get("href"))


def headlines_match_json(html: str, doc: dict) -> int:
    p = _Headlines()
    p.feed(html)
    assert p.scripts_with_src == [], "the page loads something from outside itself"
    for key, value in p.found:
        j = json_value(doc, key)
        if isinstance(j, float) and np.isnan(j):
            assert value == "NaN", key
        else:
            assert value == si_repr(j), (key, value, j)
    return len(p.found)


def test_envelope_keeps_every_extreme_in_time_order():
    rng = np.random.default_rng(1)
    n, b = 100_003, 100
    t = np.arange(n) / 100.0
    x = rng.normal(size=n)
    x[5000:5300] = np.nan  # three whole buckets masked
    env = envelope(t, [x], max_buckets=-(-n // b))
    assert env.bucket == b
    y = env.values[0]
    m = -(-n // b)
    assert y.size == env.time.size == 2 * m
    for i in (0, 7, 49, 53, 999, m - 1):
        chunk = x[i * b : (i + 1) * b]
        assert np.isfinite(chunk).any()  # bucket 50 (masked) is checked as a gap below
        lo, hi = np.nanmin(chunk), np.nanmax(chunk)
        first_is_min = np.nanargmin(chunk) <= np.nanargmax(chunk)
        assert (y[2 * i], y[2 * i + 1]) == ((lo, hi) if first_is_min else (hi, lo))
        assert env.time[2 * i] == t[i * b] and env.time[2 * i + 1] == t[min((i + 1) * b, n) - 1]
    assert np.isnan(y[100:106]).all()  # buckets 50..52 are gaps
    assert np.nanmax(y) == np.nanmax(x) and np.nanmin(y) == np.nanmin(x)


def test_short_signals_are_drawn_sample_by_sample():
    t = np.arange(500) / 100.0
    x = np.sin(t)
    env = envelope(t, [x], max_buckets=1000)
    assert env.bucket == 1 and np.array_equal(env.values[0], x) and np.array_equal(env.time, t)


def test_numbers_show_units_and_carry_si_values():
    assert fmt(41234.5, "kN", 2) == "41.23 kN"
    assert fmt(0.123, "percent", 1) == "12.3 %"
    assert fmt(5.0 / 3.6, "km/h", 1) == "5.0 km/h"
    assert fmt(9000.0, "time") == "2.50 h" and fmt(600.0, "time") == "10.0 min" and fmt(30.0, "time") == "30.0 s"
    assert fmt(float("nan"), "kN") == "n/a"
    assert fmt(12345, "-") == "12,345"
    h = headline("med_N", 0.1 + 0.2, "kN", 3)
    assert 'data-key="med_N"' in h and f'data-value="{0.1 + 0.2!r}"' in h and ">0.000 kN<" in h
    assert si_repr(float("nan")) == "NaN" and si_repr(3) == "3" and si_repr(True) == "true"
    assert json_value({"a": {"b": [1, {"c": 2}]}}, "a/b/1/c") == 2
    assert "&lt;script&gt;" in headline("k", 1.0, text="<script>")


def test_figures_are_inline_svg_with_their_own_ids():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxcvt.report.svg import figure_svg

    svgs = []
    for name in ("a", "b"):
        fig, ax = plt.subplots()
        ax.pcolormesh(np.random.default_rng(0).random((100, 100)))  # 10,000 cells: embedded as one PNG
        ax.plot([0, 1], [0, 1])
        ax.set_title("same content")
        svgs.append(figure_svg(fig, name))
        plt.close(fig)
    for s in svgs:
        assert s.startswith("<svg") and "viewBox=" in s and not re.search(r'<svg[^>]*\swidth="', s)
        assert "<image" in s and "<text" in s  # raster mesh, vector text
        assert "<style" not in s or "#fig-" in s  # matplotlib's '*' stylesheet scoped to the figure
    ids = [set(re.findall(r'id="([^"]+)"', s)) for s in svgs]
    assert ids[0] and not (ids[0] & ids[1])


def test_provenance_lists_inputs_with_hash_and_size(tmp_path):
    log = tmp_path / "day.blf"
    log.write_bytes(b"LOGG" + bytes(1000))
    prov = rf.provenance("drawbar", [log])
    prov.warn("a warning")
    prov.warn("a warning")
    j = prov.as_json()
    assert j["inputs"][0]["sha256"] == hashlib.sha256(log.read_bytes()).hexdigest()
    assert j["inputs"][0]["size"] == 1004
    assert j["warnings"] == ["a warning"]
    assert j["params_sha256"] and j["params_file"].endswith("default.toml") and j["jaxcvt_version"]
    html = prov.html()
    assert "day.blf" in html and j["params_sha256"] in html and "a warning" in html


def test_drawbar_report_json_and_page_agree(tmp_path):
    from jaxcvt.config import load_params
    from jaxcvt.report import drawbar_report_paths, write_drawbar_report
    from jaxcvt.report.testing import synthetic_drawbar

    assert [p.name for p in drawbar_report_paths(tmp_path / "F.parquet")] == ["F.report.html", "F.report.json"]
    samples, summary = synthetic_drawbar(0.05)
    html, js = write_drawbar_report(
        samples, summary, load_params(None), tmp_path / "F.parquet", rf.provenance("drawbar")
    )
    doc = json.loads(js.read_text())
    valid = samples["valid"].to_numpy()
    assert doc["samples"] == len(samples) and doc["valid"] == int(valid.sum())
    assert doc["force_max_N"] == pytest.approx(float(np.nanmax(samples["F_d"])))
    assert doc["duration_s"] == pytest.approx(len(samples) / 100.0)
    assert doc["sfc_engine_available"] and np.isfinite(doc["sfc_engine_median_kg_J"])
    assert sum(r["samples"] for r in doc["mask_reasons"]) == sum(summary["estimate"]["flag_counts"].values())
    text = html.read_text()
    assert headlines_match_json(text, doc) >= 15
    assert 'http-equiv="Content-Security-Policy"' in text and "default-src 'none'" in text
    assert doc["provenance"]["warnings"] and "masked" in doc["provenance"]["warnings"][0]


def test_fully_masked_log_says_why(tmp_path):
    from jaxcvt.config import load_params
    from jaxcvt.report import write_drawbar_report
    from jaxcvt.report.testing import synthetic_drawbar

    samples, summary = synthetic_drawbar(0.01, all_masked=True)
    html, js = write_drawbar_report(
        samples, summary, load_params(None), tmp_path / "F.parquet", rf.provenance("drawbar")
    )
    doc = json.loads(js.read_text())
    assert doc["valid"] == 0 and "every one of the" in doc["nothing_to_show"] and np.isnan(doc["force_mean_N"])
    text = html.read_text()
    assert "Nothing to show" in text and "input signal is missing" in text
    headlines_match_json(text, doc)


def test_validation_report_files_and_keys(tmp_path):
    from jaxcvt.report import write_validation_report

    paths = write_validation_report(rf.validation_result(), tmp_path, rf.provenance("validation"), title="t")
    names = {p.name for p in paths}
    assert {"report.html", "report.md", "report.json", "med_iqr.png", "load_spectra.pdf"} <= names
    doc = json.loads((tmp_path / "report.json").read_text())
    assert doc["nothing_to_show"] is None and "provenance" in doc
    n = headlines_match_json((tmp_path / "report.html").read_text(), doc)
    assert n >= 15  # Med, IQR and their intervals, NRMSE and its interval, AC, cycles ...


def test_fleet_report_counts_bad_files(tmp_path):
    from jaxcvt.report import write_fleet_report

    out = rf.fleet_folder(tmp_path / "fleet")
    write_fleet_report(out, rf.provenance("fleet"))
    doc = json.loads((out / "report.json").read_text())
    assert (doc["files"], doc["files_ok"], doc["files_truncated"], doc["files_failed"]) == (3, 1, 1, 1)
    m = doc["machines"]
    assert m["T7-0012"]["files"] == 1 and m["T7-0013"]["files_failed"] == 1
    assert doc["duration_s"] == pytest.approx(m["T7-0012"]["duration_s"] + m["T7-0013"]["duration_s"])
    assert sum(doc["mode_time_s"].values()) == pytest.approx(doc["duration_s"])
    assert any("broken.blf" in w for w in doc["provenance"]["warnings"])
    headlines_match_json((out / "report.html").read_text(), doc)


def test_calibration_hook(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxcvt.report import write_calibration_report

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    result = {
        "rmse_before_N": 2100.0,
        "rmse_after_N": 900.0,
        "parameters": {"eta_m": {"before": 0.97, "after": 0.955, "unit": "-"}},
    }
    try:
        write_calibration_report(
            tmp_path,
            result,
            {"fit": fig},
            rf.provenance("calibration"),
            headlines=[("rmse_before_N", "RMSE before", "kN", 2), ("rmse_after_N", "RMSE after", "kN", 2)],
        )
    finally:
        plt.close(fig)
    doc = json.loads((tmp_path / "report.json").read_text())
    text = (tmp_path / "report.html").read_text()
    assert headlines_match_json(text, doc) == 4 and 'data-figure="fit"' in text


def test_page_escapes_text():
    page = Page("<b>title</b>", "x")
    page.section("s").p("<script>alert(1)</script>").note("a & b", "warn")
    html = page.render()
    assert "<script>alert" not in html and "&lt;script&gt;" in html and "a &amp; b" in html
    assert "<script" not in html  # no time series: no JavaScript at all
