"""Binning and averages over trials: means in bins of a distance to the danger cylinder (in R),
rates in %, over boolean masks (N,). Empty selections give NaN."""

from __future__ import annotations

import math

import numpy as np

from .config import BAND


def _bin_index(x, edges):
    """Bin of each x (-1 outside [edges[0], edges[-1]]; the last edge belongs to the last bin)."""
    i = np.searchsorted(edges, x, side="right") - 1
    i = np.where(x == edges[-1], len(edges) - 2, i)
    return np.where((x < edges[0]) | (x > edges[-1]), -1, i)


def binned_mean(values, mask, x, x_edges, y=None, y_edges=None):
    """Means of ``values[mask]`` in bins of x (and y): (nx,) or (ny, nx), with the counts.

    Empty bins are NaN.
    """
    ix = _bin_index(x, x_edges)
    nx = len(x_edges) - 1
    if y is None:
        idx, shape = ix, (nx,)
        keep = mask & (ix >= 0)
    else:
        iy = _bin_index(y, y_edges)
        idx, shape = iy * nx + ix, (len(y_edges) - 1, nx)
        keep = mask & (ix >= 0) & (iy >= 0)
    size = int(np.prod(shape))
    s = np.bincount(idx[keep], weights=np.asarray(values, float)[keep], minlength=size)
    c = np.bincount(idx[keep], minlength=size)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = s / c
    return m.reshape(shape), c.reshape(shape)


def mean_over(values, mask):
    """Mean of values[mask] (NaN if none)."""
    return float(np.mean(values[mask])) if np.any(mask) else math.nan


def percent_over(flags, mask):
    """Percentage of flags[mask] that are true (NaN if none)."""
    return 100.0 * float(np.mean(flags[mask])) if np.any(mask) else math.nan


def average_over(values, mask, statistic):
    """The mean or root mean square (``statistic``) of values[mask] (NaN if none)."""
    if not np.any(mask):
        return math.nan
    v = values[mask]
    return float(np.mean(v)) if statistic == "mean" else float(np.sqrt(np.mean(v * v)))


def within(d, lo, hi):
    """lo <= d < hi, and d == hi in the last bin (hi == BAND)."""
    return (d >= lo) & ((d < hi) | ((hi == BAND) & (d <= hi)))
