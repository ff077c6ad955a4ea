"""``jaxcvt calibrate LOG... --measured WFT.csv... --out my.toml`` and ``jaxcvt sensitivity`` (docs/calibrate.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxcvt.commands.args import Subparsers, add_params, add_table_inputs, add_tables
from jaxcvt.errors import JaxcvtError

__all__ = ["calibrate_handler", "register", "sensitivity_handler"]


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="fit calibration parameters to logs with a measured drawbar force (exact JAX Jacobians)",
        description="Fit the free calibration parameters (docs/calibrate.md) to one or more logs, each with its "
        "measured force, by bounded robust least squares; write the calibrated parameter file and, beside "
        "it, calibrate.json, calibrate.md, calibrate_residuals.png and report.html.",
    )
    p.add_argument("logs", nargs="+", type=Path, metavar="LOG", help="CAN logs (or decoded tables)")
    p.add_argument(
        "--measured",
        nargs="+",
        type=Path,
        required=True,
        metavar="WFT.csv",
        help="measured force per log, in the same order (time, F_x_FL, F_x_FR, F_x_RL, F_x_RR in N)",
    )
    add_params(p)
    add_tables(p, allow_mismatch=False)
    add_table_inputs(p)
    p.add_argument("--dbc", type=Path, default=None, help="extra DBC file for proprietary signals")
    p.add_argument("--skip-bad", action="store_true", help="skip unreadable frames instead of failing")
    p.add_argument(
        "--free",
        default=None,
        help="comma-separated free keys by dotted TOML path (default: hydrostatic.loss_scale.vol, "
        "hydrostatic.loss_scale.mec, transmission.eta_gw, parasitic.beta_0; see docs/calibrate.md)",
    )
    p.add_argument("--max-iter", type=int, default=50, help="function evaluations of the fit at most")
    p.add_argument("--f-scale", type=float, default=1000.0, help="soft_l1 scale of the residuals, N")
    p.add_argument("--out", type=Path, required=True, help="calibrated parameter file to write (my.toml)")
    p.set_defaults(func=calibrate_handler)

    s = subparsers.add_parser(
        "sensitivity",
        help="drawbar-force uncertainty budget: the force change per calibration parameter over its range",
    )
    add_params(s)
    s.add_argument("--out", type=Path, default=Path("sensitivity"), help="folder for sensitivity.{json,md,png}")
    s.set_defaults(func=sensitivity_handler)


def _enable_x64() -> None:
    import jax

    from jaxcvt.calibrate import enable_compilation_cache

    # the fit's Jacobian and standard errors are taken in float64 (docs/calibrate.md)
    jax.config.update("jax_enable_x64", True)
    enable_compilation_cache()


def calibrate_handler(args: argparse.Namespace) -> int:
    _enable_x64()
    from jaxcvt.analysis.report import save_figures
    from jaxcvt.calibrate.fit import fit, load_session
    from jaxcvt.calibrate.outputs import calibrated_text, error_figures, fit_json, fit_markdown
    from jaxcvt.calibrate.space import free_space
    from jaxcvt.config import load_params
    from jaxcvt.io import write_json_atomic, write_text_atomic
    from jaxcvt.pipeline import resolve_tables
    from jaxcvt.report import Provenance, write_calibration_report

    if len(args.measured) != len(args.logs):
        raise JaxcvtError(
            f"calibrate: {len(args.logs)} log(s) but {len(args.measured)} --measured file(s); "
            "give one measured file per log, in the same order"
        )
    out_toml: Path = args.out
    if out_toml.suffix != ".toml":
        raise JaxcvtError(f"calibrate: --out {out_toml} must name the calibrated parameter file (NAME.toml)")
    params = load_params(args.params)
    free = None if args.free is None else [k.strip() for k in args.free.split(",") if k.strip()]
    free_space(params, free)  # a bad --free key fails before any work
    table_path = resolve_tables(params, args.tables, args.cache)
    kw = {
        "dbc": args.dbc,
        "skip_bad": args.skip_bad,
        "columns": args.columns,
        "four_wd": args.four_wd,
        "pto": args.pto,
    }
    sessions = []
    for log, meas in zip(args.logs, args.measured, strict=True):
        s = load_session(log, meas, params, table_path, estimate_kwargs=kw)
        print(f"{log}: {s.n} samples at 2 Hz with a measured force")
        sessions.append(s)
    result = fit(sessions, params, free, f_scale=args.f_scale, max_iter=args.max_iter)
    doc = fit_json(result, sessions, params, out_toml)
    text = calibrated_text(result, params, [*map(str, args.logs), *map(str, args.measured)])
    folder = out_toml.parent
    folder.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out_toml, text)
    write_json_atomic(folder / "calibrate.json", doc)
    write_text_atomic(folder / "calibrate.md", fit_markdown(doc))
    figures = error_figures(result)
    try:
        save_figures(figures, folder)
        prov = Provenance.from_params("calibration", params)
        for log, meas in zip(args.logs, args.measured, strict=True):
            prov.add_input(log, "log")
            prov.add_input(meas, "measured")
        for w in result.warnings:
            prov.warn(w)
        report = {
            **doc,
            "parameters": {
                k: {"before": v["prior"], "after": v["fitted"], "unit": "-"} for k, v in doc["params"].items()
            },
        }
        write_calibration_report(
            folder,
            report,
            figures,
            prov,
            headlines=[
                ("samples", "samples at 2 Hz", "-", 0),
                ("calibrate_s", "fit time", "s", 1),
                # each session's force error before and after the fit (seed Table 7's Med and IQR)
                *(
                    (f"files/{i}/{when}/{stat}_N", f"{Path(f['log']).name}: {stat.upper()} {when}", "kN", 2)
                    for i, f in enumerate(doc["files"])
                    for when in ("before", "after")
                    for stat in ("med", "iqr")
                ),
            ],
            captions={"calibrate_residuals": "force error against speed and force, before and after the fit"},
        )
    finally:
        import matplotlib.pyplot as plt

        for fig in figures.values():
            plt.close(fig)
    for key, v in doc["params"].items():
        flag = "" if v["identifiable"] else "  (not identifiable from these data)"
        print(f"  {key}: {v['prior']:.6g} -> {v['fitted']:.6g} +- {v['se']:.2g}{flag}")
    for f in doc["files"]:
        b, a = f["before"], f["after"]
        print(
            f"  {Path(f['log']).name}: Med {b['med_N'] / 1e3:+.3f} -> {a['med_N'] / 1e3:+.3f} kN, "
            f"IQR {b['iqr_N'] / 1e3:.3f} -> {a['iqr_N'] / 1e3:.3f} kN"
        )
    for w in result.warnings:
        print(f"  warning: {w}")
    print(f"wrote {out_toml}, {folder / 'calibrate.json'}, {folder / 'calibrate.md'}")
    if not result.converged:
        print(f"calibrate: the fit did not converge ({result.message}); the best point is kept", file=sys.stderr)
        return 1
    return 0


def sensitivity_handler(args: argparse.Namespace) -> int:
    _enable_x64()
    from jaxcvt.calibrate.sensitivity import sensitivity, write_sensitivity
    from jaxcvt.config import load_params

    params = load_params(args.params)
    result = sensitivity(params)
    for path in write_sensitivity(result, args.out):
        print(f"wrote {path}")
    for row in result["ranking"][:8]:
        print(f"  {row['key']}: {row['delta_kN']:.2f} kN over its range (worst at {row['worst_point']})")
    return 0
