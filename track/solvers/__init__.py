"""Algebraic P3P: the front :func:`solve_p3p` and the solvers, checks and numerics behind it.

- :mod:`.front`: :func:`solve_p3p` (methods ``gao-chen``, ``grunert`` and the peers);
- :mod:`.checks`, :mod:`._kernel_checks`: the input checks;
- :mod:`.tolerances`: every tolerance and step count, :data:`~.tolerances.TOLERANCES`;
- :mod:`.problem`: Gao & Chen's parameters and system (1);
- :mod:`.gao_chen_kernel`: Gao & Chen compiled with numba, from bearings to poses: the
  candidates of :mod:`.gao_chen` (with :mod:`._gao_chen_generated`), the quartics' roots of
  :mod:`._kernel_roots`, the back end of :mod:`._kernel_finish` with the double-double polish of
  :mod:`.precise`;
- :mod:`.grunert`: Grunert's solver, compiled on the same roots, refinement and back end;
- :mod:`.solutions`: bearing errors and :class:`BatchSolutions`;
- :mod:`.peers`: OpenCV's and PoseLib's solvers; :mod:`.classify`: Rieck's solution counts.
"""

from .front import METHODS, solve_p3p
from .solutions import BatchSolutions

__all__ = ["METHODS", "BatchSolutions", "solve_p3p"]
