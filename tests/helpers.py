"""Helpers shared by the tests (imported as `from helpers import ...`; pytest puts `tests/` on
the path)."""

import numpy as np

from jarc.studies import quarter_car


def max_relative_error(a, b) -> float:
    """max |a - b| / max |b|: the worst entry's error relative to the reference's scale."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def high_frequency_force(rollout, settle: float = 0.1) -> float:
    """RMS of the true actuator force in the 70-150 Hz band (N), after `settle` s."""
    return float(quarter_car.high_frequency_content(rollout, band=(70.0, 150.0), settle=settle))
