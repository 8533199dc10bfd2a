"""Analyses of run outputs (pure numpy/jax functions of snapshot and series arrays)."""
from .series import cycle_means, dominant_frequency, height_histogram, summarize_run

__all__ = ["cycle_means", "dominant_frequency", "height_histogram", "summarize_run"]
