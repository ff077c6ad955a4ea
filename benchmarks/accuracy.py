"""Benchmark ``accuracy``: the estimator on the seed-shaped missions against their simulated truth (seed Tables 7-8).

Per mission type (RT2, FD2, FT1 of docs/sim.md; 20-minute records; seeds 101-103, which no test uses) the
truth is simulated with Brixius' wheel-soil model (``[sim] soil = "brixius"`` at the mission's mobility
number, docs/sim.md "Soil"), so the estimator's own Eq. (6) fit is not the truth it is held to. Each BLF log
is then estimated twice from the CAN frames alone, through the default table:

* ``eq6``: the estimator as shipped (Eq. 6 with the ``[traction]`` fit);
* ``brixius``: the same log with Brixius' traction efficiency at the mission's ``Bn`` (``brixius=True``):
  what is left is what the pipeline itself loses (quantisation, filtering, the table);

and the difference is the share of the error that the Eq. (6) fit causes. Error indicators: Med and IQR of
``F_mod - F_meas`` (Eqs. 9-12), NRMSE and AC of the rainflow load spectra (Eqs. 13-14), from
:func:`jaxcvt.analysis.report.validate` against the simulated WFT channels (Eq. 8, 1 Hz low-pass).

Also, from the truth: the share of the valid (solved, not reduced) samples whose transmission state has a
net input outside its map (bit 16, ``NET_CLAMP``), the nets' efficiencies there against the loss model of
docs/hydro.md evaluated directly at the true ``(p, x, omega)``, and the first-order effect on the force
(the HST's power times the difference of its total efficiency, over the pinion power).

Finally the seed's section 3.2 from the ``season`` mission (60 minutes, seed 104, the default soil of
the simulator): one BLF log through ``jaxcvt map`` (:func:`jaxcvt.fleet.run_fleet`), and from its
``maps.h5``: the classified time per mode (Fig. 8), the most frequent force-speed cell and the speed
histogram's peaks (Fig. 9), the mean vehicle SFC's minimum and its means in the seed's high-consumption
regions (Fig. 10), the SFC ranges, and the drawbar force lost between the ideal and the model's
maximum-power traction curves at 6-9 km/h (Fig. 10).

``--quick``: 3-minute records, a 6-minute season and a coarse 41 x 41 x 81 table (a smoke test, not the
figures).
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / ".cache" / "tables"
#: Mission per seed type, its seed (none of the tests use 101-103) and its field soil.
MISSIONS = (("RT2", 101), ("FD2", 102), ("FT1", 103))
#: The seed's real-world figures (Table 7 means per type; Table 8 for RT2 and FT1) and the goals of docs/estimate.md.
SEED = {
    "RT": {"med_kN": 0.67, "iqr_kN": 2.35, "nrmse": 0.068, "ac": 1.04},
    "FD": {"med_kN": 0.98, "iqr_kN": 6.88},
    "FT": {"med_kN": 1.36, "iqr_kN": 8.12, "nrmse": 0.083, "ac": 0.98},
}


def _coarse_toml(default_toml: Path, out: Path) -> Path:
    """The default parameter file on a 41 x 41 x 81 grid (``--quick``), written to ``out``."""
    text = default_toml.read_text(encoding="utf-8")
    for key, value in (("n_T", 41), ("n_omega", 41), ("n_lam_half", 40)):
        line = next(ln for ln in text.splitlines() if ln.startswith(f"{key} = "))
        text = text.replace(line, f"{key} = {value}  # benchmark --quick: coarse grid")
    out.write_text(text, encoding="utf-8")
    return out


def _mission_bn(name: str, params: Any) -> float:
    from jaxcvt.sim import missions

    return {"FD": missions.BN_DRAWBAR, "FT": missions.BN_TILLAGE}.get(name[:2], params.traction.Bn)


def _net_clamp(truth_path: Path, params: Any) -> dict[str, Any]:
    """Bit-16 share of the valid truth samples, and the nets against the loss model there (docs/hydro.md)."""
    import jax
    import jax.numpy as jnp
    import pandas as pd

    from jaxcvt.hydro.maps import u1_efficiency, u2_efficiency
    from jaxcvt.hydro.snn import load_nets
    from jaxcvt.transmission.flags import NET_CLAMP
    from jaxcvt.transmission.model import make_model, solve_point

    df = pd.read_parquet(truth_path)
    valid = df["solved"].to_numpy(bool) & ~df["reduced"].to_numpy(bool)
    bits = df["limits"].to_numpy(np.int64)
    clamp = valid & ((bits & NET_CLAMP) != 0)
    share = float(clamp.sum() / max(valid.sum(), 1))
    out: dict[str, Any] = {"valid_samples": int(valid.sum()), "net_clamp_share": share}
    if not clamp.any():
        return out
    idx = np.nonzero(clamp)[0][:: max(1, int(clamp.sum()) // 4000)]
    model = make_model(params, load_nets(dtype=jnp.float64), dtype=jnp.float64)
    solve = jax.jit(jax.vmap(solve_point, in_axes=(None, 0, 0, 0, 0)))
    s = solve(
        model,
        jnp.asarray(df["T_ice"].to_numpy()[idx]),
        jnp.asarray(df["omega_ice"].to_numpy()[idx]),
        jnp.asarray(df["lam"].to_numpy()[idx]),
        jnp.asarray(df["stage"].to_numpy()[idx].astype(np.int32)),
    )
    st = {k: np.asarray(getattr(s, k), np.float64) for k in s._fields}
    hst = params.hydrostatic
    p, x = np.abs(st["p"]), np.abs(df["lam"].to_numpy()[idx])
    ev1, em1 = u1_efficiency(hst, np.maximum(p, 1.0), np.maximum(x, 1e-6), np.maximum(np.abs(st["omega_u1"]), 1e-6))
    ev2, em2 = u2_efficiency(hst, np.maximum(p, 1.0), np.maximum(np.abs(st["omega_u2"]), 1e-6))
    eta_net = st["eta_vol_u1"] * st["eta_mec_u1"] * st["eta_vol_u2"] * st["eta_mec_u2"]
    eta_model = np.clip(ev1 * em1 * ev2 * em2, 0.0, 1.0)
    P_hst = np.abs(st["T_u2"] * st["omega_u2"])
    P_pin = np.maximum(np.abs(st["T_pin"] * st["omega_pin"]), 1.0)
    dF = P_hst * (eta_net - eta_model) / P_pin  # first order: the HST's power times its efficiency difference
    V = df["V_th"].to_numpy()[idx] * 3.6
    out.update(
        {
            "clamped_checked": int(idx.size),
            "eta_hst_net_minus_model_median": float(np.median(eta_net - eta_model)),
            "force_effect_pct_median": float(100 * np.median(dF)),
            "force_effect_pct_p95_abs": float(100 * np.percentile(np.abs(dF), 95)),
            "force_effect_pct_max_abs": float(100 * np.max(np.abs(dF))),
            "share_above_0.5pct": float(np.mean(np.abs(dF) > 0.005)),
            "clamped_V_th_kmh_p5_p50_p95": [float(np.percentile(V, q)) for q in (5, 50, 95)],
            "clamped_p_bar_p5_p50_p95": [float(np.percentile(p / 1e5, q)) for q in (5, 50, 95)],
            "clamped_omega_u2_rpm_p5_p50_p95": [
                float(np.percentile(np.abs(st["omega_u2"]) * 30 / np.pi, q)) for q in (5, 50, 95)
            ],
        }
    )
    return out


def _stats(v: Any) -> dict[str, Any]:
    j = v.as_json()
    return {
        "med_kN": j["med_N"] / 1e3,
        "iqr_kN": j["iqr_N"] / 1e3,
        "nrmse": j["nrmse"],
        "ac": j["ac"],
        "minutes_compared": j["duration_s"] / 60.0,
        "mean_measured_kN": j["mean_measured_N"] / 1e3,
    }


def _season(tmp: Path, params: Any, table_path: Path, minutes: float) -> dict[str, Any]:
    """Section 3.2's figures from one simulated season through ``jaxcvt map``."""
    import jax

    from jaxcvt.analysis.maps import read_maps_h5
    from jaxcvt.fleet import run_fleet
    from jaxcvt.sim.run import simulate

    folder = tmp / "season" / "seed_tractor"
    jax.config.update("jax_enable_x64", True)
    sim = simulate("season", params, folder, minutes=minutes, fmt="blf", seed=104)
    jax.config.update("jax_enable_x64", False)
    for extra in (sim.truth, sim.wft):  # the map reads logs; the sidecars stay out of its folder
        extra.rename(tmp / extra.name)
    res = run_fleet([str(folder)], tmp / "maps", params=params.source, tables=table_path, figures=False, progress=False)
    if res.maps_path is None:
        raise RuntimeError(f"jaxcvt map wrote no maps: {res.rows}")
    data = read_maps_h5(res.maps_path)
    g = data["fleet"]
    modes = ("field_pass", "headland", "transport", "idle", "undetected")
    t = np.asarray(g["mode_time"], np.float64)
    moving = t[[0, 1, 2, 4]].sum()
    counts = np.asarray(g["force_speed_counts"], np.float64)
    fe, ve = np.asarray(g["force_edges"]) / 1e3, np.asarray(g["speed_edges"]) * 3.6
    fc, vc = 0.5 * (fe[1:] + fe[:-1]), 0.5 * (ve[1:] + ve[:-1])
    iF, iV = np.unravel_index(int(np.argmax(counts)), counts.shape)
    speed_hist = counts.sum(axis=0)
    peaks = [
        float(vc[i])
        for i in np.argsort(speed_hist)[::-1]
        if speed_hist[i] > 0
        and (i == 0 or speed_hist[i] >= speed_hist[i - 1])
        and (i == speed_hist.size - 1 or speed_hist[i] >= speed_hist[i + 1])
    ][:3]
    sfc = np.asarray(g["sfc_mean"], np.float64)
    n_sfc = np.asarray(g["sfc_count"], np.float64)
    well = np.where(n_sfc >= 200, sfc, np.nan)  # a mean of 2 s of samples at least
    jF, jV = np.unravel_index(int(np.nanargmin(well)), well.shape)
    FF, VV = np.meshgrid(fc, vc, indexing="ij")

    def region(mask: np.ndarray) -> float | None:
        w = n_sfc * mask * np.isfinite(sfc)
        return float(np.nansum(np.where(w > 0, sfc * w, 0.0)) / w.sum()) if w.sum() > 0 else None

    curves = next(d["traction_curves"] for d in data.values() if "traction_curves" in d)  # the machine's group
    V = np.asarray(curves["V"]) * 3.6
    F_ideal, F_model = np.asarray(curves["F_ideal"]), np.asarray(curves["F_model"])
    band = (V >= 6.0) & (V <= 9.0) & np.isfinite(F_model)
    return {
        "minutes": minutes,
        "reduced_share": sim.reduced_share,
        "mode_share_of_moving_time": {m: float(t[i] / moving) for i, m in enumerate(modes) if i != 3},
        "idle_s": float(t[3]),
        "most_frequent_cell": {"F_kN": float(fc[iF]), "V_kmh": float(vc[iV])},
        "speed_histogram_peaks_kmh": peaks,
        "sfc_min": {"g_kWh": float(well[jF, jV]), "F_kN": float(fc[jF]), "V_kmh": float(vc[jV])},
        "sfc_mean_F80_130_V_below_5_5": region((FF >= 80) & (FF <= 130) & (VV < 5.5)),
        "sfc_mean_V7_12_F_below_67": region((VV >= 7) & (VV <= 12) & (FF < 67)),
        "sfc_mean_all": region(np.ones_like(FF, bool)),
        "sfc_engine_range": [float(x) for x in g["sfc_engine_range"]],
        "sfc_vehicle_range": [float(x) for x in g["sfc_vehicle_range"]],
        "force_lost_6_9_kmh_kN": float(np.mean((F_ideal - F_model)[band]) / 1e3),
        "force_lost_6_9_kmh_pct": float(100 * np.mean(((F_ideal - F_model) / F_ideal)[band])),
    }


def run(quick: bool = False) -> dict[str, Any]:
    import jax

    from jaxcvt.analysis.report import read_wft_csv, validate
    from jaxcvt.config import DEFAULT_PARAMS_PATH, load_params
    from jaxcvt.pipeline import drawbar_from_log, estimation_table
    from jaxcvt.sim.run import simulate
    from jaxcvt.tables.build import build_or_load_cached

    minutes = 3.0 if quick else 20.0
    n_boot = 50 if quick else 200
    work = Path(tempfile.mkdtemp(prefix="jaxcvt-accuracy-"))
    base = load_params(_coarse_toml(DEFAULT_PARAMS_PATH, work / "coarse.toml")) if quick else load_params()
    tparams = base
    table_path = build_or_load_cached(tparams, CACHE, progress=False)
    truth_params = dataclasses.replace(base, sim=dataclasses.replace(base.sim, soil="brixius"))
    out: dict[str, Any] = {
        "table": table_path.name,
        "minutes": minutes,
        "truth": "simulated with [sim] soil = 'brixius' at the mission's Bn (docs/sim.md)",
        "missions": {},
        "seed_table7_8": SEED,
    }
    with tempfile.TemporaryDirectory() as tmp:
        for name, seed in MISSIONS:
            bn = _mission_bn(name, base)
            tp = dataclasses.replace(truth_params, traction=dataclasses.replace(base.traction, Bn=bn))
            jax.config.update("jax_enable_x64", True)  # the simulator solves its truth in float64
            sim = simulate(name, tp, Path(tmp) / name, minutes=minutes, fmt="blf", seed=seed)
            jax.config.update("jax_enable_x64", False)
            wft = read_wft_csv(sim.wft)
            row: dict[str, Any] = {"seed": seed, "Bn": bn, "reduced_share": sim.reduced_share}
            for label, est_params, brixius in (("eq6", tparams, False), ("brixius", tp_table(tparams, bn), True)):
                table = estimation_table(table_path, est_params)
                res = drawbar_from_log(sim.log, est_params, table, brixius=brixius)
                v = validate(res.samples, wft, n_boot=n_boot, seed=0)
                row[label] = _stats(v)
            row["eq6_fit_share"] = {k: row["eq6"][k] - row["brixius"][k] for k in ("med_kN", "iqr_kN", "nrmse", "ac")}
            jax.config.update("jax_enable_x64", True)
            row["net_clamp"] = _net_clamp(sim.truth, base)
            jax.config.update("jax_enable_x64", False)
            out["missions"][name] = row
        out["season"] = _season(Path(tmp), base, table_path, 6.0 if quick else 60.0)
    shutil.rmtree(work, ignore_errors=True)
    return out


def tp_table(tparams: Any, bn: float) -> Any:
    """The table's parameters with the mission's mobility number (for the Brixius estimate only)."""
    return dataclasses.replace(tparams, traction=dataclasses.replace(tparams.traction, Bn=bn))
