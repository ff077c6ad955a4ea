"""Drawbar force and specific fuel consumption from preprocessed samples (seed section 2.1.4, Eqs. 5-7, 15-16).

Each 100 Hz sample (T_ice, omega_ice, omega_pin) looks up the pinion torque in the
inverse table (trilinear on its uniform axes, vectorised), then

* Eq. (5)  ``F_d = eta_TE * T_pin * omega_pin * eta_m**n / V_grd`` (n = 2 in 2WD, 3 in 4WD),
* Eq. (7)  ``s = (V_th - V_grd) / V_th``,
* Eq. (6)  ``eta_TE = E exp(F s) + G exp(H s)`` in 4WD, 1 in 2WD,
* Eq. (16) ``rho_f = sum_k d_k theta_f**k`` (theta_f in K; the seed's units for d2 and d3 should
  read kg m^-3 K^-2 and K^-3),
* Eq. (15) ``SFC = f * rho_f / (F_d * V_grd)`` (kg/J inside; g/kWh only in the output columns).

A sample is never given a number it has not earned: below the ground-speed threshold,
outside the table, in an unreachable cell, where a limit acted in any of the eight
surrounding cells, not converged, with the PTO engaged or with a missing input, it is
masked (NaN) and the reason is in ``flags`` (bits in :data:`ESTIMATE_FLAG_NAMES`; the low
8 bits are the table's own limit bits, OR-ed over the interpolation cell).

The per-sample functions are pure and written once; :func:`lookup` and :func:`drawbar`
vmap them over arrays.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, NamedTuple, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from jaxcvt import units
from jaxcvt.config import Params
from jaxcvt.prep import EXCLUDE as PREP_EXCLUDE
from jaxcvt.prep.columns import Columns
from jaxcvt.transmission import flags

# Every flag bit is defined once, in jaxcvt.transmission.flags (table bits 1..2048, the estimate's
# own from 4096); re-exported here under the names this module's API has always used.
from jaxcvt.transmission.flags import (
    FLAG_LOW_SPEED,
    FLAG_MISSING_INPUT,
    FLAG_NOT_FINITE,
    FLAG_OUT_OF_TABLE,
    FLAG_PTO,
    FLAG_SLIP_EXTRAPOLATED,
    FLAG_SLIP_OUT_OF_DOMAIN,
    FLAG_UNREACHABLE,
    MASKING_TABLE_BITS,
)

if TYPE_CHECKING:
    from jaxcvt.tables.store import Tables

__all__ = [
    "DRAWBAR_UNITS",
    "ESTIMATE_COLUMNS",
    "ESTIMATE_FLAG_NAMES",
    "FLAG_LOW_SPEED",
    "FLAG_MISSING_INPUT",
    "FLAG_NOT_FINITE",
    "FLAG_OUT_OF_TABLE",
    "FLAG_PTO",
    "FLAG_SLIP_EXTRAPOLATED",
    "FLAG_SLIP_OUT_OF_DOMAIN",
    "FLAG_UNREACHABLE",
    "INVALID_FLAGS",
    "MASKING_TABLE_BITS",
    "DrawbarConstants",
    "EstimateTally",
    "InverseTable",
    "brixius_traction_efficiency",
    "constants_from_params",
    "drawbar",
    "drawbar_point",
    "empty_estimate",
    "engine_sfc_g_per_kWh",
    "estimate_columns",
    "estimate_samples",
    "fuel_density",
    "inverse_from_tables",
    "lookup",
    "lookup_point",
    "sfc_g_per_kWh",
    "traction_efficiency",
]

ESTIMATE_FLAG_NAMES: dict[int, str] = {
    flags.U1_SPEED: "table: U1 speed limit acted in the interpolation cell",
    flags.U2_SPEED: "table: U2 speed limit acted",
    flags.PRESSURE: "table: HST pressure limit acted",
    flags.WHEEL_TORQUE: "table: wheel torque limit acted",
    flags.NET_CLAMP: "table: a net input was clamped to its map (informational)",
    flags.BACKWARDS: "table: pinion turning backwards",
    flags.STAGE_OVERLAP: "table: stage overlap near a shift, lower stage kept (informational)",
    flags.NOT_CONVERGED: "table: not converged",
    flags.MODE_MISMATCH: "table: mode mismatch, no physical static solution (overrun near geared neutral)",
    FLAG_OUT_OF_TABLE: "sample outside the table's axes",
    FLAG_UNREACHABLE: "pinion speed not reachable at this engine point (NaN cell)",
    FLAG_LOW_SPEED: "ground speed below the threshold",
    FLAG_PTO: "PTO engaged: the transmission input is unknown",
    FLAG_MISSING_INPUT: "an input signal is missing (NaN)",
    FLAG_SLIP_EXTRAPOLATED: "slip outside the traction fit's range (informational)",
    FLAG_SLIP_OUT_OF_DOMAIN: "4WD slip outside Eq. (6)'s domain 0..0.5 (or undefined): no traction efficiency",
    FLAG_NOT_FINITE: "the equations gave no finite force",
}


class InverseTable(NamedTuple):
    """The estimation table on uniform axes, laid out for fast trilinear lookup.

    ``T_pin_pairs[i, j, k] = (T_pin[i, j, k], T_pin[i, j, k + 1])``: one row gather fetches both
    pinion-speed neighbours, so a sample costs four value gathers and one flag gather.
    ``cell_flags[i, j, k]`` is the OR of the table's limit bits over the cell's eight corners,
    plus :data:`FLAG_UNREACHABLE` where any corner is NaN: a sample is judged by its whole
    interpolation cell.
    """

    T_ice0: Float[Array, ""]
    dT_ice: Float[Array, ""]
    omega_ice0: Float[Array, ""]
    domega_ice: Float[Array, ""]
    omega_pin0: Float[Array, ""]
    domega_pin: Float[Array, ""]
    T_pin_pairs: Float[Array, "nT nW nPm1 2"]
    cell_flags: Int[Array, "nTm1 nWm1 nPm1"]

    @classmethod
    def from_axes(
        cls,
        T_ice: np.ndarray,
        omega_ice: np.ndarray,
        omega_pin: np.ndarray,
        T_pin: np.ndarray,
        limits: np.ndarray,
        dtype: jnp.dtype = jnp.float32,
    ) -> InverseTable:
        """Build from the table's axes (must be uniform, ascending) and its (nT, nW, nP) grids."""

        def step(ax: np.ndarray, name: str) -> tuple[float, float]:
            ax = np.asarray(ax, dtype=np.float64)
            d = np.diff(ax)
            if ax.size < 2 or d[0] <= 0 or not np.allclose(d, d[0], rtol=1e-6, atol=0.0):
                raise ValueError(f"inverse table axis {name} must be uniform and ascending")
            return float(ax[0]), float(d[0])

        (t0, dt), (w0, dw), (p0, dp) = step(T_ice, "T_ice"), step(omega_ice, "omega_ice"), step(omega_pin, "omega_pin")
        T_pin = np.asarray(T_pin)
        if T_pin.shape != np.shape(limits) or T_pin.shape != (len(T_ice), len(omega_ice), len(omega_pin)):
            raise ValueError(f"inverse table grids {T_pin.shape}, {np.shape(limits)} do not match the axes")
        # Built with no temporary of the pairs' size and handed to JAX without a copy (device_put of
        # a host array on the CPU aliases it): the full default table's pairs are 0.3 GB, and a
        # streamed run's peak memory is mostly this table.
        corner = np.asarray(limits).astype(np.int32)
        np.bitwise_or(corner, np.int32(FLAG_UNREACHABLE), out=corner, where=np.isnan(T_pin))
        cell = corner[:-1, :-1, :-1].copy()
        for a, b, c in ((0, 0, 1), (0, 1, 0), (0, 1, 1), (1, 0, 0), (1, 0, 1), (1, 1, 0), (1, 1, 1)):
            cell |= corner[a : a + cell.shape[0], b : b + cell.shape[1], c : c + cell.shape[2]]
        del corner
        pairs = np.empty((*T_pin.shape[:2], T_pin.shape[2] - 1, 2), dtype=np.dtype(dtype))
        pairs[..., 0] = T_pin[:, :, :-1]
        pairs[..., 1] = T_pin[:, :, 1:]
        f = lambda v: jnp.asarray(v, dtype=dtype)  # noqa: E731
        return cls(f(t0), f(dt), f(w0), f(dw), f(p0), f(dp), jax.device_put(pairs), jax.device_put(cell))


def _axis_position(x: Float[Array, ""], x0: Float[Array, ""], dx: Float[Array, ""], n: int) -> tuple:
    u = (x - x0) / dx
    inside = (u >= 0) & (u <= n - 1)
    i0 = jnp.clip(jnp.floor(u), 0, n - 2).astype(jnp.int32)
    frac = jnp.clip(u - i0, 0.0, 1.0)
    return i0, frac, inside


def lookup_point(
    table: InverseTable, T_ice: Float[Array, ""], omega_ice: Float[Array, ""], omega_pin: Float[Array, ""]
) -> tuple[Float[Array, ""], Int[Array, ""]]:
    """Trilinear T_pin at one sample and its flags (the cell's table bits, out-of-table, unreachable, missing)."""
    nT, nW, nPm1, _ = table.T_pin_pairs.shape
    iT, fT, inT = _axis_position(T_ice, table.T_ice0, table.dT_ice, nT)
    iW, fW, inW = _axis_position(omega_ice, table.omega_ice0, table.domega_ice, nW)
    iP, fP, inP = _axis_position(omega_pin, table.omega_pin0, table.domega_pin, nPm1 + 1)
    pairs = table.T_pin_pairs.reshape(-1, 2)
    base = (iT * nW + iW) * nPm1 + iP
    value = jnp.zeros((), table.T_pin_pairs.dtype)
    for a in (0, 1):  # four row gathers, unrolled at trace time
        for b in (0, 1):
            row = pairs[base + a * nW * nPm1 + b * nPm1]
            w = (fT if a else 1 - fT) * (fW if b else 1 - fW)
            value = value + w * ((1 - fP) * row[0] + fP * row[1])
    bits = table.cell_flags.reshape(-1)[(iT * (nW - 1) + iW) * nPm1 + iP]
    missing = jnp.isnan(T_ice) | jnp.isnan(omega_ice) | jnp.isnan(omega_pin)
    inside = inT & inW & inP & ~missing
    bits = jnp.where(inside, bits, 0)
    flags = bits | jnp.where(inside | missing, 0, FLAG_OUT_OF_TABLE) | jnp.where(missing, FLAG_MISSING_INPUT, 0)
    bad = ~inside | ((bits & (MASKING_TABLE_BITS | FLAG_UNREACHABLE)) != 0)
    return jnp.where(bad, jnp.nan, value), flags.astype(jnp.int32)


@jax.jit
def lookup(
    table: InverseTable, T_ice: Float[Array, " n"], omega_ice: Float[Array, " n"], omega_pin: Float[Array, " n"]
) -> tuple[Float[Array, " n"], Int[Array, " n"]]:
    """:func:`lookup_point` over many samples."""
    return jax.vmap(lookup_point, in_axes=(None, 0, 0, 0))(table, T_ice, omega_ice, omega_pin)


def traction_efficiency(
    slip: Float[ArrayLike, "*batch"], E: float | Array, F: float | Array, G: float | Array, H: float | Array
) -> Float[Array, "*batch"]:
    """Eq. (6) for 4WD: ``E exp(F s) + G exp(H s)`` (coefficients from the parameter file)."""
    return E * jnp.exp(F * slip) + G * jnp.exp(H * slip)


def brixius_traction_efficiency(slip: Float[ArrayLike, "*batch"], Bn: float | Array) -> Float[Array, "*batch"]:
    """ASABE D497 / Brixius: ``TE = (GT - MRR)/GT (1 - s)`` with mobility number ``Bn``.

    See docs/estimate.md#traction-efficiency.
    """
    GT = 0.88 * (1 - jnp.exp(-0.1 * Bn)) * (1 - jnp.exp(-7.5 * slip)) + 0.04
    MRR = 1.0 / Bn + 0.04 + 0.5 * slip / jnp.sqrt(Bn)
    return (GT - MRR) / GT * (1 - slip)


#: Eq. (16) is written once and runs on JAX arrays (traced, in the estimator) and on NumPy arrays
#: (the simulator, the fleet aggregates): its result is of the kind of its inputs.
ArrayT = TypeVar("ArrayT", Array, np.ndarray)


def fuel_density(theta_f: Float[ArrayT, "*batch"], d: Float[ArrayT, " 4"]) -> Float[ArrayT, "*batch"]:
    """Eq. (16): ``rho_f = d0 + d1 theta + d2 theta^2 + d3 theta^3``, theta_f in K (Table 6)."""
    return d[0] + theta_f * (d[1] + theta_f * (d[2] + theta_f * d[3]))


def sfc_g_per_kWh(sfc_kg_per_J: Float[Array, "*batch"]) -> Float[Array, "*batch"]:
    """kg/J to g/kWh (output edge only)."""
    return sfc_kg_per_J * 3.6e9


class DrawbarConstants(NamedTuple):
    """The estimation constants of Eqs. (5)-(7), (15)-(16) as arrays (a PyTree, so one compile serves all)."""

    eta_m: Float[Array, ""]
    n_2wd: Float[Array, ""]
    n_4wd: Float[Array, ""]
    traction: Float[Array, " 4"]  # E, F, G, H of Eq. (6)
    use_brixius: Bool[Array, ""]
    Bn: Float[Array, ""]
    slip_range: Float[Array, " 2"]
    density: Float[Array, " 4"]  # d0..d3 of Eq. (16)
    V_grd_min: Float[Array, ""]

    @classmethod
    def make(
        cls,
        *,
        eta_m: float,
        n_2wd: int,
        n_4wd: int,
        traction: tuple[float, float, float, float],
        density: tuple[float, float, float, float],
        V_grd_min: float,
        slip_range: tuple[float, float] = (0.02, 0.40),
        use_brixius: bool = False,
        Bn: float = 30.0,
        dtype: jnp.dtype = jnp.float32,
    ) -> DrawbarConstants:
        f = lambda v: jnp.asarray(v, dtype=dtype)  # noqa: E731
        return cls(
            f(eta_m),
            f(n_2wd),
            f(n_4wd),
            f(traction),
            jnp.asarray(use_brixius),
            f(Bn),
            f(slip_range),
            f(density),
            f(V_grd_min),
        )


def drawbar_point(
    c: DrawbarConstants,
    T_pin: Float[Array, ""],
    omega_pin: Float[Array, ""],
    V_th: Float[Array, ""],
    V_grd: Float[Array, ""],
    four_wd: Bool[Array, ""],
    fuel_rate: Float[Array, ""],
    theta_f: Float[Array, ""],
) -> tuple[Float[Array, ""], Float[Array, ""], Float[Array, ""], Int[Array, ""]]:
    """Eqs. (5)-(7), (15)-(16) at one sample: (F_d [N], slip [-], SFC [kg/J], flags)."""
    slip = jnp.where(V_th > 0, (V_th - V_grd) / V_th, jnp.nan)  # Eq. (7)
    n = jnp.where(four_wd, c.n_4wd, c.n_2wd)
    eta_TE_4wd = jnp.where(
        c.use_brixius, brixius_traction_efficiency(slip, c.Bn), traction_efficiency(slip, *c.traction)
    )
    eta_TE = jnp.where(four_wd, eta_TE_4wd, 1.0)  # Eq. (6): 1 in 2WD
    P_axle = T_pin * omega_pin * c.eta_m**n
    low_speed = ~(V_grd >= c.V_grd_min)  # a NaN ground speed counts as low
    F_d = jnp.where(low_speed, jnp.nan, eta_TE * P_axle / V_grd)  # Eq. (5)
    rho_f = fuel_density(theta_f, c.density)
    P_drawbar = F_d * V_grd
    sfc = jnp.where(P_drawbar > 0, fuel_rate * rho_f / P_drawbar, jnp.nan)  # Eq. (15)
    extrapolated = four_wd & ((slip < c.slip_range[0]) | (slip > c.slip_range[1]))
    # Eq. (6) is a regression over s in [0, 0.5] (seed section 2.1.4); outside it (braking, wheel
    # spin, V_th ~ 0) its exponentials mean nothing and can overflow: no number there
    out_of_domain = four_wd & ~((slip >= 0.0) & (slip <= 0.5))
    not_finite = ~low_speed & ~out_of_domain & ~jnp.isfinite(F_d) & jnp.isfinite(T_pin)
    F_d = jnp.where(out_of_domain | not_finite, jnp.nan, F_d)
    sfc = jnp.where(out_of_domain | not_finite, jnp.nan, sfc)
    flags = (
        jnp.where(low_speed, FLAG_LOW_SPEED, 0)
        | jnp.where(extrapolated, FLAG_SLIP_EXTRAPOLATED, 0)
        | jnp.where(out_of_domain & ~low_speed, FLAG_SLIP_OUT_OF_DOMAIN, 0)
        | jnp.where(not_finite, FLAG_NOT_FINITE, 0)
    )
    return F_d, slip, sfc, flags.astype(jnp.int32)


@jax.jit
def drawbar(
    c: DrawbarConstants,
    T_pin: Float[Array, " n"],
    omega_pin: Float[Array, " n"],
    V_th: Float[Array, " n"],
    V_grd: Float[Array, " n"],
    four_wd: Bool[Array, " n"],
    fuel_rate: Float[Array, " n"],
    theta_f: Float[Array, " n"],
) -> tuple[Float[Array, " n"], Float[Array, " n"], Float[Array, " n"], Int[Array, " n"]]:
    """:func:`drawbar_point` over many samples."""
    return jax.vmap(drawbar_point, in_axes=(None, 0, 0, 0, 0, 0, 0, 0))(
        c, T_pin, omega_pin, V_th, V_grd, four_wd, fuel_rate, theta_f
    )


# --------------------------------------------------------------------------- from parameters and tables

#: Output columns of :func:`estimate_samples` and their units (written into Parquet metadata).
DRAWBAR_UNITS: dict[str, str] = {
    "time": "s",
    "F_d": "N",
    "F_d_kN": "kN",
    "V_grd": "m/s",
    "V_grd_kmh": "km/h",
    "V_th": "m/s",
    "slip": "-",
    "T_pin": "N m",
    "omega_pin": "rad/s",
    "T_ice": "N m",
    "omega_ice": "rad/s",
    "P_drawbar": "W",
    "sfc": "g/kWh",
    "sfc_engine": "g/kWh",
    "four_wd": "bool",
    "pto": "bool",
    "valid": "bool",
    "flags": "bit mask, jaxcvt.estimate.ESTIMATE_FLAG_NAMES",
    "prep_flags": "bit mask, jaxcvt.prep.Flag",
    "segment": "-",
}

#: Estimate bits that make a sample invalid (informational bits 16, 64 and slip extrapolation do not).
INVALID_FLAGS = (
    MASKING_TABLE_BITS
    | FLAG_OUT_OF_TABLE
    | FLAG_UNREACHABLE
    | FLAG_LOW_SPEED
    | FLAG_PTO
    | FLAG_MISSING_INPUT
    | FLAG_SLIP_OUT_OF_DOMAIN
    | FLAG_NOT_FINITE
)


def constants_from_params(params: Params, *, brixius: bool = False, dtype: jnp.dtype = jnp.float32) -> DrawbarConstants:
    """The Eq. (5)-(7), (15)-(16) constants of a parameter set (``brixius``: Brixius instead of the Eq. 6 fit)."""
    tr, fu, es, dl = params.traction, params.fuel, params.estimate, params.driveline
    return DrawbarConstants.make(
        eta_m=dl.eta_m,
        n_2wd=dl.n_gears_2wd,
        n_4wd=dl.n_gears_4wd,
        traction=(tr.E, tr.F, tr.G, tr.H),
        density=(fu.d0, fu.d1, fu.d2, fu.d3),
        V_grd_min=es.V_grd_min,
        slip_range=(es.slip_fit_min, es.slip_fit_max),
        use_brixius=brixius,
        Bn=tr.Bn,
        dtype=dtype,
    )


def inverse_from_tables(tables: Tables, dtype: jnp.dtype = jnp.float32) -> InverseTable:
    """The estimation table of an opened table file (:func:`jaxcvt.tables.store.open_tables`).

    Reads only what the estimate uses, the inverse table's pinion torque and limit bits and its
    pinion-speed axis (not its efficiencies, pressures, stages), to keep the load's peak memory low.
    """
    inv = tables.h5["inverse"]
    T_pin = inv["T_pin"][...]
    limits = inv["limits"][...]
    return InverseTable.from_axes(tables.T_ice, tables.omega_ice, inv["omega_pin"][...], T_pin, limits, dtype=dtype)


#: Output columns of :func:`estimate_columns`, in order.
ESTIMATE_COLUMNS: tuple[str, ...] = tuple(DRAWBAR_UNITS)


@jax.jit
def _estimate_arrays(
    table: InverseTable,
    c: DrawbarConstants,
    T_ice: Float[Array, " n"],
    omega_ice: Float[Array, " n"],
    omega_pin: Float[Array, " n"],
    V_th: Float[Array, " n"],
    V_grd: Float[Array, " n"],
    four_wd: Bool[Array, " n"],
    fuel_rate: Float[Array, " n"],
    theta_f: Float[Array, " n"],
) -> tuple[Float[Array, " n"], Float[Array, " n"], Float[Array, " n"], Float[Array, " n"], Int[Array, " n"]]:
    """:func:`lookup` then :func:`drawbar` in one compiled call (one dispatch per chunk, not two)."""
    T_pin, f_lookup = jax.vmap(lookup_point, in_axes=(None, 0, 0, 0))(table, T_ice, omega_ice, omega_pin)
    F_d, slip, sfc, f_eq = jax.vmap(drawbar_point, in_axes=(None, 0, 0, 0, 0, 0, 0, 0))(
        c, T_pin, omega_pin, V_th, V_grd, four_wd, fuel_rate, theta_f
    )
    return T_pin, F_d, slip, sfc, f_lookup | f_eq


def engine_sfc_g_per_kWh(
    fuel_rate: Float[np.ndarray, " n"],
    theta_f: Float[np.ndarray, " n"],
    T_ice: Float[np.ndarray, " n"],
    omega_ice: Float[np.ndarray, " n"],
    density: Float[np.ndarray, " 4"],
) -> Float[np.ndarray, " n"]:
    """Engine SFC: fuel mass per unit of the power entering the transmission (Eq. 4 torque), g/kWh.

    ``fuel_rate * rho_f(theta_f) / (T_ice * omega_ice)`` with Eq. (16) for the density; NaN where
    that power is not positive or an input is missing. Not masked by the drawbar flags: it needs
    no table and no ground speed (docs/estimate.md).
    """
    rho = fuel_density(np.asarray(theta_f, np.float64), np.asarray(density, np.float64))
    P_ice = np.asarray(T_ice, np.float64) * np.asarray(omega_ice, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        sfc = np.asarray(fuel_rate, np.float64) * rho / P_ice * 3.6e9
    return np.where(P_ice > 0, sfc, np.nan)


def estimate_columns(
    prep: Mapping[str, np.ndarray], table: InverseTable, consts: DrawbarConstants, *, dtype: jnp.dtype = jnp.float32
) -> Columns:
    """Drawbar force, slip and SFC of preprocessed rows given as arrays (:data:`ESTIMATE_COLUMNS`).

    The per-chunk path of every front end: arrays in, arrays out, no pandas. Samples the
    preprocessing cannot vouch for (:data:`jaxcvt.prep.EXCLUDE` bits: PTO active, no reference
    torque, engine stopped, a torque or pinion speed missing) are masked here too, with
    :data:`FLAG_PTO` or :data:`FLAG_MISSING_INPUT`.
    """
    f64 = lambda name: np.asarray(prep[name], dtype=np.float64)  # noqa: E731
    col = lambda name: jnp.asarray(f64(name), dtype=dtype)  # noqa: E731
    prep_flags = np.asarray(prep["flags"]).astype(np.int64)
    pto = np.asarray(prep["pto"], dtype=bool)
    four_wd_np = np.asarray(prep["four_wd"], dtype=bool)
    excluded = (prep_flags & int(PREP_EXCLUDE)) != 0
    T_pin, F_d_j, slip, sfc, f_est = jax.device_get(
        _estimate_arrays(
            table,
            consts,
            col("T_ice"),
            col("omega_ice"),
            col("omega_pin"),
            col("V_th"),
            col("V_grd"),
            jnp.asarray(four_wd_np),
            col("fuel_rate"),
            col("theta_f"),
        )
    )
    flags = np.asarray(f_est).astype(np.int64)
    flags |= np.where(pto, FLAG_PTO, 0)
    flags |= np.where(excluded & ~pto, FLAG_MISSING_INPUT, 0)
    valid = (flags & INVALID_FLAGS) == 0
    F_d = np.where(valid, np.asarray(F_d_j, dtype=np.float64), np.nan)
    T_pin_out = np.where(valid, np.asarray(T_pin, dtype=np.float64), np.nan)
    V_grd = f64("V_grd")
    sfc_kg_J = np.asarray(sfc)
    # kg/J -> g/kWh in the estimate's own precision, as sfc_g_per_kWh does on the device
    sfc_out = np.where(valid, (sfc_kg_J * np.asarray(3.6e9, dtype=sfc_kg_J.dtype)).astype(np.float64), np.nan)
    T_ice, omega_ice, fuel, theta = f64("T_ice"), f64("omega_ice"), f64("fuel_rate"), f64("theta_f")
    return {
        "time": f64("time"),
        "F_d": F_d,
        "F_d_kN": F_d / 1e3,
        "V_grd": V_grd,
        "V_grd_kmh": units.m_s_to_kmh(V_grd),
        "V_th": f64("V_th"),
        "slip": np.asarray(slip, dtype=np.float64),
        "T_pin": T_pin_out,
        "omega_pin": f64("omega_pin"),
        "T_ice": T_ice,
        "omega_ice": omega_ice,
        "P_drawbar": F_d * V_grd,
        "sfc": sfc_out,
        "sfc_engine": engine_sfc_g_per_kWh(fuel, theta, T_ice, omega_ice, np.asarray(consts.density)),
        "four_wd": four_wd_np,
        "pto": pto,
        "valid": valid,
        "flags": flags,
        "prep_flags": prep_flags,
        "segment": np.asarray(prep["segment"]),
    }


def empty_estimate() -> Columns:
    """No rows, every column of :data:`ESTIMATE_COLUMNS` with its dtype."""
    kinds = {
        "four_wd": bool,
        "pto": bool,
        "valid": bool,
        "flags": np.int64,
        "prep_flags": np.int64,
        "segment": np.int64,
    }
    return {c: np.zeros(0, dtype=kinds.get(c, np.float64)) for c in ESTIMATE_COLUMNS}


class EstimateTally:
    """The estimate summary counts, added up chunk by chunk (a stream's summary equals the whole log's)."""

    def __init__(self, V_grd_min: float) -> None:
        self.V_grd_min = float(V_grd_min)
        self.samples = 0
        self.valid = 0
        self.moving = 0
        self.valid_moving = 0
        self.flag_counts: dict[str, int] = dict.fromkeys(ESTIMATE_FLAG_NAMES.values(), 0)

    def add(self, out: Mapping[str, np.ndarray]) -> None:
        """Count the rows of one chunk of :func:`estimate_columns` output."""
        flags = np.asarray(out["flags"]).astype(np.int64)
        valid = np.asarray(out["valid"], dtype=bool)
        moving = np.asarray(out["V_grd"], dtype=np.float64) >= self.V_grd_min
        self.samples += int(flags.size)
        self.valid += int(np.count_nonzero(valid))
        self.moving += int(np.count_nonzero(moving))
        self.valid_moving += int(np.count_nonzero(valid & moving))
        for bit, name in ESTIMATE_FLAG_NAMES.items():
            self.flag_counts[name] += int(np.count_nonzero(flags & bit))

    def summary(self) -> dict[str, Any]:
        """``samples``, ``valid``, ``moving``, ``valid_share_of_moving``, ``flag_counts`` (non-zero only)."""
        return {
            "samples": self.samples,
            "valid": self.valid,
            "moving": self.moving,
            "valid_share_of_moving": self.valid_moving / self.moving if self.moving else float("nan"),
            "flag_counts": {k: v for k, v in self.flag_counts.items() if v},
        }


def estimate_samples(
    prep: pd.DataFrame, table: InverseTable, consts: DrawbarConstants, *, dtype: jnp.dtype = jnp.float32
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """:func:`estimate_columns` of a preprocessed frame, as a frame (columns :data:`DRAWBAR_UNITS`) and a summary."""
    out = estimate_columns({str(c): prep[c].to_numpy() for c in prep.columns}, table, consts, dtype=dtype)
    tally = EstimateTally(float(consts.V_grd_min))
    tally.add(out)
    return pd.DataFrame(out, columns=list(ESTIMATE_COLUMNS)), tally.summary()
