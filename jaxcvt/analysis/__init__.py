"""Validation metrics, rainflow load spectra, force-speed maps, classification, figures."""
