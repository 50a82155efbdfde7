"""argparse value types shared by the ``energetic-swarm`` subcommands."""

from __future__ import annotations

import argparse
from collections.abc import Callable


def int_at_least(minimum: int, message: str | None = None) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum``; ``message`` formats ``{val}`` otherwise."""

    def parse(text: str) -> int:
        try:
            val = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if val < minimum:
            msg = message or f"expected an integer >= {minimum}, got {{val}}"
            raise argparse.ArgumentTypeError(msg.format(val=val))
        return val

    return parse


def positive_float(text: str) -> float:
    """An argparse type: a number > 0."""
    try:
        val = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not val > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return val
