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


def float_at_least(minimum: float, strict: bool = False) -> Callable[[str], float]:
    """An argparse `type`: a finite number of at least `minimum` (above it, with
    `strict`), else a clear usage error."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = None
        ok = value is not None and math.isfinite(value)
        ok = ok and (value > minimum if strict else value >= minimum)
        if not ok:
            relation = ">" if strict else ">="
            raise argparse.ArgumentTypeError(
                f"expected a number {relation} {minimum:g}, got {text!r}"
            )
        return value

    return parse
