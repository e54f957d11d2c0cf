"""The tolerances and step counts of the algebraic solvers, in one place (:data:`TOLERANCES`).

Distances and sides are in the normalised units of :class:`track.solvers.problem.Problem` (the
longest side is 1); angles in radians. The compiled Gao & Chen
(:mod:`track.solvers.gao_chen_kernel`) takes the tuple as an argument, so another value needs no
recompilation; Grunert's numpy code and the input checks read the same fields.
"""

from __future__ import annotations

from typing import NamedTuple


class Tolerances(NamedTuple):
    """The solvers' thresholds (floats), step counts (ints) and backtracking step lengths."""

    # input checks (check_problem): shortest side / longest (coincident points), twice the
    # triangle's area / longest side^2 (collinear points), 1 - cosine (identical bearings)
    coincide: float = 1e-12
    collinear: float = 1e-9
    identical: float = 1e-15
    # quartic roots (roots.py, _kernel_roots.py): a Ferrari root whose residual exceeds this
    # fraction of the polynomial's size sends its quartic to the companion matrix
    ferrari_check: float = 1e-10
    # a quadratic factor whose discriminant is above -quad_tol * scale has a (double) real root
    quad_tol: float = 1e-9
    # an eigenvalue of the companion matrix with |imag| <= companion_real * |value| is real
    companion_real: float = 1e-7
    # stands in for a zero leading coefficient or modulus (a divisor)
    tiny: float = 1e-300
    # Gao & Chen (gao_chen.py, section 2): |I_i| below this runs the I_i = 0 component too
    degenerate: float = 1e-3
    # TS1 roots whose linear initial m(x^2) is below this fraction of its terms also get y, z
    # from system (1)'s quadratics
    ill_conditioned: float = 1e-3
    # a complex root pair with imag below this fraction of its real part counts as a cluster of
    # real roots that round-off split (near_real_small_i1 where |I1| < small_i1)
    near_real: float = 1e-2
    near_real_small_i1: float = 0.1
    small_i1: float = 1e-4
    # roots of f1 closer than this (relative) are a cluster (near-repeated roots)
    cluster: float = 1e-3
    # a special case's defining conditions (r p - q = 0, B = 0, ...) hold below this
    condition: float = 1e-7
    # a radicand this little below zero is round-off and counts as 0 (absolute in the square
    # roots of the components, relative to the discriminant's terms in their quadratics)
    negative_slack: float = 1e-12
    # Newton refinement (refine.py, _kernel_finish.py): stops below roundoff * (x^2 + y^2 + z^2)
    roundoff: float = 1e-15
    # Gao & Chen's candidates with sigma_min(J) / |(x, y, z)| at most this are polished in
    # double-double (_kernel_finish.py)
    near_singular: float = 1e-4
    # the polish stops on a correction below this fraction of the largest distance
    polish_tol: float = 1e-15
    # back ends (finish.py, _kernel_finish.py): candidates whose residual of system (1) lies in
    # (slow_lo, slow_hi) after the first steps get slow_steps more (linear convergence next to a
    # repeated root)
    slow_lo: float = 1e-14
    slow_hi: float = 1e-2
    # before refinement, rows with more than four candidates drop those whose residual is above
    # this fraction of x^2 + y^2 + z^2
    prefilter: float = 1e-2
    # candidates whose largest bearing error (radians) exceeds this are dropped
    accept: float = 1e-9
    # two solutions whose distances agree to this are one (a repeated root), flagged
    dedup: float = 1e-7
    # ... and two polished roots of the inputs as given are one within this fraction of their
    # distances
    precise_dedup: float = 1e-7
    # Newton steps: refinement, the further steps of slow candidates, the polish at most
    refine_steps: int = 3
    slow_steps: int = 40
    polish_steps: int = 40
    # step lengths each Newton step tries in turn (a full step can overshoot a repeated root)
    backtrack: tuple[float, float, float] = (1.0, 0.5, 0.25)


#: The values every solver uses.
TOLERANCES = Tolerances()
