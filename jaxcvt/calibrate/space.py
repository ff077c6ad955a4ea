"""The calibration parameter space: which keys can be fitted, their ranges, and the free-parameter embedding.

Every calibratable number is one entry of a flat vector ``theta`` (:data:`FLAT_KEYS`, dotted TOML paths);
a fit moves a few *free* parameters ``x``, each either one flat entry or a documented combination of several
that the data cannot tell apart (docs/calibrate.md#what-the-data-can-identify):

* ``hydrostatic.loss_scale.vol`` / ``.mec``: one shared scale per kind for both units (both move together);
* ``parasitic.beta_0``: the sum of the three Eq. (3) intercepts (split in proportion to the file's values).

``theta(x) = prior + A (x - x0)``: linear, so the Jacobian in ``x`` is the one in ``theta`` times ``A``.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from jaxtyping import Float

from jaxcvt.config import Params, load_params_text
from jaxcvt.errors import ConfigError

__all__ = [
    "DEFAULT_FREE",
    "FLAT_KEYS",
    "KNOWN_ANSWER_EDITS",
    "FreeSpace",
    "apply_flat",
    "coarse_grid_text",
    "flat_prior",
    "free_space",
    "known_answer_text",
    "known_free_keys",
]

#: The flat calibration vector, in this order (dotted TOML paths).
FLAT_KEYS: tuple[str, ...] = (
    "hydrostatic.loss_scale.vol_u1",
    "hydrostatic.loss_scale.mec_u1",
    "hydrostatic.loss_scale.vol_u2",
    "hydrostatic.loss_scale.mec_u2",
    "transmission.eta_OG",
    "transmission.eta_gw",
    "driveline.eta_m",
    "parasitic.precharge.beta_0",
    "parasitic.lube.beta_0",
    "parasitic.cooling.beta_0",
    "driveline.rolling_radius_rear",
    "traction.E",
    "traction.F",
    "traction.G",
    "traction.H",
)
IDX = {k: i for i, k in enumerate(FLAT_KEYS)}

#: Free keys that combine flat entries the data cannot separate (docs/calibrate.md#what-the-data-can-identify).
GROUPS: dict[str, tuple[str, ...]] = {
    "hydrostatic.loss_scale.vol": ("hydrostatic.loss_scale.vol_u1", "hydrostatic.loss_scale.vol_u2"),
    "hydrostatic.loss_scale.mec": ("hydrostatic.loss_scale.mec_u1", "hydrostatic.loss_scale.mec_u2"),
    "parasitic.beta_0": ("parasitic.precharge.beta_0", "parasitic.lube.beta_0", "parasitic.cooling.beta_0"),
}

#: The default free set: one scale per loss kind, the planetary mesh efficiency and the parasitic sum.
DEFAULT_FREE: tuple[str, ...] = (
    "hydrostatic.loss_scale.vol",
    "hydrostatic.loss_scale.mec",
    "transmission.eta_gw",
    "parasitic.beta_0",
)

#: Absolute calibration ranges (file units = SI here); ``None``: relative to the prior (see _bounds).
_ABS_RANGE: dict[str, tuple[float, float]] = {
    "hydrostatic.loss_scale": (0.3, 3.0),
    "transmission.eta_OG": (0.85, 1.0),
    "transmission.eta_gw": (0.85, 1.0),
    "driveline.eta_m": (0.85, 1.0),
}
#: beta_0: the prior +- this many watts (per intercept; the sum gets the same band).
BETA_0_BAND_W = 10_000.0
#: rolling radius: the prior +- this fraction; traction coefficients: +- this fraction of |prior|.
RADIUS_BAND = 0.10
TRACTION_BAND = 0.50


def _get(params: Params, dotted: str) -> float:
    obj: Any = params
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return float(obj)


def flat_prior(params: Params) -> Float[np.ndarray, " P"]:
    """The flat calibration vector of a parameter set (SI)."""
    return np.asarray([_get(params, k) for k in FLAT_KEYS], dtype=np.float64)


def _bounds(key: str, prior: float) -> tuple[float, float]:
    for prefix, band in _ABS_RANGE.items():
        if key.startswith(prefix):
            return min(band[0], prior), max(band[1], prior)
    if key.startswith("parasitic."):
        return prior - BETA_0_BAND_W, prior + BETA_0_BAND_W
    if key == "driveline.rolling_radius_rear":
        return prior * (1 - RADIUS_BAND), prior * (1 + RADIUS_BAND)
    half = TRACTION_BAND * max(abs(prior), 1e-3)
    return prior - half, prior + half


def known_free_keys() -> tuple[str, ...]:
    return (*GROUPS, *FLAT_KEYS)


@dataclass(frozen=True)
class FreeSpace:
    """The free parameters of one fit and their embedding ``theta = prior + A (x - x0)``."""

    keys: tuple[str, ...]
    prior: Float[np.ndarray, " P"]
    A: Float[np.ndarray, "P n"]
    x0: Float[np.ndarray, " n"]
    lower: Float[np.ndarray, " n"]
    upper: Float[np.ndarray, " n"]

    def theta(self, x: Float[np.ndarray, " n"]) -> Float[np.ndarray, " P"]:
        return self.prior + self.A @ (np.asarray(x, dtype=np.float64) - self.x0)

    @property
    def n(self) -> int:
        return len(self.keys)


def free_space(params: Params, free: Sequence[str] | None = None) -> FreeSpace:
    """The embedding of the free keys ``free`` (default :data:`DEFAULT_FREE`); an unknown key is an error.

    A flat key and a group that contains it cannot both be free (they would be one direction twice).
    """
    keys = tuple(DEFAULT_FREE if free is None else free)
    if not keys:
        raise ConfigError("calibrate: --free names no parameter; give at least one key")
    known = known_free_keys()
    for k in keys:
        if k not in known:
            hint = ""
            if re.fullmatch(r"[A-Za-z_][\w.\[\]]*", k):
                hint = " (it is not a calibratable parameter)"
            raise ConfigError(
                f"calibrate: --free key {k!r} does not exist or is not calibratable{hint}; "
                f"calibratable keys: {', '.join(known)}"
            )
    if len(set(keys)) != len(keys):
        raise ConfigError(f"calibrate: --free names a key twice: {', '.join(keys)}")
    covered: dict[str, str] = {}
    for k in keys:
        for member in GROUPS.get(k, (k,)):
            if member in covered:
                raise ConfigError(f"calibrate: --free keys {covered[member]!r} and {k!r} both move {member}")
            covered[member] = k
    prior = flat_prior(params)
    A = np.zeros((len(FLAT_KEYS), len(keys)))
    x0 = np.zeros(len(keys))
    lo = np.zeros(len(keys))
    hi = np.zeros(len(keys))
    for j, k in enumerate(keys):
        members = GROUPS.get(k, (k,))
        vals = prior[[IDX[m] for m in members]]
        if k == "parasitic.beta_0":
            total = float(vals.sum())
            weights = vals / total if total != 0.0 else np.full(len(members), 1.0 / len(members))
            x0[j] = total
            lo[j], hi[j] = total - BETA_0_BAND_W, total + BETA_0_BAND_W
        else:
            weights = np.ones(len(members))
            x0[j] = float(vals.mean())
            b = np.asarray([_bounds(m, float(v)) for m, v in zip(members, vals, strict=True)])
            # both units stay inside their own ranges while they move together
            lo[j] = x0[j] + float(np.max(b[:, 0] - vals))
            hi[j] = x0[j] + float(np.min(b[:, 1] - vals))
        for m, w in zip(members, weights, strict=True):
            A[IDX[m], j] = w
    return FreeSpace(keys, prior, A, x0, lo, hi)


def apply_flat(params: Params, theta: Float[np.ndarray, " P"], comments: dict[str, str] | None = None) -> Params:
    """``params`` with the flat vector ``theta`` written into its text (see :func:`edit_toml`), re-read."""
    text = params.text
    prior = flat_prior(params)
    for key, new, old in zip(FLAT_KEYS, theta, prior, strict=True):
        if float(new) != float(old) or (comments and key in comments):
            text = edit_toml(text, key, float(new), (comments or {}).get(key, ""))
    return dataclasses.replace(load_params_text(text, params.source), source=params.source)


_HEADER = re.compile(r"^\s*\[([^\[\]]+)\]\s*(#.*)?$")


def edit_toml(text: str, dotted: str, value: float, comment: str = "") -> str:
    """``text`` with the key ``dotted`` (``section.sub.key``) set to ``value``; the section or key is added
    where the file has none. ``comment`` replaces the line's comment."""
    section, key = dotted.rsplit(".", 1)
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines[-1] += "\n"
    tail = f"  # {comment}" if comment else ""
    new_line = f"{key} = {value!r}{tail}\n"
    start = None
    for i, line in enumerate(lines):
        m = _HEADER.match(line)
        if m and m.group(1).strip() == section:
            start = i
            break
    if start is None:
        return "".join(lines) + f"\n[{section}]\n{new_line}"
    end = len(lines)
    for i in range(start + 1, len(lines)):
        if lines[i].lstrip().startswith("["):
            end = i
            break
    for i in range(start + 1, end):
        if re.match(rf"\s*{re.escape(key)}\s*=", lines[i]):
            old_comment = lines[i].split("#", 1)[1].strip() if "#" in lines[i] else ""
            keep = f"  # {comment}" if comment else (f"  # {old_comment}" if old_comment else "")
            lines[i] = f"{key} = {value!r}{keep}\n"
            return "".join(lines)
    lines.insert(start + 1, new_line)
    return "".join(lines)


#: The "true" machine of the known-answer experiment (docs/calibrate.md#a-known-answer): leakage scale 1.6,
#: mechanical loss scale 1.3, eta_gw 0.955, precharge beta_0 +40 %, as edits of tables/default.toml's text.
KNOWN_ANSWER_EDITS: tuple[tuple[str, str], ...] = (
    ("vol_u1 = 1.0", "vol_u1 = 1.6"),
    ("vol_u2 = 1.0", "vol_u2 = 1.6"),
    ("mec_u1 = 1.0", "mec_u1 = 1.3"),
    ("mec_u2 = 1.0", "mec_u2 = 1.3"),
    ("eta_gw = 0.97 ", "eta_gw = 0.955 "),
    ("beta_0 = 5063 ", "beta_0 = 7088.2 "),
)


def known_answer_text(text: str) -> str:
    """``text`` (the default parameter file) with the known-answer machine's values; each edited line must
    occur exactly once, or the default file has changed under the experiment."""
    for old, new in KNOWN_ANSWER_EDITS:
        if text.count(old) != 1:
            raise ConfigError(
                f"known-answer machine: {old!r} occurs {text.count(old)} times in the parameter text (expected once)"
            )
        text = text.replace(old, new)
    return text


def coarse_grid_text(text: str) -> str:
    """``text`` with the 41 x 41 x 81 grid the calibration experiments use (a table in seconds, not minutes)."""
    for key, value in (("n_T", 41), ("n_omega", 41), ("n_lam_half", 40)):
        text, n = re.subn(rf"(?m)^{key} = \S+", f"{key} = {value}", text)
        if n != 1:
            raise ConfigError(f"coarse grid: '{key} = ...' occurs {n} times in the parameter text (expected once)")
    return text
