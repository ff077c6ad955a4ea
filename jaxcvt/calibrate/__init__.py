"""Fitting machine parameters to an instrumented session, and the drawbar-force uncertainty budget.

``space``: the calibratable keys, their ranges and the free-parameter embedding; ``diff``: the drawbar
force as a differentiable JAX function of them (docs/calibrate.md).
"""
