"""Fig. 16: the sampling-frequency study. For each sample rate and controller, the best of a
set of random designs by force-error std, subject to the instability indicator staying below
2.5 N; and the paper's claim about the order of the required rates. The search, the criterion
and their reasons: `docs/models/quarter_car.md#10-scenarios-and-results-to-reproduce`."""

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from jarc import FixedStep, SineRoad, batch_map, simulate, validate
from jarc.extend import num_samples
from jarc.metrics import force_error, instability_indicator, masked_mean, masked_std

from ._claims import _claim
from ._measures import _after
from ._setup import (
    QuarterCarSetup,
    make_controller,
    make_plant,
    make_sensor,
    substeps_for,
    with_design,
)


#: Fig. 16 sweep (Hz). Every rate gives a whole number of samples over a 1 s (or 0.5 s, 0.25 s)
#: horizon; the lowest is 400 Hz because the 70-150 Hz indicator band must sit below Nyquist.
DEFAULT_SAMPLE_RATES = (400.0, 560.0, 800.0, 1120.0, 1600.0, 2240.0, 3200.0, 4000.0)

#: Log-uniform ranges of the Fig. 16 search (the paper gives none): p1 1/s, eps N^2/s, and for
#: the two-state ARC p2 1/s and delta N.
SEARCH_RANGES = {"p1": (30.0, 1000.0), "eps": (2e3, 1e6), "p2": (50.0, 3000.0), "delta": (1e4, 1e8)}


def candidate_designs(num_candidates: int, key, ranges=None) -> dict[str, jax.Array]:
    """`num_candidates` designs, log-uniform over `ranges` (default `SEARCH_RANGES`), drawn from
    `key`; candidate 0 is the paper's design (p1 = 140, eps = 15000) with the default p2 = 400,
    delta = 1e6."""
    ranges = SEARCH_RANGES if ranges is None else ranges
    if int(num_candidates) != num_candidates or num_candidates < 1:
        raise ValueError(f"num_candidates must be an integer >= 1, got {num_candidates}")
    paper = {"p1": 140.0, "eps": 15000.0, "p2": 400.0, "delta": 1e6}
    keys = jax.random.split(key, len(ranges))
    out = {}
    for k, (name, (lo, hi)) in zip(keys, ranges.items()):
        u = jax.random.uniform(k, (int(num_candidates),))
        values = jnp.exp(jnp.log(lo) + u * (jnp.log(hi) - jnp.log(lo)))
        out[name] = values.at[0].set(paper[name])
    return out


def select_best(std, indicator, ok, limit: float = 2.5) -> int:
    """Index of the lowest `std` among candidates with `ok` and `indicator < limit`; -1 if none."""
    std, indicator, ok = (np.asarray(a) for a in (std, indicator, ok))
    feasible = ok.astype(bool) & np.isfinite(std) & np.isfinite(indicator) & (indicator < limit)
    if not feasible.any():
        return -1
    return int(np.argmin(np.where(feasible, std, np.inf)))


def evaluate_designs(
    kind: str,
    sample_rate: float,
    designs: dict,
    setup: QuarterCarSetup,
    *,
    horizon: float,
    settle: float,
    key,
    chunk: int | None = None,
    indicator_statistic: str = "mean",
    indicator_measured: bool = True,
):
    """Simulate every design with `jarc.batch_map` (in chunks of `chunk` if given) at
    `sample_rate` on the base road; common random numbers (one `key` for all). Every design is
    checked by `jarc.validate` first (a `ValueError` names a non-physical one).

    **Returns:** numpy arrays `(std, indicator, ok)`: the force-error std (N) after `settle`, the
    `indicator_statistic` ("mean" or "max") over $t \\ge$ `settle` of Ind (from the measured
    $e_1$ when `indicator_measured`, else the true one), N, and the ok flags.

    The default is the time-mean of the online (measured) Ind: with the sensor noise of
    `docs/models/quarter_car.md#7-sensors-and-driver` the
    *max* of Ind over a quiet run is already ~2.5 N (noise peaks; 0.6 N without noise), so a
    max-based 2.5 N criterion would reject almost every design for noise, not vibration; the
    mean is ~0.9 N on a quiet run and grows with any sustained 70-150 Hz vibration.
    """
    if indicator_statistic not in ("mean", "max"):
        raise ValueError(
            f"indicator_statistic must be 'mean' or 'max', got {indicator_statistic!r}"
        )
    num_samples(horizon, sample_rate)
    if sample_rate <= 300.0:
        raise ValueError(
            f"sample_rate must exceed 300 Hz so the 70-150 Hz indicator band lies below "
            f"Nyquist, got {sample_rate} Hz"
        )
    plant = make_plant(setup)
    controller = make_controller(kind, setup, sample_rate, plant)
    base = with_design(controller.default_gains(), filter_frequency=setup.filter_frequency)
    sensor = make_sensor(setup)
    road = SineRoad(amplitude=setup.road_amplitude, frequency=setup.road_frequency)
    substeps = substeps_for(sample_rate, setup)
    names = ["p1", "eps"] + (["p2", "delta"] if kind == "two_state" else [])
    designs = {n: jnp.asarray(designs[n]) for n in names}
    # every candidate at once: the checks see the concrete batch before it is traced
    validate(plant, controller, with_design(base, **designs), road, sensor=sensor)

    def one(base, design):
        gains = with_design(base, **design)
        r = simulate(
            plant,
            controller,
            gains,
            road,
            horizon=horizon,
            key=key,
            sensor=sensor,
            integrator=FixedStep(substeps=substeps),
            validate=False,
        )
        mask = _after(r, settle)
        ind = instability_indicator(r, measured=indicator_measured)
        if indicator_statistic == "max":
            stat = jnp.max(jnp.where(mask, ind, 0.0))
        else:
            stat = masked_mean(ind, mask)
        return masked_std(force_error(r), mask), stat, r.ok

    n = designs["p1"].shape[0]
    chunk = n if chunk is None else int(chunk)
    batched = jax.jit(lambda part: batch_map(one, base, part))
    parts = [batched({k: v[i : i + chunk] for k, v in designs.items()}) for i in range(0, n, chunk)]
    return tuple(np.concatenate([np.asarray(p[j]) for p in parts]) for j in range(3))


@dataclasses.dataclass
class SamplingStudy:
    """Fig. 16 result. `best_std[kind][i]` is the best force-error std (N) at
    `sample_rates[i]` (NaN: no feasible design), `best_design[kind][i]` its gains (dict),
    `feasible[kind][i]` the number of feasible candidates, `seconds[kind]` the wall time (s)
    of its sweep."""

    sample_rates: tuple
    kinds: tuple
    num_candidates: int
    horizon: float
    settle: float
    indicator_limit: float
    best_std: dict
    best_design: dict
    feasible: dict
    seconds: dict


def sampling_study(
    setup: QuarterCarSetup = QuarterCarSetup(),
    *,
    sample_rates=DEFAULT_SAMPLE_RATES,
    kinds=("one_state", "two_state", "cancellation"),
    num_candidates: int = 64,
    horizon: float = 1.0,
    settle: float = 0.5,
    indicator_limit: float = 2.5,
    key=None,
    chunk: int | None = None,
    indicator_statistic: str = "mean",
) -> SamplingStudy:
    """Fig. 16: for each sample rate and controller, the best of `num_candidates` designs
    (`candidate_designs`, the same draw for every rate) by force-error std after `settle`,
    subject to Ind (`indicator_statistic` over $t \\ge$ `settle`, see `evaluate_designs`) <
    `indicator_limit` N and no divergence. Raises `ValueError` before any simulation if a rate
    does not give a whole number of samples over `horizon`."""
    for fs in sample_rates:
        num_samples(horizon, fs)
    key = jax.random.key(0) if key is None else key
    design_key, sim_key = jax.random.split(key)
    designs = candidate_designs(num_candidates, design_key)
    best_std, best_design, feasible, seconds = {}, {}, {}, {}
    for kind in kinds:
        best_std[kind], best_design[kind], feasible[kind] = [], [], []
        start = time.perf_counter()
        for fs in sample_rates:
            std, ind, ok = evaluate_designs(
                kind,
                fs,
                designs,
                setup,
                horizon=horizon,
                settle=settle,
                key=sim_key,
                chunk=chunk,
                indicator_statistic=indicator_statistic,
            )
            i = select_best(std, ind, ok, indicator_limit)
            feas = ok.astype(bool) & (ind < indicator_limit)
            feasible[kind].append(int(feas.sum()))
            best_std[kind].append(float(std[i]) if i >= 0 else math.nan)
            best_design[kind].append(
                {k: float(v[i]) for k, v in designs.items()} if i >= 0 else None
            )
        seconds[kind] = time.perf_counter() - start
    return SamplingStudy(
        tuple(sample_rates),
        tuple(kinds),
        int(num_candidates),
        horizon,
        settle,
        indicator_limit,
        best_std,
        best_design,
        feasible,
        seconds,
    )


def required_sample_rate(sample_rates, best_std, target: float) -> float:
    """Lowest sample rate (Hz) whose best std is <= `target` N; `inf` if none."""
    for fs, s in zip(sample_rates, best_std):
        if math.isfinite(s) and s <= target:
            return float(fs)
    return math.inf


def claim_sampling_order(study: SamplingStudy):
    """Fig. 16: for accuracy targets every controller reaches somewhere in the sweep (1, 1.1 and
    1.25 times the worst controller's best std), the required rate orders cancellation <=
    two-state <= one-state, with cancellation strictly below one-state for at least one.
    Raises `ValueError` if the study did not evaluate all three."""
    paper = {"order_lowest_to_highest_rate": ["cancellation", "two_state", "one_state"]}
    kinds = ("cancellation", "two_state", "one_state")
    missing = [k for k in kinds if k not in study.best_std]
    if missing:
        raise ValueError(
            f"claim_sampling_order needs a study of {list(kinds)}, got kinds={list(study.kinds)}"
        )
    curves = {k: study.best_std[k] for k in kinds}
    bests = [min((s for s in c if math.isfinite(s)), default=math.inf) for c in curves.values()]
    measured = {
        "sample_rates_Hz": list(study.sample_rates),
        "best_std_N": {k: c for k, c in curves.items()},
    }
    if not all(math.isfinite(b) for b in bests):
        measured["error"] = "a controller has no feasible design at any rate"
        return _claim(False, measured, paper)
    reference = max(bests)
    rows, ordered, strict = [], True, False
    for factor in (1.0, 1.1, 1.25):
        target = factor * reference
        req = {k: required_sample_rate(study.sample_rates, curves[k], target) for k in kinds}
        rows.append({"target_N": target, **{f"required_{k}_Hz": v for k, v in req.items()}})
        ordered &= req["cancellation"] <= req["two_state"] <= req["one_state"]
        strict |= req["cancellation"] < req["one_state"]
    measured["required_rates"] = rows
    return _claim(ordered and strict, measured, paper)
