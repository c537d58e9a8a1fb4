"""Test configuration: float64 everywhere (validation runs), headless matplotlib."""

import jax
import matplotlib


jax.config.update("jax_enable_x64", True)
matplotlib.use("Agg")
