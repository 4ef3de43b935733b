"""The shared validators (utils/checks.py) and that every module's (N, 3) check uses them."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from normalstitch.utils.checks import (
    integer_at_least,
    positive_number,
    rows_of_three,
    rows_of_three_problem,
)

SRC = Path(__file__).resolve().parents[1] / "src" / "normalstitch"


def test_scalar_validators_refuse_what_would_silently_change():
    assert integer_at_least("data.batch_size", 4, 1) == 4
    for bad in (0, 2.5, True, "8"):
        with pytest.raises(ValueError, match="data.batch_size"):
            integer_at_least("data.batch_size", bad, 1)
    assert positive_number("sigma", 0.5) == 0.5
    for bad in (0, -1.0, float("nan"), float("inf"), True, "1"):
        with pytest.raises(ValueError, match="sigma must be a finite number > 0"):
            positive_number("sigma", bad)


@pytest.mark.parametrize("shape", [(5,), (5, 2), (5, 4), (2, 5, 3)])
def test_rows_of_three_names_the_array_and_its_shape(shape):
    with pytest.raises(ValueError, match=re.escape(f"points must be (N, 3), got shape {shape}")):
        rows_of_three("points", np.zeros(shape))


def test_rows_of_three_converts_and_counts_rows():
    out = rows_of_three("normals", [[0, 0, 1], [1, 0, 0]], np.float32)
    assert out.dtype == np.float32 and out.shape == (2, 3)
    assert rows_of_three("p", np.zeros((0, 3))).shape == (0, 3)
    with pytest.raises(ValueError, match=r"p must be \(N, 3\) with N >= 1, got shape \(0, 3\)"):
        rows_of_three("p", np.zeros((0, 3)), min_rows=1)
    assert rows_of_three_problem(np.zeros((4, 3)), "x") is None


def test_no_module_hand_writes_an_n_by_3_numpy_check():
    """Issue 16 item 5: one validator. A new `x.ndim != 2 or x.shape[1] != 3` is a second
    rule (and a second message) for the same thing."""
    pattern = re.compile(r"\.ndim != 2 or \w+\.shape\[1\] != 3")
    offenders = [
        f"{path.relative_to(SRC)}:{i}"
        for path in SRC.rglob("*.py") if path.name != "checks.py"
        for i, line in enumerate(path.read_text().splitlines(), 1) if pattern.search(line)
    ]
    assert offenders == []
