"""Bounds as text, rounded in their safe direction (SPEC section 5).

A certified upper bound on a failure probability is printed rounded *up*; a certified lower
bound on a safety probability is printed rounded *down*.  So a safety bound below 1 never prints
as 1, a failure bound above 0 never prints as 0, and the printed number, read back, is still a
bound on the same side:

.. math::  \\mathrm{float}(\\mathrm{format\\_bound}(v, \\mathrm{upper}, n)) \\ge v,\\qquad
           \\mathrm{float}(\\mathrm{format\\_bound}(v, \\mathrm{lower}, n)) \\le v

The rounding is exact: the float's binary value is converted to a decimal without error and
quantized to ``digits`` significant digits toward the safe side (:mod:`decimal`, ``ROUND_CEILING``
or ``ROUND_FLOOR``).  The notation is that of ``%g``: fixed for exponents ``-4 .. digits - 1``,
else scientific with at least two exponent digits; trailing zeros are dropped.  JSON keeps full
precision: this is for text only.
"""

from __future__ import annotations

import math
from decimal import ROUND_CEILING, ROUND_FLOOR, Decimal

from ..enums import BoundSide


def format_bound(value: float, side: BoundSide | str, digits: int = 6) -> str:
    """``value`` as text with at most ``digits`` significant digits, rounded toward ``side``.

    Parameters
    ----------
    value : float
        The bound (any finite float; ``nan`` and ``inf`` are written as such).
    side : BoundSide or {"upper", "lower"}
        ``"upper"``: the text is ``>= value`` (a failure bound, rounded up); ``"lower"``: the text
        is ``<= value`` (a safety bound, rounded down).
    digits : int
        Significant digits, 1 to 17 (default 6).
    """
    side = BoundSide.parse(side, "side")
    if isinstance(digits, bool) or not isinstance(digits, int) or not 1 <= digits <= 17:
        raise ValueError(f"digits must be an integer in 1..17, got {digits!r}")
    value = float(value)
    if not math.isfinite(value):
        return repr(value)
    if value == 0.0:
        return "0"
    exact = Decimal(value)
    quantum = Decimal(1).scaleb(exact.adjusted() - digits + 1)
    rounded = exact.quantize(quantum, rounding=ROUND_CEILING if side is BoundSide.UPPER else ROUND_FLOOR)
    return _general_notation(rounded, digits)


def _general_notation(number: Decimal, digits: int) -> str:
    """``number`` (at most ``digits`` significant digits) in ``%g`` notation, trailing zeros dropped."""
    sign, figures, exponent = number.normalize().as_tuple()
    text = "".join(map(str, figures))
    point = len(text) + exponent  # the decimal point's position after the first figures
    leading = point - 1           # the exponent of the leading figure
    if -4 <= leading < digits:
        if point <= 0:
            body = "0." + "0" * -point + text
        elif point >= len(text):
            body = text + "0" * (point - len(text))
        else:
            body = text[:point] + "." + text[point:]
    else:
        mantissa = text[0] + ("." + text[1:] if len(text) > 1 else "")
        body = f"{mantissa}e{'-' if leading < 0 else '+'}{abs(leading):02d}"
    return ("-" if sign else "") + body
