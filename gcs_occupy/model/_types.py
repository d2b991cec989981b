"""Array type aliases shared by the model modules, and a cheap record constructor."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, TypeAlias, TypeVar

import numpy as np
import numpy.typing as npt

_T = TypeVar("_T")

#: Anything numpy turns into a float array: a scalar, a list, an ndarray.
ArrayLike: TypeAlias = npt.ArrayLike
#: A float64 array (0-d for scalar inputs).
FloatArray: TypeAlias = npt.NDArray[np.float64]
IntArray: TypeAlias = npt.NDArray[np.int_]
BoolArray: TypeAlias = npt.NDArray[np.bool_]


def as_float(x: ArrayLike) -> FloatArray:
    """``x`` as a float64 array without copying when it already is one."""
    return np.asarray(x, dtype=np.float64)


def scalar_or_array(x: Any) -> Any:
    """A 0-d array back to a Python float; other arrays unchanged."""
    arr = np.asarray(x)
    return arr.item() if arr.ndim == 0 else arr


def positional_maker(cls: type[_T]) -> Callable[..., _T]:
    """A positional constructor of the frozen dataclass ``cls``: ``make(*values)`` is
    ``cls(*values)`` (trailing fields left out take their defaults), the same instance
    (equal, the same repr and hash), at a third of the cost. The generated ``__init__`` of a
    frozen dataclass sets each field through ``object.__setattr__``; this fills the
    instance's dict at once (a small fleet's planning cycle builds some ten such records).
    Only for a frozen dataclass without ``__post_init__`` or default factories (checked
    here)."""
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    params = getattr(cls, "__dataclass_params__", None)
    if (params is None or not params.frozen or hasattr(cls, "__post_init__")
            or any(f.default_factory is not dataclasses.MISSING or not f.init
                   for f in fields)):
        raise TypeError(f"{cls.__name__}: not a plain frozen dataclass")
    names = tuple(f.name for f in fields)
    defaults = tuple(f.default for f in fields)
    required = sum(d is dataclasses.MISSING for d in defaults)
    if any(d is dataclasses.MISSING for d in defaults[required:]):
        raise TypeError(f"{cls.__name__}: a field without a default after one with")
    new = object.__new__

    def make(*values: object) -> _T:
        if len(values) != len(names):
            if not required <= len(values) < len(names):
                raise TypeError(f"{cls.__name__}: {len(values)} values for "
                                f"{len(names)} fields")
            values += defaults[len(values):]
        obj = new(cls)
        obj.__dict__.update(zip(names, values, strict=True))
        return obj

    return make
