"""`make demo`: the main job on the embedded default machine, written into ``out/``.

1. build the synthetic efficiency maps and draw the nets against them (seed Figs. A1-A2);
2. build the default transmission tables (cached by parameter hash in ``.cache/tables``),
   run the physical checks and draw the table figures (Fig. A4, efficiency bells, traction curve);
3. simulate a 20-minute mixed working day as a J1939 BLF log with wheel-force-transducer data;
4. estimate drawbar force, slip and SFC from the log alone, validate against the transducers,
   and write ``out/report.md``, the figures and the Parquet files;
5. map the day as a one-tractor fleet (``jaxcvt map``'s code, in this process) into ``out/fleet/``;
6. calibrate on data with a known answer (docs/calibrate.md#a-known-answer): short training missions
   simulated with a "true" machine, fitted by ``jaxcvt calibrate``'s code, a test mission estimated before
   and after, into ``out/calibration/``;
7. write ``out/report.html``: the validation report with the fleet and calibration sections
   (docs/reports.md), and print its path as the last line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def _stage(title: str) -> float:
    print(f"== {title}", flush=True)
    return time.perf_counter()


def _done(t0: float, what: str) -> None:
    print(f"   {what} ({time.perf_counter() - t0:.1f} s)", flush=True)


def _calibration(params: Any, table_path: Path, out: Path, minutes: float, seed: int) -> tuple[dict, Any]:
    """Step 6: simulate FT1, FD1, RT1 (training) and FT2 (test) with the true machine, fit the default
    machine to the training missions, estimate the test mission before and after; the report section."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import matplotlib.pyplot as plt

    from jaxcvt.analysis.report import save_figures
    from jaxcvt.calibrate.fit import errors_at, fit, load_session
    from jaxcvt.calibrate.outputs import calibrated_text, error_figures, fit_json, fit_markdown
    from jaxcvt.calibrate.space import flat_prior, known_answer_text
    from jaxcvt.config import load_params_text
    from jaxcvt.io import write_json_atomic, write_text_atomic
    from jaxcvt.report import calibration_section
    from jaxcvt.sim.run import simulate

    true_params = load_params_text(known_answer_text(params.text), "true machine (demo)")
    runs = {}
    for i, mission in enumerate(("FT1", "FD1", "RT1", "FT2")):
        simulate(mission, true_params, out / "sim", minutes=minutes, seed=seed + 100 + i)
        runs[mission] = (out / "sim" / f"{mission}.blf", out / "sim" / f"{mission}.wft.csv")
    train = [load_session(*runs[m], params, table_path) for m in ("FT1", "FD1", "RT1")]
    result = fit(train, params)
    my = out / "my.toml"
    doc = fit_json(result, train, params, my)
    write_text_atomic(my, calibrated_text(result, params, [str(p) for m in ("FT1", "FD1", "RT1") for p in runs[m]]))
    test = [load_session(*runs["FT2"], params, table_path)]
    before = errors_at(test, params, flat_prior(params))[0]
    after = errors_at(test, params, result.theta)[0]
    true_err = errors_at(test, params, flat_prior(true_params))[0]
    doc["test"] = {"mission": "FT2", "before": before, "after": after, "true": true_err}
    write_json_atomic(out / "calibrate.json", doc)
    write_text_atomic(out / "calibrate.md", fit_markdown(doc))
    figures = error_figures(result)
    save_figures(figures, out)
    section = {
        **doc,
        "parameters": {k: {"before": v["prior"], "after": v["fitted"], "unit": "-"} for k, v in doc["params"].items()},
    }

    def add(page: Any) -> tuple[str, Any]:
        try:
            calibration_section(
                page,
                section,
                figures,
                headlines=[
                    ("test/before/med_N", "test Med, default machine", "kN", 3),
                    ("test/after/med_N", "test Med, calibrated", "kN", 3),
                    ("test/after/iqr_N", "test IQR, calibrated", "kN", 3),
                    ("test/true/iqr_N", "test IQR, true machine", "kN", 3),
                ],
                captions={"calibrate_residuals": "training error against speed and force, before and after the fit"},
                heading="Calibration on a machine with a known answer",
                key_prefix="calibration/",
            )
        finally:
            for fig in figures.values():
                plt.close(fig)
        return "calibration", section

    return doc, add


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=ROOT / "out")
    parser.add_argument("--params", type=Path, default=ROOT / "tables" / "default.toml")
    parser.add_argument("--cache", type=Path, default=ROOT / ".cache" / "tables")
    parser.add_argument("--minutes", type=float, default=20.0, help="length of the simulated working day")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-fleet", action="store_true", help="skip step 5 (the fleet maps and their section)")
    parser.add_argument(
        "--no-calibration", action="store_true", help="skip step 6 (the known-answer calibration and its section)"
    )
    parser.add_argument(
        "--calibration-minutes", type=float, default=2.0, help="length of each calibration mission (step 6)"
    )
    args = parser.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    from jaxcvt.config import load_params
    from jaxcvt.errors import JaxcvtError

    try:
        params = load_params(args.params)

        from jaxcvt.hydro import figures as hydro_figures
        from jaxcvt.hydro.maps import build_maps, write_maps

        t0 = _stage("1. hydrostatic efficiency maps (synthetic substitute) and nets")
        maps_path = write_maps(build_maps(params), out / "maps.h5")
        figs = hydro_figures.write_figures(maps_path, out / "figures")
        _done(t0, f"{maps_path}, {len(figs)} figures")

        from jaxcvt.tables import figures as tables_figures
        from jaxcvt.tables.build import build_or_load_cached
        from jaxcvt.tables.checks import format_report, run_checks

        t0 = _stage("2. transmission tables (JAX grid solve, cached by parameter hash)")
        table_path = build_or_load_cached(params, args.cache, progress=True)
        results = run_checks(table_path)
        report = format_report(table_path, results)
        (out / "tables_check.txt").write_text(report + "\n")
        checks_ok = not any(r.passed is False for r in results)
        figs = tables_figures.write_figures(table_path, out / "figures")
        _done(t0, f"{table_path.name}: physical checks {'passed' if checks_ok else 'FAILED'}, {len(figs)} figures")
        if not checks_ok:
            failed = [f"{r.number} {r.name}" for r in results if r.passed is False]
            print(f"   WARNING: physical check(s) failed: {'; '.join(failed)} (details: {out / 'tables_check.txt'})")

        from jaxcvt.sim.run import simulate

        t0 = _stage(f"3. simulated {args.minutes:g}-minute mixed working day (J1939 BLF + WFT sidecar)")
        simulate("day", params, out / "sim", minutes=args.minutes, fmt="blf", seed=args.seed, progress=True)
        log, wft_csv = out / "sim" / "day.blf", out / "sim" / "day.wft.csv"
        _done(t0, f"{log} ({log.stat().st_size / 1e6:.1f} MB)")

        from jaxcvt.analysis.report import read_wft_csv, validate
        from jaxcvt.estimate import DRAWBAR_UNITS
        from jaxcvt.io import write_parquet_atomic
        from jaxcvt.pipeline import drawbar_from_log, estimation_table

        t0 = _stage("4. drawbar force and SFC from the CAN log, validated against the transducers")
        table = estimation_table(table_path, params)
        result = drawbar_from_log(log, params, table)
        result.meta.update({"tables": str(table_path), "params": params.source})
        write_parquet_atomic(result.samples, out / "drawbar.parquet", DRAWBAR_UNITS, meta=result.summary())
        v = validate(result.samples, read_wft_csv(wft_csv))
        j = v.as_json()
        _done(t0, f"{result.estimate['valid']} valid samples of {result.estimate['samples']}")

        extra = []
        if not args.no_fleet:
            from jaxcvt.fleet import run_fleet
            from jaxcvt.report import fleet_section

            t0 = _stage("5. the day as a one-tractor fleet: maps like seed Figs. 8-10")
            fleet = run_fleet([str(log)], out / "fleet", params=args.params, tables=table_path, progress=False)
            _done(t0, f"{out / 'fleet' / 'maps.h5'}, exit status {fleet.exit_code}")
            extra.append(
                lambda page: fleet_section(page, out / "fleet", heading="Fleet maps of the day", key_prefix="fleet/")
            )

        calibration = None
        if not args.no_calibration:
            t0 = _stage("6. calibration on a machine with a known answer (docs/calibrate.md#a-known-answer)")
            calibration, add = _calibration(
                params, table_path, out / "calibration", args.calibration_minutes, args.seed
            )
            extra.append(add)
            tests = calibration["test"]
            _done(
                t0,
                f"test mission FT2: Med {tests['before']['med_N'] / 1e3:+.3f} kN with the default machine, "
                f"{tests['after']['med_N'] / 1e3:+.3f} kN calibrated",
            )

        from jaxcvt.report import Provenance, write_validation_report
        from jaxcvt.report.provenance import table_info
        from jaxcvt.report.sections import table_check_warnings

        t0 = _stage("7. the HTML report")
        prov = Provenance.from_params(
            "validation",
            params,
            command=" ".join(["scripts/demo.py", *(argv if argv is not None else sys.argv[1:])]),
            table=table_info(table_path),
        )
        for w in table_check_warnings(results):
            prov.warn(w)
        prov.add_input(log, "log (simulated)")
        prov.add_input(wft_csv, "measured force (simulated WFT)")
        write_validation_report(
            v, out, prov, title="simulated mixed working day (default machine)", drawbar=result, extra_sections=extra
        )
        _done(t0, f"{out / 'report.html'} ({(out / 'report.html').stat().st_size / 1e6:.1f} MB)")
    except JaxcvtError as exc:
        print(f"demo: error: {exc}", file=sys.stderr)
        return 2

    summary = {
        "tables": str(table_path),
        "tables_checks_passed": checks_ok,
        "valid_share_of_moving": result.estimate["valid_share_of_moving"],
        "validation": j,
        "calibration": calibration,
        "wall_s": time.perf_counter() - t_start,
    }
    (out / "demo_summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    print(
        f"demo done in {summary['wall_s']:.0f} s: {out / 'report.md'}  |  Med {j['med_N'] / 1e3:.3f} kN, "
        f"IQR {j['iqr_N'] / 1e3:.3f} kN, NRMSE {j['nrmse']:.3f}, AC {j['ac']:.3f}, "
        f"mean measured force {j['mean_measured_N'] / 1e3:.1f} kN"
    )
    # the demo's job is the outputs; a failed physical check is reported above, in the report and demo_summary.json
    print((out / "report.html").resolve())
    return 0


if __name__ == "__main__":
    sys.exit(main())
