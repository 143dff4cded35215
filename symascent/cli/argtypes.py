"""argparse types shared by every command: each rejects a bad value with a message naming it."""
from __future__ import annotations

import argparse
import math


def integer_at_least(low: int, what: str, hint: str = ""):
    """An argparse type: an integer ≥ ``low``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got '{text}'") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"expected {what}, got '{text}'{hint}")
        return v
    return parse


positive_int = integer_at_least(1, "a positive integer")
nonnegative_int = integer_at_least(0, "a non-negative integer")
mc_samples = integer_at_least(2, "an integer of at least 2",
                              " (the Monte Carlo verification needs at least 2 samples; --no-montecarlo verifies "
                              "with LinCov only)")


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got '{text}'") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a positive number, got '{text}'")
    return v
