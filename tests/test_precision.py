"""Float32 decision: the default scenario (quarter car + one-state ARC, 2 kHz, 3 s, `SineRoad()`,
key 0) in float32 (a subprocess with `JAX_ENABLE_X64=0`) against float64 (this process).

Three variants: `default` (sensor noise, ADC and DAC quantisation on), `noise_off` (quantisation
still on) and `ideal` (no noise, no ADC, no DAC: only arithmetic differs). Note that with noise on
the two runs see *different* noise: `jax.random.normal` draws float32 and float64 samples from the
key differently, so `default` compares two noise realisations, not only two precisions; the
float64 key-0 vs key-1 spread of std(e1) is printed for scale.

Measured (after the `integrate_fixed` local-time fix, see `jarc/_solver.py`; run with `pytest -s`):

| variant   | std(e1) f64 | std(e1) f32 | rel. diff | max state diff / max state |
|-----------|-------------|-------------|-----------|----------------------------|
| default   | 252.990 N   | ~253.0 N    | ~1e-4     | ~1.5e-2 (different noise)  |
| noise_off | 253.077 N   | 253.066 N   | 4.5e-5    | 2.4e-3 (ADC/DAC code flips)|
| ideal     | 253.074 N   | 253.070 N   | 1.6e-5    | 9.0e-6                     |

Before the fix the `ideal` state difference was 3.9e-3: on absolute times the solver's step
h = (t + dt) - t is dt rounded to ulps of t (1.2e-7 s above 1 s in float32), a 0.1-0.2% step bias.

Bounds asserted, and why:
- float32 stays finite and `ok`.
- std(e1) within 5% of float64 in every variant: std(e1) is what the study reports, and the
  contrasts it must resolve are tens of percent (the paper's 26.2 vs 35.7 N is 36%); the ADC alone
  (2.44 N LSB on ~250 N) is a 1% effect. 5% leaves float32 usable for such comparisons and would
  still catch a broken float32 path (the pre-fix bias was 0.35% in the states).
- `ideal` state difference <= 1e-4 of each state's range: float32 round-off (6e-8 per operation)
  over 60 000 RK4 steps in a contracting loop; measured 9e-6. This guards the step-size fix.
"""

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np

import jarc


HORIZON = 3.0

SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    import jarc

    def variants():
        return {
            "default": {},
            "noise_off": dict(sensor=jarc.SensorChain.quarter_car(noise=False)),
            "ideal": dict(
                sensor=jarc.SensorChain.quarter_car(noise=False, quantize=False),
                driver=jarc.CurrentDriver(dac=False),
            ),
        }

    def run(horizon, key=0):
        plant = jarc.QuarterCar()
        ctrl = jarc.OneStateARC.from_plant(plant)
        out = {}
        for name, kwargs in variants().items():
            r = jarc.simulate(
                plant, ctrl, ctrl.default_gains(), jarc.SineRoad(),
                horizon=horizon, key=jax.random.key(key), **kwargs,
            )
            out[name] = dict(
                states=np.asarray(r.states),
                std_e1=float(jnp.std(jarc.force_error(r))),
                ok=bool(r.ok),
                dtype=str(r.states.dtype),
            )
        return out

    if __name__ == "__main__":
        res = run(float(sys.argv[1]))
        np.savez(sys.argv[2], **{k: v["states"] for k, v in res.items()})
        print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "states"}
                          for k, v in res.items()}))
    """
)


def _namespace():
    ns = {"__name__": "jarc_precision"}
    exec(SCRIPT, ns)  # the same code as the subprocess, run here in float64
    return ns


def test_float32_against_float64(tmp_path):
    script = tmp_path / "run_precision.py"
    script.write_text(SCRIPT)
    npz = tmp_path / "f32.npz"
    env = dict(os.environ, JAX_ENABLE_X64="0", JAX_PLATFORMS="cpu")
    proc = subprocess.run(
        [sys.executable, str(script), str(HORIZON), str(npz)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    f32 = json.loads(proc.stdout.strip().splitlines()[-1])
    f32_states = np.load(npz)

    assert jax.config.jax_enable_x64
    ns = _namespace()
    f64 = ns["run"](HORIZON)
    spread = ns["run"](HORIZON, key=1)["default"]["std_e1"]

    print(
        f"\nfloat64 std(e1) key 0 vs key 1 (noise-realisation spread): "
        f"{f64['default']['std_e1']:.4f} vs {spread:.4f} N"
    )
    for name in ("default", "noise_off", "ideal"):
        a, b = f32[name], f64[name]
        assert a["dtype"] == "float32" and b["dtype"] == "float64"
        states32 = f32_states[name].astype(np.float64)
        states64 = b["states"]
        assert a["ok"] and np.all(np.isfinite(states32)), name
        scale = np.max(np.abs(states64), axis=0)
        state_diff = np.max(np.abs(states32 - states64), axis=0) / scale
        std_diff = abs(a["std_e1"] - b["std_e1"]) / b["std_e1"]
        print(
            f"{name:9s}: std(e1) f64 {b['std_e1']:.4f} N, f32 {a['std_e1']:.4f} N, "
            f"rel diff {std_diff:.2e}; max state diff / max state {state_diff}"
        )
        assert std_diff <= 0.05, (name, std_diff)
        if name == "ideal":
            assert np.all(state_diff <= 1e-4), state_diff


def test_float32_in_process_guard():
    """The library does not flip x64 itself: a float64 rollout here stays float64."""
    plant = jarc.QuarterCar()
    ctrl = jarc.OneStateARC.from_plant(plant)
    r = jarc.simulate(
        plant, ctrl, ctrl.default_gains(), jarc.SineRoad(), horizon=0.01, key=jax.random.key(0)
    )
    assert r.states.dtype == jnp.float64
