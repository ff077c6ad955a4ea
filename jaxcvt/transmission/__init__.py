"""Kinematics and statics of the OG, planetary set and HST; the per-point convergence loop.

Public API (relied on by :mod:`jaxcvt.tables`):

* :func:`~jaxcvt.transmission.layout.resolve_stages` - stages with clutch ratios from synchronism;
* :func:`~jaxcvt.transmission.model.make_model`, :class:`~jaxcvt.transmission.model.Model`,
  :func:`~jaxcvt.transmission.model.solve_point`, :class:`~jaxcvt.transmission.model.PointState`;
* :func:`~jaxcvt.transmission.reference.solve_point_reference` - plain-Python reference;
* :mod:`~jaxcvt.transmission.flags` - the ``limits`` bits;
* :mod:`~jaxcvt.transmission.summary` - ``model_summary`` and loss-free derived figures.
"""

from jaxcvt.transmission.flags import FLAG_NAMES
from jaxcvt.transmission.layout import ResolvedStage, resolve_stages
from jaxcvt.transmission.model import Model, PointState, make_model, solve_point
from jaxcvt.transmission.reference import solve_point_reference
from jaxcvt.transmission.summary import (
    lossless_pinion_speed,
    model_summary,
    shift_speeds,
    top_speed,
)

__all__ = [
    "FLAG_NAMES",
    "Model",
    "PointState",
    "ResolvedStage",
    "lossless_pinion_speed",
    "make_model",
    "model_summary",
    "resolve_stages",
    "shift_speeds",
    "solve_point",
    "solve_point_reference",
    "top_speed",
]
