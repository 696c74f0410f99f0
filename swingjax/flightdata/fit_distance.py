"""How far a candidate model's figures are from the flights', and which candidate is nearest.

Both fits on flights as flown score their candidates this way: `identify`'s MoCap fit (inertia x
motor lag) and `swing_fit`'s (hook x inertia). It lives below both so that `swing_fit` need not
import `identify`, which runs it (issue 26: no import circles).
"""

from __future__ import annotations

import math

import numpy as np

from swingjax.flightdata import FlightDataError

NO_DECAY_DISTANCE = 10.0     # a simulated swing that does not decay (tau inf) while the real one does


def figure_distance(real: float, sim: float, how: str, target: float) -> float:
    """Error of one simulated median against the real one in units of its target (1 = at the target)."""
    if not np.isfinite(sim) and not np.isnan(sim) and np.isfinite(real):
        return NO_DECAY_DISTANCE
    if not (np.isfinite(real) and np.isfinite(sim)) or (how == "ratio" and (real <= 0.0 or sim <= 0.0)):
        return float("inf")
    if how == "diff":
        return abs((sim - real + 180.0) % 360.0 - 180.0) / target
    return abs(math.log(sim / real)) / math.log(1.0 + target)


def pick_candidate(distances: np.ndarray) -> int:
    """The candidate with the smallest RMS distance over the figures (inf where any is not finite)."""
    rms = np.sqrt(np.mean(np.square(distances), axis=1))
    if not np.isfinite(rms).any():
        raise FlightDataError("mocap: every candidate diverged or lost a figure; nothing to pick")
    return int(np.argmin(np.where(np.isfinite(rms), rms, np.inf)))
