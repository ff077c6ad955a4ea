"""Fitting machine parameters to an instrumented session, and the drawbar-force uncertainty budget.

``space``: the calibratable keys, their ranges and the free-parameter embedding; ``diff``: the drawbar
force as a differentiable JAX function of them (docs/calibrate.md).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["enable_compilation_cache"]


def enable_compilation_cache() -> Path:
    """Keep JAX's compiled programs on disk (``$JAXCVT_JAX_CACHE``, default ``~/.cache/jaxcvt/jax``): the exact
    Jacobian takes a minute to compile on a small CPU, a later process loads it instead (docs/calibrate.md#speed)."""
    import jax

    path = Path(os.environ.get("JAXCVT_JAX_CACHE") or Path.home() / ".cache" / "jaxcvt" / "jax")
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return path
