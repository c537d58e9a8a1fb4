"""The runs of the cylinder study: Exp. 1 (C1 vs C2 over a congested network) and Exp. 2 (RC, ARC
and ET-ARC with unlimited and rate-capped bandwidth), each one batched rollout; and the Monte Carlo
scenario of the cylinder (`make_scenario`, `make_network`) with its default uncertainty and a set
that leaves the ARC's bounds. The networks:
`docs/models/cylinder.md#29-limited-bandwidth-networks`."""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp

from jarc import FixedStep, RateCap, Rollout, Scenario, Uncertainty, batch_map, simulate, validate
from jarc.distributions import Uniform
from jarc.extend import check_positive
from jarc.signals import CongestionDropout, LoadForce, OccupationSchedule

from ._setup import (
    CylinderSetup,
    gains_for,
    gamma_vector,
    initial_state,
    make_controller,
    make_driver,
    make_plant,
    make_reference,
    make_sensor,
    substeps_for,
)


#: An "infinite" rate cap (updates/s): a `RateCap` at this rate delivers every packet, so the
#: unlimited and limited rows share one compiled rollout, batched with `vmap` over the cap.
UNLIMITED_RATE = 1e12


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
        integrator=FixedStep(substeps=substeps),
        validate=False,
    )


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


def member(rollout: Rollout, i: int) -> Rollout:
    """Member `i` of a batched rollout."""
    return jax.tree_util.tree_map(lambda x: x[i] if jnp.ndim(x) > 0 else x, rollout)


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
    """At rest at $x_d(0)$ with the pressures balancing the load at $t = 0$
    (`docs/models/cylinder.md#12-parameters`), for the scenario's own (perhaps perturbed) plant and
    load."""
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
    """A `jarc.Scenario` of the seed-2 cylinder with controller `kind` (rc, arc, etarc, c1, c2) over
    `network` (see `make_network`), the experiment's S-curve and load force, the true plant
    (`docs/models/cylinder.md#12-parameters`), ideal sensors, +-10 V saturation, starting at rest
    with the pressures balancing the load (per member); `horizon` s (default `setup.horizon`, 30 s).
    The ET-ARC trigger sees `setup.exp2_occupation` % (Eq. 37) unless the network reports its own.
    `gamma`: "paper" or "tamed" $\\Gamma$ (default `setup.gamma`).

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
        integrator=FixedStep(substeps=substeps_for(setup.sample_period, setup.plant_step)),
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
