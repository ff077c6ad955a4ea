"""Kinematics and statics of the OG, planetary set and HST; the per-point convergence loop."""
