"""The inverse (estimation) table: pinion torque and efficiency over (T_ice, omega_ice, omega_pin).

The forward tables give ``omega_pin(T_ice, omega_ice, lam)`` per stage; estimation knows the
pinion speed (from the wheel speed) and needs lam, the stage and the pinion torque. Inside one
stage ``omega_pin`` is strictly monotone along the stage's sweep wherever no limit acted
(docs/model.md#physical-checks, check 3), so each (T_ice, omega_ice, stage) curve is inverted by linear
interpolation onto a uniform pinion-speed axis. Rules (``docs/tables.md``):

* a node is covered by a stage when it lies inside the range the stage's curve spans
  (inclusive); the bracketing forward points give lam, T_pin, eta_total and p by linear
  interpolation in omega_pin, ``converged`` is the AND and ``limits`` the OR of their flags
  (only the exact node's flags where the node falls on a grid point);
* where a curve is not monotone its running maximum is inverted: the first lam along the sweep
  that reaches a speed is kept. Between unlimited points that happens only in light overrun near
  geared neutral (docs/model.md, "Light overrun"): :func:`fold_mask` finds those folds when the
  forward tables are built, their points carry bit 512 (NOT_MONOTONE), and so does every node
  they bracket;
* where two or more stages cover a node (near a shift, with losses), the lowest stage is kept
  and bit 64 (STAGE_OVERLAP) is set;
* nodes no stage reaches are NaN, stage 0, converged false, limits 0.

Everything is vectorised with NumPy over a block of rows: the curves of all rows are made one
ascending sequence by offsetting each row, so one ``searchsorted`` brackets every node.
:func:`invert_stage` and :func:`combine_stages` state the rules stage by stage on every node;
the build uses :func:`invert_block`, the same result bit for bit (tested on a full table) at a
fraction of the work: one ``searchsorted`` per curve point rather than per node, and the
interpolation only at the nodes the winning stage covers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from jaxtyping import Float

from jaxcvt.transmission.flags import LIMIT_BITS, NOT_MONOTONE, STAGE_OVERLAP

__all__ = ["NOT_MONOTONE", "STAGE_OVERLAP", "combine_stages", "fold_bits", "fold_mask", "invert_block", "invert_stage"]


def fold_mask(omega_pin: Float[np.ndarray, "... nS"], free: np.ndarray) -> np.ndarray:
    """The points of the non-monotone folds of each curve, given in sweep order along the last axis.

    Only ``free`` points (converged, no limit acted) take part; limited points are where the limit
    branches legitimately bend the curve and are flagged by their own bits. A free point is in a fold
    unless its pinion speed is above every earlier free point's and below every later one's, i.e.
    unless it is the only free point of its curve at that speed: for a curve that dips, that is every
    point from the first one the dip falls back below to the point where the curve climbs past its
    earlier peak. On a curve without a dip no point is in a fold; removing the fold points leaves
    every pair of neighbouring free points strictly increasing (check 3).
    """
    w = np.where(free, np.asarray(omega_pin, dtype=np.float64), np.nan)
    before = np.maximum.accumulate(np.where(free, w, -np.inf), axis=-1)
    before = np.concatenate([np.full((*w.shape[:-1], 1), -np.inf), before[..., :-1]], axis=-1)
    after = np.minimum.accumulate(np.where(free, w, np.inf)[..., ::-1], axis=-1)[..., ::-1]
    after = np.concatenate([after[..., 1:], np.full((*w.shape[:-1], 1), np.inf)], axis=-1)
    with np.errstate(invalid="ignore"):
        return free & ~((w > before) & (w < after))


def fold_bits(fields: Mapping[str, np.ndarray], descending: bool) -> np.ndarray:
    """``limits`` of a solved block (rows, nW, nL on the ascending lam axis) with bit 512 on its folds."""
    lim = np.asarray(fields["limits"], dtype=np.int32)
    free = ((lim & LIMIT_BITS) == 0) & np.asarray(fields["converged"], dtype=bool)
    w = np.asarray(fields["omega_pin"])
    fold = fold_mask(w[..., ::-1], free[..., ::-1])[..., ::-1] if descending else fold_mask(w, free)
    return np.where(fold, lim | NOT_MONOTONE, lim).astype(np.int32)


_FLOAT_FIELDS = ("T_pin", "eta_total", "p")


def invert_stage(
    omega_pin: Float[np.ndarray, "... nS"],
    fields: Mapping[str, np.ndarray],
    lam_sweep: Float[np.ndarray, " nS"],
    targets: Float[np.ndarray, " nP"],
) -> dict[str, np.ndarray]:
    """Invert one stage's curves, given in sweep order along the last axis.

    ``fields`` holds ``T_pin``, ``eta_total``, ``p``, ``converged``, ``limits`` shaped like
    ``omega_pin``. Returns ``lam``, the float fields, ``converged``, ``limits`` and ``covered``,
    each shaped ``(..., nP)``; uncovered nodes are NaN / false / 0.
    """
    lead = omega_pin.shape[:-1]
    nS = omega_pin.shape[-1]
    nP = targets.size
    w = np.asarray(omega_pin, dtype=np.float64).reshape(-1, nS)
    n_rows = w.shape[0]
    # A NaN point never brackets a node: -inf keeps the running maximum unchanged.
    env = np.maximum.accumulate(np.where(np.isfinite(w), w, -np.inf), axis=1)
    finite_env = np.where(np.isfinite(env), env, np.nan)
    hi = env[:, -1]
    # the running maximum's first finite value is the curve's lowest reachable speed
    lo = np.where(np.isfinite(hi), np.nanmin(np.where(np.isfinite(env), env, np.inf), axis=1), np.inf)
    any_finite = bool(np.isfinite(finite_env).any())
    base = float(np.nanmin(finite_env)) if any_finite else 0.0
    span = float(np.nanmax(finite_env)) - base if any_finite else 0.0
    # Row r occupies (r - 1/2, r + 1/2) * offset: no query of one row can land in another.
    offset = 2.0 * (span + float(np.abs(targets).max(initial=0.0)) + abs(base)) + 2.0
    row_off = np.arange(n_rows, dtype=np.float64)[:, None] * offset
    # -inf (leading NaN points) sorts first in its row: map it below the row's range.
    shifted = np.where(np.isfinite(env), env - base, -0.5 * offset) + row_off
    flat = shifted.ravel()
    q = (targets[None, :] - base) + row_off  # (rows, nP)
    j_glob = np.searchsorted(flat, q.ravel(), side="right").reshape(n_rows, nP) - 1
    j = j_glob - np.arange(n_rows)[:, None] * nS
    covered = (targets[None, :] >= lo[:, None]) & (targets[None, :] <= hi[:, None]) & np.isfinite(hi)[:, None]
    # The node equal to the curve's last value brackets the last segment with frac = 1.
    j = np.clip(j, 0, nS - 2)
    rows = np.arange(n_rows)[:, None]
    e0 = env[rows, j]
    e1 = env[rows, j + 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(e1 > e0, (targets[None, :] - e0) / (e1 - e0), 0.0)
    frac = np.clip(frac, 0.0, 1.0)
    out: dict[str, np.ndarray] = {}
    lam0 = lam_sweep[j]
    lam1 = lam_sweep[j + 1]
    out["lam"] = np.where(covered, lam0 + frac * (lam1 - lam0), np.nan)
    for name in _FLOAT_FIELDS:
        v = np.asarray(fields[name], dtype=np.float64).reshape(-1, nS)
        v0 = v[rows, j]
        v1 = v[rows, j + 1]
        out[name] = np.where(covered, v0 + frac * (v1 - v0), np.nan)
    conv = np.asarray(fields["converged"], dtype=bool).reshape(-1, nS)
    lim = np.asarray(fields["limits"], dtype=np.int32).reshape(-1, nS)
    at0 = frac == 0.0
    at1 = frac == 1.0
    c0, c1 = conv[rows, j], conv[rows, j + 1]
    l0, l1 = lim[rows, j], lim[rows, j + 1]
    c = np.where(at0, c0, np.where(at1, c1, c0 & c1))
    lm = np.where(at0, l0, np.where(at1, l1, l0 | l1))
    out["converged"] = covered & c
    out["limits"] = np.where(covered, lm, 0).astype(np.int32)
    out["covered"] = covered
    return {k: v.reshape(*lead, nP) for k, v in out.items()}


def combine_stages(per_stage: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Merge the stages' inversions: the lowest covering stage wins, bit 64 where another also covers.

    Returns the INVERSE_FIELDS arrays (``stage`` 1-based, 0 where no stage covers).
    """
    first = per_stage[0]
    shape = first["covered"].shape
    stage = np.zeros(shape, dtype=np.uint8)
    n_cover = np.zeros(shape, dtype=np.int32)
    out = {name: np.full(shape, np.nan) for name in ("T_pin", "lam", "eta_total", "p")}
    converged = np.zeros(shape, dtype=bool)
    limits = np.zeros(shape, dtype=np.int32)
    for k, res in enumerate(per_stage, start=1):
        cov = res["covered"]
        take = cov & (stage == 0)
        stage[take] = k
        for name in out:
            out[name][take] = res[name][take]
        converged[take] = res["converged"][take]
        limits[take] = res["limits"][take]
        n_cover += cov
    limits = np.where(n_cover > 1, limits | STAGE_OVERLAP, limits).astype(np.int32)
    return {**out, "stage": stage, "converged": converged, "limits": limits}


def _brackets(
    omega_pin: Float[np.ndarray, "rows nS"], targets: Float[np.ndarray, " nP"]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The running maximum, the bracket index ``j`` (rows, nP) and ``covered`` of :func:`invert_stage`.

    ``j`` comes out of the same offset comparisons as there, bit for bit, but the search runs the
    other way: each curve point finds how many nodes of its row lie strictly below it (the row's
    nodes are sorted), and a node's bracket is the count of its row's points at or below it, a
    cumulative histogram of those positions.
    """
    n_rows, nS = omega_pin.shape
    nP = targets.size
    w = np.asarray(omega_pin, dtype=np.float64)
    env = np.maximum.accumulate(np.where(np.isfinite(w), w, -np.inf), axis=1)
    finite = np.isfinite(env)
    hi = env[:, -1]
    lo = np.where(np.isfinite(hi), np.min(np.where(finite, env, np.inf), axis=1), np.inf)
    any_finite = bool(finite.any())
    base = float(np.min(env, where=finite, initial=np.inf)) if any_finite else 0.0
    span = float(np.max(env, where=finite, initial=-np.inf)) - base if any_finite else 0.0
    offset = 2.0 * (span + float(np.abs(targets).max(initial=0.0)) + abs(base)) + 2.0
    row_off = np.arange(n_rows, dtype=np.float64)[:, None] * offset
    shifted = np.where(finite, env - base, -0.5 * offset) + row_off
    q = (targets[None, :] - base) + row_off
    below = np.searchsorted(q.ravel(), shifted.ravel(), side="left").reshape(n_rows, nS)
    below -= np.arange(n_rows)[:, None] * nP  # nodes of the row strictly below the point: 0..nP
    hist = np.bincount((below + np.arange(n_rows)[:, None] * (nP + 1)).ravel(), minlength=n_rows * (nP + 1))
    j = np.cumsum(hist.reshape(n_rows, nP + 1)[:, :nP], axis=1) - 1
    j = np.clip(j, 0, nS - 2)
    covered = (targets[None, :] >= lo[:, None]) & (targets[None, :] <= hi[:, None]) & np.isfinite(hi)[:, None]
    return env, j, covered


def invert_block(
    stages: Sequence[tuple[Float[np.ndarray, "... nS"], Mapping[str, np.ndarray], Float[np.ndarray, " nS"]]],
    targets: Float[np.ndarray, " nP"],
) -> dict[str, np.ndarray]:
    """``combine_stages([invert_stage(*s, targets) for s in stages])``, bit for bit, with less work.

    Each stage is ``(omega_pin, fields, lam_sweep)`` in sweep order along the last axis, as for
    :func:`invert_stage`. Every stage's coverage is found on every node (bit 64 needs it), but the
    interpolation runs only where a stage is the lowest one covering the node.
    """
    lead = stages[0][0].shape[:-1]
    nP = targets.size
    n_nodes = int(np.prod(lead, dtype=np.int64)) * nP
    stage = np.zeros(n_nodes, dtype=np.uint8)
    n_cover = np.zeros(n_nodes, dtype=np.int32)
    out = {name: np.full(n_nodes, np.nan) for name in ("T_pin", "lam", "eta_total", "p")}
    converged = np.zeros(n_nodes, dtype=bool)
    limits = np.zeros(n_nodes, dtype=np.int32)
    for k, (omega_pin, fields, lam_sweep) in enumerate(stages, start=1):
        nS = omega_pin.shape[-1]
        env, j, covered = _brackets(np.reshape(omega_pin, (-1, nS)), targets)
        cov = covered.ravel()
        n_cover += cov
        sel = np.flatnonzero(cov & (stage == 0))
        stage[sel] = k
        rows, node = np.divmod(sel, nP)
        j0 = j.ravel()[sel]
        j1 = j0 + 1
        t = targets[node]
        e0, e1 = env[rows, j0], env[rows, j1]
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(e1 > e0, (t - e0) / (e1 - e0), 0.0)
        frac = np.clip(frac, 0.0, 1.0)
        lam0, lam1 = lam_sweep[j0], lam_sweep[j1]
        out["lam"][sel] = lam0 + frac * (lam1 - lam0)
        for name in _FLOAT_FIELDS:
            v = np.reshape(fields[name], (-1, nS))
            v0 = v[rows, j0].astype(np.float64)
            v1 = v[rows, j1].astype(np.float64)
            out[name][sel] = v0 + frac * (v1 - v0)
        conv = np.reshape(fields["converged"], (-1, nS))
        lim = np.reshape(fields["limits"], (-1, nS))
        at0, at1 = frac == 0.0, frac == 1.0
        c0, c1 = conv[rows, j0].astype(bool), conv[rows, j1].astype(bool)
        l0, l1 = lim[rows, j0].astype(np.int32), lim[rows, j1].astype(np.int32)
        converged[sel] = np.where(at0, c0, np.where(at1, c1, c0 & c1))
        limits[sel] = np.where(at0, l0, np.where(at1, l1, l0 | l1))
    limits = np.where(n_cover > 1, limits | STAGE_OVERLAP, limits).astype(np.int32)
    shape = (*lead, nP)
    res = {name: v.reshape(shape) for name, v in out.items()}
    res.update(stage=stage.reshape(shape), converged=converged.reshape(shape), limits=limits.reshape(shape))
    return res
