"""Seed 2's tuning problem: the cylinder ARC's gains $k_1, K_2, K_3$ and the event trigger's
thresholds $\\sigma$, $m$, trained over the plant's spread, the load, the network and a family
of references, against tracking and communication."""

import dataclasses
import math
from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp

import jarc
from jarc.studies import cylinder

from ..._core import Certification, Constraint, GainSpace, Objective, Problem, set_gain
from ...experiments import HeldoutSet, probe_means


#: The controllers a cylinder problem can tune (`cylinder.MONTECARLO_CONTROLLERS`): the
#: time-triggered RC and ARC, the event-triggered ET-ARC, and Exp. 1's C1 and C2.
TRIGGERS = tuple(cylinder.MONTECARLO_CONTROLLERS)

# The trigger thresholds each controller's law uses (`jarc.TriggerGains`, the gains' `trigger`):
# ET-ARC sigma (-) and m (V), Eqs. (33)-(34); C1 and C2 m alone (their sigma is 0 by
# construction); RC and ARC send every sample.
_THRESHOLDS = {
    "rc": (),
    "arc": (),
    "etarc": ("trigger.sigma", "trigger.m"),
    "c1": ("trigger.m",),
    "c2": ("trigger.m",),
}
# The triggers whose thresholds scale with the occupation through Eq. (37) (C2's is static).
_OCCUPATION_SCALED = ("etarc", "c1")

#: The default bounds of the cylinder's gain space, in the gains' units (`make_space`).
BOUNDS: dict[str, tuple[float, float]] = {
    "k1": (10.0, 300.0),
    "K2": (10.0, 1000.0),
    "K3": (10.0, 1000.0),
    "trigger.sigma": (1e-3, 0.9),
    "trigger.m": (1e-3, 1.0),
}

#: The spaces `make_space` builds: `"design"`, the gains $k_1, K_2, K_3$ and the trigger's
#: thresholds; `"full"`, the whole pragmatic ARC design: also the Lyapunov weight $w_2$ (its
#: ratio to $w_3 = 1$) and the 7 adaptation rates, the diagonal of $\Gamma$.
SPACES = ("design", "full")
#: The full space's bounds of each adaptation rate $\gamma_i$, as multiples of the printed
#: $\Gamma$'s entry (`make_space`).
GAMMA_RELATIVE_BOUNDS = (1e-4, 10.0)
#: The full space's bounds of $w_2$, N^2 s^2/m^2 (relative to $w_3 = 1$; `make_space`).
W2_BOUNDS = (1e6, 1e10)

#: The tracking term's scale per second of horizon, mm^2 s/s (`make_objective`): the
#: paper's Exp. 2 design (tamed Gamma, ET-ARC, ideal network) averages about this much
#: $\\int z_1^2 dt$ per second on the training draws (measured, 32 members: 6.95e-3 at 1 s,
#: 6.45e-3 at 2 s; the sinusoids 1.5-2x the S-curves).
L2_SCALE_PER_S = 7e-3
#: The communication term's default scale, updates/s: about the paper design's mean
#: transmission rate on the training draws (measured, 32 members: 197/s at 1 s, 150/s at 2 s,
#: the first second's transient included).
RATE_SCALE = 150.0


def _check_trigger(trigger) -> str:
    if trigger not in TRIGGERS:
        raise ValueError(f"trigger must be one of {TRIGGERS} (a controller name), got {trigger!r}")
    return trigger


def make_scenario(
    trigger: str = "etarc",
    *,
    network: str = "ideal",
    horizon: float = 1.0,
    gamma: str = "tamed",
    occupation: float = 80.0,
    relaxation: jarc.control.SigmoidRelaxation | None = None,
):
    """Seed 2's cylinder scenario for tuning: `cylinder.make_scenario(trigger, network=network,
    horizon=horizon, gamma=gamma)` with two leaves a training draw can vary.

    - The reference is a `jarc.signals.ReferenceFamily` at the Exp. 2 S-curve (shape 1, amplitude,
      speed and dwell 1: the paper's reference, to round-off), so `reference.shape`,
      `reference.amplitude`, ... are Monte Carlo parameters (`training_uncertainty`).
    - For a trigger whose thresholds scale with the occupation (ET-ARC, C1), on a network that
      reports none (`ideal`, `ratecap:R`), the background occupation is a
      `jarc.signals.ConstantOccupation` of `occupation` % (the parameter
      `controller.occupation_schedule.level`); 80 % is the Exp. 2 background of
      `docs/models/cylinder.md#29-limited-bandwidth-networks`, the
      one Table I's ET-ARC rows see under both networks. (`cylinder.make_scenario` gives ET-ARC
      over a `RateCap` no occupation, so 0 % and $\\epsilon_j = 0.1$.) Over `congestion` the
      network's own schedule stays: it also sets the drop probability.

    - `relaxation`: an optional `jarc.control.SigmoidRelaxation` put on an event trigger (ET-ARC, C1,
      C2), the experiment of a differentiable trigger. With `straight_through=True` the
      rollout is still exactly the hard one (only the reverse pass sees the sigmoid of the
      decision margin), so losses, validation and every reported number stay the exact
      simulator's while the pathwise gradient becomes the straight-through surrogate, which
      `tuning.check_estimators` then judges like any other; without it the forward pass blends
      the command too and is no longer the hard trigger's.

    **Arguments:** `trigger` (a `TRIGGERS` name), `network` (`"ideal"`,
    `"ratecap:R"` or `"congestion"`, `cylinder.make_network`), `horizon` (s), `gamma` (`"tamed"`,
    default, or `"paper"`: the printed $\\Gamma$), `occupation` (%, in [0, 100]),
    `relaxation` (None: the hard trigger).

    **Returns:** `(scenario, gains)`: the scenario and the paper's Exp. 2 gains with that
    $\\Gamma$ (the start of a tuning run).
    """
    trigger = _check_trigger(trigger)
    if not (isinstance(occupation, (int, float)) and 0.0 <= occupation <= 100.0):
        raise ValueError(
            f"occupation must be a bandwidth occupation in [0, 100] %, got {occupation!r}"
        )
    scenario, gains = cylinder.make_scenario(trigger, network=network, horizon=horizon, gamma=gamma)
    scenario = eqx.tree_at(lambda s: s.reference, scenario, jarc.signals.ReferenceFamily.exp2())
    if trigger in _OCCUPATION_SCALED and network != "congestion":
        scenario = eqx.tree_at(
            lambda s: s.controller.occupation_schedule,
            scenario,
            jarc.signals.ConstantOccupation(float(occupation)),
            is_leaf=lambda x: x is None,
        )
    name = f"{scenario.name} (tuning)"
    if relaxation is not None:
        if not _THRESHOLDS[trigger]:
            raise ValueError(
                f"relaxation: the time-triggered {trigger} has no event decision to relax; use "
                "etarc, c1 or c2"
            )
        if not isinstance(relaxation, jarc.control.SigmoidRelaxation):
            raise ValueError(
                f"relaxation must be a jarc.control.SigmoidRelaxation or None, got {relaxation!r}"
            )
        scenario = eqx.tree_at(
            lambda s: s.controller.inner.trigger.relaxation,
            scenario,
            relaxation,
            is_leaf=lambda x: x is None,
        )
        kind = "straight-through" if relaxation.straight_through else "sigmoid"
        name += f" ({kind} relaxation, T = {float(relaxation.temperature):g} V)"
    return dataclasses.replace(scenario, name=name), gains


def training_uncertainty(trigger: str = "etarc", network: str = "ideal") -> jarc.Uncertainty:
    """The training draws of the cylinder problem, over a `make_scenario(trigger,
    network=network)`:

    - the true plant inside the ARC's bounds and the load force: `cylinder.default_uncertainty`
      (mass 60-90 kg, friction, bulk modulus 7.5e8-1.5e9 Pa, leakage, load mean -150 to 50 N
      and amplitude 0-40 N);
    - the reference (`jarc.signals.ReferenceFamily`): `reference.shape` the Exp. 1 S-curve, the Exp. 2
      S-curve or the sinusoid with probabilities 1/4, 1/2, 1/4 (the paper's reference is the one the
      held-out set scores); `reference.amplitude` 0.5-1.1 (travel 0.15-0.33 m); `reference.speed`
      0.6-1.0 (at most the paper's: Exp. 2 at amplitude 1.1 and speed 1 peaks at 0.275 m/s, inside
      the valve's 0.3 m/s; faster saturates the command at +-10 V, the 17 mm regime of
      `docs/models/cylinder.md#03-the-valve-gain`); `reference.dwell` 0.3-2 (x the experiment's);
    - the occupation the trigger sees, for ET-ARC and C1 outside `congestion`:
      `controller.occupation_schedule.level` 20-95 % ($\\epsilon_j$ 0.2-0.95 by Eq. 37);
    - the rate cap of a `ratecap:R` network: `controller.network.max_rate` R +- 25 %.

    The thresholds then see more than one trajectory and more than one network: on the
    unchanged paper design a reference of another shape can reverse ET-ARC's advantage under a
    250 Hz cap, so draws of one S-curve would fit the thresholds to it.

    **Raises:** `ValueError` for an unknown trigger or network name.
    """
    trigger = _check_trigger(trigger)
    cylinder.make_network(network, cylinder.CylinderSetup().sample_period)  # checks the name
    parameters = dict(cylinder.default_uncertainty().parameters)
    parameters.update(
        {
            "reference.shape": jarc.distributions.Choice((0.0, 1.0, 2.0), (0.25, 0.5, 0.25)),
            "reference.amplitude": jarc.distributions.Uniform(0.5, 1.1),
            "reference.speed": jarc.distributions.Uniform(0.6, 1.0),
            "reference.dwell": jarc.distributions.Uniform(0.3, 2.0),
        }
    )
    if trigger in _OCCUPATION_SCALED and network != "congestion":
        parameters["controller.occupation_schedule.level"] = jarc.distributions.Uniform(20.0, 95.0)
    if network.startswith("ratecap:"):
        parameters["controller.network.max_rate"] = jarc.distributions.RelativeUniform(0.25)
    return jarc.Uncertainty(
        parameters, label=f"seed2 training ({trigger}, {network}): plant, load, network, references"
    )


# The full robust form's parameters (`jarc.CylinderARCGains`), which the pragmatic law ignores.
_FULL_ROBUST = ("eps1", "eps2", "delta1", "delta2", "young_d", "young_d1")


def _full_bounds() -> dict[str, tuple[float, float]]:
    low, high = GAMMA_RELATIVE_BOUNDS
    gammas = {f"Gamma[{i}]": (low * g, high * g) for i, g in enumerate(jarc.control.PAPER_GAMMA)}
    return {"w2": W2_BOUNDS, **gammas}


def make_space(
    trigger: str = "etarc",
    *,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    space: str = "design",
) -> GainSpace:
    """The gain space of the cylinder's `trigger`, every gain in log coordinates: $k_1$, $K_2$,
    $K_3$ for every controller, plus the thresholds its trigger uses (`jarc.TriggerGains`, the
    gains' `trigger`: $\\sigma$ and $m$ for ET-ARC, $m$ for C1 and C2; none for the
    time-triggered RC and ARC); with `space="full"` also $w_2$ and the 7 adaptation rates
    `Gamma[0]` ... `Gamma[6]` (13 gains for ET-ARC, 11 for ARC). The default bounds
    (`BOUNDS`, each holding the paper's 60, 60, 60, 0.02, 0.02):

    - `k1` in [10, 300] 1/s: the pole of $z_1 = z_2/(s + k_1)$. Below 10 1/s (a 100 ms time
      constant, the length of the Exp. 2 S-curve's jerk phase) the position error is left to
      drift through every move; 300 1/s is $k_1 T_s = 0.3$ at 1 kHz and about the hydraulic
      natural frequency $\\omega_h \\approx 2\\pi \\cdot 46$ rad/s, above which no position
      loop of this actuator is faster than its own oil column.
    - `K2`, `K3` in [10, 1000] 1/s: the velocity and the force loops' pragmatic robust gains
      (the robust terms $-K_2 z_2/\\theta_{1\\min}$, $-K_3 z_3/(g\\theta_{5\\min})$ of the law
      the scenarios run). Below 10 1/s they are slower than the position loop's slowest
      allowed pole; 1000 1/s is $K T_s = 1$, the dead-beat limit of the 1 kHz sampled loop.
    - `trigger.sigma` in [0.001, 0.9] (-), ET-ARC only: the relative threshold of Eq. (33);
      Eq. (34) needs $0 < \\sigma < 1$ (the law's robust term is scaled by $1 + \\sigma_j$ and
      the event condition must leave a margin below the held value), 0.001 is 1/20 of the
      paper's.
    - `trigger.m` in [0.001, 1] V: the absolute threshold; 1 mV is the order of a 14-bit
      converter's step over +-10 V (a smaller hold error moves nothing), 1 V is 10 % of the
      command range.

    The full space's further gains (`W2_BOUNDS`, `GAMMA_RELATIVE_BOUNDS`):

    - `w2` in [1e6, 1e10] N^2 s^2/m^2 (with $w_3 = 1$: only the ratio acts, a common factor
      is a factor on $\\Gamma$): how much the velocity error $z_2$ weighs against the force
      error $z_3$ in the Lyapunov function, the adaptation function $\\tau = w_2\\phi_2 z_2 +
      w_3\\phi_3 z_3$ and the coupling term of the force step. The paper's 1e8 makes 1 mm/s
      weigh as 10 N; the bounds, 1 N to 100 N per mm/s, two decades either side: below, the
      adaptation and the coupling hear the force loop alone, above, the velocity loop alone.
    - `Gamma[i]` in [1e-4, 10] x the printed $\\gamma_i$ (`jarc.control.PAPER_GAMMA`, units
      $\\theta_i$/(s $\\tau_i$)): a decade above the printed rates, whose $\\gamma_2$,
      $\\gamma_3$ already make $\\hat\\theta_2$, $\\hat\\theta_3$ chatter on their projection
      bounds 33-56 % of the time (`docs/models/cylinder.md#02-the-adaptation-rates`): above,
      the projection and not the rate sets $\\hat\\theta$; and down to 1e-4 x, a decade below
      the tamed $\\Gamma$'s $\\gamma_2$, $\\gamma_3$ (1e-3 x printed), where the estimate barely
      leaves $\\hat\\theta(0)$ over the 30 s experiment and the design is the robust control
      alone. One rule for all seven (the rates' units differ by 10 decades; each bound is
      relative to its own printed entry), not a per-parameter measurement. The start, the
      tamed $\\Gamma$, lies inside.

    **Arguments:** `trigger` (a `TRIGGERS` name), `bounds` (optional `{name: (low,
    high)}` replacing default bounds, in the gain's unit; only names of this trigger's space),
    `space` (a `SPACES` name).

    **Raises:** `ValueError` before any work: an unknown trigger or space, a bound for a gain
    outside the space (a parameter the controller's law does not have, such as the full
    robust form's `eps1`, or one of another space), bounds that are not positive (every
    coordinate is logarithmic), naming the gain, the value and the unit, or for ET-ARC a
    `trigger.sigma` bound outside (0, 1).
    """
    trigger = _check_trigger(trigger)
    if space not in SPACES:
        raise ValueError(f"space must be one of {SPACES}, got {space!r}")
    base = ("k1", "K2", "K3")
    extra = _full_bounds() if space == "full" else {}
    names = base + tuple(extra) + _THRESHOLDS[trigger]
    chosen = {name: BOUNDS.get(name, extra.get(name)) for name in names}
    for name, value in dict(bounds or {}).items():
        if name not in chosen:
            if name in _FULL_ROBUST:
                hint = (
                    "the scenarios run the pragmatic robust terms (K2, K3); eps1, eps2, "
                    "delta1, delta2, young_d and young_d1 act only in the full robust form"
                )
            elif name in _full_bounds():
                hint = "w2 and the Gamma[i] are gains of space='full'"
            else:
                hint = "the time-triggered rc and arc tune no threshold, c1 and c2 no trigger.sigma"
            raise ValueError(
                f"bounds name {name!r}, not a gain of the {trigger} {space} space {names}; {hint}"
            )
        chosen[name] = (float(value[0]), float(value[1]))
    if trigger == "etarc":
        low, high = chosen["trigger.sigma"]
        if not (0.0 < low and high < 1.0):
            raise ValueError(
                f"trigger.sigma's bounds must lie in (0, 1) (dimensionless) for ET-ARC, as "
                f"Eq. (34) requires, got ({low!r}, {high!r})"
            )
    for name, (low, high) in chosen.items():
        if not (low > 0 and high > 0):
            unit = jarc.extend.unit_of(jarc.CylinderARCGains, name)
            raise ValueError(
                f"bounds of {name!r} must be positive: every gain of the cylinder space moves "
                f"in log coordinates, got ({low!r}, {high!r}) {unit}"
            )
    return GainSpace.from_bounds(
        chosen, log={name: True for name in names}, like=jarc.CylinderARCGains
    )


def make_objective(
    *,
    horizon: float = 1.0,
    communication_weight: float = 0.0,
    rate_limit: float | None = None,
    rate_scale: float = RATE_SCALE,
    drop_limit: float | None = None,
    risk: str = "mean",
    failure_penalty: float = 10.0,
    certification: Certification | None = None,
) -> Objective:
    """Seed 2's tuning objective: tracking, plus communication as a weighted term or as a cap.

    - The tracking term: `l2sq_mm2_s` ($\\int z_1^2 dt$, mm^2 s) over `L2_SCALE_PER_S` x
      `horizon` (so the paper's design scores about 1 at any horizon), weight 1, under `risk`.
    - The communication term: `transmissions_per_s` over `rate_scale` (updates/s) with weight
      `communication_weight` (the trade-off of a Pareto front; 0: not priced, still reported).
    - `rate_limit` (updates/s): the constraint mean `transmissions_per_s` <= `rate_limit`
      (`Constraint`, hinge-squared on the relative excess, weight 10): tracking subject to a
      bandwidth budget.
    - `drop_fraction` (of the sent packets, under a `RateCap` or `CongestionDropout`) is a
      term of weight 0, so `Objective.report` gives its mean; with `drop_limit` (in (0, 1])
      also the constraint mean `drop_fraction` <= `drop_limit`.

    - `certification`: an optional `Certification` (constraints on a scenario of its own) or
      a tuple of them (`make_problem`'s stress members add one per network),
      e.g. the same rate budget on the paper's Exp. 2 S-curve: a budget met on average over
      the training family need not hold on one reference (measured, 20 smoothed steps at
      2 s: the family's mean rate 194 -> 173/s, the Exp. 2 S-curve's over 30 s 200 -> 272/s;
      with the certification 200 -> 207/s).

    The transmission count is piecewise constant in the thresholds (its pathwise gradient is
    exactly 0): under an event trigger tune the thresholds with the smoothed estimator
    (`tuning.check_estimators`, `tuning.choose`).

    **Raises:** `ValueError` naming the field, the value and the unit: a horizon <= 0, a
    communication weight < 0, a rate scale or a rate limit <= 0, a drop limit outside (0, 1].
    """
    if not (isinstance(horizon, (int, float)) and math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be a finite number > 0 (s), got {horizon!r}")
    if not (
        isinstance(communication_weight, (int, float))
        and math.isfinite(communication_weight)
        and communication_weight >= 0
    ):
        raise ValueError(
            f"communication_weight must be a finite number >= 0 (per unit of "
            f"transmissions_per_s / rate_scale, dimensionless), got {communication_weight!r}"
        )
    if not (isinstance(rate_scale, (int, float)) and math.isfinite(rate_scale) and rate_scale > 0):
        raise ValueError(f"rate_scale must be a finite number > 0 (updates/s), got {rate_scale!r}")
    constraints = []
    if rate_limit is not None:
        if not (
            isinstance(rate_limit, (int, float)) and math.isfinite(rate_limit) and rate_limit > 0
        ):
            raise ValueError(
                f"rate_limit must be a finite number > 0 (updates/s: the mean transmission "
                f"rate allowed), got {rate_limit!r}"
            )
        constraints.append(Constraint("transmissions_per_s", float(rate_limit)))
    if drop_limit is not None:
        if not (isinstance(drop_limit, (int, float)) and 0.0 < drop_limit <= 1.0):
            raise ValueError(
                f"drop_limit must lie in (0, 1] (a fraction of the sent packets), got "
                f"{drop_limit!r}"
            )
        constraints.append(Constraint("drop_fraction", float(drop_limit)))
    return Objective(
        terms=(
            ("l2sq_mm2_s", L2_SCALE_PER_S * float(horizon), 1.0),
            ("transmissions_per_s", float(rate_scale), float(communication_weight)),
            ("drop_fraction", 1.0, 0.0),
        ),
        risk=risk,
        constraints=tuple(constraints),
        failure_penalty=failure_penalty,
        certification=certification,
    )


#: The cylinder's held-out metrics, each reported as `<metric>_<stat>`.
HELDOUT_METRICS = tuple(jarc.metrics.CYLINDER_METRICS)  # every scenario metric
#: The reference the training never saw (the `unseen` held-out set): a sinusoid of 0.4 Hz at
#: amplitude 0.7 (0.21 m of travel, peak 0.26 m/s, inside the valve's 0.3 m/s). The training
#: family's sinusoids run at 0.25 Hz x speed 0.6-1.0, i.e. 0.15-0.25 Hz.
UNSEEN_REFERENCE = {"shape": 2.0, "sine_frequency": 0.4, "amplitude": 0.7}
#: The network of the drop-fraction set (`ratecap250_*`): Table I's 250 updates/s cap.
DROP_NETWORK = "ratecap:250"
#: The stress references' horizon, s: the tuned designs that break do so after about 5 s.
STRESS_HORIZON = 10.0
#: The key streams of the budget probes, folded into the tuning key: the paper design's rate
#: (and drop fraction) on training draws, and its rate on the Exp. 2 S-curve.
_TRAINING_PROBE, _EXP2_PROBE = 7, 8


# The stress set's default references (`stress_uncertainty`, held out): travel as a
# fraction `amplitude` of the 0.30 m stroke, and frequency, Hz.
_STRESS_AMPLITUDE, _STRESS_FREQUENCY = (0.25, 0.5), (0.6, 1.6)
#: The stress members in training (`make_problem(stress_members=)`): a travel of 0.10 m at
#: 1.0-1.4 Hz, peak speeds 0.31-0.44 m/s, 1.0-1.5x the nominal valve's no-load 0.30 m/s: the
#: edge, where the paper's design holds and a design tuned on the training family alone fails
#: (measured, 32 held-out stress members over 10 s, paper vs k1 = 292 1/s: below 0.31 m/s
#: neither saturates and both hold; at 0.33-0.45 m/s the paper's holds on 13 of 16 members over
#: the ideal network and 7 of 16 over RateCap(250), k1 = 292 fails on 7 and 6 of those, after
#: 1.8-9.7 s, and where it holds its int z1^2 is 1000-1500x the paper's; above 0.48 m/s both
#: fail on 11 of 12 and hold on the same one, so those members teach nothing). The amplitude
#: is the fraction of the 0.30 m stroke.
STRESS_TRAINING_AMPLITUDE = (1.0 / 3.0, 1.0 / 3.0)
#: The stress members' frequency range in training, Hz (see `STRESS_TRAINING_AMPLITUDE`).
STRESS_TRAINING_FREQUENCY = (1.0, 1.4)
#: The stress members' networks in training and held out: the ideal one and RateCap(250), where
#: a held command goes stale while the valve is saturated.
STRESS_NETWORKS = ("ideal", DROP_NETWORK)
#: The training stress members' horizon, s: the stiff designs that break at the edge fail after
#: 1.8-9.7 s, and their tracking is already worse than the paper's within the first periods.
STRESS_TRAINING_HORIZON = 4.0
#: The key streams of the paper design's stress probes (its mean int z1^2 per network).
_STRESS_PROBES = (9, 10)
#: The price of a stress member the design fails where the paper's design holds, per failed
#: fraction (as the quarter car's stress set).
STRESS_FAILURE_PENALTY = 10.0


def _span(value, name: str, unit: str, low: float, high: float):
    """A `(low, high)` range of a stress-set field inside `(low, high]` of its physics."""
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(
            f"stress set: {name} must be a (low, high) pair in {unit}, got {value!r}"
        ) from None
    if not (math.isfinite(a) and math.isfinite(b) and low < a <= b <= high):
        raise ValueError(
            f"stress set: {name} must satisfy {low:g} < low <= high <= {high:g} ({unit}), got "
            f"{value!r}"
        )
    return a, b


def stress_uncertainty(
    amplitude: tuple[float, float] = _STRESS_AMPLITUDE,
    frequency: tuple[float, float] = _STRESS_FREQUENCY,
) -> jarc.Uncertainty:
    """The stress set a tuned cylinder design must survive: sinusoids up to and past the valve's
    saturation speed, with the plant and load spread of `cylinder.default_uncertainty`.

    The reference is `jarc.signals.ReferenceFamily`'s sinusoid (`shape` 2) of travel
    `amplitude` x the 0.30 m stroke at `frequency` Hz, each drawn uniformly (a range with low ==
    high is that value). The default, held out: travel 0.075-0.15 m (`amplitude` 0.25-0.5) at
    0.6-1.6 Hz, peak speeds $\\pi f L$ from 0.14 to 0.75 m/s, from well inside to well past the
    valve's no-load 0.30-0.39 m/s, where the command sits at its $\\pm$10 V limit and, over a
    rate-limited network, a held command goes stale (measured, the nominal plant at 0.1 m and
    1 Hz: the command saturated 16 % of the time for the paper's and for a design tuned on the
    training family alike). The training family's references stay within the valve's speed;
    the training's stress members are `STRESS_TRAINING_AMPLITUDE`, `STRESS_TRAINING_FREQUENCY`
    (the edge, 1.0-1.5x the no-load speed).

    **Raises:** `ValueError` naming the field, the value and the unit: a range not `(low,
    high)` with low <= high, an amplitude outside (0, 1.1] (the training family's largest
    travel, 0.33 m, inside the stroke), a frequency outside (0, 10] Hz.
    """
    a_low, a_high = _span(amplitude, "amplitude", "fraction of the 0.30 m stroke", 0.0, 1.1)
    f_low, f_high = _span(frequency, "frequency", "Hz", 0.0, 10.0)

    def draw(low, high):
        return (
            jarc.distributions.Fixed(low) if low == high else jarc.distributions.Uniform(low, high)
        )

    parameters = dict(cylinder.default_uncertainty().parameters)
    parameters.update(
        {
            "reference.shape": jarc.distributions.Fixed(2.0),
            "reference.amplitude": draw(a_low, a_high),
            "reference.sine_frequency": draw(f_low, f_high),
        }
    )
    speeds = (math.pi * f_low * 0.30 * a_low, math.pi * f_high * 0.30 * a_high)
    return jarc.Uncertainty(
        parameters,
        label=f"cylinder stress: sinusoids of peak speed {speeds[0]:.2f}-{speeds[1]:.2f} m/s "
        "(the valve's no-load speed 0.30-0.39 m/s)",
    )


def _other_gamma(gamma: str) -> str:
    return "paper" if gamma == "tamed" else "tamed"


def _limit(value, name: str, unit: str, high: float | None = None):
    """A budget argument: None, "paper" or a number > 0 (and <= `high`)."""
    if value is None or value == "paper":
        return value
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name} must be None, 'paper' or a finite number ({unit}), got {value!r}")
    if value <= 0 or (high is not None and value > high):
        bounds = f"in (0, {high:g}]" if high is not None else "> 0"
        raise ValueError(f"{name} must be {bounds} ({unit}), got {value!r}")
    return float(value)


def make_problem(
    trigger: str = "etarc",
    *,
    network: str = "ideal",
    horizon: float = 2.0,
    gamma: str = "tamed",
    relaxation: jarc.control.SigmoidRelaxation | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    rate_limit: float | str | None = "paper",
    drop_limit: float | str | None = None,
    certify: int = 4,
    rate_weight: float = 0.0,
    risk: str = "mean",
    key,
    probe_members: int = 16,
    probe_dir=None,
    stress_members: int = 0,
    stress_horizon: float = STRESS_TRAINING_HORIZON,
    stress_limit: str = "probe",
    space: str = "design",
    uncertainty: jarc.Uncertainty | None = None,
) -> Problem:
    """Seed 2's tuning problem as `jarc tune cylinder` runs it: `make_scenario(trigger,
    network=network, horizon=horizon, gamma=gamma, relaxation=relaxation)` from the paper's
    Exp. 2 gains, over `training_uncertainty(trigger, network)`, the space
    `make_space(trigger, bounds=bounds, space=space)` (`"design"` or `"full"`), and
    `make_objective`: tracking subject to
    the budgets.

    - `rate_limit`: mean transmissions/s allowed on the training members, a number, None, or
      `"paper"`: the paper design's mean over `probe_members` training draws of the key
      `fold_in(key, 7)` (`probe_means`).
    - `certify`: Exp. 2 S-curve members per evaluation (a `Certification` under the plant and
      load spread) that must meet the rate budget too (the paper design's rate there, probed
      on `fold_in(key, 8)`, under `rate_limit="paper"`); 0: none. A budget met on average over
      the training family need not hold on one reference.
    - `drop_limit`: mean drop fraction allowed (in (0, 1]), None, or `"paper"` (probed as the
      rate); over a network that drops only.
    - `rate_weight`: the weight of transmissions_per_s / `RATE_SCALE` in the loss (>= 0).
    - `stress_members`: with > 0, one more `Certification` per network of `STRESS_NETWORKS`
      (ideal and RateCap(250)): that many members per evaluation of the training's stress
      references (`stress_uncertainty(STRESS_TRAINING_AMPLITUDE,
      STRESS_TRAINING_FREQUENCY)`: peak speeds 1.0-1.5x the valve's no-load speed) over
      `stress_horizon` s, each holding the mean `l2sq_mm2_s` at most the paper design's mean
      there (probed on `probe_members` draws of `fold_in(key, 9)` and `fold_in(key, 10)`) and
      pricing a member the design fails where the paper's design holds (the same member, run
      with the paper's gains in the same evaluation: `Certification.reference`) at
      `STRESS_FAILURE_PENALTY` per failed fraction: a design may not buy tracking inside the
      valve's speed with a loop that breaks at it where the paper's does not.
      `stress_limit="validation"` instead takes each limit from the paper design on the
      validation set's own stress members (those of `tune(key=key)`'s validation key,
      `jax.random.split(key)[1]`), so that where designs are compared the paper's sits exactly
      at its limits: the comparison is paired, where the probe's mean over other members of a
      metric spanning 0.01-3e4 mm^2 s is not.
    - `key`: the tuning key (`tuning.experiments.experiment_keys(seed)[0]`); `probe_dir`: a
      directory every process can write, needed over several processes (the probes are
      shared out).
    - `uncertainty`: the training draws (default `training_uncertainty(trigger, network)`),
      e.g. a plant spread identified from a rig's logs (`tuning.identify`).

    The budgets as measured are in `problem.info`: `rate_limit_per_s`,
    `rate_limit_from_paper`, `certified_rate_per_s`, `drop_limit`, `drop_limit_from_paper`,
    `certification_members`, `rate_weight`, `rate_scale_per_s`, `l2_scale_mm2_s`, and with
    stress members `stress_members`, `stress_horizon_s`, `stress_l2sq_limit_mm2_s` (per
    network) and `stress_reference`.

    **Raises:** `ValueError` naming the argument, value and unit (an unknown trigger or
    network, a drop limit over the ideal network, budgets out of range, ...).
    """
    rate_limit = _limit(rate_limit, "rate_limit", "transmissions/s")
    drop_limit = _limit(drop_limit, "drop_limit", "fraction of the sent packets", high=1.0)
    _check_budgets(network, drop_limit, certify, rate_weight, stress_members, stress_horizon)
    if stress_limit not in ("probe", "validation"):
        raise ValueError(f"stress_limit must be 'probe' or 'validation', got {stress_limit!r}")
    gain_space = make_space(trigger, bounds=bounds, space=space)
    scenario, paper_gains = make_scenario(
        trigger, network=network, horizon=horizon, gamma=gamma, relaxation=relaxation
    )
    if uncertainty is None:
        uncertainty = training_uncertainty(trigger, network)
    probe = _Probe(scenario, paper_gains, key, probe_members, probe_dir)
    wanted = [
        m
        for m, limit in (("transmissions_per_s", rate_limit), ("drop_fraction", drop_limit))
        if limit == "paper"
    ]
    measured_rate = None
    if wanted:
        paper_means = probe.means(uncertainty, wanted, _TRAINING_PROBE, "training")
        if rate_limit == "paper":
            measured_rate = rate_limit = paper_means["transmissions_per_s"]
        if drop_limit == "paper":
            drop_limit = paper_means["drop_fraction"]
    certification, certified_rate = None, None
    if rate_limit is not None and certify > 0:
        certification, certified_rate = _rate_certification(
            probe, rate_limit, measured_rate is not None, certify
        )
    settings = dict(trigger=trigger, gamma=gamma, relaxation=relaxation, horizon=stress_horizon)
    stress, stress_limits = _stress_certifications(
        probe, stress_members, stress_limit, settings, first=0 if certification is None else 1
    )
    certifications = ((certification,) if certification is not None else ()) + stress
    objective = make_objective(
        horizon=horizon,
        communication_weight=rate_weight,
        rate_limit=rate_limit,
        drop_limit=drop_limit,
        risk=risk,
        certification=certifications[0] if len(certifications) == 1 else certifications or None,
    )
    info = {
        "rate_limit_per_s": rate_limit,
        "rate_limit_from_paper": measured_rate is not None,
        "certified_rate_per_s": certified_rate,
        "drop_limit": drop_limit,
        "drop_limit_from_paper": "drop_fraction" in wanted,
        "certification_members": 0 if certification is None else certification.members,
        "rate_weight": rate_weight,
        "rate_scale_per_s": RATE_SCALE,
        "l2_scale_mm2_s": L2_SCALE_PER_S * horizon,
    }
    if stress_members:
        info.update(
            {
                "stress_members": stress_members,
                "stress_horizon_s": float(stress_horizon),
                "stress_l2sq_limit_mm2_s": stress_limits,
                "stress_limit_from": stress_limit,
                "stress_reference": {
                    "amplitude": STRESS_TRAINING_AMPLITUDE,
                    "sine_frequency_hz": STRESS_TRAINING_FREQUENCY,
                },
            }
        )
    return Problem(gain_space, objective, scenario, uncertainty, paper_gains, info=info)


def _check_budgets(network, drop_limit, certify, rate_weight, stress_members, stress_horizon):
    """`make_problem`'s budget arguments, before any work."""
    if drop_limit is not None and network == "ideal":
        raise ValueError(
            "drop_limit: the ideal network drops no packet; train over a network that drops "
            "(ratecap:R or congestion) to hold a drop fraction"
        )
    if isinstance(certify, bool) or not isinstance(certify, int) or certify < 0:
        raise ValueError(f"certify must be an integer >= 0 (members), got {certify!r}")
    if not (
        isinstance(rate_weight, int | float) and math.isfinite(rate_weight) and rate_weight >= 0
    ):
        raise ValueError(
            f"rate_weight must be a finite number >= 0 (dimensionless, per {RATE_SCALE:g} "
            f"transmissions/s), got {rate_weight!r}"
        )
    if (
        isinstance(stress_members, bool)
        or not isinstance(stress_members, int)
        or stress_members < 0
    ):
        raise ValueError(
            f"stress_members must be an integer >= 0 (members per evaluation and network), got "
            f"{stress_members!r}"
        )
    if not (
        isinstance(stress_horizon, int | float)
        and math.isfinite(stress_horizon)
        and stress_horizon > 0
    ):
        raise ValueError(f"stress_horizon must be a finite number > 0 (s), got {stress_horizon!r}")


class _Probe:
    """The paper design's means that set a budget: `probe_members` draws of a key stream of
    the tuning key, shared out through `probe_dir` over several processes."""

    def __init__(self, scenario, paper_gains, key, members, directory):
        self.scenario, self.paper_gains, self.key = scenario, paper_gains, key
        self.members, self.directory = members, directory

    def means(self, uncertainty, metrics, stream, name, scenario=None) -> dict:
        return probe_means(
            self.scenario if scenario is None else scenario,
            uncertainty,
            self.paper_gains,
            metrics,
            key=jax.random.fold_in(self.key, stream),
            out=None if self.directory is None else self.directory / name,
            n=self.members,
        )


def _rate_certification(probe, rate_limit, from_paper: bool, certify: int):
    """The rate budget held on the paper's own reference too (the family's nominal member,
    which the plant-and-load draws leave so): `(certification, its rate limit)`."""
    plant_and_load = cylinder.default_uncertainty()
    certified_rate = rate_limit
    if from_paper:
        certified_rate = probe.means(plant_and_load, ["transmissions_per_s"], _EXP2_PROBE, "exp2")
        certified_rate = certified_rate["transmissions_per_s"]
    certification = Certification(
        scenario=probe.scenario,
        uncertainty=plant_and_load,
        members=certify,
        constraints=(Constraint("transmissions_per_s", certified_rate),),
    )
    return certification, certified_rate


def _stress_certifications(probe, members: int, rule: str, settings: dict, *, first: int):
    """One stress `Certification` per network of `STRESS_NETWORKS` (`make_problem`'s
    `stress_members`), each limit the paper design's int z1^2 there: `(certifications,
    {network: limit})`."""
    stress, limits = (), {}
    if not members:
        return stress, limits
    draws = stress_uncertainty(STRESS_TRAINING_AMPLITUDE, STRESS_TRAINING_FREQUENCY)
    for j, (net, stream) in enumerate(zip(STRESS_NETWORKS, _STRESS_PROBES, strict=True)):
        stressed, _ = make_scenario(
            settings["trigger"],
            network=net,
            horizon=settings["horizon"],
            gamma=settings["gamma"],
            relaxation=settings["relaxation"],
        )
        if rule == "probe":
            # the paper design's own tracking there (its failed members left out)
            where = f"stress_{net.replace(':', '')}"
            limit = probe.means(draws, ["l2sq_mm2_s"], stream, where, scenario=stressed)
            limit = limit["l2sq_mm2_s"]
        else:
            limit = _validation_limit(probe, stressed, draws, members, first + j, net)
        limits[net] = limit
        stress += (
            Certification(
                scenario=stressed,
                uncertainty=draws,
                members=members,
                constraints=(Constraint("l2sq_mm2_s", limit),),
                failure_penalty=STRESS_FAILURE_PENALTY,
                reference=probe.paper_gains,
            ),
        )
    return stress, limits


def _validation_limit(probe, stressed, draws, members: int, index: int, net: str) -> float:
    """The paper design's mean int z1^2 on the validation set's own stress members (those of
    `tune(key=key)`'s validation key) of the certification at `index`."""
    test = Certification(scenario=stressed, uncertainty=draws, members=members, failure_penalty=1.0)
    validation_key = jax.random.split(probe.key)[1]
    values = jax.jit(lambda g: test.values(g, validation_key, index))(probe.paper_gains)
    ok = jnp.asarray(values["ok"])
    if not bool(jnp.any(ok)):
        raise ValueError(
            f"stress_limit='validation': the paper's design fails on all {members} validation "
            f"stress members over {net}, so it sets no int z1^2 limit (mm^2 s); give more "
            "stress_members or stress_limit='probe'"
        )
    return float(jnp.sum(jnp.where(ok, values["l2sq_mm2_s"], 0.0)) / jnp.sum(ok))


def make_heldout_sets(
    trigger: str = "etarc",
    *,
    key,
    network: str = "ideal",
    gamma: str = "tamed",
    horizon: float = 30.0,
    members: int = 256,
    stress_members: int = 0,
) -> tuple[HeldoutSet, ...]:
    """The held-out sets `jarc tune cylinder` scores every design on, all over the plant and
    load spread of `cylinder.default_uncertainty` (the reference fixed per set), `members`
    members each, each with its own key from `key` (`tuning.experiments.experiment_keys(seed)[1]`), with
    the hard trigger (no relaxation):

    - `heldout` (main): the Exp. 2 S-curve over `network` for `horizon` s; paired in
      `l2sq_mm2_s`, `transmissions_per_s` and, over a network that drops, `drop_fraction`;
    - `unseen` (`unseen_*`): `UNSEEN_REFERENCE`, a reference the training never saw;
    - `ratecap250` (`ratecap250_*`): the Exp. 2 S-curve over `DROP_NETWORK` (its drop
      fraction; left out when `network` is that one);
    - `other_gamma` (`printed_gamma_*` or `tamed_gamma_*`): the Exp. 2 S-curve with the other
      $\\Gamma$ than `gamma` put into each design's gains (tuned on the tamed one, reported on
      the printed one: the paper's design as printed);
    - with `stress_members` > 0, `stress` (`stress_*`) and `stress_ratecap250`
      (`stress_ratecap250_*`): the stress references (`stress_uncertainty`, sinusoids
      up to and past the valve's speed) for `STRESS_HORIZON` s over the ideal network and over
      RateCap(250), paired in `l2sq_mm2_s`, with `<prefix>failures_where_paper_holds`.
    """

    def scenario_on(net):
        return make_scenario(trigger, network=net, horizon=horizon, gamma=gamma)[0]

    plant_and_load = cylinder.default_uncertainty()
    held = scenario_on(network)
    unseen = eqx.tree_at(
        lambda s: s.reference, held, jarc.signals.ReferenceFamily(**UNSEEN_REFERENCE)
    )
    unseen = dataclasses.replace(unseen, name=f"{held.name} unseen")
    other = _other_gamma(gamma)
    other_vector = jnp.asarray(
        jarc.control.PAPER_GAMMA if other == "paper" else jarc.control.TAMED_GAMMA
    )
    label = "printed" if other == "paper" else "tamed"
    metrics = HELDOUT_METRICS
    sets = [
        HeldoutSet(
            "heldout",
            held,
            plant_and_load,
            members,
            key,
            metrics=metrics,
            paired=("l2sq_mm2_s", "transmissions_per_s")
            + (("drop_fraction",) if network != "ideal" else ()),
            description=f"the Exp. 2 S-curve over {network}",
        ),
        HeldoutSet(
            "unseen",
            unseen,
            plant_and_load,
            members,
            jax.random.fold_in(key, 1),
            metrics=metrics,
            prefix="unseen_",
            paired=("l2sq_mm2_s",),
            description=f"a {UNSEEN_REFERENCE['sine_frequency']:g} Hz sinusoid the training never saw",
        ),
    ]
    if network != DROP_NETWORK:
        sets.append(
            HeldoutSet(
                "ratecap250",
                scenario_on(DROP_NETWORK),
                plant_and_load,
                members,
                jax.random.fold_in(key, 2),
                metrics=metrics,
                prefix="ratecap250_",
                paired=("drop_fraction",),
                description=f"the Exp. 2 S-curve over {DROP_NETWORK}",
            )
        )
    sets.append(
        HeldoutSet(
            "other_gamma",
            held,
            plant_and_load,
            members,
            jax.random.fold_in(key, 3),
            metrics=metrics,
            prefix=f"{label}_gamma_",
            paired=("l2sq_mm2_s",),
            gains_of=lambda gains: set_gain(gains, "Gamma", other_vector),
            description=f"the Exp. 2 S-curve with the {label} Gamma in the design",
        )
    )
    if stress_members:
        sets += _stress_sets(trigger, gamma, stress_members, key)
    return tuple(sets)


def _stress_sets(trigger: str, gamma: str, members: int, key) -> list:
    """The held-out stress sets `stress` and `stress_ratecap250` (`make_heldout_sets`)."""
    sets = []
    names = ("stress", "stress_ratecap250")
    for j, (name, net) in enumerate(zip(names, STRESS_NETWORKS, strict=True)):
        stressed = make_scenario(trigger, network=net, horizon=STRESS_HORIZON, gamma=gamma)[0]
        sets.append(
            HeldoutSet(
                name,
                stressed,
                stress_uncertainty(),
                members,
                jax.random.fold_in(key, 4 + j),
                metrics=HELDOUT_METRICS,
                prefix=f"{name}_",
                paired=("l2sq_mm2_s",),
                description=f"sinusoids up to and past the valve's speed over {net}",
            )
        )
    return sets
