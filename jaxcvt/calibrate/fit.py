"""Fitting the free calibration parameters to logs with a measured force (docs/calibrate.md#jaxcvt-calibrate).

1. Each log is decoded, preprocessed and estimated as ``jaxcvt validate`` does (:func:`jaxcvt.pipeline.
   drawbar_from_log`); its measured force is Eq. (8) of the wheel force transducers on the estimate's
   clock, low-passed like the estimate (1 Hz zero-phase Butterworth, as :func:`jaxcvt.analysis.report.validate`).
2. The samples valid in both are decimated to 2 Hz (the 1 Hz filter leaves about that many independent
   values); the inverse table gives each its start lam and stage.
3. ``scipy.optimize.least_squares(method="trf", loss="soft_l1")`` on ``F_model(x) - F_meas`` with the
   bounds of :mod:`jaxcvt.calibrate.space` and the exact Jacobian of :func:`jaxcvt.calibrate.diff.jacobian`.
4. Standard errors: the Gauss-Newton covariance ``s^2 (J^T J)^-1`` at the fit, scaled by ``n / n_eff``
   where ``n_eff`` is the effective sample size of the residuals' autocorrelation; correlations above
   :data:`CORRELATION_WARN` are reported as not separately identifiable.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float
from scipy.optimize import least_squares

from jaxcvt.analysis.report import read_wft_csv
from jaxcvt.analysis.validation import measured_drawbar_force
from jaxcvt.config import Params
from jaxcvt.errors import JaxcvtError
from jaxcvt.prep import lowpass_zero_phase
from jaxcvt.prep.channels import Flag
from jaxcvt.transmission.flags import FLAG_LOW_SPEED, FLAG_NOT_FINITE, FLAG_SLIP_OUT_OF_DOMAIN

from .diff import BAD_BITS, NEAR_LIMIT, NO_ROOT, CalSample, CalSetup, jacobian, make_setup
from .space import FreeSpace, free_space

__all__ = [
    "CORRELATION_WARN",
    "DECIMATE_HZ",
    "CalibrationError",
    "FitResult",
    "Session",
    "effective_sample_size",
    "errors_at",
    "fit",
    "load_session",
]

#: Rate of the samples the fit uses (docs/calibrate.md#robust-fitting).
DECIMATE_HZ = 2.0
#: Pairs correlated above this are "not separately identifiable from these data".
CORRELATION_WARN = 0.95
#: Batch length of the batch-means effective sample size: 30 s at 2 Hz.
BLOCK = 60
#: soft_l1 scale: near the measurement noise of wheel force transducers (docs/calibrate.md#robust-fitting).
F_SCALE_N = 1000.0
#: Samples per device call of the Jacobian (bounded memory); a fit with more samples pads its last chunk to
#: this size, so it compiles the Jacobian once (the compile is most of a fit's time).
CHUNK = 1024
#: Bits that leave a sample out of the fit: the solution's masking bits at lam* (judged again at every
#: evaluation), no root, near a limit, and the estimate's own (low speed, slip outside Eq. 6, not finite).
_UNUSABLE = BAD_BITS | NO_ROOT | NEAR_LIMIT | FLAG_LOW_SPEED | FLAG_SLIP_OUT_OF_DOMAIN | FLAG_NOT_FINITE


class CalibrationError(JaxcvtError):
    """A calibration that cannot be done from these inputs (the message says why and what to do)."""


@dataclass
class Session:
    """One log with its measured force at the fit's 2 Hz samples."""

    log: str
    measured: str
    time: Float[np.ndarray, " n"]
    F_meas: Float[np.ndarray, " n"]
    V_grd: Float[np.ndarray, " n"]
    columns: dict[str, np.ndarray]  # the CalSample fields, float64 / bool / int32
    dropped: dict[str, int] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.time.size)


def _inverse_start(
    table_path: str | Path, params: Params, T_ice: np.ndarray, omega_ice: np.ndarray, omega_pin: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The inverse table's lam and 0-based stage at the nearest grid node (-1 where it has none)."""
    from jaxcvt.tables.store import open_tables

    with open_tables(table_path, params) as t:
        g = t.h5["inverse"]
        axis_pin = np.asarray(g["omega_pin"][...], dtype=np.float64)
        lam = np.asarray(g["lam"][...], dtype=np.float64)
        stage = np.asarray(g["stage"][...], dtype=np.int64)
        ax = (t.T_ice, t.omega_ice, axis_pin)
    idx = []
    for a, x in zip(ax, (T_ice, omega_ice, omega_pin), strict=True):
        step = (a[-1] - a[0]) / (a.size - 1)
        idx.append(np.clip(np.rint((x - a[0]) / step), 0, a.size - 1).astype(np.int64))
    lam0 = lam[idx[0], idx[1], idx[2]]
    st = stage[idx[0], idx[1], idx[2]] - 1
    st = np.where(np.isfinite(lam0), st, -1)
    return np.where(st >= 0, lam0, 0.0), st


def load_session(
    log: str | Path,
    measured: str | Path,
    params: Params,
    table_path: str | Path,
    *,
    estimate_kwargs: dict[str, Any] | None = None,
) -> Session:
    """Decode, preprocess and estimate ``log`` as ``jaxcvt validate`` does; its 2 Hz fit samples."""
    from jaxcvt.pipeline import drawbar_from_log, estimation_table

    wft = read_wft_csv(measured)
    table = estimation_table(table_path, params)
    result = drawbar_from_log(log, params, table, **(estimate_kwargs or {}))
    df = result.samples
    if df is None:  # only a streamed run has no frame; drawbar_from_log always returns one
        raise CalibrationError(f"{log}: the estimate returned no samples")
    t = df["time"].to_numpy(np.float64)
    tw = wft["time"].to_numpy(np.float64)
    if t.size < 2 or tw[-1] < t[0] or tw[0] > t[-1]:
        span = f"{t[0]:.1f}-{t[-1]:.1f} s" if t.size else "no samples"
        raise CalibrationError(
            f"{measured}: its clock ({tw[0]:.1f}-{tw[-1]:.1f} s) does not overlap the log {log} ({span}); "
            "give the measured file that was recorded with this log (the n-th --measured belongs to the n-th log)"
        )
    fs = 1.0 / float(np.median(np.diff(t)))
    four_wd = np.asarray(np.interp(tw, t, df["four_wd"].to_numpy(dtype=float)) > 0.5)
    wheel = {c: wft[c].to_numpy(np.float64) for c in ("F_x_FL", "F_x_FR", "F_x_RL", "F_x_RR")}
    F_raw = measured_drawbar_force(wheel["F_x_FL"], wheel["F_x_FR"], wheel["F_x_RL"], wheel["F_x_RR"], four_wd)
    F_meas = lowpass_zero_phase(np.interp(t, tw, F_raw, left=np.nan, right=np.nan), fs, 1.0)
    ok = df["valid"].to_numpy(bool) & np.isfinite(F_meas)
    # 2 Hz: the first usable sample of every half second
    slot = np.floor(t * DECIMATE_HZ).astype(np.int64)
    first = np.zeros(t.size, bool)
    idx_ok = np.flatnonzero(ok)
    if idx_ok.size:
        _, first_pos = np.unique(slot[idx_ok], return_index=True)
        first[idx_ok[first_pos]] = True
    sel = np.flatnonzero(first)
    pick = lambda name: df[name].to_numpy(np.float64)[sel]  # noqa: E731
    T_ice, omega_ice, omega_pin = pick("T_ice"), pick("omega_ice"), pick("omega_pin")
    lam0, stage = _inverse_start(table_path, params, T_ice, omega_ice, omega_pin)
    keep = stage >= 0
    prep_flags = df["prep_flags"].to_numpy().astype(np.int64)[sel]
    cols = {
        "T_ice": T_ice,
        "omega_ice": omega_ice,
        "omega_pin": omega_pin,
        "V_th": pick("V_th"),
        "V_grd": pick("V_grd"),
        "four_wd": df["four_wd"].to_numpy(bool)[sel],
        "pin_derived": (prep_flags & int(Flag.PIN_DERIVED)) != 0,
        "lam0": lam0,
        "stage": stage.astype(np.int32),
    }
    cols = {k: v[keep] for k, v in cols.items()}
    dropped = {"no_inverse_cell": int((~keep).sum())}
    return Session(str(log), str(measured), t[sel][keep], F_meas[sel][keep], cols["V_grd"], cols, dropped)


def effective_sample_size(residuals: Sequence[np.ndarray], max_lag: int = 200, block: int = BLOCK) -> float:
    """The effective number of independent residuals over the series (one per file, in time order).

    The smaller of two estimates: ``n / (1 + 2 sum rho_k)`` with the pooled autocorrelations summed while
    they stay positive (Geyer's initial positive sequence), and the batch-means estimate
    ``n var(r) / (block var(block means))`` over blocks of ``block`` samples, which also sees the slow,
    mission-long errors that a short-lag sum misses (a static model's error during one pull)."""
    series = [np.asarray(r, np.float64) - np.mean(r) for r in residuals if len(r) > 1]
    n = sum(len(r) for r in series)
    if n < 3:
        return float(n)
    var = sum(float(np.dot(r, r)) for r in series) / n
    if var == 0.0:
        return float(n)
    total = 0.0
    for k in range(1, min(max_lag, max(len(r) for r in series) - 1) + 1):
        num = sum(float(np.dot(r[:-k], r[k:])) for r in series if len(r) > k)
        rho = num / (n * var)
        if rho <= 0.0:
            break
        total += rho
    n_acf = n / (1.0 + 2.0 * total)
    # batch means about the pooled mean (a file's own offset is error too)
    raw = [np.asarray(r, np.float64) for r in residuals if len(r) >= block]
    mean_all = np.mean(np.concatenate(raw)) if raw else 0.0
    means = [np.mean(r[i : i + block]) - mean_all for r in raw for i in range(0, len(r) - block + 1, block)]
    if len(means) >= 5:
        var_all = float(np.var(np.concatenate(raw)))
        var_b = float(np.mean(np.square(means)))
        if var_b > 0.0:
            n_bm = n * var_all / (block * var_b)
            return float(max(1.0, min(n_acf, n_bm)))
    return float(max(1.0, n_acf))


def _stack(sessions: Sequence[Session], dtype: Any) -> CalSample:
    cat = {k: np.concatenate([s.columns[k] for s in sessions]) for k in sessions[0].columns}
    f = lambda k: jnp.asarray(cat[k], dtype)  # noqa: E731
    return CalSample(
        f("T_ice"),
        f("omega_ice"),
        f("omega_pin"),
        f("V_th"),
        f("V_grd"),
        jnp.asarray(cat["four_wd"]),
        jnp.asarray(cat["pin_derived"]),
        f("lam0"),
        jnp.asarray(cat["stage"], jnp.int32),
    )


def _padded(samples: CalSample, size: int = 0) -> tuple[CalSample, int]:
    """``samples`` padded (with its last sample) to ``size``, or to a power of two of at least 64: a handful
    of shapes, so one process compiles the Jacobian a few times, not once per session length."""
    n = int(samples.T_ice.shape[0])
    size = size or max(64, 1 << (n - 1).bit_length())
    if size == n:
        return samples, n
    return jax.tree.map(lambda v: jnp.concatenate([v, jnp.repeat(v[-1:], size - n, axis=0)]), samples), n


class _Evaluator:
    """Forces and Jacobian at a free vector ``x``, in chunks, cached (scipy asks for both at one ``x``)."""

    def __init__(self, setup: CalSetup, space: FreeSpace, samples: CalSample) -> None:
        self.setup, self.space, self.samples = setup, space, samples
        self.A = jnp.asarray(space.A, setup.prior.dtype)
        self.n = int(samples.T_ice.shape[0])
        self._key: bytes | None = None
        self._val: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.jacobian_s = 0.0
        self.calls = 0

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        key = np.asarray(x, np.float64).tobytes()
        if key != self._key or self._val is None:
            t0 = time.perf_counter()
            theta = jnp.asarray(self.space.theta(x), self.setup.prior.dtype)
            parts = []
            for a in range(0, self.n, CHUNK):
                chunk, m = _padded(
                    jax.tree.map(lambda v, a=a: v[a : a + CHUNK], self.samples), CHUNK if self.n > CHUNK else 0
                )
                parts.append(tuple(np.asarray(p)[:m] for p in jacobian(self.setup, theta, self.A, chunk)))
            F = np.concatenate([p[0] for p in parts]).astype(np.float64)
            J = np.concatenate([p[1] for p in parts]).astype(np.float64)
            bits = np.concatenate([p[2] for p in parts]).astype(np.int64)
            lam = np.concatenate([p[3] for p in parts]).astype(np.float64)
            # the next evaluation starts each sample's secant from this lam* (the parameters move little)
            good = np.isfinite(lam) & ((bits & NO_ROOT) == 0)
            lam0 = np.where(good, lam, np.asarray(self.samples.lam0))
            self.samples = self.samples._replace(lam0=jnp.asarray(lam0, self.samples.lam0.dtype))
            self.jacobian_s += time.perf_counter() - t0
            self.calls += 1
            self._key, self._val = key, (F, J, bits)
        return self._val


@dataclass
class FitResult:
    """A finished (or failed) fit and everything the report needs."""

    space: FreeSpace
    x: Float[np.ndarray, " n"]
    se: Float[np.ndarray, " n"]
    correlation: Float[np.ndarray, "n n"]
    identifiable: list[bool]
    warnings: list[str]
    converged: bool
    message: str
    iterations: int
    samples: int
    n_eff: float
    F_before: np.ndarray
    F_after: np.ndarray
    F_meas: np.ndarray
    V_grd: np.ndarray
    used: np.ndarray
    file_index: np.ndarray
    jacobian_s: float
    calibrate_s: float

    @property
    def theta(self) -> np.ndarray:
        return self.space.theta(self.x)


def _covariance(J: np.ndarray, r: np.ndarray, n_eff: float) -> np.ndarray:
    n, p = J.shape
    s2 = float(np.dot(r, r)) / max(n - p, 1)
    return s2 * np.linalg.pinv(J.T @ J) * (n / max(n_eff, 1.0))


def fit(
    sessions: Sequence[Session],
    params: Params,
    free: Sequence[str] | None = None,
    *,
    f_scale: float = F_SCALE_N,
    max_iter: int = 50,
    setup: CalSetup | None = None,
) -> FitResult:
    """Fit the free parameters to the sessions (see the module docstring)."""
    t_start = time.perf_counter()
    space = free_space(params, free)
    if not sessions or sum(s.n for s in sessions) == 0:
        raise CalibrationError(
            "calibrate: no valid samples with a measured force in any log (the estimate masks them all, or the "
            "measured force is missing there); check the logs, the measured files and the parameter file"
        )
    setup = make_setup(params) if setup is None else setup
    samples = _stack(sessions, setup.prior.dtype)
    F_meas = np.concatenate([s.F_meas for s in sessions])
    file_index = np.concatenate([np.full(s.n, i) for i, s in enumerate(sessions)])
    ev = _Evaluator(setup, space, samples)
    F0, _J0, bits0 = ev(space.x0)
    used = ((bits0 & _UNUSABLE) == 0) & np.isfinite(F0)
    if used.sum() <= space.n:
        raise CalibrationError(
            f"calibrate: only {int(used.sum())} samples are usable at the file's parameters (limits, no pinion-speed "
            f"root, low speed) for {space.n} free parameters; give a longer session with steady loaded driving"
        )

    def residual(x: np.ndarray) -> np.ndarray:
        F, _J, bits = ev(x)
        ok = used & ((bits & _UNUSABLE) == 0) & np.isfinite(F)
        return np.where(ok, F - F_meas, 0.0)

    def jac(x: np.ndarray) -> np.ndarray:
        F, J, bits = ev(x)
        ok = used & ((bits & _UNUSABLE) == 0) & np.isfinite(F) & np.all(np.isfinite(J), axis=1)
        return np.where(ok[:, None], J, 0.0)

    x0 = np.clip(space.x0, space.lower, space.upper)
    res = least_squares(
        residual,
        x0,
        jac=jac,
        bounds=(space.lower, space.upper),
        method="trf",
        loss="soft_l1",
        f_scale=f_scale,
        x_scale="jac",
        max_nfev=max_iter,
    )
    x = np.asarray(res.x, np.float64)
    F1, J1, bits1 = ev(x)
    ok1 = used & ((bits1 & _UNUSABLE) == 0) & np.isfinite(F1)
    r1 = np.where(ok1, F1 - F_meas, 0.0)
    n_eff = effective_sample_size([r1[(file_index == i) & ok1] for i in range(len(sessions))])
    cov = _covariance(np.where(ok1[:, None], J1, 0.0)[ok1], r1[ok1], n_eff)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = cov / np.outer(se, se)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    np.fill_diagonal(corr, 1.0)
    warnings: list[str] = []
    ident = []
    for i, key in enumerate(space.keys):
        partners = [space.keys[j] for j in range(space.n) if j != i and abs(corr[i, j]) > CORRELATION_WARN]
        span = space.upper[i] - space.lower[i]
        ident.append(bool(np.isfinite(se[i]) and se[i] > 0 and se[i] < 0.25 * span and not partners))
        for j in range(i + 1, space.n):
            if abs(corr[i, j]) > CORRELATION_WARN:
                warnings.append(
                    f"{key} and {space.keys[j]} are correlated (r = {corr[i, j]:+.3f}): not separately identifiable "
                    "from these data; fit one of them (--free) or add data that separates them"
                )
    at_bound = [k for k, v, lo, hi in zip(space.keys, x, space.lower, space.upper, strict=True) if v <= lo or v >= hi]
    for k in at_bound:
        warnings.append(f"{k} ended on its calibration bound: the data want it further; check the prior and the data")
    converged = bool(res.status > 0)
    return FitResult(
        space=space,
        x=x,
        se=se,
        correlation=corr,
        identifiable=ident,
        warnings=warnings,
        converged=converged,
        message=str(res.message),
        iterations=int(res.nfev),
        samples=int(ok1.sum()),
        n_eff=n_eff,
        F_before=np.where(used, F0, np.nan),
        F_after=np.where(ok1, F1, np.nan),
        F_meas=F_meas,
        V_grd=np.asarray(samples.V_grd, np.float64),
        used=ok1,
        file_index=file_index,
        jacobian_s=ev.jacobian_s,
        calibrate_s=time.perf_counter() - t_start,
    )


def errors_at(
    sessions: Sequence[Session], params: Params, theta: Float[np.ndarray, " P"], setup: CalSetup | None = None
) -> list[dict[str, float]]:
    """Med and IQR of ``F_model - F_meas`` per session with the differentiable estimator at ``theta`` (N)."""
    from .diff import forces

    setup = make_setup(params) if setup is None else setup
    out = []
    for s in sessions:
        if s.n == 0:
            out.append({"med_N": float("nan"), "iqr_N": float("nan"), "samples": 0, "mean_measured_N": float("nan")})
            continue
        padded, m = _padded(_stack([s], setup.prior.dtype))
        res = forces(setup, jnp.asarray(theta, setup.prior.dtype), padded)
        F = np.asarray(res.F_d, np.float64)[:m]
        ok = ((np.asarray(res.bits)[:m] & _UNUSABLE) == 0) & np.isfinite(F)
        e = (F - s.F_meas)[ok]
        q25, q50, q75 = np.percentile(e, [25, 50, 75]) if e.size else (np.nan,) * 3
        mean = float(np.mean(s.F_meas[ok])) if ok.any() else float("nan")
        out.append({"med_N": float(q50), "iqr_N": float(q75 - q25), "samples": int(ok.sum()), "mean_measured_N": mean})
    return out
