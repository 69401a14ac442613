"""Value ranges for settings and command-line options: every number finite and inside the
range its meaning allows, checked before any work starts, the error naming the key."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

from splinemotion.errors import UserError


@dataclass(frozen=True)
class Range:
    """Allowed values: ``low < x`` (``low <= x`` when ``closed_low``) and ``x <= high``."""

    low: float
    high: float
    closed_low: bool = False
    unit: str = ""

    def describe(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return f"{'[' if self.closed_low else '('}{self.low:g}, {self.high:g}]{unit}"

    def contains(self, value: float) -> bool:
        above = value >= self.low if self.closed_low else value > self.low
        return math.isfinite(value) and above and value <= self.high


def at_least(low: float, high: float, unit: str = "") -> Range:
    """``[low, high]``."""
    return Range(low, high, True, unit)


def check_number(where: str, value: object, allowed: Range) -> float:
    """``value`` as a float, or a :class:`UserError` naming ``where`` and the range."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not allowed.contains(float(value)):
        raise UserError(f"{where} must be a finite number in {allowed.describe()}, got "
                        f"{value!r}")
    return float(value)


def check_ranges(settings: object, ranges: dict[str, Range], prefix: str) -> None:
    """Every field of ``settings`` named in ``ranges`` (``None`` allowed where the field is
    optional) within its range; the error names ``prefix.field``."""
    for key, allowed in ranges.items():
        value = getattr(settings, key)
        if value is not None:
            check_number(f"{prefix}.{key}", value, allowed)


def option(allowed: Range, convert: type = float):
    """An ``argparse`` type: a number (``convert``: float or int) within ``allowed``
    (argparse names the option in its error)."""
    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            kind = "an integer" if convert is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {kind}, got {text!r}") from None
        if not allowed.contains(value):
            raise argparse.ArgumentTypeError(
                f"must be a finite number in {allowed.describe()}, got {text!r}")
        return value

    return parse


CONTROL_RATE = Range(0.0, 200.0, unit="control points/s")
SAMPLE_RATE = Range(0.0, 100_000.0, unit="Hz")
