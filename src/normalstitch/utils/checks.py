"""Validators: one rule for every config key, API argument and point array.

Each returns the converted value or raises a ``ValueError`` that names the setting, its
value and what it must be, so that ``0``, ``63.7``, ``True`` or ``"abc"`` never silently
become a default, get truncated, or fail later as a ``TypeError`` deep inside torch; and
every ``(N, 3)`` array (points, normals, vertices) is checked by :func:`rows_of_three`.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

__all__ = ["integer_at_least", "positive_number", "rows_of_three", "rows_of_three_problem"]


def integer_at_least(name: str, value: Any, minimum: int) -> int:
    """``value`` as an int >= ``minimum``; whole-number floats (``64.0``) are accepted,
    bools, fractions and strings are refused.

    Raises:
        ValueError: ``"<name> must be an integer >= <minimum>, got <value>"``.
    """
    integral = isinstance(value, numbers.Integral) or (
        isinstance(value, float) and math.isfinite(value) and value.is_integer())
    if isinstance(value, bool) or not integral or int(value) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def positive_number(name: str, value: Any) -> float:
    """``value`` as a finite float > 0; bools, strings, 0, negatives, NaN and inf are refused.

    Raises:
        ValueError: ``"<name> must be a finite number > 0, got <value>"``.
    """
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not math.isfinite(float(value)) or float(value) <= 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def rows_of_three_problem(array: np.ndarray, name: str, min_rows: int = 0) -> str | None:
    """What is wrong with ``array`` as an ``(N, 3)`` array, or None when nothing is.

    For callers that raise their own error type (the readers name the file); everyone else
    uses :func:`rows_of_three`.
    """
    shape = np.shape(array)
    if len(shape) != 2 or shape[1] != 3 or shape[0] < min_rows:
        rows = f" with N >= {min_rows}" if min_rows > 0 else ""
        return f"{name} must be (N, 3){rows}, got shape {tuple(shape)}"
    return None


def rows_of_three(
    name: str, value: Any, dtype: Any = None, min_rows: int = 0
) -> np.ndarray:
    """``value`` as an ``(N, 3)`` numpy array (of ``dtype`` when given).

    Raises:
        ValueError: ``"<name> must be (N, 3)[ with N >= <min_rows>], got shape <shape>"``.
    """
    array = np.asarray(value) if dtype is None else np.asarray(value, dtype=dtype)
    problem = rows_of_three_problem(array, name, min_rows)
    if problem:
        raise ValueError(problem)
    return array


def option_fields(cls: type, cfg: Any, name: str) -> dict[str, Any] | Any:
    """The fields of a ``mode``-keyed settings dataclass given as a config value.

    ``None`` -> ``{}`` (the defaults), a mode name -> ``{"mode": name}``, a mapping -> its
    items, an instance of ``cls`` -> that instance itself (returned as is). Unknown keys are
    an error naming ``name`` and the known fields, so a misspelt setting is not silently
    ignored.
    """
    if cfg is None:
        return {}
    if isinstance(cfg, cls):
        return cfg
    if isinstance(cfg, str):
        return {"mode": cfg}
    values = dict(cfg)
    known = sorted(cls.__dataclass_fields__)
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ValueError(f"{name}: unknown keys {unknown}; known: {known}")
    return values
