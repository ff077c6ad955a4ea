"""Limit and status bits stored per point in the ``limits`` bitmask (model-notes section 9).

A point's ``limits`` is the OR of the bits below. Bits 1-8 say which limit branch of the
seed's Fig. A3 acted (the point then stores the limited state and ``T_ice_effective``);
16 and 32 are warnings about the point; 64 is set only by the inverse table; 128 says the
iteration hit its cap. 256 is an extension of the issue's list: the converged state's power
directions contradict the modes chosen from the loss-free solution (in the default: overrun near
geared neutral, where the recirculating path self-locks); such a point is not physical.
"""

from __future__ import annotations

__all__ = [
    "BACKWARDS",
    "FLAG_NAMES",
    "LIMIT_BITS",
    "MODE_MISMATCH",
    "NET_CLAMP",
    "NOT_CONVERGED",
    "PRESSURE",
    "STAGE_OVERLAP",
    "U1_SPEED",
    "U2_SPEED",
    "WHEEL_TORQUE",
    "describe",
]

U1_SPEED = 1
U2_SPEED = 2
PRESSURE = 4
WHEEL_TORQUE = 8
NET_CLAMP = 16
BACKWARDS = 32
STAGE_OVERLAP = 64
NOT_CONVERGED = 128
MODE_MISMATCH = 256

#: The bits that mean a limit branch changed the state (the point is "limited").
LIMIT_BITS = U1_SPEED | U2_SPEED | PRESSURE | WHEEL_TORQUE

#: bit -> short description.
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
}


def describe(bits: int) -> list[str]:
    """The descriptions of the bits set in ``bits`` (lowest bit first)."""
    return [name for bit, name in FLAG_NAMES.items() if int(bits) & bit]
