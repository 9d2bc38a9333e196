"""Argument checks shared by the package, raised where user input enters. Imports nothing of ours."""

from __future__ import annotations

from typing import Any

import numpy as np


def check_int(name: str, value: Any, minimum: int = 1) -> int:
    """``value`` as an int if it is an integer >= ``minimum`` (bools refused), else a ValueError naming ``name``.

    :param name: the parameter's name, for the error.
    :param value: the value given.
    :param minimum: the smallest value allowed.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        allowed = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return int(value)


def check_non_negative(name: str, value: Any) -> float:
    """``value`` as a float if it is a finite real number >= 0 (bools and strings refused), else a ValueError naming ``name``.

    :param name: the parameter's name, for the error.
    :param value: the value given.
    """
    if (isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating))
            or not np.isfinite(value) or value < 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)
