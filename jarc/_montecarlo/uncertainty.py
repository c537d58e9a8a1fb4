"""Named distributions over the fields of a `jarc.Scenario`: what a Monte Carlo draws per member."""

import abc
import dataclasses
import hashlib
import json
import math
import os
import re
import zlib
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Key
from .._core.files import read_json
from .._core.units import unit_of
from .._signals.roads import ISO8608_CLASSES, AbstractRoad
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


def _is_number(value) -> bool:
    """A real number as a file or a user gives one: int, float, a NumPy / JAX scalar; not a
    bool, not a string."""
    if isinstance(value, bool | np.bool_ | str | bytes) or value is None:
        return False
    try:
        arr = np.asarray(value)
    except Exception:  # noqa: BLE001 - anything numpy cannot read is not a number
        return False
    return arr.ndim == 0 and arr.dtype.kind in "fiu"


def _number(name: str, kind: str, field: str, value, unit: str) -> float:
    """`value` as a finite float, or a `ValueError` naming the parameter, the distribution's
    field, the value and the unit."""
    if not _is_number(value):
        raise ValueError(
            f"{name}: {kind}.{field} must be a number ({unit}), got {value!r} "
            f"({type(value).__name__})"
        )
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name}: {kind}.{field} must be finite ({unit}), got {value!r}")
    return value


def _in_units(name: str) -> str:
    return f"in the units of {name}"


#: The largest LogNormal sigma (dimensionless): a factor e^10 per standard deviation is far
#: beyond any physical spread, and e^(6 sigma) stays a float.
MAX_LOG_SIGMA = 10.0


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
        _number(name, "Uniform", "low", self.low, _in_units(name))
        _number(name, "Uniform", "high", self.high, _in_units(name))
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
        _number(name, "RelativeUniform", "spread", self.spread, "dimensionless")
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
        _number(name, "Normal", "mean", self.mean, _in_units(name))
        _number(name, "Normal", "std", self.std, _in_units(name))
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
        _number(name, "LogNormal", "median", self.median, _in_units(name))
        _number(name, "LogNormal", "sigma", self.sigma, "dimensionless")
        if not self.median > 0:
            raise ValueError(
                f"{name}: LogNormal median must be > 0 (in the units of {name}), got "
                f"{self.median!r}"
            )
        if self.sigma < 0:
            raise ValueError(
                f"{name}: LogNormal sigma must be >= 0 (dimensionless), got {self.sigma!r}"
            )
        if self.sigma > MAX_LOG_SIGMA:
            raise ValueError(
                f"{name}: LogNormal sigma must be <= {MAX_LOG_SIGMA:g} (dimensionless: a "
                f"factor e^{MAX_LOG_SIGMA:g} = {math.exp(MAX_LOG_SIGMA):.3g} per standard "
                f"deviation), got {self.sigma!r}"
            )


class Choice(AbstractDistribution):
    """One of `values`, with probabilities `weights` (default equal)."""

    values: tuple[float, ...]
    weights: tuple[float, ...] | None = None
    kind: ClassVar[str] = "choice"

    def __init__(self, values, weights=None):
        # kept as given (numbers become floats) so `check` can name a value that is not one
        as_float = lambda v: float(v) if _is_number(v) else v
        self.values = tuple(as_float(v) for v in values)
        self.weights = None if weights is None else tuple(as_float(w) for w in weights)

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
        for i, v in enumerate(self.values):
            _number(name, "Choice", f"values[{i}]", v, _in_units(name))
        if self.weights is not None:
            if len(self.weights) != len(self.values):
                raise ValueError(
                    f"{name}: Choice needs one weight per value, got {len(self.weights)} "
                    f"weights for {len(self.values)} values"
                )
            for i, w in enumerate(self.weights):
                _number(name, "Choice", f"weights[{i}]", w, "dimensionless")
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
        _number(name, "Fixed", "value", self.value, _in_units(name))


def iso8608_class_mix(classes=("B", "C", "D"), weights=None) -> Choice:
    """A `Choice` over ISO 8608 road classes, as the roughness $G_d(n_0)$ (m^3) of
    `jarc.signals.ISO8608_CLASSES`, for the parameter `road.roughness`."""
    for c in classes:
        if c not in ISO8608_CLASSES:
            raise ValueError(f"road class must be one of A-H, got {c!r}")
    return Choice([ISO8608_CLASSES[c] for c in classes], weights)


_KINDS = {cls.kind: cls for cls in (Uniform, RelativeUniform, Normal, LogNormal, Choice, Fixed)}


def _fields_of(cls) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """A distribution class's JSON fields: `(required, optional)`."""
    fields = [f for f in dataclasses.fields(cls) if f.name != "kind"]
    required = tuple(
        f.name
        for f in fields
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    )
    return required, tuple(f.name for f in fields if f.name not in required)


def distribution_from_json(data: dict, name: str = "distribution") -> AbstractDistribution:
    """The distribution written by `to_json`; a `ValueError` naming `name` (the parameter) and
    the field for anything else: not an object, an unknown kind, a missing or unknown field, a
    value that is not a number (a list of numbers for `Choice`)."""
    if not isinstance(data, dict):
        raise ValueError(
            f'{name}: a distribution must be an object like {{"kind": "uniform", "low": '
            f'..., "high": ...}}, got {data!r} ({type(data).__name__})'
        )
    data = dict(data)
    kind = data.pop("kind", None)
    if not isinstance(kind, str) or kind not in _KINDS:
        raise ValueError(f"{name}: distribution kind must be one of {sorted(_KINDS)}, got {kind!r}")
    cls = _KINDS[kind]
    required, optional = _fields_of(cls)
    unknown = sorted(set(data) - set(required) - set(optional))
    if unknown:
        raise ValueError(
            f"{name}: unknown field(s) {unknown} of a {kind} distribution; its fields are "
            f"{list(required + optional)}"
        )
    missing = [f for f in required if f not in data]
    if missing:
        raise ValueError(
            f"{name}: a {kind} distribution needs {missing} (in the units of {name}), got "
            f"only {sorted(data)}"
        )
    if cls is Choice:
        for field in ("values", "weights"):
            value = data.get(field)
            if field in data and not (
                isinstance(value, list) or (field == "weights" and value is None)
            ):
                raise ValueError(f"{name}: Choice.{field} must be a list of numbers, got {value!r}")
    dist = cls(**data)
    dist.check(name)
    return dist


# --- parameter paths -------------------------------------------------------------------------

#: How far a draw may reach, relative to the parameter's nominal value (when that is not 0):
#: a range beyond a million times the nominal is a unit mistake or a typo, not a spread.
MAX_RELATIVE_RANGE = 1e6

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


def _with_y0(scenario):
    """The scenario with its initial state as an array (`y0` None means the plant's
    equilibrium), so an entry `y0[i]` can be drawn."""
    if scenario.y0 is not None:
        return scenario
    return eqx.tree_at(
        lambda s: s.y0, scenario, scenario.plant.equilibrium(), is_leaf=lambda x: x is None
    )


def _static_step(scenario, path: str):
    """The first attribute of `path` that is a static field (structure, not data: shapes,
    flags, the sample period that sets the compiled loop) as `(prefix, owner type)`; None
    when every step is a data field."""
    node, walked = scenario, []
    for step in _steps(path):
        if step.startswith("["):
            walked.append(step)
            try:
                node = node[int(step[1:-1])]
            except (IndexError, KeyError, TypeError):
                return None
            continue
        fields = (
            {f.name: f for f in dataclasses.fields(node)} if dataclasses.is_dataclass(node) else {}
        )
        field = fields.get(step)
        walked.append(("." if walked else "") + step)
        if field is not None and field.metadata.get("static", False):
            return "".join(walked), type(node).__name__
        if not hasattr(node, step):
            return None
        node = getattr(node, step)
    return None


def _nominal(scenario, name: str):
    if name == "road.roughness":
        return float(ISO8608_CLASSES["C"])
    if name == "road.speed":
        return 20.0
    if name == "sensor.noise_scale":
        return 1.0
    if _steps(name)[0] == "y0":
        scenario = _with_y0(scenario)
    get, index = _resolve(scenario, name)
    leaf = get(scenario)
    if leaf is None:
        raise ValueError(f"{name}: the scenario has no value there (None)")
    if not isinstance(leaf, jax.Array | np.ndarray | float | int) or isinstance(leaf, bool):
        raise ValueError(
            f"{name} names a {type(leaf).__name__}, not a number: name one of its numeric "
            f"fields, e.g. {name}.<field>"
        )
    if isinstance(leaf, jax.core.Tracer):  # inside the Monte Carlo's vmap: a traced nominal
        return leaf if index is None else leaf[index]
    arr = np.asarray(leaf)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} is a field of {arr.dtype} values, not of numbers to draw")
    arr = arr.astype(float)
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
        if not isinstance(parameters, dict):
            raise ValueError(
                f"Uncertainty.parameters must be a dict {{name: distribution}}, got "
                f"{type(parameters).__name__}"
            )
        wrong = [n for n in parameters if not isinstance(n, str)]
        if wrong:
            raise ValueError(f"Uncertainty.parameters: names must be strings, got {wrong!r}")
        if not isinstance(perturb_model, bool | np.bool_):
            raise ValueError(
                f"Uncertainty.perturb_model must be true or false, got {perturb_model!r} "
                f"({type(perturb_model).__name__})"
            )
        if not isinstance(label, str):
            raise ValueError(f"Uncertainty.label must be a string, got {label!r}")
        self.parameters = dict(sorted(parameters.items()))
        self.perturb_model = bool(perturb_model)
        self.label = label

    @classmethod
    def nominal(cls) -> "Uncertainty":
        """No uncertainty: every member is the nominal scenario (with its own sensor noise)."""
        return cls({}, label="nominal")

    @property
    def names(self) -> tuple[str, ...]:
        """The parameter names, sorted (the column order of the samples)."""
        return tuple(self.parameters)

    def validate(self, scenario: Scenario) -> None:
        """Raise `ValueError` naming the parameter, the value, its unit and what to do, before
        any run: an unknown path, a static field (structure: a sample period, a bit count), a
        path that is not a number, a parameter that does not apply to the scenario (a random
        road on a plant without a road, an initial state the scenario computes itself), a bad
        distribution setting, a draw range that is not finite or reaches beyond
        `MAX_RELATIVE_RANGE` times the nominal value (a unit mistake, not a spread), or a draw
        range the scenario's own checks reject (so a relative spread that can make a positive
        parameter non-positive, or a bound beyond its opposite bound, fails here)."""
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
            _check_applies(scenario, name)
            dist.check(name)
            static = None if name in SPECIAL_PARAMETERS else _static_step(scenario, name)
            if static is not None:
                where = static[0] if static[0] == name else f"{name}: {static[0]}"
                raise ValueError(
                    f"{where} is a static field of {static[1]} (structure, not "
                    "data: it sets shapes or the compiled loop), so it cannot be drawn per "
                    "member; run one Monte Carlo per value instead"
                )
            try:
                nominal = _nominal(scenario, name)
            except (AttributeError, IndexError, TypeError) as err:
                fields = _field_names(scenario, name)
                raise ValueError(
                    f"unknown parameter {name!r} for this scenario ({err}); fields there: {fields}"
                ) from None
            unit = _unit(scenario, name)
            try:
                low, high = (float(v) for v in dist.support(nominal))
            except OverflowError:
                low = high = math.inf
            if not (math.isfinite(low) and math.isfinite(high) and math.isfinite(high - low)):
                raise ValueError(
                    f"{name}: the distribution {dist.to_json()} draws from [{low!r}, {high!r}] "
                    f"({unit}), which is not a finite range of floats: narrow it"
                )
            reach = MAX_RELATIVE_RANGE * abs(nominal)
            if nominal != 0.0 and max(abs(low), abs(high)) > reach:
                raise ValueError(
                    f"{name}: the distribution {dist.to_json()} reaches "
                    f"{max(abs(low), abs(high))!r} ({unit}), more than {MAX_RELATIVE_RANGE:g} "
                    f"times the nominal {nominal!r} ({unit}): check its unit, or narrow it"
                )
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
        if any(name.startswith("y0") for name in draw):
            scenario = _with_y0(scenario)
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
    def from_json(cls, data) -> "Uncertainty":
        """The inverse of `to_json`: a dict, or the path of a JSON file.

        **Raises:** `ValueError` naming the file (or "Uncertainty JSON"), the field and the
        value for anything `to_json` does not write: an empty or malformed file, a key
        repeated within an object, a document that is not an object, unknown keys,
        `perturb_model` that is not true/false, `parameters` that is not an object, a
        distribution that is not one (`distribution_from_json`)."""
        where = "Uncertainty JSON"
        if not isinstance(data, dict):
            if not isinstance(data, str | os.PathLike):
                raise ValueError(
                    f"{where} must be an object (a dict) or the path of a JSON file, got "
                    f"{type(data).__name__}"
                )
            where = str(data)
            data = read_json(data, "uncertainty file")
        if not isinstance(data, dict):
            raise ValueError(
                f'{where}: an uncertainty must be a JSON object like {{"parameters": {{...}}}}, '
                f"got {data!r} ({type(data).__name__})"
            )
        unknown = set(data) - {"label", "perturb_model", "parameters"}
        if unknown:
            raise ValueError(
                f"{where}: unknown keys {sorted(unknown)}; an uncertainty has label, "
                "perturb_model and parameters"
            )
        perturb = data.get("perturb_model", False)
        if not isinstance(perturb, bool):
            raise ValueError(
                f"{where}: perturb_model must be true or false (a JSON boolean), got {perturb!r}"
            )
        label = data.get("label", "")
        if not isinstance(label, str):
            raise ValueError(f"{where}: label must be a string, got {label!r}")
        parameters = data.get("parameters", {})
        if not isinstance(parameters, dict):
            raise ValueError(
                f"{where}: parameters must be an object {{name: distribution}}, got "
                f"{parameters!r} ({type(parameters).__name__})"
            )
        try:
            parsed = {n: distribution_from_json(d, n) for n, d in parameters.items()}
        except ValueError as err:
            raise ValueError(f"{where}: parameters: {err}") from None
        return cls(parsed, perturb_model=perturb, label=label)

    def fingerprint(self) -> str:
        """A short hash of the canonical JSON: equal specifications, equal fingerprints."""
        text = json.dumps(self.to_json(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _check_applies(scenario, name: str) -> None:
    """A `ValueError` when parameter `name` exists in general but not for this scenario."""
    if name in ("road.roughness", "road.speed") and not isinstance(
        scenario.exogenous, AbstractRoad
    ):
        raise ValueError(
            f"{name} does not apply to this scenario: it draws a random ISO 8608 road, and "
            f"the scenario's exogenous input is a {type(scenario.exogenous).__name__}, not a "
            "road (the quarter car runs on roads; the cylinder's input is its load force)"
        )
    if _steps(name)[0] == "y0" and scenario.initial_state is not None:
        raise ValueError(
            f"{name} does not apply to this scenario: it computes each member's initial state "
            "itself (Scenario.initial_state, e.g. the cylinder's pressures balancing the load), "
            "so a drawn y0 would be ignored"
        )


def _unit(scenario, name: str) -> str:
    """The unit of parameter `name` as its field declares it, else "in the units of name"."""
    if name in SPECIAL_PARAMETERS:
        return SPECIAL_PARAMETERS[name]
    try:
        unit = unit_of(scenario, name)
    except (ValueError, AttributeError, TypeError, IndexError):
        unit = ""
    return unit or f"in the units of {name}"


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
    if _steps(name)[0] == "y0":
        scenario = _with_y0(scenario)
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
