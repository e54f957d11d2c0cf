import math
from fractions import Fraction

import numba
import numpy as np
import pytest

from track import DangerCylinder
from track.testing import points_on_circle
from track.tracker import _kernels


def triangle_with_min_angle(rng, min_angle_deg=15.0):
    """Random non-degenerate triangle in a random plane, any scale and position."""
    while True:
        P = rng.normal(size=(3, 3)) * rng.uniform(0.2, 5.0) + rng.normal(size=3) * 3
        e = [P[(j + 1) % 3] - P[j] for j in range(3)]
        ang = [np.degrees(np.arccos(np.clip(-e[j - 1] @ e[j] / np.linalg.norm(e[j - 1])
                                            / np.linalg.norm(e[j]), -1, 1))) for j in range(3)]
        if min(ang) >= min_angle_deg:
            return P


@pytest.fixture
def paper_cylinder():
    return DangerCylinder(points_on_circle())


def camera_at(cyl, rho, phi, h):
    """Canonical point (rho cos phi, rho sin phi, h) in the cylinder's world frame."""
    return cyl.to_world(np.array([rho * np.cos(phi), rho * np.sin(phi), h]))


def _exact_fma(a, b, c):
    """a * b + c rounded once (Fraction arithmetic is exact, its float() correctly rounded)."""
    a, b, c = float(a), float(b), float(c)
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        return a * b + c
    r = Fraction(a) * Fraction(b) + Fraction(c)
    return float(r) if r else a * b + c   # an exact zero keeps IEEE's sign rules


@pytest.fixture(autouse=True)
def _fma_without_the_jit(monkeypatch):
    """With ``NUMBA_DISABLE_JIT=1`` (``./dev.sh mutate`` runs the compiled kernels as plain
    Python) the LLVM fma intrinsic cannot run: a correctly rounded fma stands in for it."""
    if numba.config.DISABLE_JIT:
        monkeypatch.setattr(_kernels, "_fma", _exact_fma)
