"""Fixed-interval smoothing: the Rauch-Tung-Striebel recursion over a filter's moments.

For a linear-Gaussian model x_{t+1} = F x_t + w_t, the filter gives the filtered moments
(x_t|t, P_t|t) and the predicted ones (x_t+1|t, P_t+1|t) = (F x_t|t, F P_t|t F^T + Q). The
smoothed moments given every frame follow backwards from the last one (Rauch, Tung and Striebel,
AIAA J. 3(8), 1965):

    G_t = P_t|t F^T P_t+1|t^-1
    x_t|T = x_t|t + G_t (x_t+1|T - x_t+1|t)
    P_t|T = P_t|t + G_t (P_t+1|T - P_t+1|t) G_t^T

:class:`track.tracker.filter.FilterTracker` runs it along the line of its final best hypothesis,
where the filter linearised the cosines at each frame's estimate.
"""

from __future__ import annotations

import numpy as np


def rts_smooth(F, filtered_mean, filtered_cov, predicted_mean, predicted_cov):
    """Smoothed moments over T frames.

    Parameters
    ----------
    F : (n, n) transition matrix.
    filtered_mean, filtered_cov : (T, n), (T, n, n): x_t|t, P_t|t.
    predicted_mean, predicted_cov : (T, n), (T, n, n): x_t|t-1, P_t|t-1 (row 0 is not used).

    Returns
    -------
    (T, n) smoothed means and (T, n, n) smoothed covariances.
    """
    xf = np.asarray(filtered_mean, float)
    Pf = np.asarray(filtered_cov, float)
    xp = np.asarray(predicted_mean, float)
    Pp = np.asarray(predicted_cov, float)
    xs, Ps = xf.copy(), Pf.copy()
    for t in range(len(xf) - 2, -1, -1):
        G = np.linalg.solve(Pp[t + 1], F @ Pf[t]).T       # P_t|t F^T P_t+1|t^-1 (Pp symmetric)
        xs[t] = xf[t] + G @ (xs[t + 1] - xp[t + 1])
        Ps[t] = Pf[t] + G @ (Ps[t + 1] - Pp[t + 1]) @ G.T
        Ps[t] = 0.5 * (Ps[t] + Ps[t].T)
    return xs, Ps
