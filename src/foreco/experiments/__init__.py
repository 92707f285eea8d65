"""Experiments: forecast accuracy, controlled losses, the demo, metrics, plots and reports.

Submodules are imported on demand (plots load matplotlib lazily).
"""
