"""Algebraic P3P behind one entry point, :func:`solve_p3p`.

Gao & Chen runs compiled, from bearings to poses (:mod:`track.solvers.gao_chen_kernel`);
Grunert's solver is compiled on the same roots, refinement and back end
(:mod:`track.solvers.grunert`); the peers are called once per problem
(:mod:`track.solvers.peers`). All return camera-to-world poses padded to four per problem
(:class:`track.solvers.solutions.BatchSolutions`).
"""

from __future__ import annotations

import numpy as np

from ..conventions import cosines_from_bearings
from ..errors import TrackError
from .checks import check_problem
from .peers import solve_peer
from .problem import Problem, sides_of
from .solutions import _FIELDS

METHODS = ("gao-chen", "grunert", "opencv-p3p", "opencv-ap3p", "poselib")


def solve_p3p(bearings_cam, points_world, method: str = "gao-chen", *, refine: bool = True):
    """All distinct real P3P solutions with positive depths.

    Parameters
    ----------
    bearings_cam : (3, 3) or (N, 3, 3) unit bearings, rows towards P1, P2, P3, camera frame.
    points_world : (3, 3) or (N, 3, 3) control points, rows P1, P2, P3, world frame (a (3, 3)
        array is shared by all N problems).
    method : ``"gao-chen"`` (default; compiled, :mod:`track.solvers.gao_chen_kernel`),
        ``"grunert"``, ``"opencv-p3p"``, ``"opencv-ap3p"`` or ``"poselib"`` (the last three are
        the peers of :mod:`track.solvers.peers`).
    refine : Newton-polish the algebraic solutions on system (1) (algebraic methods only).

    Returns
    -------
    For (3, 3) input: ``list[Pose]`` (flag ``"double_root"`` on a repeated solution).
    For (N, 3, 3) input: :class:`BatchSolutions` with (N, 4, ...) arrays and a ``valid`` mask.
    """
    if method not in METHODS:
        raise TrackError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    B, P, batched = check_problem(bearings_cam, points_world)
    with np.errstate(all="ignore"):  # NaN marks a component that yields nothing
        out = _solve(method, B, P, refine)
    return out if batched else out.poses(0)


def _solve(method, B, P, refine):
    """Checked (N, 3, 3) bearings B and points P -> :class:`BatchSolutions`.

    Gao & Chen and Grunert run compiled; the rows the Gao & Chen kernel cannot solve (it flags
    them) take Grunert's solver.
    """
    # numba loads here, on the first compiled solve: importing track compiles nothing
    if method == "gao-chen":
        from . import gao_chen_kernel

        out, full = gao_chen_kernel.solve_batch(B, P, refine)
        rows = np.nonzero(full)[0]
        if len(rows):
            more = _solve("grunert", B[rows], P[rows], refine)
            for f in _FIELDS:
                getattr(out, f)[rows] = getattr(more, f)
        return out
    if method == "grunert":
        from . import grunert

        prob = Problem.from_cosines_and_sides(cosines_from_bearings(B), sides_of(P))
        return grunert.solve_batch(prob, B, P, refine)
    return solve_peer(method, B, P)


def warm_up() -> None:
    """Compile (or load from the disk cache) the Gao & Chen and Grunert kernels and the input
    checks: set-up calls this once, so that the first run does not pay the compilation."""
    P = np.array([[1.0, 0.0, 0.0], [-0.5, 0.8, 0.0], [-0.5, -0.8, 0.0]])
    v = P - np.array([0.3, -0.2, 2.0])
    B = v / np.linalg.norm(v, axis=1, keepdims=True)
    solve_p3p(B[None], P)
    solve_p3p(B[None], P, method="grunert")
    from . import grunert

    grunert.grunert_distances(Problem.from_cosines_and_sides(cosines_from_bearings(B[None]),
                                                             sides_of(P[None])))
