"""Seed 1's tuning problem, ready to run: the quarter car's scenario, uncertainty, gain space,
objective and held-out sets, as `jarc tune quarter-car` uses them."""

import dataclasses

import equinox as eqx
import jax

import jarc
from jarc.studies import quarter_car

from ..._core import Barrier, Certification, Constraint, GainSpace, Objective, Problem
from ...experiments import HeldoutSet
from ._spaces import (
    eps_adaptive_space,
    eps_schedule_space,
    lq_arc_space,
    one_state_space,
    two_state_space,
)


#: The controllers `problem` tunes, by their command-line names: seed 1's study
#: controllers (`quarter_car.MONTECARLO_CONTROLLERS`), the learned eps schedule
#: (`jarc.control.EpsilonSchedule` around the one-state ARC at the eps adaptation's 1 kHz) and
#: the LQ weights with the one-state ARC (`jarc.control.LQRDesign`, 2 kHz), tuned for ride.
CONTROLLERS = {
    **quarter_car.MONTECARLO_CONTROLLERS,
    "eps-schedule": "eps_schedule",
    "lq-arc": "lq_arc",
}

#: The ride problem's limits (`make_ride_objective`; the paper gives none):
#: suspension travel, m: a compact car corner's bump-stop clearance (the paper's design reaches
#: 0.031 m at most on 16 members of the default spread, 2 s); dynamic tyre load RMS, N: a third
#: of the static load $(m_s + m_u)g$ = 2776 N (for a Gaussian load the tyre then leaves the
#: road 0.1 % of the time; the paper's design: 821 N at most); the force loop's tracking, N:
#: the mean `force_error_std` at 1.5x the paper design's (110 N median).
SUSPENSION_TRAVEL_LIMIT = 0.05
TYRE_LOAD_LIMIT = 925.0
TRACKING_LIMIT = 150.0

#: The instability criterion of seed 1's Fig. 16: the indicator's time-mean after settling, N.
INDICATOR_LIMIT = 2.5
#: The largest fraction of samples at which the valve current may saturate.
SATURATION_LIMIT = 0.01
#: The force-tracking term of seed 1's objectives: `force_error_std` over 100 N, weight 1.
FORCE_TRACKING = (("force_error_std", 100.0, 1.0),)
#: The training members' default constraint: a design that saturates the valve current more
#: than 1 % of the time is not a design (the mean over the batch, weight 10).
SATURATION = (Constraint("current_saturation_fraction", 0.01),)

#: The stability margin's limit (`jarc.stability.Margins`: the largest log trace of the
#: truncated Stein solution over a member's operating points, N = 256 samples, every 50th
#: sample), where its barrier starts. Measured (`benchmarks/margin_agreement.py`: 28 one-state
#: designs x 36 members of the default and the stress sets, 1008 in all): a member of a stable
#: design sits at 7.4-7.8; the margin on the 1 s training horizon above 8 agrees with what a 3 s
#: rollout does (fail, or saturate the current more than 1 % of the time) for 92 % of the
#: members, 2 of 486 bad ones missed (the best limit, 20, agrees for 96 %).
STABILITY_MARGIN_LIMIT = 8.0
#: The barrier's weight per unit of the margin above its limit, and its knee's width.
MARGIN_WEIGHT, MARGIN_TEMPERATURE = 0.1, 0.5
#: Samples between the operating points of the margin (25 ms at 2 kHz).
MARGIN_EVERY = 50


def _check_knots_for(kind: str, knots):
    """`knots` as a tuple (None: the default), or `ValueError` for knots given to a controller
    without a schedule, or knots that are not strictly increasing (naming them, in N)."""
    if knots is None:
        return None
    if kind != "eps_schedule":
        raise ValueError(f"knots: only the eps-schedule controller has knots, not {kind!r}")
    return jarc.control.check_knots("knots", knots, "N")


def make_scenario(controller: str = "one-state", *, horizon: float = 1.0, knots=None):
    """The scenario of seed 1's quarter car under `controller` (a `CONTROLLERS`
    name or its kind) and the design the tuner starts from: `quarter_car.make_scenario`'s for
    the study's controllers; for `"eps-schedule"` the eps adaptation's scenario (1 kHz, the
    sine road) with a `jarc.control.EpsilonSchedule` around its one-state ARC in place of the
    adaptation (at `knots`, N, default `jarc.control.DEFAULT_INDICATOR_KNOTS`), the start its
    default schedule (15000 N^2/s up to an indicator of 5 N, 100000 by 10 N: the paper rule's
    equilibrium map) with the paper's inner gains.

    **Returns:** `(scenario, gains)`.

    **Raises:** `ValueError` for `knots` with another controller or not strictly increasing.
    """
    kind = CONTROLLERS.get(controller, controller)
    knots = _check_knots_for(kind, knots)
    if kind == "lq_arc":
        base, paper = quarter_car.make_scenario("one_state", horizon=horizon)
        controller_for = base.controller_for
        design = jarc.control.LQRDesign.from_plant(base.plant, base.controller)
        scenario = dataclasses.replace(
            base,
            controller=design,
            controller_for=lambda p: jarc.control.LQRDesign.from_plant(p, controller_for(p)),
            name="seed1 lq_arc",
        )
        return scenario, jarc.control.LQRDesignGains(inner=paper)
    if kind != "eps_schedule":
        return quarter_car.make_scenario(kind, horizon=horizon)
    base, paper = quarter_car.make_scenario("epsilon_adaptation", horizon=horizon)
    controller_for = base.controller_for
    if knots is None:
        knots = jarc.control.DEFAULT_INDICATOR_KNOTS
    schedule = jarc.control.EpsilonSchedule(base.controller.inner, knots=knots)
    scenario = dataclasses.replace(
        base,
        controller=schedule,
        controller_for=lambda p: jarc.control.EpsilonSchedule(controller_for(p).inner, knots=knots),
        name="seed1 eps_schedule",
    )
    return scenario, eqx.tree_at(lambda g: g.inner, schedule.default_gains(), paper.inner)


def test_uncertainty() -> jarc.Uncertainty:
    """Seed 1's default uncertainty without its random road: the plant's spread and the
    sensor's noise scale on the paper's own sine road (`quarter_car.make_scenario`'s), the test on
    which the paper set its instability limit."""
    parameters = quarter_car.default_uncertainty().parameters
    return jarc.Uncertainty(
        {name: d for name, d in parameters.items() if not name.startswith("road.")},
        label="seed1 sine-road test",
    )


def shifted_uncertainty() -> jarc.Uncertainty:
    """A harsher world than the training's, for a report and never a gate: ISO 8608 classes C
    and D (an average to a poor minor road) at 10-30 m/s, and a valve 20-60 % slower than the
    nominal (the lag that destabilises the one-state ARC), the rest of the plant's spread as
    in `quarter_car.default_uncertainty`."""
    parameters = dict(quarter_car.default_uncertainty().parameters)
    tau = float(quarter_car.make_plant(quarter_car.QuarterCarSetup()).servo_valve_time_constant)
    parameters["road.roughness"] = jarc.distributions.iso8608_class_mix(("C", "D"))
    parameters["plant.servo_valve_time_constant"] = jarc.distributions.Uniform(1.2 * tau, 1.6 * tau)
    return jarc.Uncertainty(parameters, label="seed1 shifted: ISO C-D roads, slower valve")


def stress_uncertainty() -> jarc.Uncertainty:
    """The stress set a tuned quarter-car design must survive, outside the training
    distribution and at the instability edge measured on the tuned designs: rough roads (ISO
    8608 classes C and D at 15-30 m/s), stiff oil (the bulk modulus 20-30 % above nominal, the
    corner of the default spread where the valve-lag instability of a high p1 appears) and a
    valve 20-60 % slower than nominal (the lag itself), with the rest of the plant's spread of
    `quarter_car.default_uncertainty`. Scored over 3 s, longer than the 1 s training horizon,
    since the instability grows over more than a second."""
    parameters = dict(quarter_car.default_uncertainty().parameters)
    plant = quarter_car.make_plant(quarter_car.QuarterCarSetup())
    tau, beta = float(plant.servo_valve_time_constant), float(plant.bulk_modulus)
    parameters["road.roughness"] = jarc.distributions.iso8608_class_mix(("C", "D"))
    parameters["road.speed"] = jarc.distributions.Uniform(15.0, 30.0)
    parameters["plant.bulk_modulus"] = jarc.distributions.Uniform(1.2 * beta, 1.3 * beta)
    parameters["plant.servo_valve_time_constant"] = jarc.distributions.Uniform(1.2 * tau, 1.6 * tau)
    return jarc.Uncertainty(
        parameters, label="quarter car stress: ISO C-D roads, stiff oil, a slower valve"
    )


def make_objective(
    controller: str = "one-state",
    *,
    horizon: float = 1.0,
    risk: str = "mean",
    test_members: int = 4,
    indicator_limit: float = INDICATOR_LIMIT,
    saturation_limit: float = SATURATION_LIMIT,
    margin: bool = False,
    margin_limit: float = STABILITY_MARGIN_LIMIT,
    margin_weight: float = MARGIN_WEIGHT,
    stress_members: int = 0,
    knots=None,
) -> Objective:
    """Seed 1's tuning objective for `controller` (a `CONTROLLERS` name; `knots`:
    the eps schedule's, as `make_scenario`'s, for the certifications' scenarios):

    - the term: force tracking, `force_error_std` over 100 N, under `risk` over the training
      members (random ISO 8608 roads and the plant's spread, `quarter_car.default_uncertainty`);
    - on the training members: `current_saturation_fraction` <= `saturation_limit` (its mean);
    - a `Certification` on the paper's test: `test_members` members of the sine road of
      `quarter_car.make_scenario` (`horizon` s) under `test_uncertainty`, whose
      `indicator_mean` must average at most `indicator_limit` (2.5 N, the paper's Fig. 16
      criterion);
    - with `margin`: a `Barrier` on every training member's `stability_margin`
      (`jarc.stability.Margins`) at `margin_limit`, weight `margin_weight` per unit of the
      margin above it (the scenario must carry `Margins`: `make_problem(margin=True)`);
    - with `stress_members` > 0: a second `Certification` of that many members of the stress
      set (`stress_uncertainty`, `horizon` s) per evaluation: the saturation
      limit, the margin's barrier and a failure price of 10 per failed fraction.

    Why the indicator is checked on the sine road and not on the training roads: the paper set
    2.5 N where sensor noise alone gives ~0.8 N, on a 5 Hz road with nothing in the indicator's
    70-150 Hz band. On random roads the band is full of road: the paper's own gains average
    3.1, 6.1 and 12.1 N on ISO A, B and C roads at 20 m/s, and ~8 N over the default
    uncertainty; a limit of 2.5 N there is infeasible for every stable design, and a tuner
    held to it trades tracking for a quiet band (measured: held-out force-error std 105 N with
    the paper's gains, 145 N "tuned"). An unstable design still shows on the random roads, as
    saturated current (0.05-0.9 of the samples, measured) and a force error near its
    indicator, which the saturation limit and the tracking term price.
    """
    scenario, _ = make_scenario(controller, horizon=horizon, knots=knots)
    test = Certification(
        scenario=scenario,
        uncertainty=test_uncertainty(),
        members=test_members,
        constraints=(Constraint("indicator_mean", indicator_limit),),
    )
    barriers = ()
    if margin:
        barriers = (Barrier("stability_margin", margin_limit, margin_weight, MARGIN_TEMPERATURE),)
    certification = test
    if stress_members:
        stress = Certification(
            scenario=_with_margins(scenario) if margin else scenario,
            uncertainty=stress_uncertainty(),
            members=stress_members,
            constraints=(Constraint("current_saturation_fraction", saturation_limit),),
            barriers=barriers,
            failure_penalty=10.0,
        )
        certification = (test, stress)
    return Objective(
        terms=FORCE_TRACKING,
        risk=risk,
        constraints=(Constraint("current_saturation_fraction", saturation_limit),),
        certification=certification,
        barriers=barriers,
    )


def make_ride_objective(
    *,
    horizon: float = 1.0,
    risk: str = "mean",
    test_members: int = 4,
    margin: bool = False,
    stress_members: int = 0,
) -> Objective:
    """The ride objective of the LQ weights with the one-state ARC (`"lq-arc"`), what a
    suspension engineer tunes:

    - the term: `body_acceleration_rms` over 1 m/s^2 under `risk` (default the mean) over the
      training members (the road spread of `quarter_car.default_uncertainty`);
    - per member, `Barrier`s at 90 % of `SUSPENSION_TRAVEL_LIMIT` (0.05 m, knee 2.5 mm,
      100 per m above) and of `TYRE_LOAD_LIMIT` (925 N RMS, knee 46 N, 0.005 per N above), so
      that no member nears either limit; and the hard limits as `Constraint`s on the
      members' CVaR(0.75) (4 members hold a tail of one);
    - the force loop's tracking quality: mean `force_error_std` <= `TRACKING_LIMIT` (150 N),
      and `current_saturation_fraction` <= `SATURATION_LIMIT` (its mean), with a per-member
      `Barrier` at half that limit (knee 0.2 %, 1 per 1 % above): with the mean alone, 3 of
      128 held-out members of a tuned design saturated more than 1 % of the time (measured,
      `benchmarks/lq_arc_heldout.py`, seed 0);
    - with `margin`: the stability margin's `Barrier` as `make_objective`'s;
    - the paper's sine-road indicator test (`test_members`) and with `stress_members` the
      stress set, as `make_objective`'s.
    """
    base = make_objective(
        "lq-arc",
        horizon=horizon,
        risk=risk,
        test_members=test_members,
        margin=margin,
        stress_members=stress_members,
    )
    ride = (
        Barrier("suspension_travel_max", 0.9 * SUSPENSION_TRAVEL_LIMIT, 100.0, 0.0025),
        Barrier("tyre_load_rms", 0.9 * TYRE_LOAD_LIMIT, 0.005, 46.0),
        Barrier("current_saturation_fraction", 0.5 * SATURATION_LIMIT, 100.0, 0.002),
    )
    constraints = (
        Constraint("current_saturation_fraction", SATURATION_LIMIT),
        Constraint("force_error_std", TRACKING_LIMIT),
        Constraint("suspension_travel_max", SUSPENSION_TRAVEL_LIMIT, risk="cvar:0.75"),
        Constraint("tyre_load_rms", TYRE_LOAD_LIMIT, risk="cvar:0.75"),
    )
    return Objective(
        terms=(("body_acceleration_rms", 1.0, 1.0),),
        risk=risk,
        constraints=constraints,
        certification=base.certification,
        barriers=base.barriers + ride,
    )


def check_objective(space, objective) -> None:
    """ValueError for an objective degenerate over `space` (a `GainSpace`): tuning an entry
    of the LQ gain with force tracking as the only term, where shrinking $K$ shrinks the
    demanded force, so the optimum is no control at all."""
    lq = [n for n in space.names if n.split(".")[-1].startswith("lq_gain")]
    tracked = {metric for metric, _, weight in objective.terms if weight > 0}
    if lq and tracked <= {"force_error_std"}:
        raise ValueError(
            f"tuning {lq} with force_error_std as the only term is degenerate: shrinking "
            "the LQ gain shrinks the demanded force and its tracking error with it (the "
            "optimum is no suspension); add a ride or handling term such as "
            "('body_acceleration_rms', 1.0, 1.0) or leave lq_gain out of the GainSpace"
        )


def _with_margins(scenario):
    """The scenario with the stability margins among its metrics."""
    return dataclasses.replace(scenario, margins=jarc.stability.Margins(every=MARGIN_EVERY))


def make_space(controller: str = "one-state", *, knots=None) -> GainSpace:
    """The default gain space of seed 1's `controller` (a `CONTROLLERS` name or its study
    kind): `one_state_space()` for the one-state ARC and for the valve cancellation (whose
    gains are the one-state ARC's: the filter's time constant and speed-up are leaves of the
    wrapper, not gains), `two_state_space()` for the two-state ARC, `eps_adaptive_space()` for
    the epsilon adaptation, `eps_schedule_space()` for the learned eps schedule,
    `lq_arc_space()` for the LQ weights with the one-state ARC. `knots`: the eps schedule's
    (`eps_schedule_space(knots)`)."""
    spaces = {
        "one_state": one_state_space,
        "cancellation": one_state_space,
        "two_state": two_state_space,
        "epsilon_adaptation": eps_adaptive_space,
        "eps_schedule": eps_schedule_space,
        "lq_arc": lq_arc_space,
    }
    kind = CONTROLLERS.get(controller, controller)
    if kind not in spaces:
        raise ValueError(
            f"controller {controller!r}: no default gain space; seed 1's controllers are "
            f"{sorted(CONTROLLERS)} (or build one with "
            "tuning.GainSpace.from_bounds)"
        )
    knots = _check_knots_for(kind, knots)
    if knots is not None:
        return eps_schedule_space(knots)
    return spaces[kind]()


def make_problem(
    controller: str = "one-state",
    *,
    gains=None,
    horizon: float = 1.0,
    risk: str | None = None,
    test_members: int = 4,
    margin: bool = False,
    stress_members: int = 0,
    knots=None,
) -> Problem:
    """Seed 1's tuning problem for `controller` (a `CONTROLLERS` name):
    the scenario of `make_scenario` over `horizon` s with the paper's gains as the
    start, the training members of `quarter_car.default_uncertainty` (random ISO 8608 A-C
    roads at 10-30 m/s, the plant's spread, sensor noise), the controller's default space
    (`make_space`) or the gains of it named in `gains`, and `make_objective`
    (force tracking under `risk`, default `"cvar:0.75"`, the saturation limit, the paper's
    sine-road test with `test_members` members per evaluation; with `margin`, the stability
    margin's barrier, the scenario carrying `jarc.stability.Margins`; with `stress_members`,
    the stress set). For `"lq-arc"` the objective is `make_ride_objective` (RMS body
    acceleration under `risk`, default `"mean"`, with the ride limits) and the start is
    Bryson's LQ weights (`jarc.control.LQRDesignGains`) with the paper's ARC gains. For
    `"eps-schedule"`, `knots` (N) sets the schedule's resolution: `len(knots) + 1` gains (the
    scaling study's family, `jarc.control.even_knots`).

    **Raises:** `ValueError` naming the controller, the gain or the knots: an unknown
    controller, one without a default space, a gain outside the space or named twice, knots
    for a controller without a schedule or not strictly increasing.
    """
    if controller not in CONTROLLERS:
        raise ValueError(
            f"controller: unknown {controller!r}; choose from {', '.join(CONTROLLERS)}"
        )
    full = make_space(controller, knots=knots)
    try:
        space = full if gains is None else full.select(gains)
    except ValueError as err:
        raise ValueError(f"gains for {controller}: {err}") from None
    scenario, paper_gains = make_scenario(controller, horizon=horizon, knots=knots)
    if CONTROLLERS[controller] == "lq_arc":
        objective = make_ride_objective(
            horizon=horizon,
            risk="mean" if risk is None else risk,
            test_members=test_members,
            margin=margin,
            stress_members=stress_members,
        )
    else:
        objective = make_objective(
            controller,
            horizon=horizon,
            risk="cvar:0.75" if risk is None else risk,
            test_members=test_members,
            margin=margin,
            stress_members=stress_members,
            knots=knots,
        )
    if margin:
        scenario = _with_margins(scenario)
    check_objective(space, objective)
    return Problem(space, objective, scenario, quarter_car.default_uncertainty(), paper_gains)


def make_heldout_sets(
    controller: str = "one-state",
    *,
    key,
    horizon: float = 3.0,
    members: int = 512,
    test_members: int = 32,
    stress_members: int = 0,
    knots=None,
) -> tuple[HeldoutSet, ...]:
    """The held-out sets `jarc tune quarter-car` scores every design on, each with its own
    key from `key` (`tuning.experiments.experiment_keys(seed)[1]`), over `horizon` s:

    - `heldout` (the main set): `members` draws of the training distribution
      (`quarter_car.default_uncertainty`), reported as `force_error_std_*`,
      `indicator_mean_*`, `current_saturation_fraction_*`, with `within_limits` the fraction
      of members that did not fail and saturate at most `SATURATION_LIMIT` of the samples;
      the tuned design's paired differences in `force_error_std`; for `"lq-arc"` also
      `body_acceleration_rms_*` (paired), `suspension_travel_max_*` and `tyre_load_rms_*`, the
      limits `SUSPENSION_TRAVEL_LIMIT` and `TYRE_LOAD_LIMIT` in `within_limits`;
    - `test`: `test_members` members of the paper's sine-road test
      (`test_uncertainty`), `test_indicator_mean_*` and `test_within_limits` (the
      indicator's time-mean at most `INDICATOR_LIMIT`);
    - `shifted`: `members` members of a harsher world (`shifted_uncertainty`: ISO
      C-D roads, a valve 20-60 % slower), `shifted_force_error_std_*`; reported, never a gate;
    - `stress` (with `stress_members` > 0): members of the stress set
      (`stress_uncertainty`: rough roads, stiff oil, a slower valve), with the
      stability margins (`stress_stability_margin_*`, `stress_spectral_radius_max_*`), the
      paired differences in `force_error_std`, and `stress_failures_where_paper_holds`.

    `knots`: the eps schedule's, as the problem's (`make_problem(knots=)`).
    """
    scenario, _ = make_scenario(controller, horizon=horizon, knots=knots)
    ride = CONTROLLERS.get(controller, controller) == "lq_arc"
    metrics = ("force_error_std", "indicator_mean", "current_saturation_fraction")
    paired, limits = ("force_error_std",), {"current_saturation_fraction": SATURATION_LIMIT}
    if ride:  # the ride problem's own metrics and limits, per member
        metrics = ("body_acceleration_rms", "suspension_travel_max", "tyre_load_rms") + metrics
        paired = ("body_acceleration_rms",) + paired
        limits = dict(
            limits,
            suspension_travel_max=SUSPENSION_TRAVEL_LIMIT,
            tyre_load_rms=TYRE_LOAD_LIMIT,
        )
    return (
        HeldoutSet(
            "heldout",
            scenario,
            quarter_car.default_uncertainty(),
            members,
            key,
            metrics=metrics,
            paired=paired,
            limits=limits,
            description="random roads and the plant's spread (the training distribution)",
        ),
        HeldoutSet(
            "test",
            scenario,
            test_uncertainty(),
            test_members,
            jax.random.fold_in(key, 1),
            metrics=("indicator_mean",),
            prefix="test_",
            limits={"indicator_mean": INDICATOR_LIMIT},
            description="the paper's sine-road test, the plant's spread",
        ),
        HeldoutSet(
            "shifted",
            scenario,
            shifted_uncertainty(),
            members,
            jax.random.fold_in(key, 2),
            metrics=("force_error_std",),
            prefix="shifted_",
            description=shifted_uncertainty().label,
        ),
    ) + (
        (
            HeldoutSet(
                "stress",
                _with_margins(scenario),
                stress_uncertainty(),
                stress_members,
                jax.random.fold_in(key, 3),
                metrics=(
                    "force_error_std",
                    "current_saturation_fraction",
                    "stability_margin",
                    "spectral_radius_max",
                    "unstable_fraction",
                ),
                prefix="stress_",
                paired=("force_error_std",),
                limits={"current_saturation_fraction": SATURATION_LIMIT},
                description=stress_uncertainty().label,
            ),
        )
        if stress_members
        else ()
    )
