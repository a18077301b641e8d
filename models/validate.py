"""The range checks of the frozen configs' ``__post_init__``: one rule, one wording.

Every config field that must be a finite number inside an interval is checked by
:func:`check_range`, every one that must be an integer by :func:`check_integer`; both
raise :class:`~models.errors.ConfigError` naming the dotted field, the rejected value and
the interval, e.g. ``stairs.rise=-1.0 is invalid: must be a number in (0.0, 0.25]``.
Booleans are neither (``True`` is an ``int`` to Python, never a length or a count to a
config).
"""

from __future__ import annotations

import math

from models.errors import ConfigError


def is_number(value: object) -> bool:
    """True for a finite ``int`` or ``float`` (``numpy.float64`` too), False for a bool."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_range(
    field: str,
    value: object,
    lo: float,
    hi: float,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
) -> None:
    """Raise unless ``value`` is a finite number in the interval from ``lo`` to ``hi``.

    Args:
        field: Dotted name of the field (``"lidar.fov_deg"``), as the error names it.
        value: The value to check.
        lo: Lower bound, included unless ``lo_open``.
        hi: Upper bound, included unless ``hi_open``; ``math.inf`` for none (a finite
            value is still required; the message then reads ``must be a number > lo``).
        lo_open: Exclude ``lo`` (the interval reads ``(lo, ...``).
        hi_open: Exclude ``hi`` (``..., hi)``).
        unit: Appended to the interval in the message (``"m"``: ``[0.5, 2.0] m``).

    Raises:
        ConfigError: ``ConfigError(field, value, "must be a number in [lo, hi]")`` with
            the interval's brackets as given (``"must be a number > lo"`` or ``>= lo``
            without an upper bound).
    """
    ok = is_number(value)
    ok = ok and (value > lo if lo_open else value >= lo)
    ok = ok and (value < hi if hi_open else value <= hi)
    if not ok:
        suffix = f" {unit}" if unit else ""
        if hi == math.inf:
            interval = f"> {lo}" if lo_open else f">= {lo}"
            raise ConfigError(field, value, f"must be a number {interval}{suffix}")
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ConfigError(field, value, f"must be a number in {lb}{lo}, {hi}{rb}{suffix}")


def check_integer(field: str, value: object, lo: int, hi: float = math.inf) -> None:
    """Raise unless ``value`` is an ``int`` (not a bool) in ``[lo, hi]``.

    Args:
        field: Dotted name of the field (``"stereo.block_size"``), as the error names it.
        value: The value to check.
        lo: Smallest allowed value.
        hi: Largest allowed value; ``math.inf`` for none.

    Raises:
        ConfigError: ``ConfigError(field, value, "must be an integer in [lo, hi]")``
            (``"must be an integer >= lo"`` without an upper bound).
    """
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        interval = f">= {lo}" if hi == math.inf else f"in [{lo}, {hi}]"
        raise ConfigError(field, value, f"must be an integer {interval}")


__all__ = ["check_integer", "check_range", "is_number"]
