"""The physical checks of docs/model.md#physical-checks, run on a whole table file.

``jaxcvt tables check FILE`` prints :func:`format_report` of :func:`run_checks` and exits
non-zero when any check fails. The checks read the file itself; where a check needs a
companion solve (the loss-free checks 1-2 on a table built with losses; the float32/float64
comparison 7) it re-solves a subset of the same grid from the parameters stored in the file
(``params_toml``) with the same solver, and says so in its detail line.

0. schema and integrity: every dataset present, no NaN or inf in a stored float;
1. loss-free power balance ``|T_pin*w_pin - T_ice*w_ice|`` within 1e-5 relative wherever no limit acted;
2. synchronous shifts (loss-free): pinion speed at the end of stage k equals that at the start of k+1 to 1e-6;
3. ``w_pin`` strictly monotone along each stage's sweep wherever no limit acted and no fold was flagged
   (both neighbours without bits 1-8 and 512); the points with bit 512 all in overrun (T_ice < 0) and at
   most 0.01 % of the grid;
4. the efficiency recomputed from the stored torques and speeds (``T_pin * w_pin`` over
   ``T_ice_effective * w_ice``) in (0, 1] at every converged, unlimited, forward-turning point with
   T_ice > 0; with losses no converged forward point gives out more power than it takes in; the
   efficiency along ground speed has a valley at every shift (lower than the best point of both stages);
5. no stored point beyond p_max, the unit speed limits or the wheel-torque limit; every point whose
   transmitted torque was reduced carries bit 4 or 8; a point with bit 4 (and not 8) sits at |p| = p_max;
   the pressure branch acts at the high-torque, low-speed end of stage 1;
6. at least 99.9 % of points converged; bit 128 exactly on the others;
7. float32 and float64 agree to 1e-4 relative on points converged in both (a random sample per stage).

Checks 0 and 3-6 look at every stored point: each is a small class that is shown the stages one at a
time (:meth:`StageCheck.add`, the stage's datasets read once for all of them) and then gives its
:class:`CheckResult`; checks 1, 2 and 7 are functions of their companion solve.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from jaxcvt.config import Params, load_params_text
from jaxcvt.errors import ConfigError, TableError
from jaxcvt.hydro.snn import load_nets
from jaxcvt.tables.engine import GridSolver, iter_stage_blocks, to_device_dtype
from jaxcvt.tables.store import STAGE_FIELDS, Tables, open_tables
from jaxcvt.transmission.flags import (
    BACKWARDS,
    LIMIT_BITS,
    MODE_MISMATCH,
    NOT_CONVERGED,
    NOT_MONOTONE,
    PRESSURE,
    WHEEL_TORQUE,
)
from jaxcvt.transmission.model import STEPPER, make_model

__all__ = [
    "CheckResult",
    "StageCheck",
    "TableContext",
    "check_dtypes",
    "check_power",
    "check_sync",
    "format_report",
    "params_from_table",
    "run_checks",
]

POWER_RTOL = 1e-5
#: Check 4: with losses the pinion may not deliver more power than the engine gives, up to rounding of the
#: stored dtype (relative to |P_ice|, floor 1 N m times the engine speed).
POWER_GAIN_RTOL = 1e-6
SYNC_RTOL = 1e-6
CONVERGED_MIN = 0.999
#: Largest share of the grid the folds of light overrun (bit 512) may cover.
FOLD_SHARE_MAX = 1e-4
DTYPE_RTOL = 1e-4
#: Relative slack on the limits for rounding of the stored dtype.
LIMIT_RTOL = {"float32": 4e-7, "float64": 1e-12}
#: Absolute floors of relative comparisons (docs/model.md#solver-semantics).
FLOORS = {"omega_pin": 1e-2, "T_pin": 1.0, "p": 1e4, "T_ice_effective": 1.0, "eta_total": 1e-3}
#: Floors of the float32/float64 comparison (check 7). Next to the pinion's standstill (stage 1 near
#: geared neutral) omega_pin is a difference of terms of ~100 rad/s, so float32 resolves it only to
#: ~2e-5 rad/s absolute and eta_total (proportional to omega_pin there) likewise: the comparison is
#: relative to max(|a|, |b|, floor), i.e. 1e-4 relative or 1e-4 rad/s (0.02 km/h at the wheels would be
#: 1 rad/s) / 1e-5 in efficiency absolute, whichever is looser.
#: T_ice_effective: where the pressure limit acts next to the statics' singular point (overrun near
#: geared neutral) it is a product den * T_u2 with |T_u2| ~ 1e3 N m at p_max: 1e-4 of 100 N m = 0.01 N m.
DTYPE_FLOORS = {"omega_pin": 1.0, "T_pin": 1.0, "p": 1e4, "T_ice_effective": 100.0, "eta_total": 0.1}
#: Pinion speeds below this (rad/s; 0.18 km/h at the default wheels) count as standstill in check 7.
STANDSTILL_OMEGA_PIN = 1.0


@dataclass
class CheckResult:
    """One check: its number, whether it passed (None: not applicable), what was found."""

    number: int
    name: str
    passed: bool | None
    detail: str
    figures: dict[str, Any] = field(default_factory=dict)

    @property
    def status(self) -> str:
        return {True: "PASS", False: "FAIL", None: "N/A "}[self.passed]


@dataclass(frozen=True)
class TableContext:
    """What every check needs to know about the table besides its per-stage datasets."""

    path: Path
    dtype: str
    lossless: bool
    n_stages: int
    descending: tuple[bool, ...]  # per stage (0-based): lam runs from +1 to -1 along the sweep
    T_ice: np.ndarray
    omega_ice: np.ndarray
    lam: np.ndarray
    table_params: Mapping[str, Any]  # the file's /params attributes (SI)

    @classmethod
    def of(cls, tables: Tables) -> TableContext:
        K = tables.n_stages
        return cls(
            path=tables.path,
            dtype=str(tables.attrs["dtype"]),
            lossless=bool(tables.attrs["lossless"]),
            n_stages=K,
            descending=tuple(tables.stage_attrs(k)["sweep"] == "descending" for k in range(1, K + 1)),
            T_ice=tables.T_ice,
            omega_ice=tables.omega_ice,
            lam=tables.lam,
            table_params=tables.params,
        )

    def sweep(self, arr: np.ndarray, k: int) -> np.ndarray:
        """``arr`` (last axis on the ascending lam axis) in stage ``k``'s sweep order (k is 1-based)."""
        return arr[..., ::-1] if self.descending[k - 1] else arr


def params_from_table(tables: Tables) -> Params:
    """The parameters stored in a table (``params_toml``), loaded with this jaxcvt's schema."""
    try:
        return load_params_text(str(tables.attrs["params_toml"]), f"{tables.path}:/params_toml")
    except ConfigError as exc:
        raise TableError(
            f"{tables.path}: the parameter text stored in the table does not load with this version of jaxcvt"
            f" ({exc}); rebuild the table with 'jaxcvt tables build'"
        ) from None


def format_report(path: str | Path, results: list[CheckResult]) -> str:
    lines = [f"jaxcvt tables check {path}"]
    for r in results:
        lines.append(f"[{r.status}] {r.number} {r.name}: {r.detail}")
    n_fail = sum(r.passed is False for r in results)
    lines.append("all checks passed" if n_fail == 0 else f"{n_fail} check(s) FAILED")
    return "\n".join(lines)


# --------------------------------------------------------------------------- checks on every stored point


class StageCheck(Protocol):
    """A check over every stored point: shown each stage once, then asked for its result."""

    @property
    def fields(self) -> tuple[str, ...]:
        """The per-stage datasets it reads."""
        ...

    def add(self, k: int, f: Mapping[str, np.ndarray]) -> None: ...

    def result(self) -> CheckResult: ...


def _free(f: Mapping[str, np.ndarray]) -> np.ndarray:
    """Converged points where no limit branch acted."""
    return ((f["limits"] & LIMIT_BITS) == 0) & f["converged"]


class FiniteCheck:
    """Check 0: every stored float finite (the schema itself was validated when the file was opened)."""

    fields = tuple(name for name, spec in STAGE_FIELDS.items() if spec.kind == "float")

    def __init__(self, ctx: TableContext) -> None:
        self.n_bad = 0
        self.where: list[str] = []

    def add(self, k: int, f: Mapping[str, np.ndarray]) -> None:
        for name in self.fields:
            nb = int(f[name].size - np.count_nonzero(np.isfinite(f[name])))
            if nb:
                self.n_bad += nb
                self.where.append(f"/stage{k}/{name} ({nb})")

    def result(self) -> CheckResult:
        ok = self.n_bad == 0
        detail = (
            "every dataset present, every stored float finite"
            if ok
            else f"{self.n_bad} NaN/inf values in {', '.join(self.where[:6])}"
        )
        return CheckResult(0, "schema and finite values", ok, detail, {"n_nonfinite": self.n_bad})


class MonotoneCheck:
    """Check 3: omega_pin strictly increasing along each sweep between neighbouring unlimited points
    outside the flagged folds; the folds (bit 512) only in overrun and on at most 0.01 % of the grid."""

    fields = ("omega_pin", "limits", "converged")

    def __init__(self, ctx: TableContext) -> None:
        self.ctx = ctx
        self.n_viol = self.n_pairs = self.n_fold = self.n_fold_driving = self.n_points = 0
        self.where: list[str] = []
        self.fold_where: list[str] = []

    @staticmethod
    def _span(ctx: TableContext, k: int, iT: np.ndarray, iW: np.ndarray, iL: np.ndarray) -> str:
        lam_s = ctx.sweep(ctx.lam, k)
        return (
            f"stage {k}: T_ice {ctx.T_ice[iT].min():g}..{ctx.T_ice[iT].max():g} N m,"
            f" omega_ice {ctx.omega_ice[iW].min():.4g}..{ctx.omega_ice[iW].max():.4g} rad/s,"
            f" lam {lam_s[iL].min():g}..{lam_s[iL].max():g}"
        )

    def add(self, k: int, f: Mapping[str, np.ndarray]) -> None:
        ctx = self.ctx
        w = ctx.sweep(f["omega_pin"].astype(np.float64), k)
        lim = ctx.sweep(f["limits"], k)
        fold = (lim & NOT_MONOTONE) != 0
        fr = ctx.sweep(_free(f), k) & ~fold
        pair = fr[..., 1:] & fr[..., :-1]
        bad = pair & (np.diff(w, axis=-1) <= 0.0)
        nb = int(np.count_nonzero(bad))
        self.n_viol += nb
        self.n_pairs += int(np.count_nonzero(pair))
        self.n_points += int(w.size)
        if nb:
            iT, iW, iL = np.nonzero(bad)
            self.where.append(f"{nb} pairs at " + self._span(ctx, k, iT, iW, np.concatenate([iL, iL + 1])))
        nf = int(np.count_nonzero(fold))
        if nf:
            iT, iW, iL = np.nonzero(fold)
            self.n_fold += nf
            self.n_fold_driving += int(np.count_nonzero(ctx.T_ice[iT] >= 0.0))
            self.fold_where.append(f"{nf} points at " + self._span(ctx, k, iT, iW, iL))

    def result(self) -> CheckResult:
        share = self.n_fold / max(self.n_points, 1)
        ok = self.n_viol == 0 and self.n_pairs > 0 and self.n_fold_driving == 0 and share <= FOLD_SHARE_MAX
        return CheckResult(
            3,
            "w_pin strictly monotone along each sweep",
            ok,
            f"{self.n_viol} of {self.n_pairs} neighbouring unlimited pairs outside the folds not increasing"
            + (f" ({'; '.join(self.where)})" if self.where else "")
            + f"; {self.n_fold} points ({share * 100:.4f} % of the grid, at most {FOLD_SHARE_MAX * 100:g} %)"
            f" in folds flagged 512, {self.n_fold_driving} of them with T_ice >= 0"
            + (f" ({'; '.join(self.fold_where)})" if self.fold_where else ""),
            {
                "violations": self.n_viol,
                "pairs": self.n_pairs,
                "where": self.where,
                "fold_points": self.n_fold,
                "fold_share": share,
                "fold_driving": self.n_fold_driving,
                "fold_where": self.fold_where,
            },
        )


class EfficiencyCheck:
    """Check 4: the efficiency recomputed from the stored torques and speeds, ``T_pin * omega_pin`` over
    ``T_ice_effective * omega_ice`` (not the stored ``eta_total``), in (0, 1] at converged, unlimited,
    forward, physical points with T_ice > 0; with losses, no converged forward physical point (limited or
    not, driving or in overrun) gives out more power than it takes in; a valley at every shift along the
    sweep at the 60 %-torque row and the middle engine speed."""

    fields = ("omega_pin", "T_pin", "T_ice_effective", "limits", "converged")

    def __init__(self, ctx: TableContext) -> None:
        self.ctx = ctx
        self.n_viol = self.n = self.n_backwards = self.n_mismatch = self.n_power = self.n_gain = 0
        self.worst_gain = -math.inf
        self.eta_min, self.eta_max = math.inf, -math.inf
        self.curves: list[np.ndarray] = []  # eta along the sweep at the check row, per stage
        self.it_row = int(np.argmin(np.abs(ctx.T_ice - 0.6 * ctx.T_ice.max())))
        self.iw_row = int(np.argmin(np.abs(ctx.omega_ice - ctx.omega_ice.mean())))

    def add(self, k: int, f: Mapping[str, np.ndarray]) -> None:
        lim = f["limits"]
        fwd = (lim & BACKWARDS) == 0
        self.n_backwards += int(np.count_nonzero(~fwd))
        # bit 256: the solver found no state consistent with its modes (not physical): flagged, counted
        physical = (lim & MODE_MISMATCH) == 0
        self.n_mismatch += int(np.count_nonzero(~physical))
        w_ice = self.ctx.omega_ice[None, :, None]
        P_in = f["T_ice_effective"].astype(np.float64) * w_ice
        P_out = f["T_pin"].astype(np.float64) * f["omega_pin"].astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            eta = np.where(P_in == 0.0, 0.0, P_out / np.where(P_in == 0.0, 1.0, P_in))
        sel = _free(f) & fwd & physical & (self.ctx.T_ice[:, None, None] > 0.0) & (f["omega_pin"] > 0.0)
        eta_hi = 1.0 + POWER_RTOL if self.ctx.lossless else 1.0  # loss-free: 1 up to rounding
        self.n_viol += int(np.count_nonzero(sel & ~((eta > 0.0) & (eta <= eta_hi))))
        self.n += int(np.count_nonzero(sel))
        if sel.any():
            self.eta_min = min(self.eta_min, float(eta[sel].min()))
            self.eta_max = max(self.eta_max, float(eta[sel].max()))
        if not self.ctx.lossless:
            every = f["converged"] & fwd & physical
            gain = (P_out - P_in) / np.maximum(np.abs(P_in), FLOORS["T_ice_effective"] * w_ice)
            self.n_power += int(np.count_nonzero(every))
            self.n_gain += int(np.count_nonzero(every & (gain > POWER_GAIN_RTOL)))
            if every.any():
                self.worst_gain = max(self.worst_gain, float(gain[every].max()))
        self.curves.append(self.ctx.sweep(eta[self.it_row, self.iw_row], k))

    def result(self) -> CheckResult:
        if self.ctx.lossless:
            return CheckResult(
                4,
                "0 < eta_total <= 1",
                self.n_viol == 0,
                f"loss-free table: T_pin w_pin / (T_ice_effective w_ice) in [{self.eta_min:.6g}, {self.eta_max:.6g}]"
                f" on {self.n} points; bell/valley not applicable",
            )
        valley_detail, valley_ok = _valley(self.curves)
        return CheckResult(
            4,
            "0 < eta_total <= 1, no power gain, valley at the shifts",
            self.n_viol == 0 and self.n > 0 and valley_ok and self.n_gain == 0 and self.n_power > 0,
            f"efficiency recomputed as T_pin w_pin / (T_ice_effective w_ice): {self.n_viol} of {self.n} converged"
            f" unlimited forward points outside (0, 1] (range [{self.eta_min:.4g}, {self.eta_max:.4g}]);"
            f" {self.n_gain} of {self.n_power} converged forward points give out more power than they take in"
            f" (largest (P_pin - P_ice)/|P_ice| {self.worst_gain:.3g}, slack {POWER_GAIN_RTOL:g});"
            f" {self.n_backwards} points flagged backwards and {self.n_mismatch} flagged mode-mismatch (256),"
            f" not counted; {valley_detail}",
            {
                "violations": self.n_viol,
                "n": self.n,
                "eta_min": self.eta_min,
                "eta_max": self.eta_max,
                "power_gain": self.n_gain,
                "n_power": self.n_power,
            },
        )


def _valley(curves: list[np.ndarray]) -> tuple[str, bool]:
    """At each shift, the efficiency is below the best efficiency of both adjoining stages."""
    if len(curves) < 2:
        return "one stage: no valley to check", True
    parts, ok = [], True
    for k in range(len(curves) - 1):
        at_shift = max(float(curves[k][-1]), float(curves[k + 1][0]))
        best = min(float(np.nanmax(curves[k])), float(np.nanmax(curves[k + 1])))
        ok &= at_shift < best
        parts.append(f"{k + 1}->{k + 2}: {at_shift:.3f} < {best:.3f}")
    return "valley at the shifts (eta at shift < both stages' best) " + ", ".join(parts), ok


class LimitsCheck:
    """Check 5: no stored point beyond a limit; reduced torque always flagged; bit 4 at |p| = p_max; the
    pressure branch acts at the high-torque, geared-neutral end of stage 1."""

    fields = ("T_pin", "omega_u1", "omega_u2", "p", "T_ice_effective", "limits", "converged")

    def __init__(self, ctx: TableContext) -> None:
        self.ctx = ctx
        pa = ctx.table_params
        self.rtol = LIMIT_RTOL.get(ctx.dtype, 1e-6)
        eta_dl = 1.0 if ctx.lossless else float(pa["eta_m"]) ** min(int(pa["n_gears_2wd"]), int(pa["n_gears_4wd"]))
        self.T_pin_max = float(pa["T_wheels_max"]) / (float(pa["rear_axle_ratio"]) * eta_dl)
        self.over = {"p": 0.0, "omega_u1": 0.0, "omega_u2": 0.0, "T_wheels": 0.0}
        self.unflagged = self.p_off = 0
        self.p_branch_stage1 = False

    def add(self, k: int, f: Mapping[str, np.ndarray]) -> None:
        pa, over, lim = self.ctx.table_params, self.over, f["limits"]
        over["p"] = max(over["p"], float(np.abs(f["p"]).max()) / float(pa["p_max"]) - 1.0)
        over["omega_u1"] = max(over["omega_u1"], float(np.abs(f["omega_u1"]).max()) / float(pa["omega_u1_max"]) - 1)
        over["omega_u2"] = max(over["omega_u2"], float(np.abs(f["omega_u2"]).max()) / float(pa["omega_u2_max"]) - 1)
        over["T_wheels"] = max(over["T_wheels"], float(np.abs(f["T_pin"]).max()) / self.T_pin_max - 1.0)
        T_full = self.ctx.T_ice[:, None, None]
        reduced = np.abs(f["T_ice_effective"] - T_full) > 1e-5 * np.maximum(np.abs(T_full), 1.0)
        self.unflagged += int(np.count_nonzero(reduced & ((lim & (PRESSURE | WHEEL_TORQUE)) == 0)))
        p_only = ((lim & PRESSURE) != 0) & ((lim & WHEEL_TORQUE) == 0) & f["converged"]
        p_rel = np.abs(np.abs(f["p"].astype(np.float64)) / float(pa["p_max"]) - 1.0)
        self.p_off += int(np.count_nonzero(p_only & (p_rel > 1e-5)))
        if k == 1:
            start = -1 if self.ctx.descending[0] else 0
            self.p_branch_stage1 = bool(np.any(lim[-1, :3, start] & PRESSURE))

    def result(self) -> CheckResult:
        worst = max(self.over.values())
        ok = worst <= self.rtol and self.unflagged == 0 and self.p_off == 0 and self.p_branch_stage1
        return CheckResult(
            5,
            "limits respected and flagged",
            ok,
            "max excess over the limits: "
            + ", ".join(f"{k} {max(v, 0.0):.2g}" for k, v in self.over.items())
            + f" (slack {self.rtol:g}); {self.unflagged} reduced-torque points without bit 4/8;"
            f" {self.p_off} pressure-limited points off |p| = p_max;"
            " pressure branch at high torque / geared-neutral end of stage 1: "
            + ("yes" if self.p_branch_stage1 else "NO"),
            {"over": self.over, "unflagged": self.unflagged, "p_off": self.p_off},
        )


class ConvergenceCheck:
    """Check 6: at least 99.9 % converged, and bit 128 exactly on the points that did not."""

    fields = ("converged", "limits")

    def __init__(self, ctx: TableContext) -> None:
        self.n_conv = self.n = self.mismatch = 0

    def add(self, k: int, f: Mapping[str, np.ndarray]) -> None:
        conv = f["converged"]
        self.n_conv += int(np.count_nonzero(conv))
        self.n += conv.size
        self.mismatch += int(np.count_nonzero(conv == ((f["limits"] & NOT_CONVERGED) != 0)))

    def result(self) -> CheckResult:
        share = self.n_conv / max(self.n, 1)
        return CheckResult(
            6,
            "convergence",
            share >= CONVERGED_MIN and self.mismatch == 0,
            f"{share * 100:.4f} % of {self.n} points converged (minimum {CONVERGED_MIN * 100:g} %);"
            f" {self.mismatch} points whose bit 128 disagrees with converged",
            {"share": share, "mismatch": self.mismatch},
        )


STAGE_CHECKS: tuple[Callable[[TableContext], StageCheck], ...] = (
    FiniteCheck,
    MonotoneCheck,
    EfficiencyCheck,
    LimitsCheck,
    ConvergenceCheck,
)


# --------------------------------------------------------------------------- checks with a companion solve


def _lossfree_subgrid(
    tables: Tables, params: Params, n_sub: int
) -> tuple[list[dict[str, np.ndarray]], np.ndarray, str]:
    """Loss-free solve of every lam on an n_sub x n_sub subset of the table's (T_ice, omega_ice)."""
    dtype = str(tables.attrs["dtype"])
    jd = to_device_dtype(dtype)
    iT = np.unique(np.linspace(0, tables.T_ice.size - 1, n_sub).round().astype(int))
    iW = np.unique(np.linspace(0, tables.omega_ice.size - 1, n_sub).round().astype(int))
    T, W = tables.T_ice[iT], tables.omega_ice[iW]
    model = make_model(params, None, dtype=jd, lossless=True, planetary_losses=str(tables.attrs["planetary_losses"]))
    solver = GridSolver(model, STEPPER, batch_size=params.grid.batch_size, max_iter=int(tables.attrs["max_iter"]))
    idx = [int(tables.stage_attrs(k)["index"]) for k in range(1, tables.n_stages + 1)]
    parts: list[dict[str, list[np.ndarray]]] = [{} for _ in idx]
    for blk in iter_stage_blocks(solver, T, W, tables.lam, idx, dtype=np.dtype(dtype)):
        for name, v in blk.fields.items():
            parts[blk.stage - 1].setdefault(name, []).append(v)
    merged = [{n: np.concatenate(v, axis=0) for n, v in part.items()} for part in parts]
    return merged, W, f"re-solved loss-free on {T.size} x {W.size} x {tables.lam.size} points per stage"


def check_power(stages: list[dict[str, np.ndarray]], W: np.ndarray, source: str) -> CheckResult:
    """Check 1 on loss-free stages: output power equals input power where no limit acted."""
    worst, n = 0.0, 0
    for f in stages:
        ok = _free(f)
        w = W[None, :, None]
        P_in = f["T_ice_effective"].astype(np.float64) * w
        P_out = f["T_pin"].astype(np.float64) * f["omega_pin"].astype(np.float64)
        rel = np.abs(P_out - P_in) / np.maximum(np.abs(P_in), FLOORS["T_ice_effective"] * w)
        if ok.any():
            worst = max(worst, float(rel[ok].max()))
            n += int(ok.sum())
    return CheckResult(
        1, "loss-free power balance", worst <= POWER_RTOL and n > 0,
        f"max relative |P_pin - P_ice| = {worst:.3g} over {n} unlimited points (limit {POWER_RTOL:g}); {source}",
        {"max_rel": worst, "n": n},
    )  # fmt: skip


def check_sync(stages: list[dict[str, np.ndarray]], ctx: TableContext, source: str) -> CheckResult:
    """Check 2 on loss-free stages: the pinion speed at the end of stage k equals that at the start of k+1."""
    if len(stages) < 2:
        return CheckResult(2, "synchronous shifts", None, "one stage: no shift")
    worst = 0.0
    for k in range(1, len(stages)):
        end = ctx.sweep(stages[k - 1]["omega_pin"], k)[..., -1].astype(np.float64)
        start = ctx.sweep(stages[k]["omega_pin"], k + 1)[..., 0].astype(np.float64)
        rel = np.abs(end - start) / np.maximum(np.abs(start), FLOORS["omega_pin"])
        worst = max(worst, float(rel.max()))
    return CheckResult(
        2, "synchronous shifts", worst <= SYNC_RTOL,
        f"max relative pinion-speed jump at the {len(stages) - 1} shift(s) = {worst:.3g} (limit {SYNC_RTOL:g});"
        f" {source}",
        {"max_rel": worst},
    )  # fmt: skip


def check_dtypes(tables: Tables, params: Params, n_sample: int, seed: int) -> CheckResult:
    """Check 7: re-solve a random sample of points in the other dtype and compare with the stored table."""
    dtype = str(tables.attrs["dtype"])
    other = "float64" if dtype == "float32" else "float32"
    lossless = bool(tables.attrs["lossless"])
    jd = to_device_dtype(other)
    nets = None if lossless else load_nets(dtype=jd)
    mode = str(tables.attrs["planetary_losses"])
    model = make_model(params, nets, dtype=jd, lossless=lossless, planetary_losses=mode)
    solver = GridSolver(model, STEPPER, batch_size=256, max_iter=int(tables.attrs["max_iter"]))
    rng = np.random.default_rng(seed)
    nT, nW, nL = tables.shape
    names = ("omega_pin", "T_pin", "p", "eta_total", "T_ice_effective")
    worst: dict[str, float] = dict.fromkeys(names, 0.0)
    n_cmp = n_back = 0
    skip = BACKWARDS | MODE_MISMATCH
    for k in range(1, tables.n_stages + 1):
        n = n_sample
        iT, iW, iL = rng.integers(0, nT, n), rng.integers(0, nW, n), rng.integers(0, nL, n)
        g = tables.stage(k)
        stored = {name: g[name][...][iT, iW, iL] for name in (*names, "converged", "limits")}
        pad = -(-n // solver.quantum) * solver.quantum - n
        T_s, W_s, L_s = (
            np.concatenate([a, np.full(pad, a[-1])]).astype(np.dtype(other))
            for a in (tables.T_ice[iT], tables.omega_ice[iW], tables.lam[iL])
        )
        S = np.full(n + pad, int(tables.stage_attrs(k)["index"]), np.int32)
        res = solver.solve(T_s, W_s, L_s, S)
        back = ((stored["limits"] & skip) != 0) | ((res["limits"][:n] & skip) != 0)
        # next to the pinion's standstill float32 resolves omega_pin (and eta_total ~ omega_pin) only to
        # ~2e-5 rad/s absolute: compare away from it
        back |= np.abs(stored["omega_pin"].astype(np.float64)) < STANDSTILL_OMEGA_PIN
        n_back += int(back.sum())
        both = stored["converged"] & res["converged"][:n] & ~back
        n_cmp += int(both.sum())
        for name in names:
            sel = both
            if name == "eta_total":
                # in overrun eta_total = P_pin/P_ice divides by the few N m the pressure limit leaves
                # next to the statics' singular point: compare it where the engine drives
                sel = both & (tables.T_ice[iT] > 0.0)
            a = stored[name].astype(np.float64)[sel]
            b = res[name][:n].astype(np.float64)[sel]
            if a.size:
                rel = np.abs(a - b) / np.maximum(np.maximum(np.abs(a), np.abs(b)), DTYPE_FLOORS[name])
                worst[name] = max(worst[name], float(rel.max()))
    w = max(worst.values())
    return CheckResult(
        7, "float32 vs float64", w <= DTYPE_RTOL and n_cmp > 0,
        f"{dtype} table vs a {other} re-solve of {n_sample} random points per stage ({n_cmp} converged in both;"
        f" {n_back} points at the standstill (|omega_pin| < {STANDSTILL_OMEGA_PIN:g} rad/s, or flagged"
        " backwards) or flagged mode-mismatch skipped):"
        f" max relative difference {w:.3g} (limit {DTYPE_RTOL:g}, floors {DTYPE_FLOORS}; "
        + ", ".join(f"{k} {v:.2g}" for k, v in worst.items()) + ")",
        {"worst": worst, "n": n_cmp},
    )  # fmt: skip


# --------------------------------------------------------------------------- all of them


def _lossfree_checks(
    tables: Tables, ctx: TableContext, params: Params, recompute: bool, n_sub: int
) -> list[CheckResult]:
    """Checks 1 and 2: on the stored table if it is loss-free, else on a loss-free re-solve of a subgrid."""
    if ctx.lossless:
        names = ("omega_pin", "T_pin", "T_ice_effective", "limits", "converged")
        stages = [{n: tables.stage(k)[n][...] for n in names} for k in range(1, ctx.n_stages + 1)]
        W, src = ctx.omega_ice, "on the stored loss-free table"
    elif recompute:
        stages, W, src = _lossfree_subgrid(tables, params, n_sub)
    else:
        return [
            CheckResult(1, "loss-free power balance", None, "skipped (no recompute)"),
            CheckResult(2, "synchronous shifts", None, "skipped (no recompute)"),
        ]
    return [check_power(stages, W, src), check_sync(stages, ctx, src)]


def run_checks(
    path: str | Path,
    *,
    recompute: bool = True,
    n_sub: int = 17,
    n_sample: int = 2000,
    seed: int = 0,
) -> list[CheckResult]:
    """Run checks 0-7 on the table at ``path``; ``recompute=False`` skips the companion solves."""
    with open_tables(path) as tables:
        params = params_from_table(tables)
        ctx = TableContext.of(tables)
        results = _lossfree_checks(tables, ctx, params, recompute, n_sub)
        stage_checks = [cls(ctx) for cls in STAGE_CHECKS]
        names = sorted({name for c in stage_checks for name in c.fields})
        for k in range(1, ctx.n_stages + 1):
            g = tables.stage(k)
            f = {name: g[name][...] for name in names}  # each dataset read once for every check
            for c in stage_checks:
                c.add(k, f)
            del f
        results += [c.result() for c in stage_checks]
        if recompute:
            results.append(check_dtypes(tables, params, n_sample, seed))
        else:
            results.append(CheckResult(7, "float32 vs float64", None, "skipped (no recompute)"))
    return sorted(results, key=lambda r: r.number)
