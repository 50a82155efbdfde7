"""Exception classes of swarm_env: catch these, never match an error's message text.

Every class subclasses the built-in a caller would catch without knowing swarm_env
(``ValueError`` for a bad value, ``TypeError`` for a bad keyword), so ``except ValueError``
keeps working.

==================================  ================================================================
:class:`SwarmEnvError`              base of every error raised on purpose here
:class:`InvalidValueError`          an argument's value is not allowed (``ValueError``)
:class:`InvalidTypeError`           an argument's type is not allowed (``TypeError``)
:class:`UnknownOptionError`         an unknown keyword option (``TypeError``)
:class:`CoincidentMembersError`     two members share a position (``ValueError``)
:class:`ConfigError`                a configuration or model file, key or value is not valid
:class:`StaleResultError`           a saved result was computed with other settings
:class:`MissingFileError`           a file the call needs is missing (``FileNotFoundError``)
:class:`SolverError`                a numerical solver failed where it should not (``RuntimeError``)
:class:`SimulationError`            a run, the engine or a study failed (``RuntimeError``)
:class:`CallOrderError`             a call out of order, e.g. before ``reset()`` (``RuntimeError``)
:class:`UnsupportedAttributeError`  an attribute refused on purpose (``AttributeError``)
:class:`NotCopyableError`           an object that owns an engine cannot be copied (``TypeError``)
:class:`DisplayUnavailableError`    a GUI was asked for without a display (``RuntimeError``)
:class:`EnvelopeWarning`            a warning: the design point is outside the envelope
==================================  ================================================================

Built-in classes are raised directly only where Python's protocols ask for them:
``NotImplementedError`` in abstract methods and ``AttributeError`` in a module's
``__getattr__``. A test of the package layout enforces this.
"""

from __future__ import annotations

__all__ = [
    "CallOrderError",
    "CoincidentMembersError",
    "ConfigError",
    "DisplayUnavailableError",
    "EnvelopeWarning",
    "InvalidTypeError",
    "InvalidValueError",
    "MissingFileError",
    "NotCopyableError",
    "SimulationError",
    "SolverError",
    "StaleResultError",
    "SwarmEnvError",
    "UnknownOptionError",
    "UnsupportedAttributeError",
]


class SwarmEnvError(Exception):
    """Base class of the errors swarm_env raises on purpose."""


class InvalidValueError(SwarmEnvError, ValueError):
    """An argument's value is not allowed; the message names it and what is allowed."""


class InvalidTypeError(SwarmEnvError, TypeError):
    """An argument's type is not allowed; the message names it and the type expected."""


class UnknownOptionError(SwarmEnvError, TypeError):
    """A keyword option is unknown; the message lists the valid ones."""


class CoincidentMembersError(InvalidValueError):
    """Two members share a position: the repulsion A / r^2 is undefined there."""


class ConfigError(InvalidValueError):
    """A configuration or model file (YAML, URDF), section, key or value is not valid."""


class MissingFileError(SwarmEnvError, FileNotFoundError):
    """A file the call needs (a model, a fit, a URDF, an output folder) does not exist;
    the message names the path and how to make it."""


class StaleResultError(InvalidValueError):
    """A saved (resumable) result was computed with other settings than the ones asked for."""


class SolverError(SwarmEnvError, RuntimeError):
    """A numerical solver (LP, QP) failed on a problem it should always solve."""


class SimulationError(SwarmEnvError, RuntimeError):
    """A simulation, the physics engine or a study failed to run to its end (it diverged,
    the engine refused), or runs that must agree did not."""


class CallOrderError(SwarmEnvError, RuntimeError):
    """A method was called in a state that does not allow it (before ``reset()``, after
    ``close()``, after the episode ended); the message says what to call first."""


class UnsupportedAttributeError(SwarmEnvError, AttributeError):
    """An attribute or method an interface names is refused on purpose by this
    implementation (e.g. per-sub-env attributes of a batched vector env)."""


class NotCopyableError(SwarmEnvError, TypeError):
    """An object that owns an external resource (a physics client) refuses to be copied;
    the message says why and what to do instead."""


class DisplayUnavailableError(SwarmEnvError, RuntimeError):
    """A GUI window (PyBullet's, ``render_mode="human"``) was asked for where no display
    can be reached; the message says how to provide one (e.g. ``xvfb-run -a``)."""


class EnvelopeWarning(UserWarning):
    """A design point lies outside the operational envelope: ``B u = nu`` cannot hold
    within the bound there, and the allocation will relax it."""
