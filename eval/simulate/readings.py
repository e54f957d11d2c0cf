"""The open choices of the paper's text as switches (Rieck, section 5.4 and Appendices A, C):
:class:`Reading`, :data:`SWITCHES`, and Appendix C's lock point under each reading. Points in
the canonical frame of the constants k (radius 1, units of R); cosines (N, 3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from track.cosines import cosines as model_cosines
from track.cosines import distances
from track.tracker.lock import lock_onto_cylinder, refine_on_cylinder
from track.tracker.paper import COSTOL

from ..errors import EvalError
from .config import (BAND, COSTOL_LOOSE, PAPER_GRUNERT_ERROR, PAPER_GRUNERT_LOCK_ERROR,
                     PAPER_LOOSE_ERROR_FAR, PAPER_LOOSE_ERROR_NEAR, PAPER_LOOSE_LOCK_FAR_PCT,
                     PAPER_LOOSE_LOCK_NEAR_PCT)

#: The lock point's Z' (Appendix C; the printed formula lost its signs). Each squared law of
#: cosines of system (1) is a quadratic alpha_j Z^2 + beta_j Z + gamma_j = 0 in Z = z^2 once
#: (x', y') is known; "laws j-k" eliminates Z^2 between two of them, "printed" sums the three
#: such eliminations (the printed formula's terms, signs restored), "least-squares" eliminates
#: Z^2 with least-squares weights (track.tracker.lock's, the baseline) and "previous" keeps
#: the previous estimate's Z.
Z_VARIANTS = ("least-squares", "printed", "laws 1-2", "laws 2-3", "laws 3-1", "previous")
#: The frame of Appendix C's closed form: DangerCylinder's (t = (-0.83, -0.22, 1.06)) or the
#: paper's t = (4.3, -4.0, -0.3). A cyclic relabelling of the points gives the same point for
#: the symmetric Z' variants and swaps the "laws j-k" ones (tests/eval/test_simulate_readings).
FRAMES = ("canonical", "paper")
#: Gauss-Newton steps along the cylinder after the closed form (refine_on_cylinder of
#: track.tracker.lock).
REFINES = (0, 1)
#: What COSTOL bounds, for measured cosines c^_j, the lock point's c'_j and their angles:
#: sum_j (c'_j - c^_j)^2 (Appendix A as printed), sum_j |c'_j - c^_j|, max_j |c'_j - c^_j|,
#: sum_j (arccos c'_j - arccos c^_j)^2 (radians^2).
BOUNDS = ("squares", "sum", "max", "angles")
#: The camera "within a distance 0.1 of the previously estimated position": uniform in the
#: ball, on its sphere, per coordinate (a cube), or pairs uniform jointly (both drawn in the
#: band, kept when within the move: previous estimates with more room around them weigh more).
MOVES = ("ball", "sphere", "cube", "pairs")
#: Heights "between 1 and 4" for both positions, or for the previous estimate only.
HEIGHT_LIMITS = ("both", "previous")
#: The previous estimate's band (the camera's stays BAND): 0.04 as printed, or wider.
PREVIOUS_BANDS = (BAND, 0.1)
#: Lock rates over the trials that may lock (previous estimate within CLOSE; Figure 5's text)
#: or over every trial in the camera's bin.
RATES_OVER = ("may lock", "all")
#: Errors averaged over the locked trials, or over every trial counted in the rate (an unlocked
#: one keeps basic-iteration's estimate, as in the tracker).
ERRORS_OVER = ("locked", "all")
#: The average: the mean or the root mean square of the distances (in R).
STATISTICS = ("mean", "rms")
#: Grunert with locking: the nearness test (|d| <= CLOSE) on the previous estimate or on
#: Grunert's new solution; the error over all trials of the comparison or the locked ones only;
#: the COSTOL of its lock decision.
GRUNERT_NEAR = ("previous", "new")
GRUNERT_ERRORS_OVER = ("all", "locked")
GRUNERT_COSTOLS = (COSTOL, COSTOL_LOOSE)
#: The switches in the order of the table, each with its levels (the first: the baseline's).
SWITCHES = {"z": Z_VARIANTS, "frame": FRAMES, "refine": REFINES, "bounds": BOUNDS,
            "move": MOVES, "heights": HEIGHT_LIMITS, "previous_band": PREVIOUS_BANDS,
            "rates_over": RATES_OVER, "errors_over": ERRORS_OVER, "statistic": STATISTICS,
            "grunert_near": GRUNERT_NEAR, "grunert_errors_over": GRUNERT_ERRORS_OVER,
            "grunert_costol": GRUNERT_COSTOLS}
#: The six numbers of section 5.4, in the order of the readings table's columns.
PAPER_NUMBERS = (PAPER_LOOSE_LOCK_NEAR_PCT, PAPER_LOOSE_ERROR_NEAR, PAPER_LOOSE_LOCK_FAR_PCT,
                 PAPER_LOOSE_ERROR_FAR, PAPER_GRUNERT_ERROR, PAPER_GRUNERT_LOCK_ERROR)
NUMBER_NAMES = ("lock % near", "error near", "lock % far", "error far", "Grunert",
                "Grunert+lock")
#: A cell reproduces the paper's number when within this fraction of it.
MATCH = 0.15


@dataclass(frozen=True)
class Reading:
    """One reading of the paper's open choices: a level of each of :data:`SWITCHES`.

    The defaults are the reading that reproduces all six of section 5.4's numbers within 15 %
    (found by :func:`simulate_readings` over every combination; see :data:`BASELINE` for the
    choices made before it): Z' from the first two laws of cosines, one refinement step,
    COSTOL bounding max_j |c'_j - c^_j|, Grunert-with-locking's error over its locked trials.
    """

    z: str = "laws 1-2"
    frame: str = FRAMES[0]
    refine: int = 1
    bounds: str = "max"
    move: str = MOVES[0]
    heights: str = HEIGHT_LIMITS[0]
    previous_band: float = PREVIOUS_BANDS[0]
    rates_over: str = RATES_OVER[0]
    errors_over: str = ERRORS_OVER[0]
    statistic: str = STATISTICS[0]
    grunert_near: str = GRUNERT_NEAR[0]
    grunert_errors_over: str = "locked"
    grunert_costol: float = GRUNERT_COSTOLS[0]

    def __post_init__(self):
        for name, levels in SWITCHES.items():
            if getattr(self, name) not in levels:
                raise EvalError(f"reading switch {name} must be one of "
                                f"{', '.join(map(str, levels))}; got {getattr(self, name)!r}")

    def label(self) -> str:
        """The switches that differ from :data:`BASELINE`, as ``name=level`` (``baseline`` if
        none)."""
        diff = [f"{n}={getattr(self, n)}" for n in SWITCHES
                if getattr(self, n) != getattr(BASELINE, n)]
        return ", ".join(diff) or "baseline"

    def changes(self) -> int:
        """How many switches differ from :data:`BASELINE`."""
        return sum(getattr(self, n) != getattr(BASELINE, n) for n in SWITCHES)


#: The choices made before the readings were swept (the first level of every switch): the
#: lock of track.tracker.lock without refinement, the printed sum of squares, the whole
#: comparison averaged.
BASELINE = Reading(**{name: levels[0] for name, levels in SWITCHES.items()})


def parse_reading(text: str) -> Reading:
    """A :class:`Reading` from ``"switch=level,switch=level"`` (switches not named keep the
    default's levels), e.g. ``"z=least-squares,refine=0"``; an empty text is the default."""
    changes = {}
    for part in filter(None, (p.strip() for p in str(text).split(","))):
        name, eq, level = (x.strip() for x in part.partition("="))
        if not eq or name not in SWITCHES:
            raise EvalError(f"a reading is switch=level pairs separated by commas, the switches "
                            f"being {', '.join(SWITCHES)}; got {part!r}")
        found = [v for v in SWITCHES[name] if str(v) == level
                 or (not isinstance(v, str) and _same_number(level, v))]
        if not found:
            raise EvalError(f"reading switch {name} must be one of "
                            f"{', '.join(map(str, SWITCHES[name]))}; got {level!r}")
        changes[name] = found[0]
    return Reading(**changes)


def _same_number(text, value) -> bool:
    try:
        return float(text) == float(value)
    except ValueError:
        return False


def law_coefficients(E, D, C):
    """System (1)'s laws of cosines, squared, as quadratics in Z = z^2 for a point above (x, y):
    alpha_j Z^2 + beta_j Z + gamma_j = 0, from E_j = (x - x_j)^2 + (y - y_j)^2, D_j = d_j^2 and
    C_j = c_j^2 (three sequences of arrays). Returns (alpha, beta, gamma), each a list of three."""
    alpha, beta, gamma = [], [], []
    for j, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):
        s = E[a] + E[b]
        # (r_a^2 + r_b^2 - D_j)^2 = 4 C_j r_a^2 r_b^2 with r^2 = E + Z.
        alpha.append(4.0 - 4.0 * C[j])
        beta.append(4.0 * (s - D[j]) - 4.0 * C[j] * s)
        gamma.append((s - D[j]) ** 2 - 4.0 * C[j] * E[a] * E[b])
    return alpha, beta, gamma


def lock_height(E, D, C, variant="least-squares", Z_previous=None):
    """The lock point's Z' = z'^2 by one of :data:`Z_VARIANTS` (arguments of
    :func:`law_coefficients`; ``Z_previous``, the previous estimate's z^2, for "previous")."""
    if variant == "previous":
        if Z_previous is None:
            raise EvalError("the 'previous' Z' needs the previous estimate's Z")
        return np.asarray(Z_previous, dtype=float)
    al, be, ga = law_coefficients(E, D, C)
    if variant == "least-squares":
        ab = sum(a * b for a, b in zip(al, be))
        aa = sum(a * a for a in al)
        lam = [ab * a - aa * b for a, b in zip(al, be)]
        num, den = -sum(m * g for m, g in zip(lam, ga)), sum(m * b for m, b in zip(lam, be))
    else:
        pairs = {"printed": ((0, 1), (1, 2), (2, 0)), "laws 1-2": ((0, 1),),
                 "laws 2-3": ((1, 2),), "laws 3-1": ((2, 0),)}.get(variant)
        if pairs is None:
            raise EvalError(f"Z' variant must be one of {', '.join(Z_VARIANTS)}; got {variant!r}")
        # alpha_k q_j - alpha_j q_k has no Z^2 term.
        num = -sum(al[k] * ga[j] - al[j] * ga[k] for j, k in pairs)
        den = sum(al[k] * be[j] - al[j] * be[k] for j, k in pairs)
    with np.errstate(invalid="ignore", divide="ignore"):
        return num / den


def reading_lock_points(cosines, side, k, z="least-squares", refine=0, Z_previous=None):
    """Appendix C's lock point with the reading's Z' and refinement: (points (N, 3), their
    cosines c' (N, 3)), in the frame of the constants k (radius 1)."""
    cos = np.asarray(cosines, dtype=float)
    c1, c2, c3 = cos[:, 0], cos[:, 1], cos[:, 2]
    (x, y, _), _, _, Z = lock_onto_cylinder(c1, c2, c3, k, side, 0)
    if z != "least-squares":
        E = [(x - k.x1) ** 2 + (y - k.y1) ** 2, (x - k.x2) ** 2 + (y - k.y2) ** 2,
             (x - k.x3) ** 2 + (y - k.y3) ** 2]
        Z = lock_height(E, (k.D1, k.D2, k.D3), (c1 * c1, c2 * c2, c3 * c3), z, Z_previous)
    zz = side * np.sqrt(np.nan_to_num(np.maximum(Z, 0.0), nan=0.0, posinf=0.0))
    for _ in range(refine):
        x, y, zz = refine_on_cylinder(x, y, zz, c1, c2, c3, k)
    lc = model_cosines(*distances(x, y, zz, k), k)
    return np.stack([x, y, zz], axis=1), np.stack(lc, axis=1)


def cosine_mismatch(measured, lock, bounds="squares"):
    """What COSTOL bounds (:data:`BOUNDS`) between measured cosines and the lock point's, (N,)."""
    m, c = np.asarray(measured, dtype=float), np.asarray(lock, dtype=float)
    if bounds == "squares":
        return np.sum((c - m) ** 2, axis=1)
    if bounds == "sum":
        return np.sum(np.abs(c - m), axis=1)
    if bounds == "max":
        return np.max(np.abs(c - m), axis=1)
    if bounds == "angles":
        return np.sum((np.arccos(np.clip(c, -1.0, 1.0))
                       - np.arccos(np.clip(m, -1.0, 1.0))) ** 2, axis=1)
    raise EvalError(f"bounds must be one of {', '.join(BOUNDS)}; got {bounds!r}")

