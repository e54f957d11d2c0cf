"""Algebraic P3P: the front :func:`solve_p3p` and the solvers, checks and numerics behind it.

- :mod:`.front`: :func:`solve_p3p` (methods ``gao-chen``, ``grunert`` and the peers);
- :mod:`.checks`, :mod:`._kernel_checks`: the input checks;
- :mod:`.tolerances`: every tolerance and step count, :data:`~.tolerances.TOLERANCES`;
- :mod:`.problem`: Gao & Chen's parameters and system (1);
- :mod:`.roots`: quartic roots (Ferrari, companion matrix);
- :mod:`.gao_chen` (with :mod:`._gao_chen_generated`), :mod:`.grunert`: candidate distances;
- :mod:`.refine`, :mod:`.precise`: Newton refinement and the double-double polish;
- :mod:`.finish`, :mod:`.solutions`: the shared back end and :class:`BatchSolutions`;
- :mod:`.gao_chen_kernel` (with :mod:`._kernel_roots`, :mod:`._kernel_candidates`,
  :mod:`._kernel_finish`): Gao & Chen and the back end compiled with numba;
- :mod:`.peers`: OpenCV's and PoseLib's solvers; :mod:`.classify`: Rieck's solution counts.
"""

from .front import METHODS, solve_p3p
from .solutions import BatchSolutions

__all__ = ["METHODS", "BatchSolutions", "solve_p3p"]
