"""Named distributions over the fields of a `jarc.Scenario`: what a Monte Carlo draws per member."""

import abc
import dataclasses
import hashlib
import json
import math
import re
import zlib
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Key
from .._signals.roads import ISO8608_CLASSES
from .scenario import Scenario


# --- distributions -----------------------------------------------------------------------------


class AbstractDistribution(eqx.Module):
    """A distribution of one scalar parameter. `sample(key, nominal)` is traceable (it runs inside
    the Monte Carlo's `vmap`); `support(nominal)` gives the range checked against the scenario's
    own validation (`jarc.Uncertainty.validate`)."""

    kind: ClassVar[str]

    @abc.abstractmethod
    def sample(self, key: Key, nominal) -> Array:
        """One draw (a scalar), given the scenario's nominal value of the field."""

    @abc.abstractmethod
    def support(self, nominal) -> tuple[float, float]:
        """The values a draw can take, as `(low, high)` (a wide central range for unbounded
        distributions: 6 standard deviations for the normal)."""

    @abc.abstractmethod
    def check(self, name: str) -> None:
        """Raise `ValueError` naming the parameter, the value and what to do for bad settings."""

    def to_json(self) -> dict:
        """`{"kind": ..., field: value, ...}`, the inverse of `distribution_from_json`."""
        out = {"kind": self.kind}
        for field, value in vars(self).items():
            out[field] = list(value) if isinstance(value, tuple) else value
        return out


def _finite(name: str, field: str, value) -> None:
    if not all(math.isfinite(float(v)) for v in np.atleast_1d(value)):
        raise ValueError(f"{name}: {field} must be finite, got {value!r}")


class Uniform(AbstractDistribution):
    """Uniform on `[low, high]`, in the field's units."""

    low: float
    high: float
    kind: ClassVar[str] = "uniform"

    def sample(self, key, nominal):
        del nominal
        return jax.random.uniform(key, (), minval=self.low, maxval=self.high)

    def support(self, nominal):
        return float(self.low), float(self.high)

    def check(self, name):
        _finite(name, "low", self.low)
        _finite(name, "high", self.high)
        if not self.low < self.high:
            raise ValueError(
                f"{name}: Uniform needs low < high, got low = {self.low!r} >= high = "
                f"{self.high!r} (in the units of {name}); swap or widen them"
            )


class RelativeUniform(AbstractDistribution):
    """`nominal * (1 + u)` with `u` uniform on `[-spread, spread]` (spread dimensionless)."""

    spread: float
    kind: ClassVar[str] = "relative_uniform"

    def sample(self, key, nominal):
        u = jax.random.uniform(key, (), minval=-self.spread, maxval=self.spread)
        return nominal * (1.0 + u)

    def support(self, nominal):
        a, b = float(nominal) * (1.0 - self.spread), float(nominal) * (1.0 + self.spread)
        return min(a, b), max(a, b)

    def check(self, name):
        _finite(name, "spread", self.spread)
        if self.spread < 0:
            raise ValueError(
                f"{name}: RelativeUniform spread must be >= 0 (dimensionless), got {self.spread!r}"
            )


class Normal(AbstractDistribution):
    """Normal with `mean` and standard deviation `std`, in the field's units."""

    mean: float
    std: float
    kind: ClassVar[str] = "normal"

    def sample(self, key, nominal):
        del nominal
        return self.mean + self.std * jax.random.normal(key, ())

    def support(self, nominal):
        return self.mean - 6.0 * self.std, self.mean + 6.0 * self.std

    def check(self, name):
        _finite(name, "mean", self.mean)
        _finite(name, "std", self.std)
        if self.std < 0:
            raise ValueError(
                f"{name}: Normal std must be >= 0 (in the units of {name}), got {self.std!r}"
            )


class LogNormal(AbstractDistribution):
    """`median * exp(sigma * z)`, `z` standard normal: a positive parameter's relative spread."""

    median: float
    sigma: float
    kind: ClassVar[str] = "lognormal"

    def sample(self, key, nominal):
        del nominal
        return self.median * jnp.exp(self.sigma * jax.random.normal(key, ()))

    def support(self, nominal):
        return self.median * math.exp(-6.0 * self.sigma), self.median * math.exp(6.0 * self.sigma)

    def check(self, name):
        _finite(name, "median", self.median)
        _finite(name, "sigma", self.sigma)
        if not self.median > 0:
            raise ValueError(
                f"{name}: LogNormal median must be > 0 (in the units of {name}), got "
                f"{self.median!r}"
            )
        if self.sigma < 0:
            raise ValueError(
                f"{name}: LogNormal sigma must be >= 0 (dimensionless), got {self.sigma!r}"
            )


class Choice(AbstractDistribution):
    """One of `values`, with probabilities `weights` (default equal)."""

    values: tuple[float, ...]
    weights: tuple[float, ...] | None = None
    kind: ClassVar[str] = "choice"

    def __init__(self, values, weights=None):
        self.values = tuple(float(v) for v in values)
        self.weights = None if weights is None else tuple(float(w) for w in weights)

    def _probabilities(self):
        w = np.ones(len(self.values)) if self.weights is None else np.asarray(self.weights)
        return w / w.sum()

    def sample(self, key, nominal):
        del nominal
        index = jax.random.choice(key, len(self.values), p=jnp.asarray(self._probabilities()))
        return jnp.asarray(self.values)[index]

    def support(self, nominal):
        return min(self.values), max(self.values)

    def check(self, name):
        if not self.values:
            raise ValueError(f"{name}: Choice needs at least one value")
        _finite(name, "values", self.values)
        if self.weights is not None:
            if len(self.weights) != len(self.values):
                raise ValueError(
                    f"{name}: Choice needs one weight per value, got {len(self.weights)} "
                    f"weights for {len(self.values)} values"
                )
            _finite(name, "weights", self.weights)
            if min(self.weights) < 0 or sum(self.weights) <= 0:
                raise ValueError(
                    f"{name}: Choice weights must be >= 0 with a positive sum, got {self.weights}"
                )


class Fixed(AbstractDistribution):
    """Always `value` (to pin a parameter away from its nominal)."""

    value: float
    kind: ClassVar[str] = "fixed"

    def sample(self, key, nominal):
        del key, nominal
        return jnp.asarray(self.value, dtype=float)

    def support(self, nominal):
        return float(self.value), float(self.value)

    def check(self, name):
        _finite(name, "value", self.value)


def iso8608_class_mix(classes=("B", "C", "D"), weights=None) -> Choice:
    """A `Choice` over ISO 8608 road classes, as the roughness $G_d(n_0)$ (m^3) of
    `jarc.signals.ISO8608_CLASSES`, for the parameter `road.roughness`."""
    for c in classes:
        if c not in ISO8608_CLASSES:
            raise ValueError(f"road class must be one of A-H, got {c!r}")
    return Choice([ISO8608_CLASSES[c] for c in classes], weights)


_KINDS = {cls.kind: cls for cls in (Uniform, RelativeUniform, Normal, LogNormal, Choice, Fixed)}


def distribution_from_json(data: dict) -> AbstractDistribution:
    """The distribution written by `to_json`."""
    data = dict(data)
    kind = data.pop("kind", None)
    if kind not in _KINDS:
        raise ValueError(f"distribution kind must be one of {sorted(_KINDS)}, got {kind!r}")
    return _KINDS[kind](**data)


# --- parameter paths -------------------------------------------------------------------------

#: Parameters that do not name one scenario leaf: `road.roughness` (m^3, $G_d(n_0)$) and
#: `road.speed` (m/s) make the exogenous input a spectral ISO 8608 road drawn per member;
#: `sensor.noise_scale` (-) multiplies every channel's noise standard deviation.
SPECIAL_PARAMETERS = {
    "road.roughness": "m^3",
    "road.speed": "m/s",
    "sensor.noise_scale": "(dimensionless)",
}
_PATH = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*|\[\d+\])*$")
_ROOTS = ("plant", "controller", "exogenous", "sensor", "driver", "reference", "y0")


def _steps(path: str):
    return re.findall(r"[A-Za-z_]\w*|\[\d+\]", path)


def _resolve(scenario, path: str):
    """`(container_getter, index)` for `path`: the array leaf holding the parameter and the
    entry index in it (None for a scalar leaf)."""
    steps = _steps(path)
    index = None
    if steps and steps[-1].startswith("["):
        index = int(steps[-1][1:-1])
        steps = steps[:-1]

    def get(s):
        for step in steps:
            s = s[int(step[1:-1])] if step.startswith("[") else getattr(s, step)
        return s

    return get, index


def _nominal(scenario, name: str):
    if name == "road.roughness":
        return float(ISO8608_CLASSES["C"])
    if name == "road.speed":
        return 20.0
    if name == "sensor.noise_scale":
        return 1.0
    get, index = _resolve(scenario, name)
    leaf = get(scenario)
    if leaf is None:
        raise ValueError(f"{name}: the scenario has no value there (None)")
    arr = np.asarray(leaf, dtype=float)
    if index is None:
        if arr.ndim != 0:
            raise ValueError(
                f"{name} is an array of shape {arr.shape}: name one entry, e.g. {name}[0]"
            )
        return float(arr)
    if arr.ndim != 1 or not 0 <= index < arr.shape[0]:
        raise ValueError(f"{name}: index {index} out of range for shape {arr.shape}")
    return float(arr[index])


def _replace(scenario, name: str, value):
    get, index = _resolve(scenario, name)
    if index is None:
        return eqx.tree_at(get, scenario, jnp.asarray(value, dtype=float))
    return eqx.tree_at(get, scenario, jnp.asarray(get(scenario), dtype=float).at[index].set(value))


def _stream(name: str) -> int:
    """The fold-in constant of a parameter's random stream: a hash of its name, so adding or
    removing another parameter never changes this one's draws."""
    return zlib.crc32(name.encode()) & 0x7FFFFFFF


#: Streams of a member's key that are not parameters.
ROLLOUT_STREAM = _stream("rollout")
ROAD_PHASE_STREAM = _stream("road.phases")


class Uncertainty(eqx.Module):
    """Named distributions over a `jarc.Scenario`: member $i$ of a key's draw is
    `draw(fold_in(key, i))`, and parameter `name` of it comes from
    `fold_in(member_key, crc32(name))`, so member $i$ is the same whatever the batch, the chunk or
    the other parameters.

    **Parameters** are dotted paths into the scenario (an entry of an array leaf as `[i]`):
    `plant.<field>` (the *true* plant; the controller keeps its nominal model, unless
    `perturb_model`), `exogenous.<field>` (a sine road's amplitude and frequency, a load force),
    `controller.<...>`, `reference.<field>`, `y0[i]` (initial state entry, absolute), and the
    special `road.roughness` (m^3) / `road.speed` (m/s): a spectral ISO 8608 road drawn per member
    (class mix: `iso8608_class_mix`), and `sensor.noise_scale` (-).

    **Fields:**

    - `parameters`: `{name: distribution}` (`Uniform`, `RelativeUniform`, `Normal`, `LogNormal`,
      `Choice`, `Fixed`).
    - `perturb_model` (static): also rebuild the controller from the perturbed plant (with the
      scenario's `controller_for`), reported as such; default False.
    - `label` (static): a name for reports.
    """

    parameters: dict[str, AbstractDistribution] = eqx.field(static=True)
    perturb_model: bool = eqx.field(static=True, default=False)
    label: str = eqx.field(static=True, default="")

    def __init__(self, parameters: dict, *, perturb_model: bool = False, label: str = ""):
        self.parameters = dict(sorted(parameters.items()))
        self.perturb_model = bool(perturb_model)
        self.label = str(label)

    @classmethod
    def nominal(cls) -> "Uncertainty":
        """No uncertainty: every member is the nominal scenario (with its own sensor noise)."""
        return cls({}, label="nominal")

    @property
    def names(self) -> tuple[str, ...]:
        """The parameter names, sorted (the column order of the samples)."""
        return tuple(self.parameters)

    def validate(self, scenario: Scenario) -> None:
        """Raise `ValueError` naming the parameter, the value and what to do: an unknown path, a
        bad distribution setting, or a draw range the scenario's own checks reject (so a relative
        spread that can make a positive parameter non-positive fails here, before any run)."""
        for name, dist in self.parameters.items():
            if not isinstance(dist, AbstractDistribution):
                raise TypeError(f"{name}: expected a jarc distribution, got {type(dist).__name__}")
            if not _PATH.match(name) or (
                name not in SPECIAL_PARAMETERS and _steps(name)[0] not in _ROOTS
            ):
                raise ValueError(
                    f"unknown parameter {name!r}: name a field path under one of {_ROOTS} "
                    f"(e.g. plant.sprung_mass, exogenous.amplitude, y0[2]) or one of "
                    f"{sorted(SPECIAL_PARAMETERS)}"
                )
            dist.check(name)
            try:
                nominal = _nominal(scenario, name)
            except (AttributeError, IndexError, TypeError) as err:
                fields = _field_names(scenario, name)
                raise ValueError(
                    f"unknown parameter {name!r} for this scenario ({err}); fields there: {fields}"
                ) from None
            low, high = dist.support(nominal)
            unit = SPECIAL_PARAMETERS.get(name, f"in the units of {name}")
            if name in SPECIAL_PARAMETERS and not low > 0:
                raise ValueError(
                    f"{name} must stay > 0 ({unit}); its distribution reaches {low!r}: narrow it"
                )
            for value in (low, high):
                if name in SPECIAL_PARAMETERS:
                    continue
                try:
                    _check_value(scenario, name, value)
                except ValueError as err:
                    raise ValueError(
                        f"{name}: the distribution {dist.to_json()} reaches {value!r} ({unit}), "
                        f"which the scenario rejects: {err}. Narrow the spread or bounds."
                    ) from None
        if self.perturb_model and scenario.controller_for is None:
            raise ValueError(
                "Uncertainty.perturb_model needs Scenario.controller_for (a function plant -> "
                "controller) to rebuild the controller's model from each perturbed plant"
            )

    def draw(self, member_key: Key, scenario: Scenario) -> dict[str, Array]:
        """One member's draw, `{name: scalar}` (traceable; the scenario gives the nominals of
        relative distributions)."""
        return {
            name: jnp.asarray(
                dist.sample(
                    jax.random.fold_in(member_key, _stream(name)), _nominal(scenario, name)
                ),
                dtype=float,
            )
            for name, dist in self.parameters.items()
        }

    def sample(self, key: Key, n: int, scenario: Scenario) -> dict[str, Array]:
        """`n` members' draws, `{name: (n,) array}`; member `i` from `fold_in(key, i)`."""
        if int(n) != n or n < 1:
            raise ValueError(f"n must be an integer >= 1, got {n!r} members")
        keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(int(n)))
        return jax.vmap(lambda k: self.draw(k, scenario))(keys)

    def apply(self, scenario: Scenario, draw: dict, member_key: Key | None = None) -> Scenario:
        """The scenario with one member's draw in place (traceable). `member_key` seeds the
        random road's phases when `road.roughness`/`road.speed` are drawn."""
        plant_changed = False
        for name, value in draw.items():
            if name in SPECIAL_PARAMETERS:
                continue
            scenario = _replace(scenario, name, value)
            plant_changed |= name.startswith("plant.")
        if "sensor.noise_scale" in draw:
            scenario = eqx.tree_at(
                lambda s: s.sensor.noise_std,
                scenario,
                scenario.sensor.noise_std * draw["sensor.noise_scale"],
            )
        if "road.roughness" in draw or "road.speed" in draw:
            if member_key is None:
                raise ValueError("a random road draw needs the member's key (member_key=)")
            scenario = _with_random_road(
                scenario,
                draw.get("road.roughness", _nominal(scenario, "road.roughness")),
                draw.get("road.speed", _nominal(scenario, "road.speed")),
                jax.random.fold_in(member_key, ROAD_PHASE_STREAM),
            )
        if self.perturb_model and plant_changed:
            scenario = eqx.tree_at(
                lambda s: s.controller, scenario, scenario.controller_for(scenario.plant)
            )
        return scenario

    def to_json(self) -> dict:
        """A JSON-ready dict (`Uncertainty.from_json` gives the same uncertainty back)."""
        return {
            "label": self.label,
            "perturb_model": self.perturb_model,
            "parameters": {name: d.to_json() for name, d in self.parameters.items()},
        }

    @classmethod
    def from_json(cls, data: dict) -> "Uncertainty":
        """The inverse of `to_json` (a dict, or the path of a JSON file)."""
        if not isinstance(data, dict):
            with open(data) as f:
                data = json.load(f)
        unknown = set(data) - {"label", "perturb_model", "parameters"}
        if unknown:
            raise ValueError(f"Uncertainty JSON: unknown keys {sorted(unknown)}")
        parameters = {n: distribution_from_json(d) for n, d in data.get("parameters", {}).items()}
        return cls(
            parameters,
            perturb_model=bool(data.get("perturb_model", False)),
            label=str(data.get("label", "")),
        )

    def fingerprint(self) -> str:
        """A short hash of the canonical JSON: equal specifications, equal fingerprints."""
        text = json.dumps(self.to_json(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _field_names(scenario, name: str):
    steps = _steps(name)
    obj = scenario
    for step in steps[:-1]:
        try:
            obj = obj[int(step[1:-1])] if step.startswith("[") else getattr(obj, step)
        except (AttributeError, IndexError, TypeError):
            break
    if not dataclasses.is_dataclass(obj):
        return []
    return sorted(f.name for f in dataclasses.fields(obj) if not f.name.startswith("_"))


def _check_value(scenario, name: str, value: float) -> None:
    """Run the scenario's own checks with `value` in place of the parameter."""
    s = _replace(scenario, name, value)
    root = _steps(name)[0]
    if root == "plant":
        s.plant.validate()
    elif root == "controller":
        s.controller.validate(s.controller.default_gains())
    elif root == "y0":
        s.plant.check_state(s.y0)
    else:
        getattr(s, root).validate()


def _with_random_road(scenario: Scenario, roughness, speed, key) -> Scenario:
    from .._signals.roads import iso8608_road

    road = iso8608_road(
        key,
        roughness=roughness,
        speed=speed,
        horizon=scenario.horizon,
        sample_period=scenario.controller.sample_period,
    )
    return eqx.tree_at(lambda s: s.exogenous, scenario, road)
