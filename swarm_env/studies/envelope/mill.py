"""The study's initial conditions (a perturbed mill), its references and the ring scale.

A *mill* is the swarm rotating as a ring about its fixed center: every member at the
same radius, moving tangentially at the same speed. It is the steady state in which
T and J are constant while no pair closes in, so the per-step minimum feasible bound
is set by the ring (its radius and speed) and not by close encounters, whose depth
changes from one trajectory to the next.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.distance import pdist

from swarm_env.core.params import SwarmParams
from swarm_env.core.references import Constant, Reference, Sinusoid
from swarm_env.errors import InvalidValueError
from swarm_env.studies.envelope.config import EnvelopeConfig, TrackingConfig

__all__ = [
    "initial_condition",
    "mill_state",
    "regulation_reference",
    "ring_estimate",
    "tracking_reference",
]


def mill_state(
    num_members: int,
    temperature: float,
    potential: float,
    rng: np.random.Generator,
    *,
    noise: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """A perturbed planar mill with temperature ``temperature`` and potential ``potential``.

    Members sit evenly on the circle of radius ``R = sqrt(2 J / M)`` (unit potential
    weights: then ``J = M R^2 / 2``) at a random orientation and move
    counter-clockwise at ``sqrt(2 T)`` (unit energy weights and masses: then
    ``T = |v|^2 / 2``). Each radius is scaled by ``1 + noise N(0, 1)``, each angle
    shifted by ``noise N(0, 1)`` rad, and each velocity perturbed by
    ``noise sqrt(2 T) N(0, I)``.

    Parameters
    ----------
    num_members : int
        M >= 2.
    temperature, potential : float
        T and J of the unperturbed mill (> 0).
    rng : numpy.random.Generator
        Source of the orientation and the perturbations.
    noise : float
        Relative perturbation (>= 0).

    Returns
    -------
    x, v : (M, 2) arrays
        Positions (m) and velocities (m/s); the center is near the origin.
    """
    radius = math.sqrt(2.0 * potential / num_members)
    speed = math.sqrt(2.0 * temperature)
    ang = 2.0 * math.pi * np.arange(num_members) / num_members + rng.uniform(0.0, 2.0 * math.pi)
    ang = ang + noise * rng.normal(size=num_members)
    r = radius * (1.0 + noise * rng.normal(size=num_members))
    x = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    v = speed * np.column_stack([-np.sin(ang), np.cos(ang)])
    v = v + noise * speed * rng.normal(size=(num_members, 2))
    return x, v


def initial_condition(config: EnvelopeConfig, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The study's initial condition number ``seed`` (the same at every grid point)."""
    if config.params.dim != 2:
        dim = config.params.dim
        raise InvalidValueError(f"the mill is planar: params.dim must be 2, got {dim}")
    return mill_state(
        config.num_members,
        config.ic_temperature,
        config.ic_potential,
        np.random.default_rng(seed),
        noise=config.ic_noise,
    )


def regulation_reference(t_des: float, j_des: float, dim: int = 2) -> Reference:
    """Center held at the origin, constant T_des and J_des."""
    return Reference.regulation(t_des, j_des, dim)


def tracking_reference(
    t0: float, j0: float, rate_t: float, rate_j: float, config: TrackingConfig
) -> Reference:
    """Center at the origin, ``T0 + a_T sin(rate_t t)`` and ``J0 + a_J sin(rate_j t + phase)``."""
    return Reference(
        Constant((0.0,) * config.params.dim),
        Sinusoid(t0, config.amplitude_t, rate_t),
        Sinusoid(j0, config.amplitude_j, rate_j, config.phase_j),
    )


def ring_estimate(t_des: float, j_des: float, params: SwarmParams) -> float:
    """Force per member that holds an ideal mill at (T, J): the radial demand.

    Holding J'' = 0 needs ``nu_J = -xi``; on a mill ``xi`` is the kinetic term
    ``sum |v_i - vbar|^2 = 2 M T`` plus the pair term ``g sum_pairs (A - B r_ij)``.
    The potential row of B is ``g (x_i - xbar)``, so radial forces deliver it with
    ``|u_i| = |nu_J| / (g sqrt(2 M J))`` at the ring radius ``sqrt(2 J / M)``.
    The per-step bound lies between this magnitude divided by sqrt(2) (forces along
    the diagonals of the box) and the magnitude itself, depending on the ring's
    orientation (docs/envelope.md).

    Parameters
    ----------
    t_des, j_des : float
        Operating point.
    params : SwarmParams
        Uniform mass and gain are assumed, weights of 1.

    Returns
    -------
    float
        Force magnitude per member, N.
    """
    m = params.num_members
    g = float(np.mean(params.input_gain / params.mass))
    radius = math.sqrt(2.0 * j_des / m)
    ang = 2.0 * math.pi * np.arange(m) / m
    ring = radius * np.column_stack([np.cos(ang), np.sin(ang)])
    pair = pdist(ring)
    demand = 2.0 * m * t_des + g * float(np.sum(params.repulsion - params.attraction * pair))
    return demand / (g * math.sqrt(2.0 * m * j_des))
