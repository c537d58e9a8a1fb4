"""Which gains are tuned, within which physical bounds, in which coordinates."""

import math
import re
from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jarc


# Relative slack of `GainSpace.check` on the bounds, far below any physical tolerance and far
# above the few ulps of exp(log(bound)).
_ROUNDING = 1e-12

_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


def _parse(name: str) -> tuple[tuple[str, ...], tuple[int, ...]]:
    """`"inner.lq_gain[2]"` -> `(("inner", "lq_gain"), (2,))`: attributes, then the index into
    the array leaf they reach (only the last part may be indexed)."""
    parts = name.split(".")
    attributes: list[str] = []
    index: tuple[int, ...] = ()
    for position, part in enumerate(parts):
        match = _PART.match(part)
        if match is None or (match.group(2) and position != len(parts) - 1):
            raise ValueError(
                f"gain name {name!r} is not a dotted path like 'p1', 'lq_gain[0]' or "
                "'inner.eps0' (only its last part may carry an index)"
            )
        attributes.append(match.group(1))
        index = tuple(int(i) for i in re.findall(r"\[(\d+)\]", match.group(2)))
    return tuple(attributes), index


def _field(gains, attributes: tuple[str, ...], name: str):
    node = gains
    for depth, attribute in enumerate(attributes):
        if not hasattr(node, attribute):
            where = ".".join(attributes[:depth]) or "the gains"
            fields = list(getattr(node, "__dataclass_fields__", {}))
            raise ValueError(
                f"unknown gain {name!r}: {where} ({type(node).__name__}) has no field "
                f"{attribute!r}; its fields are {fields}"
            )
        node = getattr(node, attribute)
    return node


def get_gain(gains, name: str):
    """The value of gain `name` (a dotted name, e.g. `"lq_gain[0]"`) in the gains pytree, as an
    array of shape `()`; ValueError naming the field for an unknown name or a bad index."""
    attributes, index = _parse(name)
    value = jnp.asarray(_field(gains, attributes, name))
    if value.ndim != len(index):
        raise ValueError(
            f"gain {name!r} must name one number: the field has shape {value.shape}, so give "
            f"{value.ndim} index(es) like '{'.'.join(attributes)}{'[0]' * value.ndim}'"
        )
    if any(i >= n for i, n in zip(index, value.shape)):
        raise ValueError(f"gain {name!r}: index out of range for a field of shape {value.shape}")
    return value[index] if index else value


def set_gain(gains, name: str, value):
    """`gains` with gain `name` replaced by `value` (traceable: `value` may be a tracer)."""
    attributes, index = _parse(name)
    get_node = lambda g: _field(g, attributes, name)
    if index:
        array = jnp.asarray(get_node(gains))
        return eqx.tree_at(get_node, gains, array.at[index].set(value.astype(array.dtype)))
    return eqx.tree_at(get_node, gains, value, is_leaf=lambda x: x is None)


class GainSpace(eqx.Module):
    """The tuned gains: dotted names into the controller's gains pytree, their physical bounds,
    and the coordinates the optimiser moves in.

    The tuning vector $z$ has one entry per name, in the order given: $z_j = \\log g_j$ for a
    gain in log coordinates (the default wherever the bounds are positive, so a step is a
    relative change: p1 = 70 and 280 1/s are equally far from 140), else $z_j = g_j$. The
    start is the base (paper) gains' value; `project` clips $z$ to the box of the bounds in the
    same coordinates.

    **Fields** (all static: a space is structure, not data):

    - `names`: the dotted names, e.g. `"p1"`, `"eps11"`, `"lq_gain[0]"`, `"inner.eps0"`,
        `"one_state.p1"` (attribute path into the gains pytree; an entry of an array field by
        `[i]`).
    - `lows`, `highs`: the bounds of each gain, in the gain's own unit (`units`).
    - `log`: per gain, whether it moves in log coordinates.
    - `units`: per gain, its unit as the gains the space is built for declare it
      (`jarc.extend.unit_of`: every jarc gain's field carries its unit); `""` for a space built
      without them.

    Build one with `GainSpace.from_bounds({name: (low, high)}, log={name: bool}, like=gains)`;
    the papers' spaces are `tuning.papers.quarter_car.space(controller)` and
    `tuning.papers.cylinder.space(trigger)`.
    """

    names: tuple[str, ...] = eqx.field(static=True)
    lows: tuple[float, ...] = eqx.field(static=True)
    highs: tuple[float, ...] = eqx.field(static=True)
    log: tuple[bool, ...] = eqx.field(static=True)
    units: tuple[str, ...] = eqx.field(static=True)

    def __check_init__(self):
        if not self.names:
            raise ValueError("a GainSpace needs at least one gain name")
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"gain names must be distinct, got {self.names}")
        for name, low, high, log, unit in zip(
            self.names, self.lows, self.highs, self.log, self.units, strict=True
        ):
            _parse(name)
            unit_text = f" {unit}" if unit else ""
            if not (math.isfinite(low) and math.isfinite(high)):
                raise ValueError(
                    f"gain {name!r}: bounds must be finite, got ({low}, {high}){unit_text}"
                )
            if not low < high:
                raise ValueError(
                    f"gain {name!r}: the lower bound must be below the upper one, got low = "
                    f"{low}{unit_text} >= high = {high}{unit_text}; swap them or widen the box"
                )
            if log and low <= 0:
                raise ValueError(
                    f"gain {name!r}: log coordinates need positive bounds, got low = {low}"
                    f"{unit_text}; raise the lower bound above 0 or pass log={{{name!r}: False}}"
                )

    @classmethod
    def from_bounds(
        cls,
        bounds: Mapping[str, tuple[float, float]],
        *,
        log: Mapping[str, bool] | None = None,
        like=None,
    ) -> "GainSpace":
        """A space from `{name: (low, high)}` (bounds in the gain's unit), in that order.

        `log` overrides the coordinates per name; by default a gain with a positive lower
        bound moves in log coordinates, any other in its own unit.

        `like`: the gains the space is for (e.g. the controller's `default_gains()`), or their
        class (`jarc.ARCGains`: the units are the class's, and reading them builds no array,
        so a space can be made before JAX starts): each name's unit is read from the field it
        names (`jarc.extend.unit_of(like, name)`), and a name that reaches no field of `like` is a
        `ValueError` here. Without it the units are unknown (`""`); `check` and
        `tuning.save_gains` still read them from the gains they are given.
        """
        log = dict(log or {})
        for name, bound in bounds.items():
            try:
                pair = not isinstance(bound, str) and len(tuple(bound)) == 2
            except TypeError:
                pair = False
            if not pair:
                raise ValueError(
                    f"gain {name!r}: bounds must be a (low, high) pair in the gain's unit, got "
                    f"{bound!r}"
                )
        unknown = sorted(set(log) - set(bounds))
        if unknown:
            raise ValueError(f"log names gains {unknown} that have no bounds; give them bounds")
        names = tuple(bounds)
        lows = tuple(float(bounds[n][0]) for n in names)
        highs = tuple(float(bounds[n][1]) for n in names)
        flags = tuple(bool(log.get(n, low > 0)) for n, low in zip(names, lows))
        if like is None:
            units = ("",) * len(names)
        else:
            if not isinstance(like, type):
                for name in names:
                    get_gain(like, name)  # names one number of `like`, or says why not
            units = tuple(jarc.extend.unit_of(like, name) for name in names)
        return cls(names, lows, highs, flags, units)

    @property
    def size(self) -> int:
        """The number of tuned gains (the length of $z$)."""
        return len(self.names)

    def select(self, names) -> "GainSpace":
        """The space of the gains `names` (a subset, in the given order) with their bounds,
        coordinates and units.

        **Raises:** `ValueError` naming the gains that are not in the space, or one named
        twice."""
        names = tuple(names)
        unknown = [n for n in names if n not in self.names]
        if not names or unknown:
            raise ValueError(
                f"unknown gain(s) {unknown or list(names)}; choose from {', '.join(self.names)}"
            )
        if len(set(names)) != len(names):
            raise ValueError(f"a gain is named twice in {list(names)}")
        index = [self.names.index(n) for n in names]
        return GainSpace(
            names,
            tuple(self.lows[i] for i in index),
            tuple(self.highs[i] for i in index),
            tuple(self.log[i] for i in index),
            tuple(self.units[i] for i in index),
        )

    def coordinate_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The box `(lower, upper)` in the tuner's coordinates (the log of the bounds for log
        coordinates)."""
        lower = np.array([math.log(v) if g else v for v, g in zip(self.lows, self.log)])
        upper = np.array([math.log(v) if g else v for v, g in zip(self.highs, self.log)])
        return lower, upper

    def check(self, gains) -> None:
        """ValueError unless every name reaches one number of `gains`, in the unit the space
        holds for it, and every value lies within its bounds (the message names the gain, its
        value, its unit as `gains` declare it, and the bounds). The bounds hold to 1e-12 of
        their size: the round trip through log coordinates lands a gain at a bound up to an ulp
        outside it (`exp(log(20.0))` is 19.999999999999996)."""
        for name, low, high, expected in zip(self.names, self.lows, self.highs, self.units):
            # eager even inside a trace (a problem rebuilt while a step is traced: its base
            # gains are constants, whose reads JAX would otherwise stage out)
            with jax.ensure_compile_time_eval():
                value = float(get_gain(gains, name))
            unit = jarc.extend.unit_of(gains, name)
            if expected and unit and unit != expected:
                raise ValueError(
                    f"gain {name!r}: the space's bounds are in {expected}, but the field it "
                    f"names in these gains ({type(gains).__name__}) is in {unit}; build the "
                    "space for these gains (GainSpace.from_bounds(..., like=gains))"
                )
            unit_text = f" {unit}" if unit else ""
            slack = _ROUNDING * max(abs(low), abs(high))
            if not low - slack <= value <= high + slack:
                raise ValueError(
                    f"gain {name!r} starts at {value:.6g}{unit_text}, outside its bounds "
                    f"[{low:.6g}, {high:.6g}]{unit_text}; widen the bounds or start from gains "
                    "inside them"
                )

    def to_vector(self, gains):
        """The tuning vector $z$ (shape `(size,)`, float) of `gains`, in the space's coordinates.
        Checks the names and bounds first (`check`)."""
        self.check(gains)
        return self.values_to_vector(jnp.stack([get_gain(gains, n) for n in self.names]))

    def values_to_vector(self, values):
        """Gain values (shape `(size,)`, in their units) to $z$; traceable."""
        flags = jnp.asarray(self.log)
        return jnp.where(flags, jnp.log(jnp.where(flags, values, 1.0)), values)

    def vector_to_values(self, z):
        """$z$ to the gain values (shape `(size,)`, in their units); traceable."""
        flags = jnp.asarray(self.log)
        return jnp.where(flags, jnp.exp(jnp.where(flags, z, 0.0)), z)

    def from_vector(self, z, base_gains):
        """`base_gains` with the tuned gains set from $z$; traceable and differentiable in
        $z$ (the other leaves are `base_gains`' own)."""
        values = self.vector_to_values(jnp.asarray(z))
        gains = base_gains
        for j, name in enumerate(self.names):
            gains = set_gain(gains, name, values[j])
        return gains

    def project(self, z):
        """$z$ clipped to the bounds' box in the space's coordinates; traceable."""
        lower, upper = self.coordinate_bounds()
        return jnp.clip(z, jnp.asarray(lower, dtype=z.dtype), jnp.asarray(upper, dtype=z.dtype))
