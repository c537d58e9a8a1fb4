"""A batched what-if: how does the nominal LQ + one-state ARC do if the real car is heavier or
lighter, and its oil stiffer or softer, than the design assumed?

The controller is designed once for the nominal plant (`jarc.OneStateARC.from_plant`); the
plant's sprung mass and bulk modulus then vary over a grid, and the whole grid runs as one
`jax.vmap` of `jarc.simulate` (one compilation: the parameters are traced leaves). With the
stiffest oil the closed loop goes unstable (with 16x the integrator substeps too, so it is the
loop, not the integrator): those members are flagged by `ok` with their `failure_time`, their
values stay finite, and their metrics are not reported.

    python examples/what_if_batch.py [--horizon SECONDS]
"""

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp


jax.config.update("jax_enable_x64", True)
import jarc  # noqa: E402


SPRUNG_MASSES = (180.0, 243.0, 320.0)  # kg; 243 is the paper's
BULK_MODULI = (2.2e7, 4.4e7, 1e9, 1e10)  # Pa; 4.4e7 is the paper's (air-laden oil)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=1.0, help="simulated time, s")
    args = parser.parse_args(argv)

    nominal = jarc.QuarterCar()
    controller = jarc.OneStateARC.from_plant(nominal)
    gains = controller.default_gains()
    road = jarc.SineRoad(amplitude=0.01, frequency=5.0)
    masses, moduli = (
        grid.ravel() for grid in jnp.meshgrid(jnp.array(SPRUNG_MASSES), jnp.array(BULK_MODULI))
    )
    # Inside vmap the leaves are tracers and simulate cannot check them: check each member here.
    for mass, modulus in zip(masses, moduli):
        plant = dataclasses.replace(nominal, sprung_mass=mass, bulk_modulus=modulus)
        jarc.validate(plant, controller, gains, road)

    def what_if(mass, modulus):
        plant = dataclasses.replace(nominal, sprung_mass=mass, bulk_modulus=modulus)
        rollout = jarc.simulate(
            plant, controller, gains, road, horizon=args.horizon, key=jax.random.key(0)
        )
        metrics = jarc.quarter_car_metrics(rollout)
        return metrics["force_error_std"], rollout.ok, rollout.failure_time

    start = time.perf_counter()
    std, ok, failure_time = jax.block_until_ready(jax.jit(jax.vmap(what_if))(masses, moduli))
    wall = time.perf_counter() - start

    print(
        f"LQ + one-state ARC designed for m_s = {nominal.sprung_mass:g} kg, "
        f"beta = {nominal.bulk_modulus:g} Pa; {args.horizon:g} s of a 5 Hz sine road"
    )
    print(f"{'sprung mass [kg]':>16}  {'bulk modulus [Pa]':>17}  ok  force_error_std [N]")
    for mass, modulus, s, good, t_fail in zip(masses, moduli, std, ok, failure_time):
        result = f"{float(s):.4g}" if good else f"diverged at t = {float(t_fail):.4g} s"
        print(f"{float(mass):>16g}  {float(modulus):>17.3g}  {int(good):>2}  {result}")
    print(
        f"{int(ok.sum())} of {ok.size} members ok; all values finite: {bool(jnp.isfinite(std).all())}"
    )
    print(f"(one vmap of {ok.size} rollouts, compile + run {wall:.1f} s)")


if __name__ == "__main__":
    main()
