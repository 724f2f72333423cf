"""Checks of detection settings."""

import numpy as np


def check_count(value, name: str, minimum: int) -> None:
    """A ValueError naming `name` unless `value` is an integer (not a bool) >= `minimum`."""
    if isinstance(value, bool) or not (isinstance(value, (int, np.integer)) and value >= minimum):
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
