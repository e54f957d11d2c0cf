"""The numbers of :mod:`eval.bench.motions`' table: position errors in R, their quantiles,
the shares of frames and runs off by more than a threshold, and the covariance's coverage."""

from __future__ import annotations

import numpy as np

from eval.metrics import CHI2_3DOF_95

#: Error thresholds (units of R) of the frame and run shares.
FRAME_OFF_R = 0.1
RUN_LOST_R = 0.5


def position_errors(C_est_world, C_true_world, radius: float) -> np.ndarray:
    """Euclidean errors ||C_est - C_true|| / R, (...,); non-finite estimates give inf."""
    e = np.linalg.norm(np.asarray(C_est_world, float) - np.asarray(C_true_world, float),
                       axis=-1) / radius
    return np.where(np.isfinite(e), e, np.inf)


def mahalanobis_sq(e_world, covariance_world) -> np.ndarray:
    """e^T Sigma^-1 e (...,) for errors (..., 3) and covariances (..., 3, 3), world units
    (:func:`eval.metrics.mahalanobis_sq` frame by frame).

    A non-finite covariance or error gives inf, as does an error outside a singular
    covariance's range.
    """
    from eval.metrics import mahalanobis_sq as one_frame

    e = np.asarray(e_world, dtype=float)
    S = np.asarray(covariance_world, dtype=float)
    flat_e, flat_S = e.reshape(-1, 3), S.reshape(-1, 3, 3)
    out = np.full(len(flat_e), np.inf)
    for i in np.nonzero(np.isfinite(flat_e).all(axis=1))[0]:
        d2 = one_frame(flat_e[i], flat_S[i])
        if np.isfinite(d2):
            out[i] = d2
    return out.reshape(e.shape[:-1])


def coverage(mahalanobis_sq_values, threshold: float = CHI2_3DOF_95) -> float | None:
    """Share of frames with e^T Sigma^-1 e <= threshold; None when no frame has a covariance.

    ``mahalanobis_sq_values`` is an array with NaN for frames without a covariance; those
    frames count as not covered unless every frame lacks one (then None).
    """
    d2 = np.asarray(mahalanobis_sq_values, dtype=float)
    if d2.size == 0 or np.isnan(d2).all():
        return None
    return float(np.mean(np.nan_to_num(d2, nan=np.inf) <= threshold))


def share_frames_over(errors_R, threshold_R: float = FRAME_OFF_R) -> float:
    """Share of all frames (of all runs) whose error exceeds ``threshold_R``."""
    return float(np.mean(np.asarray(errors_R, dtype=float) > threshold_R))


def share_runs_over(errors_R, threshold_R: float = RUN_LOST_R) -> float:
    """Share of runs (rows of a (runs, frames) array) with some frame over ``threshold_R``."""
    e = np.asarray(errors_R, dtype=float)
    return float(np.mean(np.any(e > threshold_R, axis=-1)))


def error_quantile(errors_R, q: float) -> float:
    """Quantile ``q`` of the errors (inf counted as larger than any finite error)."""
    e = np.asarray(errors_R, dtype=float).ravel()
    big = np.finfo(float).max
    val = float(np.quantile(np.where(np.isfinite(e), e, big), q))
    return np.inf if val >= big / 2 else val


def summarize(errors_R, mahalanobis_sq_values=None) -> dict:
    """The table's numbers for one cell: errors_R (runs, frames), Mahalanobis (runs, frames)."""
    d2 = None if mahalanobis_sq_values is None else coverage(mahalanobis_sq_values)
    return {
        "median_R": error_quantile(errors_R, 0.5),
        "p95_R": error_quantile(errors_R, 0.95),
        "frames_over_0.1R": share_frames_over(errors_R),
        "runs_over_0.5R": share_runs_over(errors_R),
        "coverage95": d2,
    }
