"""Operational envelope of the saturated allocation (paper II.C, eqs. 33-40, Fig. 1).

How small may the symmetric actuator bound U (``|u_k| <= U``, N) be before the
bounded allocation (33) turns infeasible in steady state, as a function of the
operating point (T, J)? At every point of a grid over 5 <= T <= 20, 5 <= J <= 20
the swarm regulates T and J (center held at the origin) from several seeded
initial conditions, and one experiment gives two measurements of the threshold:

experimental
    The smallest U for which the bounded-QP closed loop's steady window is
    feasible at U and at every larger U tried: searched from above, refined by
    bisection and verified above (:mod:`.search`), so monotone by construction.
exact
    The largest per-step LP value ``min_feasible_bound(B, nu)`` along the same
    bounded loop, the one at the experimental threshold.

The swarm runs as a mill, a ring rotating about its center (:mod:`.mill`): the
steady state with constant T and J in which no pair closes in. Four members share
the four-fold symmetry of the component-wise bound, so the bounded QP keeps the
ring intact. Fits: (37) ``u_sat_min ~ c0 + c1 T + c2 J`` on the named statistic over
the initial conditions, the conservative plane (38) above every point, and (40)
``c0 + c1 T + c2 J + c3 T' + c4 J''`` over sinusoidal references at several rates.

Modules: :mod:`.config` (settings), :mod:`.mill` (initial conditions, references),
:mod:`.runs` (closed loops, per-step LP), :mod:`.search` (threshold search),
:mod:`.experiment` (one point), :mod:`.fit`, :mod:`.study` (sweeps and files),
:mod:`.plots`, :mod:`.check` (design-point check). See ``docs/envelope.md``.

Units: T is kinetic energy per member (J with 1 kg members), J is
``1/2 sum alpha_i |x_i - xbar|^2`` (m^2 with alpha = 1), bounds are forces (N).
"""

from swarm_env.studies.envelope.check import (
    DEFAULT_BOUND,
    DEFAULT_FIT,
    DEFAULT_TRACKING_BOUND,
    DEFAULT_TRACKING_FIT,
    check_design_point,
    load_study,
)
from swarm_env.studies.envelope.config import (
    DEFAULT_DT,
    ENVELOPE_GAINS,
    ENVELOPE_MEMBERS,
    PAPER_COEFFICIENTS,
    STATISTICS,
    EnvelopeConfig,
    TrackingConfig,
    grid_points,
    tracking_cases,
)
from swarm_env.studies.envelope.experiment import (
    _regulation_job,
    _tracking_job,
    measure_initial_condition,
    point_statistic,
    regulation_point,
    tracking_point,
)
from swarm_env.studies.envelope.fit import conservative_bound, fit_linear, predict, residuals
from swarm_env.studies.envelope.mill import initial_condition, mill_state, ring_estimate
from swarm_env.studies.envelope.search import ThresholdSearch, Trial, threshold_of
from swarm_env.studies.envelope.study import run_envelope, run_tracking_envelope

__all__ = [
    "DEFAULT_BOUND",
    "DEFAULT_DT",
    "DEFAULT_FIT",
    "DEFAULT_TRACKING_BOUND",
    "DEFAULT_TRACKING_FIT",
    "ENVELOPE_GAINS",
    "ENVELOPE_MEMBERS",
    "PAPER_COEFFICIENTS",
    "STATISTICS",
    "EnvelopeConfig",
    "ThresholdSearch",
    "TrackingConfig",
    "Trial",
    "check_design_point",
    "conservative_bound",
    "fit_linear",
    "grid_points",
    "initial_condition",
    "load_study",
    "measure_initial_condition",
    "mill_state",
    "point_statistic",
    "predict",
    "regulation_point",
    "residuals",
    "ring_estimate",
    "run_envelope",
    "run_tracking_envelope",
    "threshold_of",
    "tracking_cases",
    "tracking_point",
]

# Sweep job functions, importable by name for process pools and Ray.
_JOBS = (_regulation_job, _tracking_job)
