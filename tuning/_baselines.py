"""Derivative-free baselines for the tuner: random search, CMA-ES (pycma) and a two-gain grid.
Each minimises a validation loss over the box of a `GainSpace` and counts its budget in
evaluations, rollouts and wall seconds."""

import dataclasses
import math
import time
import warnings

import jax
import numpy as np


@dataclasses.dataclass(frozen=True)
class SearchResult:
    """What a baseline search found.

    **Fields:**

    - `best_z`: the tuning vector with the lowest validation loss (NumPy, shape
        `(space.size,)`, the space's coordinates; `space.from_vector(best_z, base_gains)` gives
        the gains).
    - `best_loss`: its validation loss.
    - `evaluations`: calls of `val_loss`.
    - `rollouts`: `members` x `evaluations`, the simulator's forward rollouts (the budget to
        compare with a gradient method's).
    - `seconds`: wall time of the search, `val_loss`'s compilation included.
    - `history`: one dict per evaluation, in order: `evaluation` (0, 1, ...), `z` (list of
        floats), `loss` (float; non-finite where `val_loss` was), `best_loss` (the best so far),
        `seconds` (wall time since the search started when its value was known: the anytime
        curve).
    """

    best_z: np.ndarray
    best_loss: float
    evaluations: int
    rollouts: int
    seconds: float
    history: list


def _check_count(name: str, value, minimum: int, what: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum} ({what}), got {value!r}")


def _check_inside(space, z, name: str) -> np.ndarray:
    lower, upper = space.coordinate_bounds()
    z = np.asarray(z, dtype=float)
    if z.shape != (space.size,):
        raise ValueError(f"{name} must have shape ({space.size},) (one per gain), got {z.shape}")
    outside = [
        f"{n} = {v:.6g}" for n, v, lo, hi in zip(space.names, z, lower, upper) if not lo <= v <= hi
    ]
    if outside:
        raise ValueError(
            f"{name} lies outside the space's bounds (in its coordinates: log of the gain for a "
            f"gain in log coordinates) at {outside}; project it with space.project first"
        )
    return z


def _check_seconds(max_seconds) -> None:
    if max_seconds is not None and not (
        isinstance(max_seconds, (int, float)) and math.isfinite(max_seconds) and max_seconds > 0
    ):
        raise ValueError(
            f"max_seconds must be None or a finite number > 0 (s), got {max_seconds!r}"
        )


class _Counter:
    """Calls `val_loss`, keeps the history and the best point, and says when the wall-time
    budget `max_seconds` is spent (never before the first evaluation)."""

    def __init__(self, val_loss, max_seconds=None):
        self.val_loss = val_loss
        self.history: list = []
        self.best_z: np.ndarray | None = None
        self.best_loss = math.inf
        self.start = time.perf_counter()
        self.max_seconds = max_seconds

    def out_of_time(self) -> bool:
        return (
            self.max_seconds is not None
            and bool(self.history)
            and time.perf_counter() - self.start >= self.max_seconds
        )

    def __call__(self, z) -> float:
        z = np.array(z, dtype=float)
        return self._record(z, float(self.val_loss(z)))

    def batch(self, val_losses, Z) -> list[float]:
        """Score the rows of `Z` in one call of the batched `val_losses`."""
        Z = np.asarray(Z, dtype=float)
        losses = np.asarray(val_losses(Z), dtype=float)
        return [self._record(z, float(loss)) for z, loss in zip(Z, losses)]

    def _record(self, z, loss: float) -> float:
        # a non-finite loss (a diverged design) is never the best
        if math.isfinite(loss) and (self.best_z is None or loss < self.best_loss):
            self.best_z, self.best_loss = z, loss
        self.history.append(
            {
                "evaluation": len(self.history),
                "z": z.tolist(),
                "loss": loss,
                "best_loss": self.best_loss,
                "seconds": time.perf_counter() - self.start,
            }
        )
        return loss

    def result(self, members: int) -> SearchResult:
        best_z = self.best_z
        if best_z is None:  # every loss was non-finite: report the first point
            best_z = np.asarray(self.history[0]["z"])
        return SearchResult(
            best_z=best_z,
            best_loss=self.best_loss,
            evaluations=len(self.history),
            rollouts=members * len(self.history),
            seconds=time.perf_counter() - self.start,
            history=self.history,
        )


def random_search(
    val_loss,
    space,
    *,
    candidates: int,
    key,
    z0=None,
    members: int = 1,
    max_seconds=None,
    val_losses=None,
    batch: int = 1,
):
    """Random search: `candidates` points drawn uniformly in the box of `space`'s bounds, in its
    coordinates (log-uniform for a gain in log coordinates), each scored by `val_loss`; with
    `z0` (the start, e.g. `space.to_vector(base_gains)`) it is candidate 0 and the other
    `candidates` - 1 are drawn.

    **Arguments:** `val_loss` (`val_loss(z) -> float`, $z$ a NumPy vector of shape
    `(space.size,)`: the validation loss, on fixed members), `space` (a `GainSpace`),
    `candidates` (>= 1 evaluations), `key` (a PRNG key or an integer seed: same key, same
    candidates), `z0` (optional start, inside the bounds), `members` (Monte Carlo members one
    `val_loss` call rolls out, for the `rollouts` count), `max_seconds` (a wall-time budget in
    s, compilation included: no candidate starts after it is spent, so `candidates` becomes an
    upper bound; None, the default, evaluates them all).

    **Returns:** a `SearchResult`.
    """
    _check_count("candidates", candidates, 1, "evaluations of val_loss")
    _check_count("members", members, 1, "rollouts per evaluation")
    _check_seconds(max_seconds)
    key = jax.random.key(key) if isinstance(key, int) else key
    lower, upper = space.coordinate_bounds()
    drawn = candidates if z0 is None else candidates - 1
    unit = np.asarray(jax.random.uniform(key, (drawn, space.size)), dtype=float)
    points = lower[None, :] + unit * (upper - lower)[None, :]
    if z0 is not None:
        points = np.concatenate([_check_inside(space, z0, "z0")[None, :], points])
    counter = _Counter(val_loss, max_seconds)
    if val_losses is None:
        for z in points:
            if counter.out_of_time():
                break
            counter(z)
        return counter.result(members)
    _check_count("batch", batch, 1, "candidates per call")
    for start in range(0, len(points), batch):
        if counter.out_of_time():
            break
        counter.batch(val_losses, points[start : start + batch])
    return counter.result(members)


def cma_search(
    val_loss,
    space,
    z0,
    *,
    budget_evaluations: int,
    sigma0: float = 0.3,
    seed: int,
    members: int = 1,
    max_seconds=None,
    val_losses=None,
    restarts: int = 0,
    popsize: int | None = None,
):
    """CMA-ES (Hansen's pycma, `cma.CMAEvolutionStrategy`) from `z0` within `space`'s box, by
    ask and tell, for at most `budget_evaluations` evaluations of the validation loss.

    The search runs in the space's coordinates with pycma's bound handling (`"bounds"`: the
    box, so every evaluated point lies inside it). The generation that would overrun the budget
    is evaluated only up to it (those points count for the best, not for the strategy), so a
    search that pycma does not stop early uses exactly `budget_evaluations`.

    At its strongest (`val_losses` and `restarts`): each generation's population is scored as
    one batch (`val_losses`, the batched validation loss of `tuning.validation_loss(...,
    batch=...)`: the population's members in a few wide calls), and when a run stops (pycma's
    own termination: tolerances, stagnation, a flat fitness) it restarts with a population
    twice as large from a uniformly random point in the box (IPOP-CMA-ES, Auger & Hansen
    2005), up to `restarts` times, while budget and time last; the best point over all runs is
    the result.

    **Arguments:** `val_loss` and `members` as in `random_search`; `space` (a `GainSpace`),
    `z0` (the first run's start, inside the bounds, shape `(space.size,)`),
    `budget_evaluations` (>= 1), `sigma0` (> 0: the initial step size in units of $z$; 0.3 is
    a ~35 % change of a gain in log coordinates), `seed` (>= 1: pycma's seed; it takes 0 to
    mean the clock; restart $r$ uses `seed + r` and draws its start from it), `max_seconds` (a
    wall-time budget in s, as in `random_search`: no generation starts after it is spent),
    `val_losses` (None: one point per call of `val_loss`), `restarts` (>= 0), `popsize`
    (the first run's population; default pycma's $4 + \\lfloor 3\\ln n\\rfloor$).

    **Returns:** a `SearchResult`.
    """
    import cma

    _check_count("budget_evaluations", budget_evaluations, 1, "evaluations of val_loss")
    _check_count("members", members, 1, "rollouts per evaluation")
    _check_count("seed", seed, 1, "pycma's random seed; 0 would mean the clock")
    if isinstance(restarts, bool) or not isinstance(restarts, int) or restarts < 0:
        raise ValueError(f"restarts must be an integer >= 0 (IPOP restarts), got {restarts!r}")
    if popsize is not None:
        _check_count("popsize", popsize, 2, "candidates per generation")
    _check_seconds(max_seconds)
    if not (isinstance(sigma0, (int, float)) and math.isfinite(sigma0) and sigma0 > 0):
        raise ValueError(f"sigma0 must be > 0 (step size in units of z), got {sigma0!r}")
    z0 = _check_inside(space, z0, "z0")
    lower, upper = space.coordinate_bounds()
    counter = _Counter(val_loss, max_seconds)
    start, population = z0, popsize
    for run in range(restarts + 1):
        left = budget_evaluations - len(counter.history)
        if left <= 0 or counter.out_of_time():
            break
        options = {
            "bounds": [lower.tolist(), upper.tolist()],
            "seed": seed + run,
            "maxfevals": left,
            "verbose": -9,
        }
        if population is not None:
            options["popsize"] = population
        with warnings.catch_warnings():
            # pycma warns about one-dimensional problems and about its own restarts
            warnings.simplefilter("ignore")
            strategy = cma.CMAEvolutionStrategy(start.tolist(), sigma0, options)
            population = strategy.popsize
            _generations(strategy, counter, val_losses, budget_evaluations)
        # IPOP: the next run twice as wide, from a random point of the box
        population = 2 * population
        rng = np.random.default_rng(seed + run + 1)
        start = lower + rng.uniform(size=space.size) * (upper - lower)
    return counter.result(members)


def _generations(strategy, counter, val_losses, budget_evaluations) -> None:
    """Ask and tell until pycma stops, the budget is spent or the time is up."""
    while not strategy.stop():
        if counter.out_of_time():
            break
        solutions = strategy.ask()
        left = budget_evaluations - len(counter.history)
        if val_losses is not None:
            losses = counter.batch(val_losses, np.asarray(solutions[:left]))
        else:
            losses = []
            for z in solutions[:left]:
                if counter.out_of_time():
                    break
                losses.append(counter(z))
        if len(losses) < len(solutions):  # out of budget mid-generation: not told
            break
        # pycma ranks the losses: a diverged design is just the worst
        strategy.tell(solutions, [f if math.isfinite(f) else 1e300 for f in losses])
        if len(counter.history) >= budget_evaluations:
            break


def grid_search(val_loss, space, *, points_per_axis: int, members: int = 1):
    """The full grid over a two-gain space, as seed 1's Fig. 16 maps its (p1, eps) plane:
    `points_per_axis` equally spaced values per gain from its lower to its upper bound in the
    space's coordinates (log-spaced for a gain in log coordinates), all
    `points_per_axis`$^2$ combinations, the first gain varying slowest.

    **Arguments:** `val_loss` and `members` as in `random_search`; `space` (a `GainSpace` of
    exactly 2 gains), `points_per_axis` (>= 2).

    **Returns:** a `SearchResult`.
    """
    if space.size != 2:
        raise ValueError(
            f"grid_search needs a space of exactly 2 gains, got {space.size} ({space.names}); "
            "use random_search or cma_search for more"
        )
    _check_count("points_per_axis", points_per_axis, 2, "grid values per gain")
    _check_count("members", members, 1, "rollouts per evaluation")
    lower, upper = space.coordinate_bounds()
    axes = [np.linspace(lo, hi, points_per_axis) for lo, hi in zip(lower, upper)]
    counter = _Counter(val_loss)
    for a in axes[0]:
        for b in axes[1]:
            counter(np.array([a, b]))
    return counter.result(members)
