"""Test configuration: float64 everywhere (validation runs), strict rank promotion (an implicit
broadcast between arrays of different rank is an error, as in diffrax's tests), headless
matplotlib, JAX's persistent compilation cache, the longest checks first."""

import jax
import matplotlib

from jarc.cli._common import start_compilation_cache


jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
matplotlib.use("Agg")

# The command line's cache (`$JARC_COMPILATION_CACHE`, default
# `~/.cache/jarc/jax-compilation-cache`; `off` turns it off), which the tests' `jarc`
# subprocesses use too: a second test run reads most of its programs back instead of compiling
# them, and within one run the two xdist workers and the subprocesses share what either
# compiled first. On a clean CI machine only that sharing is left (see README, Performance).
start_compilation_cache(None)


# The longest tests (the two quick seed reproductions, the tuner's command line and its
# refinement: 50-190 s each on 2 cores) start first, so that none of them, collected late
# (alphabetically), ends alone on one worker of `-n 2`.
_LONGEST = (
    "test_quarter_car_study.py",
    "test_cylinder_claims.py",
    "test_tuning_cli.py",
    "test_tuning_stability.py",
)


def pytest_collection_modifyitems(items):
    items.sort(key=lambda item: item.path.name not in _LONGEST)
