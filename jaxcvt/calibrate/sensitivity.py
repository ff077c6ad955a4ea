"""The drawbar-force uncertainty budget (docs/calibrate.md#jaxcvt-sensitivity).

At documented operating points (:data:`POINTS`: field work 5-10 km/h at high load, transport 20-40 km/h at
part load, each in 2WD and 4WD) the exact derivative of the modelled force in every calibration parameter
(:func:`jaxcvt.calibrate.diff.jacobian`) times the width of that parameter's calibration range is the force
change the parameter can cause; ranked by its largest value over the points, it says which numbers of a
machine must be right.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcvt import units
from jaxcvt.config import Params
from jaxcvt.io import atomic_path, write_json_atomic, write_text_atomic
from jaxcvt.transmission import flags
from jaxcvt.transmission.layout import resolve_stages
from jaxcvt.transmission.model import solve_point

from .diff import NO_ROOT, CalSample, jacobian, make_setup
from .space import FLAT_KEYS, free_space

__all__ = ["POINTS", "OperatingPoint", "sensitivity", "write_sensitivity"]


class OperatingPoint(NamedTuple):
    """A documented operating point: ground speed, engine speed, share of the full-load torque, slip, 4WD."""

    name: str
    V_kmh: float
    omega_rpm: float
    load: float  # share of the full-load torque at omega
    slip: float
    four_wd: bool


#: Field work at high load (5-10 km/h, 80 % torque, 12 % slip in 4WD, 8 % in 2WD) and transport at part
#: load (20-40 km/h, 45 % torque, 2 % slip), each in 2WD and 4WD (docs/calibrate.md#jaxcvt-sensitivity).
POINTS: tuple[OperatingPoint, ...] = tuple(
    OperatingPoint(f"{kind} {v:g} km/h {'4WD' if fwd else '2WD'}", v, rpm, load, slip_4 if fwd else slip_2, fwd)
    for kind, speeds, rpm, load, slip_4, slip_2 in (
        ("field", (5.0, 7.5, 10.0), 1850.0, 0.80, 0.12, 0.08),
        ("transport", (20.0, 30.0, 40.0), 1500.0, 0.45, 0.02, 0.02),
    )
    for v in speeds
    for fwd in (False, True)
)

_N_LAM = 41


def _samples(params: Params, setup: Any) -> tuple[CalSample, list[str]]:
    """The operating points as samples: lam and stage where the solver meets the pinion speed (lowest stage)."""
    dl, eng = params.driveline, params.engine
    stages = resolve_stages(params)
    solve = jax.jit(jax.vmap(solve_point, in_axes=(None, 0, 0, 0, 0)))
    rows, names = [], []
    for op in POINTS:
        omega = units.rpm_to_rad_s(op.omega_rpm)
        # a share of the [engine] full-load curve (the transmission input torque of Eq. 4 at that load)
        T_ice = op.load * float(np.interp(omega, eng.full_load_speed, eng.full_load_torque))
        V_grd = units.kmh_to_m_s(op.V_kmh)
        V_th = V_grd / (1.0 - op.slip)
        omega_pin = V_th / dl.rolling_radius_rear * dl.rear_axle_ratio
        found = None
        for k, st in enumerate(stages):
            lam = np.linspace(st.lam_start, st.lam_end, _N_LAM)
            out = solve(
                setup.model,
                jnp.full(_N_LAM, T_ice),
                jnp.full(_N_LAM, omega),
                jnp.asarray(lam),
                jnp.full(_N_LAM, k, jnp.int32),
            )
            w = np.asarray(out.omega_pin) - omega_pin
            ok = (np.asarray(out.limits) & flags.MASKING_TABLE_BITS) == 0
            cross = np.flatnonzero((np.sign(w[:-1]) != np.sign(w[1:])) & ok[:-1] & ok[1:])
            if cross.size:
                i = int(cross[0])
                found = (float(lam[i] - w[i] * (lam[i + 1] - lam[i]) / (w[i + 1] - w[i])), k)
                break
        if found is None:
            continue
        rows.append((T_ice, omega, omega_pin, V_th, V_grd, op.four_wd, False, found[0], found[1]))
        names.append(op.name)
    cols = list(zip(*rows, strict=True))
    dt = setup.prior.dtype
    return (
        CalSample(
            jnp.asarray(cols[0], dt),
            jnp.asarray(cols[1], dt),
            jnp.asarray(cols[2], dt),
            jnp.asarray(cols[3], dt),
            jnp.asarray(cols[4], dt),
            jnp.asarray(cols[5]),
            jnp.asarray(cols[6]),
            jnp.asarray(cols[7], dt),
            jnp.asarray(cols[8], jnp.int32),
        ),
        names,
    )


def sensitivity(params: Params) -> dict[str, Any]:
    """The budget: per point the force and, per parameter, ``dF/dtheta * (upper - lower)``; the ranking."""
    t0 = time.perf_counter()
    setup = make_setup(params)
    samples, names = _samples(params, setup)
    space = free_space(params, list(FLAT_KEYS))
    F, J, bits, _lam = (np.asarray(a) for a in jacobian(setup, setup.prior, jnp.asarray(space.A), samples))
    width = space.upper - space.lower
    delta = np.abs(J) * width[None, :]
    usable = ((bits & (flags.MASKING_TABLE_BITS | NO_ROOT)) == 0) & np.isfinite(F)
    delta = np.where(usable[:, None], delta, np.nan)
    ranking: list[dict[str, Any]] = []
    for j, key in enumerate(FLAT_KEYS):
        col = delta[:, j]
        if not np.isfinite(col).any():
            continue
        worst = int(np.nanargmax(col))
        ranking.append(
            {
                "key": key,
                "lower": float(space.lower[j]),
                "upper": float(space.upper[j]),
                "delta_kN": float(col[worst]) / 1e3,
                "delta_pct": float(100.0 * col[worst] / abs(F[worst])),
                "worst_point": names[worst],
                "per_point_kN": {n: float(v) / 1e3 for n, v in zip(names, col, strict=True)},
            }
        )
    ranking.sort(key=lambda r: -float(r["delta_kN"]))
    return {
        "points": [
            {"name": n, "F_kN": float(f) / 1e3, "usable": bool(u)} for n, f, u in zip(names, F, usable, strict=True)
        ],
        "ranking": ranking,
        "sensitivity_s": time.perf_counter() - t0,
        "params_file": params.source,
    }


def write_sensitivity(result: dict[str, Any], out: str | Path) -> list[Path]:
    """``sensitivity.json``, ``sensitivity.md`` (the ranked table) and ``sensitivity.png`` (bars) in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Drawbar-force sensitivity",
        "",
        f"Parameters: `{result['params_file']}`. Force change per calibration parameter over its calibration "
        "range (exact derivative times the range), at the worst of the operating points.",
        "",
        "| rank | parameter | range | force change (kN) | % of the force | at |",
        "|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(result["ranking"], start=1):
        lines.append(
            f"| {i} | `{r['key']}` | {r['lower']:.4g} - {r['upper']:.4g} | {r['delta_kN']:.2f} | "
            f"{r['delta_pct']:.1f} | {r['worst_point']} |"
        )
    lines += ["", "Operating points:", ""]
    lines += [
        f"- {p['name']}: {p['F_kN']:.1f} kN" + ("" if p["usable"] else " (limited: left out)") for p in result["points"]
    ]
    paths = [write_json_atomic(folder / "sensitivity.json", result)]
    paths.append(write_text_atomic(folder / "sensitivity.md", "\n".join(lines) + "\n"))
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(result["ranking"]) + 1.5))
    keys = [r["key"] for r in result["ranking"]][::-1]
    ax.barh(keys, [r["delta_kN"] for r in result["ranking"]][::-1], color="tab:blue")
    ax.set_xlabel("drawbar force change over the parameter's range (kN, worst operating point)")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    png = folder / "sensitivity.png"
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
    paths.append(png)
    return paths
