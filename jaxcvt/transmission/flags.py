"""Every flag bit of jaxcvt, defined once: the tables' ``limits`` bits and the estimate's own bits.

This module imports nothing but the standard library (no JAX, no NumPy), so a table reader, a
checker or an argument parser can use it without starting JAX.

Table bits (:class:`Limit`, docs/model.md section 4, docs/tables.md "Flag bits"): a point's
``limits`` is the OR of them. Bits 1-8 say which limit branch of the seed's Fig. A3 acted (the
point then stores the limited state and ``T_ice_effective``); 16 and 32 are warnings about the
point; 64 is set only by the inverse table; 128 says the iteration hit its cap; 256 says the
solved state's power directions contradict the modes chosen from the loss-free solution (overrun
near geared neutral, where the recirculating path self-locks: not physical); 512 says
``omega_pin`` is not monotone along the stage's sweep there, so the inverse is ambiguous. Bits up
to 2048 are the table's.

Estimate bits (:class:`EstimateFlag`, docs/estimate.md) start at 4096, above every table bit,
so one mask holds both: an estimated sample's ``flags`` is the OR of the table cell's bits and
its own.

Array code uses the plain-``int`` names (``PRESSURE``, ``FLAG_OUT_OF_TABLE``, ...): NumPy treats
an ``IntFlag`` member as int64 and would widen an int32 ``limits`` array it is combined with.
"""

from __future__ import annotations

from enum import IntFlag
from typing import Final

__all__ = [
    "BACKWARDS",
    "ESTIMATE_BITS",
    "FLAG_LOW_SPEED",
    "FLAG_MISSING_INPUT",
    "FLAG_NAMES",
    "FLAG_NOT_FINITE",
    "FLAG_OUT_OF_TABLE",
    "FLAG_PTO",
    "FLAG_SLIP_EXTRAPOLATED",
    "FLAG_SLIP_OUT_OF_DOMAIN",
    "FLAG_UNREACHABLE",
    "LIMIT_BITS",
    "MASKING_TABLE_BITS",
    "MODE_MISMATCH",
    "NET_CLAMP",
    "NOT_CONVERGED",
    "NOT_MONOTONE",
    "PRESSURE",
    "STAGE_OVERLAP",
    "TABLE_BITS",
    "U1_SPEED",
    "U2_SPEED",
    "WHEEL_TORQUE",
    "EstimateFlag",
    "Limit",
    "describe",
    "limit_names",
]


class Limit(IntFlag):
    """The bits of a table point's ``limits`` (and of an inverse-table cell's)."""

    U1_SPEED = 1
    U2_SPEED = 2
    PRESSURE = 4
    WHEEL_TORQUE = 8
    NET_CLAMP = 16
    BACKWARDS = 32
    STAGE_OVERLAP = 64
    NOT_CONVERGED = 128
    MODE_MISMATCH = 256
    #: omega_pin not monotone along the stage's sweep at this point: the inverse is ambiguous there
    NOT_MONOTONE = 512


class EstimateFlag(IntFlag):
    """The estimate's own bits of a sample's ``flags`` (above every table bit)."""

    OUT_OF_TABLE = 1 << 12
    UNREACHABLE = 1 << 13
    LOW_SPEED = 1 << 14
    PTO = 1 << 15
    MISSING_INPUT = 1 << 16
    SLIP_EXTRAPOLATED = 1 << 17
    SLIP_OUT_OF_DOMAIN = 1 << 18
    NOT_FINITE = 1 << 19


U1_SPEED: Final[int] = Limit.U1_SPEED.value
U2_SPEED: Final[int] = Limit.U2_SPEED.value
PRESSURE: Final[int] = Limit.PRESSURE.value
WHEEL_TORQUE: Final[int] = Limit.WHEEL_TORQUE.value
NET_CLAMP: Final[int] = Limit.NET_CLAMP.value
BACKWARDS: Final[int] = Limit.BACKWARDS.value
STAGE_OVERLAP: Final[int] = Limit.STAGE_OVERLAP.value
NOT_CONVERGED: Final[int] = Limit.NOT_CONVERGED.value
MODE_MISMATCH: Final[int] = Limit.MODE_MISMATCH.value
NOT_MONOTONE: Final[int] = Limit.NOT_MONOTONE.value

#: The bits that mean a limit branch changed the state (the point is "limited").
LIMIT_BITS: Final[int] = U1_SPEED | U2_SPEED | PRESSURE | WHEEL_TORQUE
#: Every bit the tables may set (1..2048 are reserved for them).
TABLE_BITS: Final[int] = (1 << 12) - 1

FLAG_OUT_OF_TABLE: Final[int] = EstimateFlag.OUT_OF_TABLE.value
FLAG_UNREACHABLE: Final[int] = EstimateFlag.UNREACHABLE.value
FLAG_LOW_SPEED: Final[int] = EstimateFlag.LOW_SPEED.value
FLAG_PTO: Final[int] = EstimateFlag.PTO.value
FLAG_MISSING_INPUT: Final[int] = EstimateFlag.MISSING_INPUT.value
FLAG_SLIP_EXTRAPOLATED: Final[int] = EstimateFlag.SLIP_EXTRAPOLATED.value
FLAG_SLIP_OUT_OF_DOMAIN: Final[int] = EstimateFlag.SLIP_OUT_OF_DOMAIN.value
FLAG_NOT_FINITE: Final[int] = EstimateFlag.NOT_FINITE.value
#: Every bit the estimate sets itself.
ESTIMATE_BITS: Final[int] = sum(f.value for f in EstimateFlag)

#: Table bits that mask an estimated sample: a limit acted, the pinion turned backwards, no
#: convergence, no physical solution, or an ambiguous inverse (bit 512). Bit 16 (a net input at its
#: map's edge) and bit 64 (lower stage kept) only inform.
MASKING_TABLE_BITS: Final[int] = LIMIT_BITS | BACKWARDS | NOT_CONVERGED | MODE_MISMATCH | NOT_MONOTONE

#: table bit -> short description (the bits the solver and the inverse table set).
FLAG_NAMES: dict[int, str] = {
    U1_SPEED: "U1 speed limit acted: |omega_u1| clamped to omega_u1_max, efficiencies re-evaluated",
    U2_SPEED: "U2 speed limit acted: |omega_u2| clamped to omega_u2_max, efficiencies re-evaluated",
    PRESSURE: "pressure limit acted: transmitted engine torque reduced until |p| = p_max",
    WHEEL_TORQUE: "wheel-torque limit acted: mechanical outputs recalculated at T_wheels_max, pressure limited",
    NET_CLAMP: "an efficiency-net input was outside its map's domain and was clamped to it",
    BACKWARDS: "the pinion turns backwards (against the stage's forward direction)",
    STAGE_OVERLAP: "inverse table: two stages reach this pinion speed; the lower stage is kept",
    NOT_CONVERGED: "the iteration reached max_iter without meeting the stopping rule",
    MODE_MISMATCH: "a power direction of the solved state contradicts the mode fixed from the loss-free solution"
    " (U1 pump/motor, OG, or a planetary member); the static model has no consistent solution there",
    NOT_MONOTONE: "omega_pin not monotone along the sweep: inverse ambiguous (a fold of light overrun near"
    " geared neutral; the point keeps its solved values, the inverse keeps the first lam along the sweep)",
}


def limit_names() -> dict[int, str]:
    """table bit -> its constant name (``PRESSURE``, ...), for every bit of :data:`FLAG_NAMES`."""
    return {bit: Limit(bit).name or f"bit{bit}" for bit in FLAG_NAMES}


def describe(bits: int) -> list[str]:
    """The descriptions of the table bits set in ``bits`` (lowest bit first)."""
    return [name for bit, name in FLAG_NAMES.items() if int(bits) & bit]
