"""Array type aliases used on jarc's public signatures (jaxtyping)."""

from jaxtyping import Array, ArrayLike, Bool, Float, Int, PRNGKeyArray


Scalar = Float[Array, ""]
ScalarLike = float | Float[ArrayLike, ""]
State = Float[Array, " state"]
Input = Float[Array, " input"]
Key = PRNGKeyArray

__all__ = [
    "Array",
    "ArrayLike",
    "Bool",
    "Float",
    "Int",
    "Key",
    "Scalar",
    "ScalarLike",
    "State",
    "Input",
]
