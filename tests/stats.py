"""Thresholds for counts of seeded random trials, from a stated binomial model.

A test that counts how often something happens over n independent seeded trials states the rate
p it claims (measured on other seeds, or argued) and accepts any count the binomial model
Bin(n, p) makes likely: a false alarm has probability at most ``alpha``, whatever the seed.
"""

from math import comb

ALPHA = 1e-3


def _pmf(n, p, k):
    return comb(n, k) * p ** k * (1.0 - p) ** (n - k)


def most_events(n: int, p: float, alpha: float = ALPHA) -> int:
    """The smallest k with P(X > k) <= alpha for X ~ Bin(n, p): accept X <= k."""
    tail, k = 1.0, -1
    while tail > alpha:
        k += 1
        tail -= _pmf(n, p, k)
    return k


def fewest_events(n: int, p: float, alpha: float = ALPHA) -> int:
    """The largest k with P(X < k) <= alpha for X ~ Bin(n, p): accept X >= k."""
    return n - most_events(n, 1.0 - p, alpha)
