"""The argument checks every layer of `tuning` shares: integers, positive numbers, keys and
member indices, each written once. They run on Python values before any JAX work and never
inside traced code."""

import math

import jax
import jax.numpy as jnp


class ConfigError(ValueError):
    """A bad setting of a tuning object, before any work: `field` names the setting (a
    dataclass field, e.g. `"validation_members"`), and the message reads
    `"<owner>.<field> <what is wrong>"`. The command line shows it under its flag
    (`--validation-members <what is wrong>`): a config's fields are named after the flags."""

    def __init__(self, owner: str, field: str, text: str):
        self.owner, self.field, self.text = owner, field, text
        super().__init__(self.shown(f"{owner}.{field}" if owner else field))

    def shown(self, name: str) -> str:
        """The message with the setting called `name` (e.g. its command-line flag)."""
        return f"{name}{'' if self.text.startswith(':') else ' '}{self.text}"


def is_int(value) -> bool:
    """An integer that is not a boolean."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value) -> bool:
    """An int or float that is not a boolean."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def _unit(text: str) -> str:
    """` s` after a value for a unit, ` (what it counts)` for words."""
    if not text:
        return ""
    return f" ({text})" if " " in text else f" {text}"


def check_int(name: str, value, minimum: int = 1, what: str = "", owner: str = "") -> int:
    """`value` if it is an integer >= `minimum`, else `ConfigError` naming `name`, the value
    and what it counts."""
    if not is_int(value) or value < minimum:
        raise ConfigError(
            owner, name, f"must be an integer >= {minimum}, got {value!r}{_unit(what)}"
        )
    return value


def check_positive(name: str, value, unit: str, owner: str = "") -> float:
    """`value` if it is a finite number > 0, else `ConfigError` naming `name`, the value and
    the unit."""
    if not (is_number(value) and math.isfinite(value) and value > 0):
        raise ConfigError(owner, name, f"must be finite and > 0, got {value!r}{_unit(unit)}")
    return value


def check_nonnegative(name: str, value, unit: str, owner: str = "") -> float:
    """`value` if it is a finite number >= 0, else `ConfigError`."""
    if not (is_number(value) and math.isfinite(value) and value >= 0):
        raise ConfigError(owner, name, f"must be finite and >= 0, got {value!r}{_unit(unit)}")
    return value


def as_key(key):
    """A PRNG key from a key or an integer seed (`jax.random.key(seed)`)."""
    return jax.random.key(key) if is_int(key) else key


def member_indices(members):
    """Member indices from a batch size n (members 0 .. n - 1) or a 1-D array of indices."""
    if is_int(members):
        if members < 1:
            raise ValueError(f"members must be >= 1 (a batch size), got {members}")
        return jnp.arange(members)
    indices = jnp.asarray(members)
    if indices.ndim != 1 or indices.shape[0] < 1:
        raise ValueError(
            f"members must be a batch size or a 1-D array of member indices, got shape "
            f"{indices.shape}"
        )
    return indices
