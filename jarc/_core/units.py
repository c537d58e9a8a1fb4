"""Units declared once, in the fields' metadata, and read back by dotted name.

A field declares its unit where it is defined, `leaf(140.0, unit="1/s")` (or `unit_field` for a
field `leaf` does not fit): SI text such as `"N^2/s"`, `"-"` for a dimensionless number, or a
tuple with one unit per entry of an array field (the LQ gain's `("N/m", "N s/m", ...)`).
`unit_of(tree, name)` reads it by the dotted name a tuner uses (`"inner.p1"`, `"lq_gain[1]"`,
`"trigger.m"`), so two fields named alike in different modules keep their own units.
"""

import dataclasses
import re
import types
import typing


#: The metadata key of a field's unit.
UNIT = "unit"
#: The unit of a dimensionless number.
DIMENSIONLESS = "-"

_UNIONS = (typing.Union, types.UnionType)
_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


def parse_name(name: str) -> tuple[tuple[str, ...], tuple[int, ...]]:
    """`"inner.lq_gain[2]"` -> `(("inner", "lq_gain"), (2,))`: the attributes of a dotted name,
    then the index into the array field they reach (only the last part may be indexed).

    **Raises:** `ValueError` for a name that is not such a path.
    """
    parts = name.split(".") if isinstance(name, str) else [None]
    attributes: list[str] = []
    index: tuple[int, ...] = ()
    for position, part in enumerate(parts):
        match = _PART.match(part) if isinstance(part, str) else None
        if match is None or (match.group(2) and position != len(parts) - 1):
            raise ValueError(
                f"name {name!r} is not a dotted path like 'p1', 'lq_gain[0]' or 'inner.eps0' "
                "(only its last part may carry an index)"
            )
        attributes.append(match.group(1))
        index = tuple(int(i) for i in re.findall(r"\[(\d+)\]", match.group(2)))
    return tuple(attributes), index


def _fields(node) -> dict[str, dataclasses.Field]:
    if not dataclasses.is_dataclass(node):
        return {}
    return {f.name: f for f in dataclasses.fields(node)}


def _annotated_modules(field: dataclasses.Field) -> tuple[type, ...]:
    """The module classes a field's annotation admits: `TriggerGains`, or each of a union's
    (`ARCGains | TwoStateARCGains`); none for a number."""
    annotation = field.type
    members = typing.get_args(annotation) if typing.get_origin(annotation) in _UNIONS else ()
    candidates = members or (annotation,)
    return tuple(c for c in candidates if isinstance(c, type) and dataclasses.is_dataclass(c))


def _lookup(node, attributes: tuple[str, ...], name: str, depth: int = 0):
    """The field that `attributes[depth:]` reach from `node` (a module or a module class) and
    the value there (the class of a nested module when walking classes, None for a number)."""
    attribute = attributes[depth]
    fields = _fields(node)
    if attribute not in fields:
        where = ".".join(attributes[:depth]) or "the tree"
        kind = node.__name__ if isinstance(node, type) else type(node).__name__
        raise ValueError(
            f"unknown name {name!r}: {where} ({kind}) has no field {attribute!r}; its fields "
            f"are {list(fields)}"
        )
    field = fields[attribute]
    last = depth + 1 == len(attributes)
    if not isinstance(node, type):
        value = getattr(node, attribute)
        return (field, value) if last else _lookup(value, attributes, name, depth + 1)
    # A class: nested modules by the field's annotation, without building anything.
    candidates = _annotated_modules(field)
    if last:
        return field, (candidates[0] if candidates else None)
    if not candidates:
        raise ValueError(
            f"unknown name {name!r}: {'.'.join(attributes[: depth + 1])} of {node.__name__} is "
            "not a module with fields"
        )
    found, errors = [], []
    for candidate in candidates:
        try:
            found.append(_lookup(candidate, attributes, name, depth + 1))
        except ValueError as error:
            errors.append(error)
    if not found:
        raise errors[0]
    if len({f.metadata.get(UNIT, "") for f, _ in found}) > 1:
        raise ValueError(
            f"name {name!r}: {attribute!r} of {node.__name__} may be any of "
            f"{[c.__name__ for c in candidates]}, whose units differ; pass the gains themselves "
            "rather than their class"
        )
    return found[0]


def unit_of(tree, name: str) -> str:
    """The unit of the number `name` names in `tree`, as its field declares it.

    **Arguments:**

    - `tree`: an `eqx.Module` of leaves (gains, a plant, ...), nested modules allowed, or its
      class: the units are the class's, so `jarc.extend.unit_of(jarc.CylinderARCGains, "k1")` builds
      nothing (no array, no JAX computation); through a class, nested modules are found by
      their fields' annotations (`ARCGains | TwoStateARCGains`: the one that has the field).
    - `name`: a dotted name into it, e.g. `"p1"`, `"inner.p1"`, `"trigger.sigma"`, with an entry
      of an array field by `[i]` (`"lq_gain[1]"`, `"Gamma[1]"`).

    **Returns:** the unit text (`"1/s"`, `"-"` for a dimensionless number). An entry of a field
    with one unit per entry gets its own (`"lq_gain[1]"`: `"N s/m"`); the whole field, all of
    them as `"(N/m, N s/m, N/m, N s/m)"`. `""` where the field declares no unit (a module
    written without them).

    **Raises:** `ValueError` naming the module and its fields when `name` reaches no field, or
    reaches a module rather than a number; `ValueError` for an entry index beyond a per-entry
    unit tuple.
    """
    attributes, index = parse_name(name)
    field, value = _lookup(tree, attributes, name)
    if dataclasses.is_dataclass(value):
        kind = value.__name__ if isinstance(value, type) else type(value).__name__
        raise ValueError(
            f"name {name!r} reaches a {kind}, not a number: name one of its fields, "
            f"{list(_fields(value))}"
        )
    unit = field.metadata.get(UNIT, "")
    if isinstance(unit, tuple):
        if not index:
            return "(" + ", ".join(unit) + ")"
        if len(index) != 1 or index[0] >= len(unit):
            raise ValueError(
                f"name {name!r}: the field has one unit per entry of {len(unit)}, so give one "
                f"index below {len(unit)}"
            )
        return unit[index[0]]
    return unit


def unit_text(tree, name: str) -> str:
    """`unit_of(tree, name)` as an error message writes it: `"(dimensionless)"` for `"-"`."""
    unit = unit_of(tree, name)
    return "(dimensionless)" if unit == DIMENSIONLESS else unit
