"""Initial member states: Poisson-disc positions in a ball, Gaussian velocities, and a
start inside the barrier's safe set, for any member count.

Positions are drawn by dart throwing (random sequential adsorption): a uniform point in
the ball is kept when it is at least ``min_distance`` from every point kept so far.
This succeeds quickly while the members fill a small fraction of the ball; callers grow
the ball with ``M`` (:mod:`swarm_env.scenarios.scaling`) so that fraction stays put. A
ball too small for ``M`` members is refused up front with the radius that would do
(:data:`MAX_FILL`), and a draw that runs out of tries says so, never loops forever.
"""

from __future__ import annotations

import numpy as np

from swarm_env.core.safety import barrier_margin
from swarm_env.errors import InvalidValueError
from swarm_env.validation import positive_float

__all__ = ["MAX_FILL", "initial_state", "place_positions", "required_radius"]

#: Largest fraction of the ball that the members' discs of diameter ``min_distance`` may
#: fill. Random sequential adsorption jams at about 0.55 in 2-D and 0.38 in 3-D; 0.35
#: keeps the number of tries per member small.
MAX_FILL = 0.35


def _fill(num_members: int, dim: int, radius: float, min_distance: float) -> float:
    """Fraction of the ball of ``radius`` covered by ``M`` balls of diameter ``min_distance``."""
    return num_members * (0.5 * min_distance / radius) ** dim


def required_radius(num_members: int, dim: int, min_distance: float) -> float:
    """Smallest ball radius (m) that :func:`place_positions` accepts for ``M`` members."""
    return 0.5 * min_distance * (num_members / MAX_FILL) ** (1.0 / dim)


def place_positions(
    num_members: int, dim: int, rng: np.random.Generator, radius: float, min_distance: float
) -> np.ndarray:
    """``M`` points uniform in the ball of ``radius`` around 0, pairwise ``>= min_distance``.

    Raises
    ------
    InvalidValueError
        If the ball is too small (the members would fill more than :data:`MAX_FILL` of
        it), naming the radius that is large enough, or if the tries run out.
    """
    if min_distance > 0 and _fill(num_members, dim, radius, min_distance) > MAX_FILL * (1 + 1e-9):
        need = required_radius(num_members, dim, min_distance)
        raise InvalidValueError(
            f"cannot place {num_members} members {min_distance:g} m apart in a ball of "
            f"radius {radius:g} m (they would fill more than {MAX_FILL:.0%} of it); use a "
            f"radius of at least {need:.3g} m or fewer members"
        )
    pts = np.empty((num_members, dim))
    count = 0
    d2 = min_distance * min_distance
    for _ in range(10000 * num_members):
        p = rng.normal(size=dim)
        p *= radius * rng.uniform() ** (1.0 / dim) / max(np.linalg.norm(p), 1e-12)
        if count:
            diff = pts[:count] - p
            if np.einsum("ij,ij->i", diff, diff).min() < d2:
                continue
        pts[count] = p
        count += 1
        if count == num_members:
            return pts
    raise InvalidValueError(
        f"placed only {count} of {num_members} members {min_distance:g} m apart in a ball "
        f"of radius {radius:g} m after {10000 * num_members} tries; use a larger radius"
    )


def initial_state(
    num_members: int,
    dim: int,
    rng: np.random.Generator,
    *,
    radius: float = 3.0,
    speed: float = 1.0,
    min_distance: float = 0.5,
    center: np.ndarray | None = None,
    velocity: np.ndarray | None = None,
    barrier: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Random initial positions in a ball and Gaussian velocities.

    Positions: :func:`place_positions` in the ball of ``radius`` around ``center``;
    velocities ``velocity + speed * N(0, I)``, so T > 0 and B has full rank.

    ``barrier = (D, alpha)`` makes the start lie in the safe set of the pairwise barrier
    ``b = |dx|^2 - D^2`` (:mod:`swarm_env.core.safety`): every pair has ``b' + alpha b >=
    0``, i.e. a pair ``r`` apart closes at no more than ``alpha (r^2 - D^2) / (2 r)`` m/s;
    outside that set a pair may already close faster than any admissible braking stops.
    The whole state is redrawn while that is cheap (up to ``max(3, 6000 // M)`` draws;
    a draw that passes at once is the draw without ``barrier``); then the members of the
    pairs still outside keep their positions and their velocities' spread about the
    mean is halved until every pair is inside (with no spread a pair ``r >= min_distance
    > D`` apart is inside, so this ends).

    Returns
    -------
    x, v : (M, n) arrays

    Raises
    ------
    InvalidValueError
        If the members cannot be placed, or ``barrier`` asks for ``D >= min_distance``.
    """
    if barrier is None:
        center = np.zeros(dim) if center is None else np.asarray(center, dtype=float)
        velocity = np.zeros(dim) if velocity is None else np.asarray(velocity, dtype=float)
        x = place_positions(num_members, dim, rng, radius, min_distance) + center
        v = velocity + speed * rng.normal(size=(num_members, dim))
        return x, v
    distance = positive_float("barrier D", barrier[0])
    rate = positive_float("barrier alpha", barrier[1])
    if distance >= min_distance:
        raise InvalidValueError(
            f"barrier distance D={distance:g} m must be below min_distance={min_distance:g} m "
            "(members placed closer than D start outside the safe set)"
        )
    kwargs = dict(radius=radius, speed=speed, min_distance=min_distance, center=center)
    for _ in range(max(3, 6000 // num_members)):
        x, v = initial_state(num_members, dim, rng, velocity=velocity, **kwargs)
        psi, i, j = barrier_margin(x, v, distance, rate)
        if np.all(psi >= 0.0):
            return x, v
    mean = v.mean(axis=0)
    while True:
        psi, i, j = barrier_margin(x, v, distance, rate)
        bad = psi < 0.0
        if not bad.any():
            return x, v
        members = np.union1d(i[bad], j[bad])
        v[members] = mean + 0.5 * (v[members] - mean)
