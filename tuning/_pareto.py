"""Two-objective fronts: the non-dominated set of designs scored on two costs (both
minimised) and its hypervolume, for tracking-versus-communication trade-offs."""

import numpy as np


def _points(points) -> np.ndarray:
    array = np.asarray(points, dtype=float)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(
            f"points must have shape (n, 2) (two costs per design), got shape {array.shape}"
        )
    return array


def pareto_front(points) -> list[int]:
    """The indices of the designs no other design dominates, both costs minimised: point $i$ is
    dominated when some $j$ is no worse in both costs and better in one. A point with a
    non-finite cost (a failed design) is never on the front. Equal points are all kept.

    **Arguments:** `points` (shape `(n, 2)`, e.g. mean transmissions/s and mean $\\int z_1^2$).

    **Returns:** the front's indices in increasing order of the first cost (then the second).
    """
    array = _points(points)
    finite = np.all(np.isfinite(array), axis=1)
    keep = []
    for i in np.flatnonzero(finite):
        a = array[i]
        others = array[finite]
        dominated = np.any(np.all(others <= a, axis=1) & np.any(others < a, axis=1))
        if not dominated:
            keep.append(int(i))
    return sorted(keep, key=lambda i: (array[i, 0], array[i, 1]))


def hypervolume_2d(points, reference) -> float:
    """The area dominated by `points` and bounded by `reference`, both costs minimised: the
    measure of $\\{y : \\exists p,\\ p \\le y \\le r\\}$ (the 2-D hypervolume indicator).
    Points not strictly better than the reference in both costs add nothing; non-finite ones
    are ignored. In the costs' units multiplied (e.g. mm^2 s x 1/s).

    **Arguments:** `points` (shape `(n, 2)`), `reference` (two finite costs, e.g. 1.1x a
    baseline design's).

    **Returns:** the area (0.0 when no point is better than the reference in both costs).
    """
    array = _points(points)
    ref = np.asarray(reference, dtype=float)
    if ref.shape != (2,) or not np.all(np.isfinite(ref)):
        raise ValueError(f"reference must be two finite costs, got {reference!r}")
    inside = array[np.all(np.isfinite(array), axis=1) & np.all(array < ref, axis=1)]
    if len(inside) == 0:
        return 0.0
    front = inside[pareto_front(inside)]
    # sweep in increasing first cost: each front point adds the strip up to the next one's
    area, ceiling = 0.0, ref[1]
    for x, y in front:
        if y < ceiling:
            area += (ref[0] - x) * (ceiling - y)
            ceiling = y
    return float(area)


def dominates(a, b) -> bool:
    """Whether design `a` dominates design `b` (two costs each, minimised): no worse in both
    and better in at least one."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return bool(np.all(np.isfinite(a)) and np.all(a <= b) and np.any(a < b))
