"""The fleet report: ``jaxcvt map`` writes ``DIR/report.html`` and ``DIR/report.json`` beside ``maps.h5``.

Read from the run's own outputs (``manifest.csv``, ``maps.h5``, ``run.json``; nothing is
recomputed): the fleet's Figs. 8-10, the force lost at maximum power and the SFC distributions,
a summary per machine (files by status, hours, valid hours, time per operating mode, SFC
ranges), and the whole manifest with every file that is not ``ok`` and its reason first. A run
in which no file could be mapped still gets its page, with the manifest saying why.

Keys of ``report.json``: ``files``, ``files_ok``, ``files_truncated``, ``files_failed``,
``duration_s``, ``valid_duration_s``, ``mode_time_s`` and ``mode_share`` (by mode name),
``sfc_engine_range_kg_J``, ``sfc_vehicle_range_kg_J``, ``machines`` (the same per machine id),
``bad_files`` (file, machine, status, error, notes), ``exit_code``, ``nothing_to_show``,
``provenance``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from jaxcvt import units
from jaxcvt.analysis.maps import read_maps_h5
from jaxcvt.analysis.modes import MODE_NAMES
from jaxcvt.report.page import Page, Section, esc, fmt, headline, range_headline
from jaxcvt.report.provenance import Provenance
from jaxcvt.report.sections import add_figures, write_json

__all__ = ["fleet_report_data", "fleet_section", "read_manifest", "write_fleet_report"]


def read_manifest(out_dir: str | Path) -> list[dict[str, str]]:
    """The rows of ``DIR/manifest.csv`` (empty when the run wrote none)."""
    p = Path(out_dir) / "manifest.csv"
    if not p.is_file():
        return []
    with open(p, encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def _group_summary(g: dict[str, Any], rows: list[dict[str, str]]) -> dict[str, Any]:
    st = [r["status"] for r in rows]
    out: dict[str, Any] = {
        "files": len(rows),
        "files_ok": st.count("ok"),
        "files_truncated": st.count("truncated"),
        "files_failed": st.count("failed"),
    }
    if g:
        a = g["attrs"]
        period = float(a["sample_period"])
        samples = int(a["samples"])
        mode_time = {m: float(g["mode_time"][i]) for i, m in enumerate(MODE_NAMES)}
        total = sum(mode_time.values())
        out.update(
            duration_s=samples * period,
            valid_duration_s=int(a["valid_samples"]) * period,
            mode_time_s=mode_time,
            mode_share={m: (v / total if total else float("nan")) for m, v in mode_time.items()},
            sfc_engine_range_kg_J=[float(units.from_unit(v, "g/kWh")) for v in g["sfc_engine_range"]],
            sfc_vehicle_range_kg_J=[float(units.from_unit(v, "g/kWh")) for v in g["sfc_vehicle_range"]],
        )
    else:
        nan = float("nan")
        out.update(
            duration_s=0.0,
            valid_duration_s=0.0,
            mode_time_s={},
            mode_share={},
            sfc_engine_range_kg_J=[nan, nan],
            sfc_vehicle_range_kg_J=[nan, nan],
        )
    return out


def fleet_report_data(out_dir: str | Path) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """The report's numbers (see the module docstring) and the ``maps.h5`` data (empty without maps)."""
    out = Path(out_dir)
    rows = read_manifest(out)
    maps = read_maps_h5(out / "maps.h5") if (out / "maps.h5").is_file() else {}
    run: dict[str, Any] = {}
    if (out / "run.json").is_file():
        run = json.loads((out / "run.json").read_text(encoding="utf-8"))
    data = _group_summary(maps.get("fleet", {}), rows)
    machines = sorted({r["machine"] for r in rows})
    data["machines"] = {
        m: _group_summary(maps.get(f"machine/{m}", {}), [r for r in rows if r["machine"] == m]) for m in machines
    }
    order = {"failed": 0, "truncated": 1, "ok": 2}
    data["bad_files"] = [
        {k: r.get(k, "") for k in ("file", "machine", "status", "error", "notes")}
        for r in sorted(rows, key=lambda r: (order.get(r["status"], 3), r["machine"], r["file"]))
        if r["status"] != "ok"
    ]
    data["exit_code"] = run.get("exit_code")
    data["nothing_to_show"] = None if maps else "no file could be mapped: see the manifest for each file's reason"
    return data, maps


def _machine_table(s: Section, data: dict[str, Any], prefix: str) -> None:
    rows = []
    for mid, m in [*data["machines"].items(), ("fleet", data)]:
        key = prefix if mid == "fleet" else f"{prefix}machines/{mid}/"
        share = m.get("mode_share") or {}
        rows.append(
            [
                f"<strong>{esc(mid)}</strong>",
                headline(f"{key}files", m["files"]),
                f"{m['files_ok']} / {m['files_truncated']} / {m['files_failed']}",
                headline(f"{key}duration_s", m["duration_s"], "time"),
                headline(f"{key}valid_duration_s", m["valid_duration_s"], "time"),
                *[fmt(share.get(name), "percent", 1) if name in share else "-" for name in MODE_NAMES],
                f"{fmt(m['sfc_engine_range_kg_J'][0], 'g/kWh', 0, unit_text=False)}-"
                f"{fmt(m['sfc_engine_range_kg_J'][1], 'g/kWh', 0)}",
                f"{fmt(m['sfc_vehicle_range_kg_J'][0], 'g/kWh', 0, unit_text=False)}-"
                f"{fmt(m['sfc_vehicle_range_kg_J'][1], 'g/kWh', 0)}",
            ]
        )
    s.table(
        ["machine", "files", "ok / trunc. / failed", "log", "valid", *MODE_NAMES, "engine SFC", "vehicle SFC"],
        rows,
        numeric=[False, True, True, True, True, *[True] * len(MODE_NAMES), True, True],
        raw=True,
    )


def _manifest_table(s: Section, rows: list[dict[str, str]]) -> None:
    order = {"failed": 0, "truncated": 1, "ok": 2}
    body = []
    for r in sorted(rows, key=lambda r: (order.get(r["status"], 3), r["machine"], r["file"])):
        try:
            dur = fmt(float(r.get("duration_s") or 0.0), "time")
        except ValueError:
            dur = esc(r.get("duration_s", ""))
        body.append(
            [
                f'<span class="status-{esc(r["status"])}">{esc(r["status"])}</span>',
                esc(r["machine"]),
                f'<span class="path" title="{esc(r["file"])}">{esc(Path(r["file"]).name)}</span>',
                esc(r.get("error") or r.get("notes") or ""),
                esc(r.get("samples", "")),
                esc(r.get("valid_samples", "")),
                dur,
                f'<span class="hash">{esc((r.get("sha256") or "")[:16])}</span>',
            ]
        )
    s.table(
        ["status", "machine", "file", "reason / notes", "samples", "valid", "duration", "sha256 (first 16)"],
        body,
        numeric=[False, False, False, False, True, True, True, False],
        raw=True,
    )


def fleet_section(
    page: Page, out_dir: str | Path, *, heading: str = "Fleet maps", key_prefix: str = ""
) -> tuple[str, dict[str, Any]]:
    """Add the fleet's section to ``page``; returns ``(JSON key, numbers)`` for the page's JSON.

    ``key_prefix``: where the numbers sit in the page's JSON: ``""`` for the fleet's own
    ``report.json``, ``"fleet/"`` when another report nests them under ``fleet`` (the demo).
    """
    p = key_prefix
    import matplotlib.pyplot as plt

    from jaxcvt.analysis.fleet_figures import FIGURE_CAPTIONS, fleet_figure_objects

    data, maps = fleet_report_data(out_dir)
    s = page.section(heading, "fleet")
    if data["nothing_to_show"]:
        s.note(f"Nothing to show: {data['nothing_to_show']}.", "empty")
    if data["bad_files"]:
        s.note(
            f"{len(data['bad_files'])} of {data['files']} files are not ok "
            f"({data['files_failed']} failed, {data['files_truncated']} truncated): see the manifest below.",
            "bad" if data["files_failed"] else "warn",
        )
    s.kpis(
        [
            ("files", headline(f"{p}files", data["files"]), ""),
            ("ok", headline(f"{p}files_ok", data["files_ok"]), ""),
            ("truncated", headline(f"{p}files_truncated", data["files_truncated"]), ""),
            ("failed", headline(f"{p}files_failed", data["files_failed"]), ""),
            ("hours of log", headline(f"{p}duration_s", data["duration_s"], "time"), ""),
            ("valid hours", headline(f"{p}valid_duration_s", data["valid_duration_s"], "time"), ""),
            *[
                (f"time in {m}", headline(f"{p}mode_time_s/{m}", data["mode_time_s"][m], "time"), "")
                for m in MODE_NAMES
                if m in data["mode_time_s"]
            ],
            (
                "engine SFC, 1st-99th",
                range_headline(f"{p}sfc_engine_range_kg_J", data["sfc_engine_range_kg_J"], "g/kWh", 0),
                "seed 3.2: 160-310",
            ),
            (
                "vehicle SFC, 1st-99th",
                range_headline(f"{p}sfc_vehicle_range_kg_J", data["sfc_vehicle_range_kg_J"], "g/kWh", 0),
                "seed 3.2: 190-380",
            ),
        ]
    )
    s.h3("Per machine")
    _machine_table(s, data, p)
    if maps:
        s.h3("Maps of the fleet (seed Figs. 8-10)")
        figs = fleet_figure_objects(maps, "fleet")
        try:
            add_figures(s, figs, FIGURE_CAPTIONS, "fleet")
        finally:
            for f in figs.values():
                plt.close(f)
    s.h3("Manifest")
    s.p(
        "Every file of the run; files that are not ok come first, with the reason "
        "(full paths and hashes in the provenance below)."
    )
    _manifest_table(s, read_manifest(out_dir))
    return key_prefix.rstrip("/"), data


def write_fleet_report(out_dir: str | Path, provenance: Provenance) -> list[Path]:
    """Write ``DIR/report.html`` and ``DIR/report.json`` from a finished (or failed) ``jaxcvt map`` run in ``DIR``."""
    out = Path(out_dir)
    page = Page(f"Fleet report: {out.name}", "fleet", f"{out}")
    _, data = fleet_section(page, out)
    for r in read_manifest(out):
        provenance.add_input(r["file"], f"log ({r['machine']})", sha256=r.get("sha256") or None)
    for b in data["bad_files"]:
        provenance.warn(f"{b['status']}: {b['file']}: {b['error'] or b['notes']}")
    if data["nothing_to_show"]:
        provenance.warn(f"nothing to show: {data['nothing_to_show']}")
    write_json(out / "report.json", {**data, "provenance": provenance.as_json()})
    page.write(out / "report.html", provenance.html())
    return [out / "report.html", out / "report.json"]
