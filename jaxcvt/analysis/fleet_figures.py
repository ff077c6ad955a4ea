"""Figures of the fleet maps like the seed's Figs. 8-10 (PNG and PDF, matplotlib Agg), and the traction curves.

* ``fig8_modes``: (a) the modal operating mode of each cell of the 60 x 60 grid, (b) the share
  of that cell's samples in its modal mode (seed Fig. 8);
* ``fig9_frequency``: the 100 x 100 frequency map of the working points with the kernel density
  estimates of drawbar force and ground speed on its sides (seed Fig. 9);
* ``fig10_sfc``: the mean vehicle SFC map with the ideal and the model's maximum-power traction
  curves (seed Fig. 10);
* ``force_lost``: drawbar force lost between the two curves by speed band (seed section 3.2);
* ``sfc_distributions``: the engine and vehicle SFC histograms with their 1st-99th percentile ranges.

Both curves are at the wheels with no slip, so the gap is the transmission's loss alone:
ideal ``F = P_max / V`` (a 100 % efficient IHMCVT, seed section 3.2); model: the most force the
table gives over the full-load curve (net of the Eq. 3 parasitic powers), times ``eta_m**n``
(4WD, Eq. 5), at each theoretical speed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from jaxtyping import Float

from jaxcvt import units
from jaxcvt.analysis.maps import read_maps_h5, sfc_range
from jaxcvt.analysis.modes import MODE_NAMES
from jaxcvt.io import atomic_path
from jaxcvt.prep import net_torque, parasitic_power

__all__ = [
    "FIGURE_CAPTIONS",
    "fig8_modes",
    "fig9_frequency",
    "fig10_sfc",
    "fleet_figure_objects",
    "fleet_figures",
    "force_lost",
    "max_power_traction_curves",
    "sfc_distributions",
    "traction_curves_of",
    "weighted_kde",
]

_MODE_COLOURS = {
    "field_pass": "#1b7837",
    "headland": "#e08214",
    "transport": "#2166ac",
    "idle": "#969696",
    "undetected": "#d6604d",
}


def max_power_traction_curves(params: Any, table: Any, n_speed: int = 240, n_engine: int = 48) -> dict[str, np.ndarray]:
    """Ideal and model maximum-power traction curves: ``V`` (m/s), ``F_ideal``, ``F_model`` (N; NaN unreachable)."""
    import jax.numpy as jnp

    from jaxcvt.estimate import lookup

    eng, dl, par = params.engine, params.driveline, params.parasitic
    V_max = params.maps.V_grd_max
    V = np.linspace(V_max / n_speed, V_max, n_speed)
    omega_ice = np.linspace(max(eng.low_idle, float(table.omega_ice0)), eng.high_idle, n_engine)
    T_fl = np.interp(omega_ice, np.asarray(eng.full_load_speed), np.asarray(eng.full_load_torque))
    P_par = sum(parasitic_power(omega_ice, r) for r in (par.precharge, par.lube, par.cooling))
    T_net = np.asarray(net_torque(T_fl * omega_ice, P_par, 0.0, 0.0, omega_ice))  # arrays in, an array out
    omega_pin = V / dl.rolling_radius_rear * dl.rear_axle_ratio
    TT, WW, PP = (a.ravel() for a in np.broadcast_arrays(T_net[:, None], omega_ice[:, None], omega_pin[None, :]))
    dtype = table.T_pin_pairs.dtype
    T_pin, _ = lookup(table, jnp.asarray(TT, dtype), jnp.asarray(WW, dtype), jnp.asarray(PP, dtype))
    P_wheel = np.asarray(T_pin, np.float64) * PP * dl.eta_m**dl.n_gears_4wd
    F = (P_wheel / (PP / dl.rear_axle_ratio * dl.rolling_radius_rear)).reshape(n_engine, n_speed)
    F_model = np.where(np.isfinite(F).any(axis=0), np.nanmax(np.where(np.isfinite(F), F, -np.inf), axis=0), np.nan)
    return {"V": V, "F_ideal": eng.P_max / V, "F_model": F_model}


def weighted_kde(
    centres: Float[np.ndarray, " n"], counts: Float[np.ndarray, " n"], grid: Float[np.ndarray, " m"]
) -> Float[np.ndarray, " m"]:
    """Gaussian KDE of binned data (bin centres weighted by counts; Scott's bandwidth); zeros when empty."""
    from scipy.stats import gaussian_kde

    w = np.asarray(counts, np.float64)
    if (w > 0).sum() < 2:
        return np.zeros_like(grid)
    return gaussian_kde(centres, weights=w)(grid)


def _save(fig: Any, out: Path, name: str) -> list[Path]:
    paths = []
    for ext in ("png", "pdf"):
        p = out / f"{name}.{ext}"
        with atomic_path(p) as tmp:
            fig.savefig(tmp, format=ext, dpi=150, bbox_inches="tight")
        paths.append(p)
    return paths


def _kn(x: np.ndarray) -> np.ndarray:
    return units.to_unit(np.asarray(x, np.float64), "kN")


def _kmh(x: np.ndarray) -> np.ndarray:
    return units.to_unit(np.asarray(x, np.float64), "km/h")


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: Captions of the figures (the HTML report shows them under each figure).
FIGURE_CAPTIONS: dict[str, str] = {
    "fig8_modes": "Modal operating mode of each cell of the 60 x 60 force-speed grid (a) and the share of that "
    "cell's samples in its modal mode (b) (cf. seed Fig. 8).",
    "fig9_frequency": "Frequency of the traction working points on the 100 x 100 force-speed grid, with the KDEs of "
    "ground speed (top) and drawbar force (right) (cf. seed Fig. 9).",
    "fig10_sfc": "Mean vehicle SFC (Eq. 15) per cell, with the ideal and the model's maximum-power traction curves "
    "(cf. seed Fig. 10).",
    "force_lost": "Drawbar force lost at maximum power between the ideal and the model's traction curve, by 3 km/h "
    "speed band (seed section 3.2).",
    "sfc_distributions": "Distributions of engine SFC (fuel per unit of the power entering the transmission) and "
    "vehicle SFC (Eq. 15) over the valid samples, with the 1st and 99th percentiles.",
}


def fig8_modes(g: dict[str, Any]) -> Any:
    """Fig. 8 from one group of ``maps.h5``: (a) modal mode per cell, (b) its share."""
    plt = _pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap

    mc = g["mode_counts"].astype(np.float64)
    mfe, mse = _kn(g["mode_force_edges"]), _kmh(g["mode_speed_edges"])
    tot = mc.sum(axis=2)
    modal = np.where(tot > 0, mc.argmax(axis=2), np.nan)
    share = np.where(tot > 0, 100 * mc.max(axis=2) / np.maximum(tot, 1), np.nan)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    cmap = ListedColormap([_MODE_COLOURS[m] for m in MODE_NAMES])
    im = axes[0].pcolormesh(
        mse, mfe, modal, cmap=cmap, norm=BoundaryNorm(np.arange(len(MODE_NAMES) + 1) - 0.5, len(MODE_NAMES))
    )
    cb = fig.colorbar(im, ax=axes[0], ticks=range(len(MODE_NAMES)))
    cb.ax.set_yticklabels(MODE_NAMES)
    axes[0].set_title("(a) modal operating mode")
    im = axes[1].pcolormesh(mse, mfe, share, cmap="viridis", vmin=0, vmax=100)
    fig.colorbar(im, ax=axes[1], label="share in the modal mode, %")
    axes[1].set_title("(b) share of the modal mode")
    for ax in axes:
        ax.set_xlabel("ground speed V_grd, km/h")
        ax.set_ylabel("drawbar force F_d, kN")
    return fig


def fig9_frequency(
    counts: np.ndarray,
    force_edges: np.ndarray,
    speed_edges: np.ndarray,
    title: str = "frequency of the traction working points",
) -> Any:
    """Fig. 9: the force-speed frequency map (counts on SI edges) with KDE marginals."""
    plt = _pyplot()
    from matplotlib.colors import LogNorm

    counts = np.asarray(counts, np.float64)
    fe, se = _kn(force_edges), _kmh(speed_edges)
    fig = plt.figure(figsize=(8, 7))
    gs = fig.add_gridspec(2, 2, width_ratios=(4, 1), height_ratios=(1, 4), hspace=0.05, wspace=0.05)
    ax = fig.add_subplot(gs[1, 0])
    ax_top = fig.add_subplot(gs[0, 0], sharex=ax)
    ax_right = fig.add_subplot(gs[1, 1], sharey=ax)
    masked = np.ma.masked_where(counts <= 0, counts)
    if counts.max(initial=0) > 0:
        im = ax.pcolormesh(se, fe, masked, cmap="magma_r", norm=LogNorm(vmin=1, vmax=counts.max()))
        fig.colorbar(im, ax=ax_right, label="samples per cell")
    else:
        ax.text(0.5, 0.5, "no valid sample in the map", transform=ax.transAxes, ha="center", va="center")
    ax.set_xlim(se[0], se[-1])
    ax.set_ylim(fe[0], fe[-1])
    ax.set_xlabel("ground speed V_grd, km/h")
    ax.set_ylabel("drawbar force F_d, kN")
    sc, fc = 0.5 * (se[1:] + se[:-1]), 0.5 * (fe[1:] + fe[:-1])
    sg, fg = np.linspace(se[0], se[-1], 300), np.linspace(fe[0], fe[-1], 300)
    ax_top.plot(sg, weighted_kde(sc, counts.sum(axis=0), sg), color="k")
    ax_top.set_ylabel("KDE V_grd")
    ax_right.plot(weighted_kde(fc, counts.sum(axis=1), fg), fg, color="k")
    ax_right.set_xlabel("KDE F_d")
    ax_top.tick_params(labelbottom=False)
    ax_right.tick_params(labelleft=False)
    ax_top.set_title(title)
    return fig


def fig10_sfc(
    sfc_mean_gkwh: np.ndarray,
    force_edges: np.ndarray,
    speed_edges: np.ndarray,
    curves: dict[str, np.ndarray] | None = None,
) -> Any:
    """Fig. 10: the mean vehicle SFC map (g/kWh; NaN where empty) with the maximum-power traction curves."""
    plt = _pyplot()

    fe, se = _kn(force_edges), _kmh(speed_edges)
    fig, ax = plt.subplots(figsize=(8, 5.5), constrained_layout=True)
    sfc = np.asarray(sfc_mean_gkwh, np.float64)
    finite = sfc[np.isfinite(sfc)]
    if finite.size:
        vmax = float(np.percentile(finite, 98))
        im = ax.pcolormesh(se, fe, np.ma.masked_invalid(sfc), cmap="turbo", vmax=vmax)
        fig.colorbar(im, ax=ax, label="mean vehicle SFC, g/kWh")
    else:
        ax.text(0.5, 0.5, "no valid SFC sample in the map", transform=ax.transAxes, ha="center", va="center")
    if curves is not None:
        V = _kmh(curves["V"])
        ax.plot(V, _kn(curves["F_ideal"]), "k--", label="ideal (100 % efficient), max power")
        ax.plot(V, _kn(curves["F_model"]), "k-", label="model, max power")
        ax.legend(loc="upper right")
    ax.set_xlim(se[0], se[-1])
    ax.set_ylim(fe[0], fe[-1])
    ax.set_xlabel("ground speed V_grd, km/h")
    ax.set_ylabel("drawbar force F_d, kN")
    ax.set_title("mean vehicle SFC (Eq. 15)")
    return fig


def force_lost(curves: dict[str, np.ndarray], speed_edges: np.ndarray) -> Any:
    """Drawbar force lost between the ideal and the model's maximum-power traction curves, by 3 km/h band."""
    plt = _pyplot()

    se = _kmh(speed_edges)
    V = _kmh(curves["V"])
    lost = _kn(curves["F_ideal"] - curves["F_model"])
    bands = np.arange(0.0, float(se[-1]) + 3.0, 3.0)
    idx = np.digitize(V, bands) - 1
    mean_lost = np.array(
        [np.nanmean(lost[idx == b]) if np.isfinite(lost[idx == b]).any() else np.nan for b in range(bands.size - 1)]
    )
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    ax.bar(bands[:-1], np.nan_to_num(mean_lost), width=2.7, align="edge", color="#b2182b")
    ax.set_xlabel("ground speed band, km/h")
    ax.set_ylabel("drawbar force lost, kN (ideal - model)")
    ax.set_title("drawbar force lost at maximum power by speed band")
    return fig


def sfc_distributions(
    engine_hist: np.ndarray,
    vehicle_hist: np.ndarray,
    edges_gkwh: np.ndarray,
    ranges_gkwh: dict[str, tuple[float, float]] | None = None,
) -> Any:
    """Histograms of engine and vehicle SFC (counts on ``edges_gkwh``), each with its 1st-99th percentile range."""
    plt = _pyplot()

    edges = np.asarray(edges_gkwh, np.float64)
    width = np.diff(edges)
    fig, ax = plt.subplots(figsize=(8, 3.8), constrained_layout=True)
    shown = False
    for i, (label, hist) in enumerate((("engine", engine_hist), ("vehicle (drawbar)", vehicle_hist))):
        h = np.asarray(hist, np.float64)
        if h.sum() <= 0:
            continue
        shown = True
        ax.bar(edges[:-1], h / h.sum() / width, width=width, align="edge", alpha=0.5, color=f"C{i}", label=label)
        key = "engine" if i == 0 else "vehicle"
        if ranges_gkwh and key in ranges_gkwh and np.all(np.isfinite(ranges_gkwh[key])):
            for v in ranges_gkwh[key]:
                ax.axvline(v, color=f"C{i}", ls="--", lw=1)
    if not shown:
        ax.text(0.5, 0.5, "no valid SFC sample", transform=ax.transAxes, ha="center", va="center")
    else:
        ax.legend()
        nz = np.flatnonzero((np.asarray(engine_hist) + np.asarray(vehicle_hist)) > 0)
        ax.set_xlim(edges[max(nz[0] - 2, 0)], edges[min(nz[-1] + 3, edges.size - 1)])
    ax.set_xlabel("specific fuel consumption, g/kWh")
    ax.set_ylabel("density, 1/(g/kWh)")
    ax.set_title("engine and vehicle SFC (dashed: 1st and 99th percentiles)")
    return fig


def traction_curves_of(data: dict[str, dict[str, Any]], group: str) -> dict[str, np.ndarray] | None:
    """The traction curves of ``group``, or of the first machine that has them (the fleet has none of its own)."""
    curves = data[group].get("traction_curves")
    if curves is None:
        curves = next(
            (d["traction_curves"] for k, d in data.items() if k.startswith("machine/") and "traction_curves" in d), None
        )
    return curves


def fleet_figure_objects(data: dict[str, dict[str, Any]], group: str = "fleet") -> dict[str, Any]:
    """The figures of one group of :func:`jaxcvt.analysis.maps.read_maps_h5` data (the caller closes them)."""
    g = data[group]
    curves = traction_curves_of(data, group)
    figs: dict[str, Any] = {
        "fig8_modes": fig8_modes(g),
        "fig9_frequency": fig9_frequency(g["force_speed_counts"], g["force_edges"], g["speed_edges"]),
        "fig10_sfc": fig10_sfc(g["sfc_mean"], g["force_edges"], g["speed_edges"], curves),
    }
    if curves is not None:
        figs["force_lost"] = force_lost(curves, g["speed_edges"])
    ranges = {
        "engine": sfc_range(g["sfc_engine_hist"], g["sfc_hist_edges"]),
        "vehicle": sfc_range(g["sfc_vehicle_hist"], g["sfc_hist_edges"]),
    }
    figs["sfc_distributions"] = sfc_distributions(
        g["sfc_engine_hist"], g["sfc_vehicle_hist"], g["sfc_hist_edges"], ranges
    )
    return figs


def fleet_figures(maps_path: str | Path, out_dir: str | Path, group: str = "fleet") -> list[Path]:
    """Write the figures of one group of ``maps.h5`` (``fleet`` or ``machine/<id>``); returns the paths."""
    plt = _pyplot()
    figs = fleet_figure_objects(read_maps_h5(maps_path), group)
    out = Path(out_dir)
    paths: list[Path] = []
    try:
        for name, fig in figs.items():
            paths += _save(fig, out, name)
    finally:
        for fig in figs.values():
            plt.close(fig)
    return paths
