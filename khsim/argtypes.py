"""argparse ``type=`` converters that refuse nonsense numbers with a usage error.

``type=positive_int`` etc. make argparse print ``khsim CMD: error: argument --x: ...``
and exit 2, before any file is created or any world is built. :func:`parse_size` checks
a ``WxH`` option after parsing (its default depends on what the command makes).
"""

from __future__ import annotations

import argparse
import math

from khsim.errors import KhsimError

MAX_FPS = 240.0  # video frame rate ceiling: above it, a slip of the finger fills the disk


def _number(text: str, kind: type) -> float | int:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    value = _number(text, int)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, not {value}")
    return value


def seed(text: str) -> int:
    """A random seed: an integer >= 0 (what numpy's generators accept)."""
    value = _number(text, int)
    if value < 0:
        raise argparse.ArgumentTypeError(f"a seed must be >= 0, not {value}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _number(text, float)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, not {text}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0."""
    value = _number(text, float)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, not {text}")
    return value


def frame_rate(text: str) -> float:
    """A video frame rate: > 0 and at most :data:`MAX_FPS`."""
    value = positive_float(text)
    if value > MAX_FPS:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_FPS:g} frames per second")
    return value


def parse_size(text: str | None, default: tuple[int, int], flag: str = "--size") -> tuple[int, int]:
    """``"1920x1080"`` -> (1920, 1080), checked against 16x16 .. 3840x2160; errors name
    the option ``flag``."""
    if text is None:
        return default
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise KhsimError(f"{flag} {text!r}: expected WIDTHxHEIGHT, e.g. 1920x1080") from None
    if not (16 <= w <= 3840 and 16 <= h <= 2160):
        raise KhsimError(f"{flag} {text}: must be between 16x16 and 3840x2160")
    return w, h
