"""Seed 2 study: Exp. 1 (C1 vs C2 over a congested network), Exp. 2 (Table I: RC, ARC, ET-ARC
with unlimited and rate-capped bandwidth), Zeno statistics, and the paper's claims as checks
(Chen et al., IEEE TSMC 2025; sheet `seed2-model.md`).

Everything is a function of a `CylinderSetup` (the documented [A] choices of the sheet) and a key.
Each claim function returns `{"holds": bool, "measured": {...}, "paper": {...}}`.

"Better tracking" is decided on the three metrics of Table I: $\\|z_1\\|_1 = \\int|z_1|dt$,
$\\int z_1^2dt$ (the sheet's reading of the column "$\\|z_1\\|_2$"; its square root orders the
runs identically) and $\\max|z_1|$: A is better than B when it is smaller on all three.
"""

import dataclasses
import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jarc import (
    PAPER_GAMMA,
    TAMED_GAMMA,
    AbsoluteThresholdTrigger,
    AdjustableTrigger,
    CongestionDropout,
    CurrentDriver,
    CylinderARC,
    CylinderARCGains,
    LoadForce,
    NetworkedController,
    OccupationSchedule,
    RateCap,
    Rollout,
    Scenario,
    SCurveReference,
    SensorChain,
    SingleRodCylinder,
    TimeTrigger,
    Uncertainty,
    Uniform,
    batch_map,
    check_in_range,
    check_nonnegative,
    check_positive,
    cylinder_metrics,
    simulate,
    validate,
)


#: Table I of the paper (Exp. 2, 30 s): L1 (mm s), "L2" (printed, read as mm^2 s), max (mm).
PAPER_TABLE1 = {
    "inf_rc": {"l1_mm_s": 12.92, "l2_printed": 15.16, "max_mm": 3.21},
    "inf_arc": {"l1_mm_s": 8.12, "l2_printed": 6.88, "max_mm": 3.08},
    "lim_rc": {"l1_mm_s": 19.27, "l2_printed": 29.73, "max_mm": 4.27},
    "lim_arc": {"l1_mm_s": 16.34, "l2_printed": 26.52, "max_mm": 4.03},
    "lim_etarc": {"l1_mm_s": 11.03, "l2_printed": 16.73, "max_mm": 3.51},
}
TABLE1_LABELS = {
    "inf_rc": "Infinite bandwidth, RC",
    "inf_arc": "Infinite bandwidth, ARC",
    "lim_rc": "Limited bandwidth, RC",
    "lim_arc": "Limited bandwidth, ARC",
    "lim_etarc": "Limited bandwidth, ET-ARC",
}
#: An "infinite" rate cap (updates/s): a `RateCap` at this rate delivers every packet, so the
#: unlimited and limited rows share one compiled rollout, batched with `vmap` over the cap.
UNLIMITED_RATE = 1e12
#: The metrics that decide "better" (Table I's columns).
DECIDING_METRICS = ("l1_mm_s", "l2sq_mm2_s", "max_mm")


@dataclasses.dataclass(frozen=True)
class CylinderSetup:
    """Calibration of the seed 2 study; every field is a sheet [A] default unless marked.

    - `gamma`: `"paper"` (the printed $\\Gamma$ [P], default) or `"tamed"`
      ($\\gamma_2 = \\gamma_3 = 10^{-5}$, sheet 0.2 [A]). The claims use this one; the report
      shows the other beside it. The paper's value is the default for the same reason as every
      other printed number in jarc's reproductions: where the paper gives a value, it is used.
      (Under the tamed $\\Gamma$, ARC's max |z1| exceeds RC's and three Table I claims fail;
      the report prints both verdicts.)
    - `horizon` (s): 30 [P] for both experiments.
    - `sample_period` (s): controller, trigger and network rate, 1 ms [A].
    - `plant_step` (s): RK4 step upper bound, 0.1 ms [A] (a whole number per sample).
    - `sensor_noise`: add white noise of `noise_std` (m, m/s, Pa, Pa) at the samples; off by
      default (ideal 4-channel sensors [A]).
    - `rate_cap` (updates/s): Exp. 2 $f_{cap}$, 250 [A]; `rate_cap_mode`: `"stochastic"` (the
      paper's "lose ... stochastically") or `"window"`; `rate_cap_sensitivity`: other caps.
    - `exp2_occupation` (%): the background occupation the ET-ARC trigger sees in Exp. 2
      (the paper: "the bulk of the bandwidth hogged by two virtual nodes"; no number) [A] 80 %,
      so $\\epsilon_j = 0.8$ by Eq. (37).
    - `exp1_switch_time` (s), `exp1_levels` (%): idle 20 % before 15 s [P: idle 0-15 s],
      congested 80 % after [A].
    - `static_epsilon`: $\\bar\\epsilon$ of C2 (sheet 2.7 [A], 0.5).
    - `ack`: acknowledgement from the actuator (sheet: off).
    - `zeno_horizon` (s), `zeno_sample_period` (s): the fine-check ET-ARC run, 0.1 ms.
    - `seeds`: network seeds for the seed spread (vmapped).
    """

    gamma: str = "paper"
    horizon: float = 30.0
    sample_period: float = 1e-3
    plant_step: float = 1e-4
    sensor_noise: bool = False
    noise_std: tuple = (1e-6, 1e-4, 1e3, 1e3)
    rate_cap: float = 250.0
    rate_cap_mode: str = "stochastic"
    rate_cap_sensitivity: tuple = (150.0, 400.0)
    exp2_occupation: float = 80.0
    exp1_switch_time: float = 15.0
    exp1_levels: tuple = (20.0, 80.0)
    static_epsilon: float = 0.5
    ack: bool = False
    zeno_horizon: float = 30.0
    zeno_sample_period: float = 1e-4
    seeds: tuple = (0, 1, 2)

    def __post_init__(self):
        if self.gamma not in ("paper", "tamed"):
            raise ValueError(f"CylinderSetup.gamma must be 'paper' or 'tamed', got {self.gamma!r}")
        check_positive("CylinderSetup.horizon", self.horizon, "s")
        check_positive("CylinderSetup.sample_period", self.sample_period, "s")
        check_positive("CylinderSetup.plant_step", self.plant_step, "s")
        check_positive("CylinderSetup.rate_cap", self.rate_cap, "updates/s")
        check_positive(
            "CylinderSetup.rate_cap_sensitivity", list(self.rate_cap_sensitivity), "updates/s"
        )
        check_in_range("CylinderSetup.exp2_occupation", self.exp2_occupation, 0.0, 100.0, "%")
        check_in_range("CylinderSetup.exp1_levels", list(self.exp1_levels), 0.0, 100.0, "%")
        check_nonnegative("CylinderSetup.noise_std", list(self.noise_std), "(m, m/s, Pa, Pa)")

    def shortened(self, horizon: float) -> "CylinderSetup":
        """The same setup over `horizon` s, the Exp. 1 congestion starting at half of it."""
        return dataclasses.replace(
            self,
            horizon=horizon,
            exp1_switch_time=horizon / 2.0,
            zeno_horizon=min(self.zeno_horizon, horizon),
        )


# --- scenario builders -----------------------------------------------------------------------


def make_plant(setup: CylinderSetup | None = None) -> SingleRodCylinder:
    """The sheet's mismatched true plant (`SingleRodCylinder.true_plant()`)."""
    del setup
    return SingleRodCylinder.true_plant()


def make_reference(experiment: int) -> SCurveReference:
    """The 30 s back-and-forth S-curve of Exp. 1 or Exp. 2 (sheet 2.8)."""
    if experiment == 1:
        return SCurveReference.exp1()
    if experiment == 2:
        return SCurveReference.exp2()
    raise ValueError(f"experiment must be 1 or 2, got {experiment!r}")


def make_sensor(setup: CylinderSetup) -> SensorChain:
    """The plant's sensors (`SingleRodCylinder.default_sensor`: ideal, 4 channels), or with
    white noise of `setup.noise_std` (m, m/s, Pa, Pa) on the same channels (no lag, no ADC)."""
    sensor = make_plant(setup).default_sensor()
    if not setup.sensor_noise:
        return sensor
    return SensorChain(
        channels=sensor.channels,
        names=sensor.names,
        noise_std=jnp.asarray(setup.noise_std),
        full_scale=jnp.full(4, jnp.inf),
        lag=False,
        noise=True,
        quantize=False,
    )


def make_driver() -> CurrentDriver:
    """The plant's driver (`SingleRodCylinder.default_driver`): $\\pm 10$ V hard saturation,
    no DAC (sheet 1.2)."""
    return SingleRodCylinder().default_driver()


def initial_state(plant: SingleRodCylinder, reference: SCurveReference, load: LoadForce):
    """Sheet 1.2: at rest at $x_d(0)$, pressures balancing $F(0)$ with equal valve drops;
    checked by `SingleRodCylinder.check_state`."""
    y0 = plant.equilibrium_state(reference(0.0)[0], load.inputs(0.0)[0])
    plant.check_state(y0)
    return y0


def substeps_for(sample_period: float, plant_step: float) -> int:
    """RK4 steps per sample so that the step is at most `plant_step`."""
    return max(1, math.ceil(sample_period / plant_step - 1e-9))


def gains_for(experiment: int, gamma: str) -> CylinderARCGains:
    """Exp. 1 or Exp. 2 gains of the paper with the chosen $\\Gamma$."""
    return CylinderARCGains.exp1(gamma) if experiment == 1 else CylinderARCGains.exp2(gamma)


def gamma_vector(gamma: str):
    return jnp.asarray(PAPER_GAMMA if gamma == "paper" else TAMED_GAMMA)


# The trigger of each controller kind: RC and ARC send every sample (Yao 2000), C1 and C2 are
# Exp. 1's comparison triggers, ET-ARC the paper's adjustable trigger (Eqs. 33-37).
_TRIGGERS = {
    "rc": TimeTrigger(),
    "arc": TimeTrigger(),
    "c1": AbsoluteThresholdTrigger.c1(),
    "c2": AbsoluteThresholdTrigger.c2(),
    "etarc": AdjustableTrigger(),
}


def make_controller(
    kind: str, setup: CylinderSetup, network, *, sample_period=None, occupation=None
) -> NetworkedController:
    """`kind` in `"rc"`, `"arc"` (time-triggered, Yao 2000), `"etarc"`, `"c1"`, `"c2"`,
    wrapped with `network` (whose `sample_period` must match)."""
    if kind not in _TRIGGERS:
        raise ValueError(f"kind must be one of {tuple(_TRIGGERS)}, got {kind!r}")
    sample_period = setup.sample_period if sample_period is None else sample_period
    inner = CylinderARC(
        sample_period=sample_period, adaptation=(kind != "rc"), trigger=_TRIGGERS[kind]
    )
    schedule = None if occupation is None else OccupationSchedule((0.0,), (float(occupation),))
    return NetworkedController(inner, network, occupation_schedule=schedule, ack=setup.ack)


def _validate(plant, controller, gains, load, reference, setup, y0):
    """`jarc.validate` on the concrete inputs, once, before the batch is traced (inside it the
    leaves are tracers and `simulate` skips the checks)."""
    validate(
        plant,
        controller,
        gains,
        load,
        sensor=make_sensor(setup),
        driver=make_driver(),
        reference=reference,
        y0=y0,
    )


def _simulate(plant, controller, gains, load, reference, setup, key, horizon, substeps, y0):
    return simulate(
        plant,
        controller,
        gains,
        load,
        horizon=horizon,
        key=key,
        sensor=make_sensor(setup),
        driver=make_driver(),
        reference=reference,
        y0=y0,
        substeps=substeps,
        validate=False,
    )


def exp2_batch(
    kind: str,
    setup: CylinderSetup,
    rate_caps,
    gammas=("tamed",),
    keys=None,
    horizon=None,
    sample_period=None,
    occupation=None,
) -> Rollout:
    """Exp. 2 rollouts of controller `kind` under `RateCap(max_rate)` for every combination
    of `rate_caps` (updates/s; `UNLIMITED_RATE` for the infinite-bandwidth rows), `gammas`
    and `keys`, one `jarc.batch_map` over the flattened grid (shape `(len(rate_caps) *
    len(gammas) * len(keys),)`, rate caps slowest). **Returns:** a batched `Rollout`."""
    horizon = setup.horizon if horizon is None else horizon
    sample_period = setup.sample_period if sample_period is None else sample_period
    keys = [jax.random.key(s) for s in setup.seeds[:1]] if keys is None else keys
    occupation = setup.exp2_occupation if occupation is None else occupation
    plant, reference, load = make_plant(setup), make_reference(2), LoadForce()
    network = RateCap(
        sample_period=sample_period, max_rate=setup.rate_cap, mode=setup.rate_cap_mode
    )
    controller = make_controller(
        kind,
        setup,
        network,
        sample_period=sample_period,
        occupation=occupation if kind == "etarc" else None,
    )
    gains0 = gains_for(2, setup.gamma)
    y0 = initial_state(plant, reference, load)
    _validate(plant, controller, gains0, load, reference, setup, y0)
    substeps = substeps_for(sample_period, setup.plant_step)
    grid = [(r, g, k) for r in rate_caps for g in gammas for k in keys]
    caps = jnp.asarray([float(r) for r, _, _ in grid])
    gam = jnp.stack([gamma_vector(g) for _, g, _ in grid])
    ks = jnp.stack([k for _, _, k in grid])

    def one(shared_gains, member):
        cap, gamma, key = member
        ctrl = eqx.tree_at(lambda c: c.network.max_rate, controller, cap)
        gains = eqx.tree_at(lambda g: g.Gamma, shared_gains, gamma)
        return _simulate(plant, ctrl, gains, load, reference, setup, key, horizon, substeps, y0)

    # The shared gains are compile-time constants (closed over, not jit arguments): as jit
    # arguments XLA folds fewer constants and the rollouts move by ~1e-12 relative.
    return jax.jit(functools.partial(batch_map, one, gains0))((caps, gam, ks))


def exp1_batch(
    kind: str, setup: CylinderSetup, gammas=("tamed",), keys=None, horizon=None
) -> Rollout:
    """Exp. 1 rollouts of `kind` (`"c1"` or `"c2"`) over `CongestionDropout` with the
    idle/congested schedule, batched over `gammas` x `keys`."""
    horizon = setup.horizon if horizon is None else horizon
    keys = [jax.random.key(s) for s in setup.seeds[:1]] if keys is None else keys
    plant, reference, load = make_plant(setup), make_reference(1), LoadForce()
    schedule = OccupationSchedule(
        (0.0, float(setup.exp1_switch_time)), tuple(float(v) for v in setup.exp1_levels)
    )
    network = CongestionDropout(sample_period=setup.sample_period, occupation_schedule=schedule)
    controller = make_controller(kind, setup, network)
    gains0 = gains_for(1, setup.gamma)
    gains0 = eqx.tree_at(lambda g: g.trigger.static_epsilon, gains0, setup.static_epsilon)
    y0 = initial_state(plant, reference, load)
    _validate(plant, controller, gains0, load, reference, setup, y0)
    substeps = substeps_for(setup.sample_period, setup.plant_step)
    grid = [(g, k) for g in gammas for k in keys]
    gam = jnp.stack([gamma_vector(g) for g, _ in grid])
    ks = jnp.stack([k for _, k in grid])

    def one(shared_gains, member):
        gamma, key = member
        gains = eqx.tree_at(lambda g: g.Gamma, shared_gains, gamma)
        return _simulate(
            plant, controller, gains, load, reference, setup, key, horizon, substeps, y0
        )

    return jax.jit(functools.partial(batch_map, one, gains0))((gam, ks))


def member(rollout: Rollout, i: int) -> Rollout:
    """Member `i` of a batched rollout."""
    return jax.tree_util.tree_map(lambda x: x[i] if jnp.ndim(x) > 0 else x, rollout)


# --- metrics ---------------------------------------------------------------------------------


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


# --- claims ----------------------------------------------------------------------------------


def _claim(holds, measured, paper):
    return {"holds": bool(holds), "measured": measured, "paper": paper}


def better(a: dict, b: dict, metrics=DECIDING_METRICS) -> bool:
    """A tracks better than B: smaller on every one of `metrics`."""
    return all(a[m] < b[m] for m in metrics)


def _pick(row: dict):
    keys = ("l1_mm_s", "l2sq_mm2_s", "l2_mm_s05", "max_mm", "transmissions_per_s", "drop_fraction")
    return {k: row[k] for k in keys if k in row}


def claim_unlimited_arc_beats_rc(table: dict):
    """Table I, infinite bandwidth: ARC < RC on L1, $\\int z_1^2$ and max."""
    paper = {
        "inf_rc": PAPER_TABLE1["inf_rc"],
        "inf_arc": PAPER_TABLE1["inf_arc"],
        "ratio_rc_over_arc": {"l1": 1.59, "l2_printed": 2.20, "max": 1.04},
    }
    a, r = table["inf_arc"], table["inf_rc"]
    measured = {
        "inf_rc": _pick(r),
        "inf_arc": _pick(a),
        "ratio_rc_over_arc": {m: r[m] / a[m] for m in DECIDING_METRICS},
    }
    return _claim(better(a, r), measured, paper)


def claim_limited_order(table: dict):
    """Table I, limited bandwidth: ET-ARC better than ARC and RC, and ARC better than RC."""
    e, a, r = table["lim_etarc"], table["lim_arc"], table["lim_rc"]
    parts = {
        "etarc_beats_arc": better(e, a),
        "etarc_beats_rc": better(e, r),
        "arc_beats_rc": better(a, r),
    }
    paper = {k: PAPER_TABLE1[k] for k in ("lim_rc", "lim_arc", "lim_etarc")}
    paper["ratio_arc_over_etarc"] = {"l1": 1.48, "l2_printed": 1.59, "max": 1.15}
    measured = {
        **parts,
        **{k: _pick(table[k]) for k in ("lim_rc", "lim_arc", "lim_etarc")},
        "ratio_arc_over_etarc": {m: a[m] / e[m] for m in DECIDING_METRICS},
    }
    return _claim(all(parts.values()), measured, paper)


def claim_limited_etarc_beats_arc(table: dict):
    """Limited bandwidth: ET-ARC better than ARC (one part of `claim_limited_order`)."""
    e, a = table["lim_etarc"], table["lim_arc"]
    return _claim(
        better(e, a),
        {"lim_etarc": _pick(e), "lim_arc": _pick(a)},
        {k: PAPER_TABLE1[k] for k in ("lim_arc", "lim_etarc")},
    )


def claim_limited_arc_beats_rc(table: dict):
    """Limited bandwidth: ARC better than RC."""
    a, r = table["lim_arc"], table["lim_rc"]
    return _claim(
        better(a, r),
        {"lim_arc": _pick(a), "lim_rc": _pick(r)},
        {k: PAPER_TABLE1[k] for k in ("lim_rc", "lim_arc")},
    )


def claim_unlimited_arc_best(table: dict):
    """ARC with infinite bandwidth is the best of the five rows on every Table I metric."""
    best = table["inf_arc"]
    others = {k: v for k, v in table.items() if k != "inf_arc"}
    parts = {k: better(best, v) for k, v in others.items()}
    measured = {
        "beats": parts,
        **{k: _pick(v) for k, v in table.items()},
        "degradation_lim_over_inf_arc": {
            m: table["lim_arc"][m] / best[m] for m in DECIDING_METRICS
        },
    }
    paper = {
        "table1": PAPER_TABLE1,
        "degradation_lim_over_inf_arc": {"l1": 2.0, "l2_printed": 3.9, "max": 1.3},
    }
    return _claim(all(parts.values()), measured, paper)


def claim_etarc_below_cap(table: dict, rate_cap: float):
    """Fig. 7: ET-ARC's mean trigger rate stays below the cap while ARC/RC (1 kHz) exceed it."""
    e = table["lim_etarc"]["transmissions_per_s"]
    a = table["lim_arc"]["transmissions_per_s"]
    r = table["lim_rc"]["transmissions_per_s"]
    measured = {
        "rate_cap_Hz": rate_cap,
        "etarc_per_s": e,
        "arc_per_s": a,
        "rc_per_s": r,
        "etarc_drop_fraction": table["lim_etarc"]["drop_fraction"],
        "arc_drop_fraction": table["lim_arc"]["drop_fraction"],
    }
    paper = {
        "statement": "ET-ARC average triggers per second below the cap; ARC and RC "
        "above it, losing data stochastically (Fig. 7, no numbers)"
    }
    return _claim(e < rate_cap < min(a, r), measured, paper)


#: Drop fraction above which a phase counts as a loss blackout (the loop is open, so "tracks
#: better" compares two lost loops and says nothing about the trigger).
BLACKOUT_DROP_FRACTION = 0.5


def claim_exp1_congested(c1: dict, c2: dict):
    """Exp. 1, congested phase: C1 transmits less than C2 and tracks better (all 3 metrics),
    with the control still reaching the valve: the claim is about tracking under congestion, so
    it does not hold when either run's drop fraction exceeds `BLACKOUT_DROP_FRACTION`."""
    parts = {
        "c1_transmits_less": c1["transmissions"] < c2["transmissions"],
        "c1_tracks_better": better(c1, c2),
        "no_blackout": max(c1["drop_fraction"], c2["drop_fraction"]) <= BLACKOUT_DROP_FRACTION,
    }
    measured = {
        **parts,
        "c1": _pick(c1) | {"transmissions": c1["transmissions"], "drops": c1["drops"]},
        "c2": _pick(c2) | {"transmissions": c2["transmissions"], "drops": c2["drops"]},
    }
    paper = {"statement": "t in [15, 30): C1 fewer triggers than C2 and better tracking (Fig. 5)"}
    return _claim(all(parts.values()), measured, paper)


def claim_exp1_idle(c1: dict, c2: dict):
    """Exp. 1, idle phase: C1 tracks better than C2 (and, with smaller thresholds, sends
    more; reported, not required)."""
    measured = {
        "c1_tracks_better": better(c1, c2),
        "c1_transmits_more": c1["transmissions"] > c2["transmissions"],
        "c1": _pick(c1) | {"transmissions": c1["transmissions"], "drops": c1["drops"]},
        "c2": _pick(c2) | {"transmissions": c2["transmissions"], "drops": c2["drops"]},
    }
    paper = {"statement": "t in [0, 15): more accurate tracking by C1 with smaller thresholds"}
    return _claim(measured["c1_tracks_better"], measured, paper)


def claim_no_zeno(coarse: dict, fine: dict, coarse_period: float, fine_period: float):
    """Theorem 1 (no Zeno behaviour), checked with a discrete trigger: the minimum
    inter-event time exceeds the check period both at `coarse_period` (1 ms) and at
    `fine_period` (0.1 ms), i.e. the trigger never fires on two consecutive checks."""
    keys = ("inter_event_min_s", "inter_event_p1_s", "inter_event_mean_s", "transmissions_per_s")
    measured = {
        "check_1ms": {"check_period_s": coarse_period, **{k: coarse[k] for k in keys}},
        "check_0p1ms": {"check_period_s": fine_period, **{k: fine[k] for k in keys}},
    }
    holds = (coarse["inter_event_min_s"] > coarse_period * (1 + 1e-9)) and (
        fine["inter_event_min_s"] > fine_period * (1 + 1e-9)
    )
    paper = {"statement": "t_j^* > 0 for every inter-event interval (Theorem 1, Zeno-free)"}
    return _claim(holds, measured, paper)


__all__ = [
    "DECIDING_METRICS",
    "PAPER_TABLE1",
    "CylinderSetup",
    "UNLIMITED_RATE",
    "better",
    "claim_etarc_below_cap",
    "claim_exp1_congested",
    "claim_exp1_idle",
    "claim_limited_arc_beats_rc",
    "claim_limited_etarc_beats_arc",
    "claim_limited_order",
    "claim_no_zeno",
    "claim_unlimited_arc_beats_rc",
    "claim_unlimited_arc_best",
    "exp1_batch",
    "exp2_batch",
    "initial_state",
    "make_controller",
    "make_plant",
    "make_reference",
    "make_sensor",
    "member",
    "metrics_dict",
]


# --- Monte Carlo scenarios and the default uncertainty ----------------------------------------

#: The Monte Carlo names of the controllers (`jarc montecarlo cylinder --controller`).
MONTECARLO_CONTROLLERS = ("rc", "arc", "etarc", "c1", "c2")


def make_network(spec: str, sample_period: float):
    """A network from its command-line name: `"ideal"`, `"ratecap:R"` (a `RateCap` at R
    updates/s, stochastic drops) or `"congestion"` (`CongestionDropout` with the Exp. 1
    idle/congested schedule of `CylinderSetup`)."""
    from jarc import IdealNetwork

    if spec == "ideal":
        return IdealNetwork(sample_period=sample_period)
    if spec.startswith("ratecap:"):
        rate = float(spec.split(":", 1)[1])
        check_positive("network rate cap", rate, "updates/s")
        return RateCap(sample_period=sample_period, max_rate=rate)
    if spec == "congestion":
        setup = CylinderSetup()
        schedule = OccupationSchedule(
            (0.0, float(setup.exp1_switch_time)), tuple(float(v) for v in setup.exp1_levels)
        )
        return CongestionDropout(sample_period=sample_period, occupation_schedule=schedule)
    raise ValueError(f"network must be 'ideal', 'ratecap:RATE' or 'congestion', got {spec!r}")


def _equilibrium_start(scenario):
    """At rest at $x_d(0)$ with the pressures balancing the load at $t = 0$ (sheet 1.2), for the
    scenario's own (perhaps perturbed) plant and load."""
    return scenario.plant.equilibrium_state(
        scenario.reference(0.0)[0], scenario.exogenous.inputs(0.0)[0]
    )


def make_scenario(
    kind: str = "etarc",
    setup: CylinderSetup = CylinderSetup(),
    *,
    network: str = "ideal",
    experiment: int = 2,
    horizon: float | None = None,
    gamma: str | None = None,
):
    """A `jarc.Scenario` of the seed-2 cylinder with controller `kind` (rc, arc, etarc, c1,
    c2) over `network` (see `make_network`), the experiment's S-curve and load force, the sheet's
    true plant, ideal sensors, +-10 V saturation, starting at rest with the pressures balancing
    the load (per member); `horizon` s (default `setup.horizon`, 30 s). The ET-ARC trigger sees
    `setup.exp2_occupation` % (Eq. 37) unless the network reports its own. `gamma`: "paper" or
    "tamed" $\\Gamma$ (default `setup.gamma`).

    **Returns:** `(scenario, gains)` with the paper's gains of the experiment.
    """
    if kind not in MONTECARLO_CONTROLLERS:
        raise ValueError(f"controller must be one of {MONTECARLO_CONTROLLERS}, got {kind!r}")
    horizon = setup.horizon if horizon is None else horizon
    net = make_network(network, setup.sample_period)
    occupation = setup.exp2_occupation if (kind == "etarc" and network == "ideal") else None
    controller = make_controller(kind, setup, net, occupation=occupation)
    gains = gains_for(experiment, setup.gamma if gamma is None else gamma)
    if kind == "c2":
        gains = eqx.tree_at(lambda g: g.trigger.static_epsilon, gains, setup.static_epsilon)
    scenario = Scenario(
        plant=make_plant(setup),
        controller=controller,
        exogenous=LoadForce(),
        horizon=horizon,
        sensor=make_sensor(setup),
        driver=make_driver(),
        reference=make_reference(experiment),
        substeps=substeps_for(setup.sample_period, setup.plant_step),
        settle=0.0,
        initial_state=_equilibrium_start,
        name=f"seed2 {kind} {network}",
    )
    return scenario, gains


def default_uncertainty() -> Uncertainty:
    """The cylinder's default robustness set: the true parameters drawn *inside* the ARC's known
    bounds $\\Omega_\\theta$ of Sec. IV-A (so the adaptation's premise holds), and the load:

    - `plant.mass` 60-90 kg ($\\theta_1 = 1/M \\in [0.011, 0.017]$, bounds [0.01, 0.02]);
    - `plant.viscous_friction_coefficient` 50-200 N s/m ($B_f/M \\in [0.56, 3.3]$, bounds
      [0.3, 4]); `plant.coulomb_friction_coefficient` 30-100 N ($A_f/M \\in [0.33, 1.7]$,
      bounds [0.1, 2]);
    - `plant.bulk_modulus` 7.5e8-1.5e9 Pa (bounds [7e8, 2e9]);
    - `plant.leakage_flow_1`, `plant.leakage_flow_2` 0-6e-8 m^3/s ($\\beta_eD \\le 90$, bounds
      +-120 Pa m^3/s);
    - `exogenous.mean` -150 to 50 N and `exogenous.amplitude` 0-40 N: the load force
      ($\\bar F/M$ stays inside +-4 m/s^2).

    `out_of_bounds_uncertainty()` is the labelled set that leaves the bounds.
    """
    return Uncertainty(
        {
            "plant.mass": Uniform(60.0, 90.0),
            "plant.viscous_friction_coefficient": Uniform(50.0, 200.0),
            "plant.coulomb_friction_coefficient": Uniform(30.0, 100.0),
            "plant.bulk_modulus": Uniform(7.5e8, 1.5e9),
            "plant.leakage_flow_1": Uniform(0.0, 6e-8),
            "plant.leakage_flow_2": Uniform(0.0, 6e-8),
            "exogenous.mean": Uniform(-150.0, 50.0),
            "exogenous.amplitude": Uniform(0.0, 40.0),
        },
        label="seed2 default (inside the ARC bounds)",
    )


def out_of_bounds_uncertainty() -> Uncertainty:
    """A labelled set whose true parameters leave the ARC's bounds: mass 40-130 kg (1/M down to
    0.0077 < 0.01), bulk modulus 5e8-2.5e9 Pa, leakage up to 1e-7 m^3/s; load as the default."""
    return Uncertainty(
        {
            "plant.mass": Uniform(40.0, 130.0),
            "plant.viscous_friction_coefficient": Uniform(50.0, 300.0),
            "plant.coulomb_friction_coefficient": Uniform(30.0, 150.0),
            "plant.bulk_modulus": Uniform(5e8, 2.5e9),
            "plant.leakage_flow_1": Uniform(0.0, 1e-7),
            "plant.leakage_flow_2": Uniform(0.0, 1e-7),
            "exogenous.mean": Uniform(-150.0, 50.0),
            "exogenous.amplitude": Uniform(0.0, 40.0),
        },
        label="seed2 out of the ARC bounds",
    )
