"""Wheel-soil relations of the simulator: slip from net traction, and the 'true' traction efficiency.

* Field (4WD): slip from Brixius' net traction ratio (ASABE D497, docs/estimate.md#traction-efficiency),
  ``NT(s) = GT(s) - MRR(s)`` with ``GT = 0.88 (1 - e^{-0.1 Bn})(1 - e^{-7.5 s}) + 0.04`` and
  ``MRR = 1/Bn + 0.04 + 0.5 s / sqrt(Bn)``, inverted for ``s`` by bisection on its rising branch.
  ``NT`` peaks (about 0.74 at Bn = 30, s = 0.56): a demand above the peak cannot be pulled and is
  reported, never silently met.
* Road (2WD): a linear slip stiffness, ``s = NT / k_slip_road`` (the seed: road slip below 0.02).
* The traction efficiency that turns axle power into drawbar power (Eq. 5) is the estimator's own
  Eq. (6) (``soil = "eq6"``, default) or Brixius' ``TE`` (``soil = "brixius"``), both taken from
  :mod:`jaxcvt.estimate` so that simulator and estimator share one definition.
* The mobility number ``Bn`` is the parameter file's (``[traction] Bn``) unless a mission gives its own
  per sample (the drawbar-test lane and the ploughed field of docs/sim.md, "Soil").

Numpy in and out: these run once per mission, before the solver.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Bool, Float

from jaxcvt.config import Params
from jaxcvt.estimate import brixius_traction_efficiency, traction_efficiency

__all__ = ["brixius_net_traction", "eta_te", "net_traction_peak", "net_traction_peaks", "slip_from_force"]

_S_HI = 0.95  # bisection bracket; the rising branch ends well before (about 0.56 at Bn = 30)


def brixius_net_traction(slip: Float[np.ndarray, "*n"], Bn: float | Float[np.ndarray, "*n"]) -> Float[np.ndarray, "*n"]:
    """Brixius net traction ratio ``NT = GT - MRR`` (ASABE D497) at ``slip``."""
    GT = 0.88 * (1.0 - np.exp(-0.1 * Bn)) * (1.0 - np.exp(-7.5 * slip)) + 0.04
    MRR = 1.0 / Bn + 0.04 + 0.5 * slip / np.sqrt(Bn)
    return GT - MRR


def net_traction_peak(Bn: float) -> tuple[float, float]:
    """(slip, NT) where Brixius' net traction ratio peaks: ``dNT/ds = 0``."""
    s_peak, nt_peak = net_traction_peaks(np.asarray(float(Bn)))
    return float(s_peak), float(nt_peak)


def net_traction_peaks(Bn: Float[np.ndarray, "*n"]) -> tuple[Float[np.ndarray, "*n"], Float[np.ndarray, "*n"]]:
    """:func:`net_traction_peak` per element of ``Bn``: (slip, NT) arrays."""
    Bn = np.asarray(Bn, dtype=np.float64)
    a = 0.88 * (1.0 - np.exp(-0.1 * Bn))
    s_peak = np.log(7.5 * a * np.sqrt(Bn) / 0.5) / 7.5
    return s_peak, brixius_net_traction(s_peak, Bn)


def _mobility(params: Params, Bn: Float[np.ndarray, " n"] | None, n: int) -> Float[np.ndarray, " n"]:
    """The mobility number per sample: the mission's, else the parameter file's."""
    if Bn is None:
        return np.full(n, float(params.traction.Bn))
    return np.broadcast_to(np.asarray(Bn, dtype=np.float64), (n,))


def slip_from_force(
    F_d: Float[np.ndarray, " n"],
    W_driven: Float[np.ndarray, " n"],
    four_wd: Bool[np.ndarray, " n"],
    params: Params,
    Bn: Float[np.ndarray, " n"] | None = None,
) -> tuple[Float[np.ndarray, " n"], Bool[np.ndarray, " n"]]:
    """Slip for a net traction force ``F_d`` on driven-axle weight ``W_driven`` (N), mobility ``Bn`` per sample.

    Returns ``(slip, over_peak)``: ``over_peak`` marks 4WD samples whose traction ratio exceeds
    Brixius' peak (the slip is then the peak slip; the caller reduces the force and says so).
    Below ``NT(0) = -1/Bn`` (braking in the field) the slip continues linearly with the slope at 0.
    """
    tr = params.traction
    F_d = np.asarray(F_d, dtype=np.float64)
    W = np.asarray(W_driven, dtype=np.float64)
    nt = F_d / W
    bn = _mobility(params, Bn, nt.shape[0])
    s_peak, nt_peak = net_traction_peaks(bn)
    # field: bisection on the rising branch [0, s_peak]
    lo = np.zeros_like(nt)
    hi = s_peak.copy()
    target = np.minimum(nt, nt_peak)
    for _ in range(60):  # 2^-60 of the bracket: exact to float64
        mid = 0.5 * (lo + hi)
        above = brixius_net_traction(mid, bn) > target
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    s_field = 0.5 * (lo + hi)
    nt0 = -1.0 / bn
    slope0 = 7.5 * 0.88 * (1.0 - np.exp(-0.1 * bn)) - 0.5 / np.sqrt(bn)
    s_field = np.where(nt < nt0, (nt - nt0) / slope0, s_field)
    s_road = nt / tr.k_slip_road
    four_wd = np.asarray(four_wd, dtype=bool)
    slip = np.where(four_wd, s_field, s_road)
    over_peak = four_wd & (nt > nt_peak)
    return slip, over_peak


def eta_te(
    slip: Float[np.ndarray, " n"],
    four_wd: Bool[np.ndarray, " n"],
    params: Params,
    Bn: Float[np.ndarray, " n"] | None = None,
) -> Float[np.ndarray, " n"]:
    """The 'true' traction efficiency of seed Eq. (6): the soil model in 4WD, 1 in 2WD."""
    tr = params.traction
    s = np.asarray(slip, dtype=np.float64)
    if params.sim.soil == "brixius":
        bn = jnp.asarray(_mobility(params, Bn, s.shape[0]))
        te = np.asarray(brixius_traction_efficiency(s, bn), dtype=np.float64)
    else:
        te = np.asarray(traction_efficiency(s, tr.E, tr.F, tr.G, tr.H), dtype=np.float64)
    return np.where(np.asarray(four_wd, dtype=bool), te, 1.0)
