"""Figures of the hydrostatic maps and nets (seed Fig. A1 and Fig. A2), PNG and PDF, Agg backend.

Every figure says that the maps are a synthetic substitute for the manufacturer's.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display

import matplotlib.pyplot as plt
import numpy as np

from jaxcvt.hydro.maps import read_maps
from jaxcvt.hydro.snn import NET_NAMES, SNN_DIR, load_snn, snn_eval_numpy
from jaxcvt.hydro.training import net_metrics

__all__ = ["write_figures"]

_SUBSTITUTE = "synthetic loss-model map (substitute for the manufacturer's)"
_LABEL = {
    "eta_vol_u1": r"U1 volumetric $\eta_{vol,u1}$",
    "eta_mec_u1": r"U1 hydromechanical $\eta_{m,u1}$",
    "eta_vol_u2": r"U2 volumetric $\eta_{vol,u2}$",
    "eta_mec_u2": r"U2 hydromechanical $\eta_{m,u2}$",
}


def _save(fig: plt.Figure, out_dir: Path, stem: str) -> list[Path]:
    paths = []
    for ext in ("png", "pdf"):
        path = out_dir / f"{stem}.{ext}"
        tmp = out_dir / f".{stem}.tmp.{ext}"
        fig.savefig(tmp, dpi=150, bbox_inches="tight", format=ext)
        tmp.replace(path)  # atomic: a reader never sees half a figure
        paths.append(path)
    plt.close(fig)
    return paths


def write_figures(
    maps_path: str | Path, out_dir: str | Path, nets_dir: str | Path = SNN_DIR, max_points: int = 20_000
) -> list[Path]:
    """Write Fig. A1 (U1 volumetric efficiency at full displacement over normalised speed and pressure)
    and one Fig. A2 regression plot per net (estimated vs map efficiency; ``max_points`` drawn, R and
    RMSE over the whole map). Returns the files written."""
    maps = read_maps(maps_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    # Fig. A1: eta_vol_u1 at lam = 1 over (omega / omega_max, p / p_max)
    p_n = maps.u1_p / maps.u1_p.max()
    w_n = maps.u1_omega / maps.u1_omega.max()
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    cs = ax.contourf(w_n, p_n, maps.u1_eta_vol[:, -1, :], levels=20, cmap="viridis")
    lines = ax.contour(w_n, p_n, maps.u1_eta_vol[:, -1, :], levels=10, colors="k", linewidths=0.5)
    ax.clabel(lines, fmt="%.3f", fontsize=7)
    fig.colorbar(cs, ax=ax, label=r"$\eta_{vol,u1}$ [-]")
    ax.set_xlabel(r"normalised U1 speed $\omega_{u1}/\omega_{u1,max}$ [-]")
    ax.set_ylabel(r"normalised pressure $p/p_{max}$ [-]")
    ax.set_title(f"U1 volumetric efficiency at full displacement ($\\lambda$ = 1)\n{_SUBSTITUTE}", fontsize=9)
    written += _save(fig, out, "fig_a1_eta_vol_u1")

    # Fig. A2 for each net
    rng = np.random.default_rng(0)
    for name in NET_NAMES:
        net = load_snn(Path(nets_dir) / f"{name}.npz")
        m = net_metrics(net, maps, name)
        x = maps.inputs(name)
        y = maps.target(name)
        idx = rng.choice(y.size, min(max_points, y.size), replace=False)
        y_hat = snn_eval_numpy(net, x[idx])
        fig, ax = plt.subplots(figsize=(5.2, 5.0))
        ax.plot(y[idx], y_hat, ".", ms=1.5, alpha=0.4, label=f"{idx.size} of {y.size} map points")
        lo, hi = float(y.min()), float(y.max())
        ax.plot([lo, hi], [lo, hi], "k-", lw=0.8, label="bisector")
        ax.set_xlabel(r"$\eta_{real}$ (map) [-]")
        ax.set_ylabel(r"$\eta_{est}$ (net) [-]")
        ax.set_title(
            f"{_LABEL[name]}, {m['architecture']} net: R = {m['R_all']:.5f}, RMSE = {m['rmse_all_pp']:.3f} pp\n"
            f"(whole map; map std {m['map_std_pp']:.2f} pp) - {_SUBSTITUTE}",
            fontsize=8,
        )
        ax.legend(loc="upper left", fontsize=7)
        ax.set_aspect("equal")
        written += _save(fig, out, f"fig_a2_{name}")
    return written
