"""Validators for scalar settings: one rule for every config key and API argument.

Each returns the converted value or raises a ``ValueError`` that names the setting, its
value and what it must be, so that ``0``, ``63.7``, ``True`` or ``"abc"`` never silently
become a default, get truncated, or fail later as a ``TypeError`` deep inside torch.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

__all__ = ["integer_at_least", "positive_number"]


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
