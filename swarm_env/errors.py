"""Exception classes of swarm_env: catch these, never match an error's message text.

Every class subclasses the built-in a caller would catch without knowing swarm_env
(``ValueError`` for a bad value, ``TypeError`` for a bad keyword), so ``except ValueError``
keeps working.

=============================  ================================================
:class:`SwarmEnvError`         base of every error raised on purpose here
:class:`InvalidValueError`     an argument's value is not allowed (``ValueError``)
:class:`UnknownOptionError`    an unknown keyword option (``TypeError``)
:class:`CoincidentMembersError` two members share a position (``ValueError``)
:class:`ConfigError`           a configuration file, key or value is not valid
:class:`StaleResultError`      a saved result was computed with other settings
:class:`SolverError`           a numerical solver failed where it should not (``RuntimeError``)
:class:`NotCopyableError`      an object that owns an engine cannot be copied (``TypeError``)
:class:`DisplayUnavailableError` a GUI was asked for without a display (``RuntimeError``)
:class:`EnvelopeWarning`         a warning: the design point is outside the envelope
=============================  ================================================
"""

from __future__ import annotations

__all__ = [
    "CoincidentMembersError",
    "ConfigError",
    "DisplayUnavailableError",
    "EnvelopeWarning",
    "InvalidValueError",
    "NotCopyableError",
    "SolverError",
    "StaleResultError",
    "SwarmEnvError",
    "UnknownOptionError",
]


class SwarmEnvError(Exception):
    """Base class of the errors swarm_env raises on purpose."""


class InvalidValueError(SwarmEnvError, ValueError):
    """An argument's value is not allowed; the message names it and what is allowed."""


class UnknownOptionError(SwarmEnvError, TypeError):
    """A keyword option is unknown; the message lists the valid ones."""


class CoincidentMembersError(InvalidValueError):
    """Two members share a position: the repulsion A / r^2 is undefined there."""


class ConfigError(InvalidValueError):
    """A configuration file, section, key or value is not valid."""


class StaleResultError(InvalidValueError):
    """A saved (resumable) result was computed with other settings than the ones asked for."""


class SolverError(SwarmEnvError, RuntimeError):
    """A numerical solver (LP, QP) failed on a problem it should always solve."""


class NotCopyableError(SwarmEnvError, TypeError):
    """An object that owns an external resource (a physics client) refuses to be copied;
    the message says why and what to do instead."""


class DisplayUnavailableError(SwarmEnvError, RuntimeError):
    """A GUI window (PyBullet's, ``render_mode="human"``) was asked for where no display
    can be reached; the message says how to provide one (e.g. ``xvfb-run -a``)."""


class EnvelopeWarning(UserWarning):
    """A design point lies outside the operational envelope: ``B u = nu`` cannot hold
    within the bound there, and the allocation will relax it."""
