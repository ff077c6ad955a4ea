"""Hydrostatic units: synthetic efficiency maps, shallow nets, Levenberg-Marquardt training."""
