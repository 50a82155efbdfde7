"""argparse value types shared by the ``energetic-swarm`` subcommands.

They are :func:`swarm_env.validation.arg_type` around the library's own checks, so the
command line refuses a value in the same words as the Python API.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from swarm_env.errors import MissingFileError
from swarm_env.validation import arg_type, integer
from swarm_env.validation import positive_float as _positive_float

__all__ = ["int_at_least", "non_negative_float", "positive_float"]


def int_at_least(minimum: int, message: str | None = None) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum``; ``message`` (formatting ``{val}``)
    replaces the standard wording for an integer below it."""
    check = arg_type(integer, minimum, parse=int)
    if message is None:
        return check

    def parse(text: str) -> int:
        try:
            return check(text)
        except argparse.ArgumentTypeError:
            val = int(text) if text.lstrip("+-").isdigit() else None
            if val is None:
                raise
            raise argparse.ArgumentTypeError(message.format(val=val)) from None

    return parse


#: An argparse type: a number > 0.
positive_float = arg_type(_positive_float)
#: An argparse type: a number >= 0.
non_negative_float = arg_type(_positive_float, allow_zero=True)


def benchmarks_module():
    """``benchmarks.run`` of the source checkout (the benchmarks are not installed): on the
    path already (``python -m benchmarks`` from a clone), or found in the current
    directory or beside the imported ``swarm_env`` package (an editable install).

    Raises
    ------
    FileNotFoundError
        Outside a checkout, saying what to run instead.
    """
    import importlib
    import sys
    from pathlib import Path

    try:
        return importlib.import_module("benchmarks.run")
    except ImportError:
        pass
    package_root = Path(__file__).resolve().parents[2]
    for root in (Path.cwd(), package_root):
        if (root / "benchmarks" / "run.py").is_file():
            sys.path.insert(0, str(root))
            try:
                return importlib.import_module("benchmarks.run")
            except ImportError:
                sys.path.remove(str(root))
    raise MissingFileError(
        "the benchmarks ship with the source checkout, not the installed package: run "
        "`python -m benchmarks ...` from the root of a clone of the repository"
    ) from None
