"""Argument checks shared by every layer: one wording, one exception class.

Each check returns the value converted (``float``, ``int``, array) or raises
:class:`~swarm_env.errors.InvalidValueError` (a ``ValueError``) whose message names the
argument, the bad value and what is allowed; :func:`check_options` raises
:class:`~swarm_env.errors.UnknownOptionError` (a ``TypeError``) listing the valid options.
The command line wraps the same checks as argparse types (:mod:`swarm_env.cli.args`).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Collection, Iterable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_env.errors import InvalidValueError, UnknownOptionError

__all__ = [
    "arg_type",
    "check_options",
    "choice",
    "finite_array",
    "integer",
    "number",
    "positive_float",
    "positive_int",
    "value_range",
]


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    if math.isinf(lo) and math.isinf(hi):
        return "a finite number"
    if math.isinf(hi):
        return f"a finite number {'>' if lo_open else '>='} {lo:g}"
    if math.isinf(lo):
        return f"a finite number {'<' if hi_open else '<='} {hi:g}"
    return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def number(
    name: str,
    value: Any,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """``value`` as a finite float in the interval from ``lo`` to ``hi``.

    Parameters
    ----------
    name : str
        The argument's name, for the message.
    value : Any
        A real number (``bool`` is refused: ``True`` is rarely meant as 1.0).
    lo, hi : float
        Interval ends (infinite = no end).
    lo_open, hi_open : bool
        Whether the end itself is excluded.

    Raises
    ------
    InvalidValueError
        If ``value`` is not a real number, not finite, or outside the interval.
    """
    allowed = _interval(lo, hi, lo_open, hi_open)
    if isinstance(value, bool):
        raise InvalidValueError(f"{name} must be {allowed}, got {value!r}")
    try:
        val = float(value)
    except (TypeError, ValueError):
        raise InvalidValueError(f"{name} must be {allowed}, got {value!r}") from None
    inside = (val > lo if lo_open else val >= lo) and (val < hi if hi_open else val <= hi)
    if not (math.isfinite(val) and inside):
        raise InvalidValueError(f"{name} must be {allowed}, got {value!r}")
    return val


def positive_float(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """``value`` as a finite float > 0 (>= 0 with ``allow_zero``)."""
    return number(name, value, 0.0, lo_open=not allow_zero)


def integer(name: str, value: Any, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an ``int`` within ``[minimum, maximum]`` (``None`` = no end).

    Integral floats are refused on purpose (``2.0`` members is a bug upstream); numpy
    integers are accepted.
    """
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    ok = ok and (minimum is None or value >= minimum) and (maximum is None or value <= maximum)
    if not ok:
        if minimum is not None and maximum is not None:
            allowed = f"an integer in [{minimum}, {maximum}]"
        elif minimum is not None:
            allowed = f"an integer >= {minimum}"
        elif maximum is not None:
            allowed = f"an integer <= {maximum}"
        else:
            allowed = "an integer"
        raise InvalidValueError(f"{name} must be {allowed}, got {value!r}")
    return int(value)


def positive_int(name: str, value: Any, minimum: int = 1) -> int:
    """``value`` as an ``int`` >= ``minimum`` (default 1)."""
    return integer(name, value, minimum)


def choice(name: str, value: Any, allowed: Collection[Any]) -> Any:
    """``value`` if it is one of ``allowed``, else an error listing them."""
    try:
        ok = value in allowed
    except TypeError:  # unhashable value against a set
        ok = False
    if not ok:
        raise InvalidValueError(f"{name} must be one of {list(allowed)}, got {value!r}")
    return value


def value_range(name: str, value: Any, *, positive: bool = True) -> tuple[float, float]:
    """``value`` as a pair ``(low, high)`` of finite floats with ``low < high`` (and 0 < low)."""
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InvalidValueError(f"{name} must be a pair (low, high), got {value!r}") from None
    ok = math.isfinite(lo) and math.isfinite(hi) and lo < hi and (lo > 0 or not positive)
    if not ok:
        cond = "0 < low < high" if positive else "low < high"
        raise InvalidValueError(f"{name} must satisfy {cond} (finite), got ({lo}, {hi})")
    return lo, hi


def finite_array(
    name: str, value: ArrayLike, shape: tuple[int | None, ...] | None = None
) -> NDArray[np.float64]:
    """``value`` as a finite float array; ``shape`` entries of ``None`` match any length."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        what = "a numeric array" if shape is None else f"a numeric array of shape {shape}"
        raise InvalidValueError(f"{name} must be {what}, got {value!r}") from None
    if shape is not None and (
        array.ndim != len(shape)
        or any(w is not None and g != w for g, w in zip(array.shape, shape, strict=True))
    ):
        raise InvalidValueError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InvalidValueError(f"{name} must be finite, got non-finite entries")
    return array


def check_options(
    kind: str, given: Mapping[str, Any] | Iterable[str], valid: Iterable[str]
) -> None:
    """Raise :class:`UnknownOptionError` for unknown keyword options, listing the valid ones."""
    valid = set(valid)
    unknown = sorted(set(given) - valid)
    if unknown:
        raise UnknownOptionError(
            f"unknown {kind} option(s) {unknown}; valid options are {sorted(valid)}"
        )


def arg_type(
    check: Callable[..., Any], *args: Any, parse: Callable[[str], Any] = float, **kwargs: Any
) -> Callable[[str], Any]:
    """An argparse ``type=`` running ``check(name, parse(text), *args, **kwargs)``.

    ``parse`` turns the command-line text into a number first (``float`` or ``int``); a
    failure of either step becomes ``argparse.ArgumentTypeError`` with the check's message,
    so the command line and the library reject a value in the same words.
    """

    def convert(text: str) -> Any:
        try:
            value = parse(text)
        except ValueError:
            kind = "an integer" if parse is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {kind}, got {text!r}") from None
        try:
            return check("value", value, *args, **kwargs)
        except InvalidValueError as exc:
            message = str(exc).replace("value must be", "expected")
            raise argparse.ArgumentTypeError(message) from None

    convert.__name__ = getattr(check, "__name__", "value")  # argparse names it in errors
    return convert
