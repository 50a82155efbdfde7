"""Monotone threshold search: from above, refined, verified.

Feasibility of the bounded closed loop need not be monotone in the bound U: with an
active bound the QP moves the members, and the loop at a larger U can meet a state
that a smaller U avoided. The experimental threshold is therefore *defined* on the
bounds actually tried: it is the smallest tried bound that is feasible together with
every larger tried bound. :class:`ThresholdSearch` chooses the trials:

1. *from above*: the bound at which the QP reproduces the unbounded loop (feasible
   by construction), then a descending ladder around a guess, until the first
   infeasible bound;
2. *refine*: bisection between the largest infeasible and the smallest feasible
   bound until they are ``rel_tol`` apart;
3. *verify*: bounds a little above the threshold (and any others asked for); an
   infeasible one above a feasible one is a violation of monotonicity, the
   threshold moves above it and is refined again.

The result records every trial, so the definition can be checked from it alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from swarm_env.validation import number, positive_float

__all__ = ["LADDER", "VERIFY_OFFSETS", "ThresholdSearch", "Trial", "threshold_of"]

#: Descending ladder of the search from above, as offsets from the guess.
LADDER: tuple[float, ...] = (0.16, 0.08, 0.04, 0.02, 0.01, 0.0, -0.01, -0.02, -0.04, -0.08)
#: Offsets above the threshold tried when verifying it.
VERIFY_OFFSETS: tuple[float, ...] = (0.0025, 0.0075, 0.015, 0.03, 0.06)


@dataclass(frozen=True)
class Trial:
    """One closed-loop trial: the bound (N), its outcome and why it was run."""

    bound: float
    feasible: bool
    phase: str
    info: dict[str, Any] = field(default_factory=dict, compare=False)


def threshold_of(trials: Iterable[Trial]) -> tuple[float, float]:
    """(threshold, lower) of a set of trials.

    ``threshold`` is the smallest feasible bound such that every tried bound at or
    above it is feasible; ``lower`` the largest infeasible bound (below it), or 0.
    ``threshold`` is ``inf`` when the largest bound tried is infeasible.
    """
    ordered = sorted(trials, key=lambda tr: -tr.bound)
    best = math.inf
    for tr in ordered:
        if not tr.feasible:
            return best, tr.bound
        best = tr.bound
    return best, 0.0


class ThresholdSearch:
    """Search of the smallest bound that is feasible together with every larger bound tried.

    Parameters
    ----------
    trial : callable ``U -> (feasible, info)``
        Runs the closed loop at bound U (N); ``info`` is a JSON-ready dict kept with
        the trial.
    rel_tol : float
        Refinement stops when lower and threshold are within ``rel_tol * threshold``.
    max_rounds : int
        Verification rounds; each violation found moves the threshold and starts a
        new round.
    """

    def __init__(
        self,
        trial: Callable[[float], tuple[bool, dict[str, Any]]],
        *,
        rel_tol: float = 0.005,
        max_rounds: int = 4,
    ) -> None:
        self._trial = trial
        self.rel_tol = number("rel_tol", rel_tol, 0.0, 0.5, lo_open=True, hi_open=True)
        self.max_rounds = int(max_rounds)
        self.trials: list[Trial] = []

    # ----------------------------------------------------------------- state
    @property
    def threshold(self) -> float:
        """Smallest tried bound feasible together with every larger tried bound (N)."""
        return threshold_of(self.trials)[0]

    @property
    def lower(self) -> float:
        """Largest infeasible bound below the threshold (N), 0 if none."""
        return threshold_of(self.trials)[1]

    @property
    def violations(self) -> list[tuple[float, float]]:
        """Pairs (feasible U, infeasible U') with U < U': monotonicity broken."""
        out = []
        for a in self.trials:
            if a.feasible:
                out += [
                    (a.bound, b.bound) for b in self.trials if not b.feasible and b.bound > a.bound
                ]
        return out

    @property
    def monotone(self) -> bool:
        """No infeasible bound above a feasible one among the trials."""
        return not self.violations

    def outcome(self, bound: float) -> bool | None:
        """Feasibility of a bound already tried (None otherwise)."""
        for tr in self.trials:
            if tr.bound == bound:
                return tr.feasible
        return None

    def run(self, bound: float, phase: str) -> bool:
        """Try ``bound`` (once: a repeated bound returns the stored outcome)."""
        bound = positive_float("bound (N)", bound)
        known = self.outcome(bound)
        if known is not None:
            return known
        feasible, info = self._trial(bound)
        self.trials.append(Trial(bound, bool(feasible), phase, dict(info)))
        return bool(feasible)

    def _near_tried(self, bound: float) -> bool:
        return any(abs(tr.bound - bound) <= 0.5 * self.rel_tol * bound for tr in self.trials)

    # ----------------------------------------------------------------- phases
    def from_above(self, start: float, guess: float, floor: float) -> None:
        """Try ``start`` (expected feasible), then a ladder around ``guess`` downwards.

        Stops at the first infeasible bound. ``floor`` is a bound known to be
        infeasible (or the lowest worth trying); it is tried last.
        """
        if not self.run(start, "start"):
            # Not expected; go up until feasible so that there is a threshold.
            up = start
            for _ in range(6):
                up *= 1.5
                if self.run(up, "start"):
                    break
            else:
                return
        for off in LADDER:
            bound = guess * (1.0 + off)
            if bound >= self.threshold or bound <= floor:
                continue
            if not self.run(bound, "descent"):
                return
        low = self.threshold
        while low * 0.84 > floor:
            low *= 0.84
            if not self.run(low, "descent"):
                return
        self.run(floor, "descent")

    def refine(self) -> None:
        """Bisect between :attr:`lower` and :attr:`threshold` down to ``rel_tol``."""
        for _ in range(60):
            hi, lo = threshold_of(self.trials)
            if not math.isfinite(hi) or hi - lo <= self.rel_tol * hi:
                return
            self.run(0.5 * (hi + lo), "refine")

    def verify(self, bounds: Iterable[float] = ()) -> bool:
        """Try bounds above the threshold; re-refine after each violation found.

        Parameters
        ----------
        bounds : iterable of float
            Extra bounds to try (e.g. multiples of a point's threshold); bounds
            ``threshold * (1 + VERIFY_OFFSETS)`` are always tried.

        Returns
        -------
        bool
            True when a round found no bound above the threshold infeasible.
        """
        extra = [float(b) for b in bounds]
        for _ in range(self.max_rounds):
            thr = self.threshold
            if not math.isfinite(thr):
                return False
            clean = True
            candidates = [thr * (1.0 + off) for off in VERIFY_OFFSETS] + extra
            for bound in sorted(candidates):
                if bound <= thr or self.outcome(bound) is not None:
                    continue
                if bound in extra or not self._near_tried(bound):
                    if not self.run(bound, "verify"):
                        clean = False
            if clean:
                return True
            self.refine()
        return False

    def result(self) -> dict[str, Any]:
        """Threshold, lower, monotonicity and every trial (JSON-ready)."""
        thr, low = threshold_of(self.trials)
        return {
            "threshold": thr,
            "lower": low,
            "bracket_rel": (thr - low) / thr if math.isfinite(thr) and thr > 0 else None,
            "monotone": self.monotone,
            "violations": len(self.violations),
            "trials": [
                {"bound": tr.bound, "feasible": tr.feasible, "phase": tr.phase, **tr.info}
                for tr in self.trials
            ],
        }
