"""Data files shipped with swarm_env (robot URDFs) and their path resolution.

Assets are resolved through :mod:`importlib.resources`, so the same call works from a source
checkout and from an installed wheel (``assets/*.urdf`` is declared as package data).
"""

from __future__ import annotations

import atexit
import contextlib
from importlib import resources
from pathlib import Path

from swarm_env.errors import InvalidValueError, MissingFileError

__all__ = ["asset_path", "available_assets"]

# Resources inside a zip archive are extracted to a temporary file on first use; the stack
# keeps those files alive until the interpreter exits (a no-op for normal installs).
_EXTRACTED = contextlib.ExitStack()
atexit.register(_EXTRACTED.close)


def available_assets() -> list[str]:
    """Names of the data files in this package.

    Returns
    -------
    list of str
        Sorted file names (e.g. ``"diffdrive.urdf"``), Python modules excluded.
    """
    root = resources.files(__name__)
    return sorted(
        entry.name
        for entry in root.iterdir()
        if entry.is_file() and not entry.name.endswith((".py", ".pyc"))
    )


def asset_path(name: str) -> Path:
    """Filesystem path of a packaged asset.

    Parameters
    ----------
    name : str
        Plain file name of the asset, e.g. ``"diffdrive.urdf"`` (no directories).

    Returns
    -------
    pathlib.Path
        Absolute path to an existing file.

    Raises
    ------
    InvalidValueError
        If ``name`` is empty or contains a path separator (a ``ValueError``).
    MissingFileError
        If no asset of that name exists; the message lists the available assets.
    """
    if not isinstance(name, str) or not name or "/" in name or "\\" in name or name in {".", ".."}:
        raise InvalidValueError(
            f"asset name must be a plain file name such as 'diffdrive.urdf', got {name!r}"
        )
    resource = resources.files(__name__) / name
    if not resource.is_file():
        raise MissingFileError(
            f"no asset named {name!r} in swarm_env.assets; available: {available_assets()}"
        )
    if isinstance(resource, Path):
        return resource.resolve()
    return _EXTRACTED.enter_context(resources.as_file(resource))
