"""Tune the one-state ARC's p1 and eps by gradient descent through the whole rollout.

The cost is the mean square force error $e_1 = F_a - F_d'$ (N^2) of one quarter-car run on a
sine road, with the sensor noise of one fixed key (the same draw at every step, so the cost is
a deterministic function of the gains). The optimiser works on $\\log p_1$ and $\\log\\varepsilon$
($\\varepsilon_{11} = \\varepsilon_{12} = \\varepsilon$): both must stay positive and span
decades, so steps in log coordinates are relative changes. `jax.grad` goes through
`jarc.simulate` (its discrete adjoint); `optax.adam` takes the steps.

    python examples/tune_p1_eps.py [--horizon SECONDS] [--steps N]
"""

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import optax


jax.config.update("jax_enable_x64", True)
import jarc  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=0.5, help="simulated time, s")
    parser.add_argument("--steps", type=int, default=8, help="adam steps")
    parser.add_argument("--learning-rate", type=float, default=0.2, help="per step, in log units")
    args = parser.parse_args(argv)

    plant = jarc.QuarterCar()
    controller = jarc.OneStateARC.from_plant(plant)
    road = jarc.SineRoad(amplitude=0.01, frequency=5.0)
    initial = controller.default_gains()  # the paper's p1 = 140 1/s, eps = 15000 N^2/s
    jarc.validate(plant, controller, initial, road)

    def gains_from(log_params):
        eps = jnp.exp(log_params["log_eps"])
        return dataclasses.replace(initial, p1=jnp.exp(log_params["log_p1"]), eps11=eps, eps12=eps)

    def loss(log_params):
        rollout = jarc.simulate(
            plant,
            controller,
            gains_from(log_params),
            road,
            horizon=args.horizon,
            key=jax.random.key(0),
        )
        # a diverged run is frozen at its last good sample: finite, but no result; make it
        # expensive instead of letting its frozen error look good
        return jnp.where(rollout.ok, jnp.mean(jarc.force_error(rollout) ** 2), jnp.inf)

    log_params = {"log_p1": jnp.log(initial.p1), "log_eps": jnp.log(initial.eps11)}
    optimiser = optax.adam(args.learning_rate)
    opt_state = optimiser.init(log_params)

    @jax.jit
    def step(log_params, opt_state):
        value, grads = jax.value_and_grad(loss)(log_params)
        updates, opt_state = optimiser.update(grads, opt_state)
        return optax.apply_updates(log_params, updates), opt_state, value, grads

    print(f"mean square force error over {args.horizon:g} s of a 5 Hz sine road")
    print(
        f"{'step':>4}  {'loss [N^2]':>12}  {'p1 [1/s]':>10}  {'eps [N^2/s]':>12}  "
        f"{'dL/dlog p1':>11}  {'dL/dlog eps':>11}"
    )
    start = time.perf_counter()
    first = None
    for i in range(args.steps + 1):
        new_params, new_state, value, grads = step(log_params, opt_state)
        first = float(value) if first is None else first
        print(
            f"{i:>4}  {float(value):>12.6g}  {float(jnp.exp(log_params['log_p1'])):>10.4g}  "
            f"{float(jnp.exp(log_params['log_eps'])):>12.4g}  "
            f"{float(grads['log_p1']):>11.4g}  {float(grads['log_eps']):>11.4g}"
        )
        if i < args.steps:  # the last call only evaluates the final gains
            log_params, opt_state = new_params, new_state
    print(
        f"loss {first:.6g} -> {float(value):.6g} N^2 in {args.steps} adam steps "
        f"({time.perf_counter() - start:.1f} s, compile included)"
    )


if __name__ == "__main__":
    main()
