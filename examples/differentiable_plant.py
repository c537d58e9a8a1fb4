"""The quarter car as a differentiable plant inside your own `diffrax.diffeqsolve`.

No `jarc.simulate` here: the controller is yours and continuous-time. A skyhook force law
$F_d = -c_{sky}\\dot x_c$ (N, body velocity in m/s) becomes a valve current through a
proportional force loop $i_{sv} = \\mathrm{clip}(k_F (F_d - F_a), \\pm 30\\,\\mathrm{mA})$,
all inside the vector field; the road is `jarc.SineRoad`. Then `jax.grad` of a ride-comfort
cost (mean square body acceleration) with respect to the skyhook gain goes through
`diffeqsolve`, checked against a central finite difference.

    python examples/differentiable_plant.py [--horizon SECONDS]
"""

import argparse
import time

import diffrax
import jax
import jax.numpy as jnp


jax.config.update("jax_enable_x64", True)
import jarc  # noqa: E402


# The force loop: the valve (gain K_sv, lag tau) and the force dynamics make it second order,
# dF/dt ~ theta1 k3 sqrt(P_s) K_sv i = 3.8e7 N/(s A) per A at the default plant; k_F = 3e-6
# A/N puts its poles near 155 rad/s with damping ~0.7 (omega_n^2 = 3.8e7 k_F / tau).
FORCE_LOOP_GAIN = 3e-6  # A/N
CURRENT_LIMIT = 0.03  # A, the servo amplifier's saturation


def valve_current(skyhook_gain, y):
    """The user's controller: skyhook force demand, then a saturated force loop, A."""
    body_velocity, force = y[3], y[4]
    force_demand = -skyhook_gain * body_velocity
    return jnp.clip(FORCE_LOOP_GAIN * (force_demand - force), -CURRENT_LIMIT, CURRENT_LIMIT)


def closed_loop(plant, road):
    """The plant's vector field with the controller and the road evaluated inside it."""

    def vector_field(t, y, skyhook_gain):
        road_inputs = road.inputs(t)  # [x_r, dx_r/dt], m and m/s
        u = jnp.concatenate([valve_current(skyhook_gain, y)[None], road_inputs])
        return plant.vector_field(t, y, u)

    return vector_field


def solve(plant, road, skyhook_gain, horizon, num_saves=200):
    """Integrate from rest with an adaptive Tsit5; the states at `num_saves` instants."""
    ts = jnp.linspace(0.0, horizon, num_saves)
    solution = diffrax.diffeqsolve(
        diffrax.ODETerm(closed_loop(plant, road)),
        diffrax.Tsit5(),
        t0=0.0,
        t1=horizon,
        dt0=1e-4,
        y0=plant.equilibrium(),
        args=skyhook_gain,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=1e-7, atol=1e-9),
        max_steps=100_000,
    )
    return ts, solution.ys


def comfort_cost(skyhook_gain, plant, road, horizon):
    """Mean square body acceleration over the run, (m/s^2)^2, from the plant's own outputs;
    the saved states as the auxiliary result."""
    ts, ys = solve(plant, road, skyhook_gain, horizon)

    def body_acceleration(t, y):
        u = jnp.concatenate([valve_current(skyhook_gain, y)[None], road.inputs(t)])
        return plant.outputs(t, y, u)["body_acceleration"]

    return jnp.mean(jax.vmap(body_acceleration)(ts, ys) ** 2), ys


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=2.0, help="simulated time, s")
    parser.add_argument("--skyhook-gain", type=float, default=2000.0, help="c_sky, N s/m")
    args = parser.parse_args(argv)

    plant = jarc.QuarterCar()
    road = jarc.SineRoad(amplitude=0.01, frequency=1.5)  # near the body resonance
    plant.validate()
    road.validate()

    # one compiled function for all three calls below: only the gain's value changes
    value_and_grad = jax.jit(jax.value_and_grad(comfort_cost, has_aux=True), static_argnums=(3,))
    start = time.perf_counter()
    (cost, ys), grad = value_and_grad(args.skyhook_gain, plant, road, args.horizon)
    wall = time.perf_counter() - start
    print(f"closed loop over {args.horizon:g} s, skyhook gain {args.skyhook_gain:g} N s/m:")
    print(f"  max |body velocity|  {float(jnp.max(jnp.abs(ys[:, 3]))):.4g} m/s")
    print(f"  max |actuator force| {float(jnp.max(jnp.abs(ys[:, 4]))):.4g} N")
    print(f"comfort cost J = mean(body acceleration^2) = {float(cost):.6g} (m/s^2)^2")
    print(f"dJ/dc_sky by jax.grad through diffeqsolve = {float(grad):.6g} (m/s^2)^2/(N s/m)")
    step = 1e-3 * args.skyhook_gain
    (up, _), _ = value_and_grad(args.skyhook_gain + step, plant, road, args.horizon)
    (down, _), _ = value_and_grad(args.skyhook_gain - step, plant, road, args.horizon)
    print(f"dJ/dc_sky by central finite difference    = {float((up - down) / (2 * step)):.6g}")
    print(f"(compile + gradient {wall:.1f} s wall)")


if __name__ == "__main__":
    main()
