"""What ``jaxcvt calibrate`` writes: the calibrated parameter file, ``calibrate.json``, ``calibrate.md`` and the
residual figure (docs/calibrate.md#jaxcvt-calibrate)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxcvt.config import Params, load_params_text
from jaxcvt.errors import JaxcvtError

from .fit import FitResult, Session
from .space import FLAT_KEYS, GROUPS, IDX, edit_toml

__all__ = ["calibrated_text", "error_figures", "fit_json", "fit_markdown", "med_iqr"]


def med_iqr(e: np.ndarray) -> dict[str, float]:
    """Med and IQR of the error ``F_model - F_meas`` (seed Eqs. 11-12), N."""
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {"med_N": float("nan"), "iqr_N": float("nan")}
    q25, q50, q75 = np.percentile(e, [25, 50, 75])
    return {"med_N": float(q50), "iqr_N": float(q75 - q25)}


def fit_json(result: FitResult, sessions: Sequence[Session], params: Params, out_toml: Path) -> dict[str, Any]:
    """The ``calibrate.json`` document."""
    sp = result.space
    out: dict[str, Any] = {
        "params": {},
        "correlation": {"keys": list(sp.keys), "matrix": result.correlation.tolist()},
        "files": [],
        "samples": result.samples,
        "effective_samples": result.n_eff,
        "iterations": result.iterations,
        "calibrate_s": result.calibrate_s,
        "jacobian_s": result.jacobian_s,
        "converged": result.converged,
        "message": result.message,
        "warnings": list(result.warnings),
        "prior_file": params.source,
        "calibrated_file": str(out_toml),
    }
    for i, key in enumerate(sp.keys):
        members = GROUPS.get(key, (key,))
        out["params"][key] = {
            "prior": float(sp.x0[i]),
            "fitted": float(result.x[i]),
            "se": float(result.se[i]),
            "identifiable": bool(result.identifiable[i]),
            "lower": float(sp.lower[i]),
            "upper": float(sp.upper[i]),
            "writes": list(members),
        }
    for i, s in enumerate(sessions):
        m = (result.file_index == i) & result.used
        out["files"].append(
            {
                "log": s.log,
                "measured": s.measured,
                "samples": int(m.sum()),
                "mean_measured_N": float(np.mean(result.F_meas[m])) if m.any() else float("nan"),
                "before": med_iqr((result.F_before - result.F_meas)[m]),
                "after": med_iqr((result.F_after - result.F_meas)[m]),
            }
        )
    return out


def fit_markdown(doc: dict[str, Any]) -> str:
    """``calibrate.md``: the fitted values, the errors before and after, the warnings."""
    lines = [
        "# Calibration",
        "",
        f"Prior: `{doc['prior_file']}`; calibrated file: `{doc['calibrated_file']}`.",
        f"{doc['samples']} samples at 2 Hz (effective sample size {doc['effective_samples']:.0f}), "
        f"{doc['iterations']} function evaluations, {doc['calibrate_s']:.1f} s; "
        + ("converged." if doc["converged"] else f"**NOT CONVERGED** ({doc['message']}): the best point is kept."),
        "",
        "| parameter | prior | fitted | standard error | identifiable |",
        "|---|---|---|---|---|",
    ]
    for key, v in doc["params"].items():
        ident = "yes" if v["identifiable"] else "no"
        lines.append(f"| `{key}` | {v['prior']:.6g} | {v['fitted']:.6g} | {v['se']:.3g} | {ident} |")
    lines += [
        "",
        "| log | samples | Med before (kN) | IQR before | Med after (kN) | IQR after |",
        "|---|---|---|---|---|---|",
    ]
    for f in doc["files"]:
        b, a = f["before"], f["after"]
        lines.append(
            f"| `{Path(f['log']).name}` | {f['samples']} | {b['med_N'] / 1e3:.3f} | {b['iqr_N'] / 1e3:.3f} | "
            f"{a['med_N'] / 1e3:.3f} | {a['iqr_N'] / 1e3:.3f} |"
        )
    keys = doc["correlation"]["keys"]
    lines += ["", "Correlation of the fitted parameters:", "", "| | " + " | ".join(f"`{k}`" for k in keys) + " |"]
    lines.append("|---" * (len(keys) + 1) + "|")
    for k, row in zip(keys, doc["correlation"]["matrix"], strict=True):
        lines.append(f"| `{k}` | " + " | ".join(f"{v:+.2f}" for v in row) + " |")
    if doc["warnings"]:
        lines += ["", "Warnings:", ""] + [f"- {w}" for w in doc["warnings"]]
    lines += [
        "",
        "The errors are `F_model - F_meas` on the fit's samples, from the differentiable estimator at the prior "
        "and at the fitted values; the residual figure is `calibrate_residuals.png`.",
        "",
    ]
    return "\n".join(lines)


def calibrated_text(result: FitResult, params: Params, sources: Sequence[str]) -> str:
    """The input parameter file with the fitted values, each changed line commented with its standard error
    and the files it came from; re-read to prove it is a valid parameter file with those values."""
    theta = result.theta
    text = params.text
    where = ", ".join(Path(s).name for s in sources)
    for i, key in enumerate(result.space.keys):
        for member in GROUPS.get(key, (key,)):
            value = float(theta[IDX[member]])
            comment = (
                f"calibrated: {key} = {result.x[i]:.6g} +- {result.se[i]:.2g} "
                f"(prior {result.space.x0[i]:.6g}) by jaxcvt calibrate from {where}"
            )
            text = edit_toml(text, member, value, comment)
    check = load_params_text(text, "calibrated parameters")
    from .space import flat_prior

    got = flat_prior(check)
    for i, key in enumerate(FLAT_KEYS):
        if not np.isclose(got[i], theta[i], rtol=1e-12, atol=1e-12):
            raise JaxcvtError(f"calibrate: writing {key} into the parameter file failed ({got[i]} != {theta[i]})")
    return text


def error_figures(result: FitResult) -> dict[str, Any]:
    """The residual figure: error against ground speed and against measured force, before and after."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    m = result.used
    v_kmh = result.V_grd * 3.6
    for name, F, c in (("before", result.F_before, "tab:red"), ("after", result.F_after, "tab:blue")):
        e = (F - result.F_meas)[m] / 1e3
        axes[0].scatter(v_kmh[m], e, s=4, alpha=0.5, color=c, label=name)
        axes[1].scatter(result.F_meas[m] / 1e3, e, s=4, alpha=0.5, color=c, label=name)
    axes[0].set_xlabel("ground speed (km/h)")
    axes[1].set_xlabel("measured drawbar force (kN)")
    axes[0].set_ylabel("F_model - F_meas (kN)")
    for ax in axes:
        ax.axhline(0.0, color="k", lw=0.8)
        ax.grid(alpha=0.3)
    axes[1].legend(loc="best")
    fig.tight_layout()
    return {"calibrate_residuals": fig}
