"""`tuning.experiments.pareto_front`, `hypervolume_2d` and `dominates` against brute force: every pair
compared for the front, and the dominated area counted on a fine raster."""

import numpy as np
import pytest

from tuning.experiments import dominates, hypervolume_2d, pareto_front


def _brute_front(points):
    keep = []
    for i, a in enumerate(points):
        if not np.all(np.isfinite(a)):
            continue
        if not any(
            np.all(np.isfinite(b)) and np.all(b <= a) and np.any(b < a)
            for j, b in enumerate(points)
            if j != i
        ):
            keep.append(i)
    return sorted(keep)


def _raster_area(points, reference, cells=800):
    # the fraction of cell centres of [0, ref] that some point dominates, times the box's area
    xs = (np.arange(cells) + 0.5) / cells * reference[0]
    ys = (np.arange(cells) + 0.5) / cells * reference[1]
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    covered = np.zeros_like(X, dtype=bool)
    for x, y in points:
        if np.isfinite(x) and np.isfinite(y):
            covered |= (X >= x) & (Y >= y)
    return covered.mean() * reference[0] * reference[1]


def test_a_single_point_dominates_its_rectangle_and_the_staircase_adds_up():
    assert hypervolume_2d([[1.0, 2.0]], [3.0, 5.0]) == pytest.approx(2.0 * 3.0)
    # two points: (1, 3) and (2, 1) against (4, 4): 3 x 1 + 2 x 2 (the strips below each)
    assert hypervolume_2d([[1.0, 3.0], [2.0, 1.0]], [4.0, 4.0]) == pytest.approx(7.0)
    # a point at or beyond the reference in either cost adds nothing
    assert hypervolume_2d([[4.0, 1.0], [1.0, 4.0]], [4.0, 4.0]) == 0.0
    assert hypervolume_2d([[np.nan, 1.0]], [4.0, 4.0]) == 0.0


@pytest.mark.parametrize("seed", range(5))
def test_front_and_hypervolume_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    points = rng.uniform(0.0, 1.0, size=(25, 2))
    points[3] = points[7]  # a duplicate: both kept when on the front
    points[11, 0] = np.inf  # a failed design
    front = pareto_front(points)
    assert sorted(front) == _brute_front(points)
    firsts = [points[i, 0] for i in front]
    assert firsts == sorted(firsts)
    reference = np.array([1.1, 1.1])
    exact = hypervolume_2d(points, reference)
    # the raster's error is at most the front's perimeter times a cell
    assert exact == pytest.approx(_raster_area(points, reference), abs=4 * 1.1 / 800 * 2.2)
    # the front alone carries the whole area
    assert hypervolume_2d(points[front], reference) == pytest.approx(exact)


def test_dominates():
    assert dominates([1.0, 1.0], [1.0, 2.0])
    assert not dominates([1.0, 2.0], [1.0, 2.0])  # equal: neither dominates
    assert not dominates([0.5, 3.0], [1.0, 2.0])
    assert not dominates([np.nan, 0.0], [1.0, 2.0])


def test_bad_points_are_named():
    with pytest.raises(ValueError, match=r"points must have shape \(n, 2\).*\(3,\)"):
        pareto_front([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="reference must be two finite costs"):
        hypervolume_2d([[1.0, 1.0]], [1.0, np.inf])
