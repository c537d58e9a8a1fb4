"""Units declared once, in the fields' metadata, and read back by dotted name.

A field declares its unit where it is defined, `leaf(140.0, unit="1/s")` (or `unit_field` for a
field `leaf` does not fit): SI text such as `"N^2/s"`, `"-"` for a dimensionless number, or a
tuple with one unit per entry of an array field (the LQ gain's `("N/m", "N s/m", ...)`).
`unit_of(tree, name)` reads it by the dotted name a tuner uses (`"inner.p1"`, `"lq_gain[1]"`,
`"trigger.m"`), so two fields named alike in different modules keep their own units.
"""

import dataclasses
import re


#: The metadata key of a field's unit.
UNIT = "unit"
#: The unit of a dimensionless number.
DIMENSIONLESS = "-"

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


def unit_of(tree, name: str) -> str:
    """The unit of the number `name` names in `tree`, as its field declares it.

    **Arguments:**

    - `tree`: an `eqx.Module` of leaves (gains, a plant, ...), nested modules allowed.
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
    node = tree
    for depth, attribute in enumerate(attributes):
        fields = _fields(node)
        if attribute not in fields:
            where = ".".join(attributes[:depth]) or "the tree"
            raise ValueError(
                f"unknown name {name!r}: {where} ({type(node).__name__}) has no field "
                f"{attribute!r}; its fields are {list(fields)}"
            )
        field = fields[attribute]
        node = getattr(node, attribute)
    if dataclasses.is_dataclass(node):
        raise ValueError(
            f"name {name!r} reaches a {type(node).__name__}, not a number: name one of its "
            f"fields, {list(_fields(node))}"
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
