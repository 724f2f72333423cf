"""Argument types shared by the subcommands."""

import argparse
import math
from collections.abc import Callable


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse `type`: an integer of at least `minimum`, else a clear usage error."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return value

    return parse


def float_at_least(
    minimum: float, strict: bool = False, maximum: float | None = None
) -> Callable[[str], float]:
    """An argparse `type`: a finite number of at least `minimum` (above it, with
    `strict`) and, when given, at most `maximum`, else a clear usage error."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = None
        ok = value is not None and math.isfinite(value)
        ok = ok and (value > minimum if strict else value >= minimum)
        ok = ok and (maximum is None or value <= maximum)
        if not ok:
            if maximum is not None:
                bracket = "(" if strict else "["
                expected = f"in {bracket}{minimum:g}, {maximum:g}]"
            else:
                expected = f"{'>' if strict else '>='} {minimum:g}"
            raise argparse.ArgumentTypeError(f"expected a number {expected}, got {text!r}")
        return value

    return parse
