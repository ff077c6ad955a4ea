"""Benchmark ``calibrate``: the fit of item 6 of docs/calibrate.md, and ``sensitivity``.

30 minutes of training data (FT1, FD1, RT1, 10 minutes each, simulated with a "true" machine that differs
from the default in its loss scales, eta_gw and the precharge intercept), 8 free parameters (the four
loss scales one by one, eta_OG, eta_gw, eta_m, the parasitic sum), fitted to the default machine on a
coarse table grid (41 x 41 x 81: the table only gives the secant's start and the masks; the fit itself
runs on the direct solver). ``calibrate_s``: loading the sessions (decode, preprocess, estimate) plus the
fit, compile included (a fresh process; ``compilation_cache`` says whether JAX's on-disk cache of compiled
programs already held them); ``jacobian_s``: the time spent in the exact Jacobian;
``sensitivity_s``: ``jaxcvt sensitivity``'s computation in the same process (its compile included).
``--quick``: 2-minute missions.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import jax

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / ".cache" / "tables"
FREE = (
    "hydrostatic.loss_scale.vol_u1",
    "hydrostatic.loss_scale.vol_u2",
    "hydrostatic.loss_scale.mec_u1",
    "hydrostatic.loss_scale.mec_u2",
    "transmission.eta_OG",
    "transmission.eta_gw",
    "driveline.eta_m",
    "parasitic.beta_0",
)


def run(quick: bool = False) -> dict[str, Any]:
    jax.config.update("jax_enable_x64", True)
    from jaxcvt.calibrate import enable_compilation_cache
    from jaxcvt.calibrate.fit import fit, load_session
    from jaxcvt.calibrate.sensitivity import sensitivity
    from jaxcvt.calibrate.space import coarse_grid_text, known_answer_text
    from jaxcvt.config import DEFAULT_PARAMS_PATH, load_params, load_params_text
    from jaxcvt.sim.run import simulate
    from jaxcvt.tables.build import build_or_load_cached

    cache = enable_compilation_cache()
    warm_cache = any(cache.iterdir())
    minutes = 2.0 if quick else 10.0
    text = DEFAULT_PARAMS_PATH.read_text()
    true_params = load_params_text(known_answer_text(text), "true machine")
    prior = load_params_text(coarse_grid_text(text), "default machine, coarse grid")
    table = build_or_load_cached(prior, CACHE, progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        runs = []
        for mission, seed in (("FT1", 1), ("FD1", 2), ("RT1", 3)):
            simulate(mission, true_params, Path(tmp) / mission, minutes=minutes, seed=seed)
            runs.append((Path(tmp) / mission / f"{mission}.blf", Path(tmp) / mission / f"{mission}.wft.csv"))
        t0 = time.perf_counter()
        sessions = [load_session(log, wft, prior, table) for log, wft in runs]
        load_s = time.perf_counter() - t0
        result = fit(sessions, prior, FREE)
        calibrate_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    sens = sensitivity(load_params())
    sensitivity_s = time.perf_counter() - t1
    return {
        "calibrate_s": round(calibrate_s, 3),
        "load_s": round(load_s, 3),
        "fit_s": round(result.calibrate_s, 3),
        "jacobian_s": round(result.jacobian_s, 3),
        "samples": result.samples,
        "free_params": len(FREE),
        "iterations": result.iterations,
        "converged": result.converged,
        "training_minutes": 3 * minutes,
        "sensitivity_s": round(sensitivity_s, 3),
        "sensitivity_top": [r["key"] for r in sens["ranking"][:3]],
        "compilation_cache": "warm" if warm_cache else "cold",
        "goal": "calibrate_s <= 60 s (30 min, 8 free), sensitivity_s <= 20 s, on the 2-core machine",
    }
