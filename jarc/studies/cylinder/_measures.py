"""What the cylinder study measures on a rollout beyond `jarc.cylinder_metrics`."""

import math

import numpy as np

from jarc import CylinderARCGains, Rollout, cylinder_metrics


def metrics_dict(rollout: Rollout, reference, t0=0.0, t1=math.inf) -> dict[str, float]:
    """`jarc.cylinder_metrics` of one (unbatched) rollout as Python floats."""
    return {k: float(v) for k, v in cylinder_metrics(rollout, reference, t0, t1).items()}


def theta_bound_fraction(rollout: Rollout, gains: CylinderARCGains) -> list[float]:
    """Fraction of samples each $\\hat\\theta_i$ sits on a projection bound."""
    out = []
    for i in range(7):
        th = np.asarray(rollout.signals[f"theta_hat_{i + 1}"])
        lo, hi = float(gains.theta_min[i]), float(gains.theta_max[i])
        span = hi - lo
        out.append(float(np.mean((th <= lo + 1e-9 * span) | (th >= hi - 1e-9 * span))))
    return out
