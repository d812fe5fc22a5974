"""The exact Mann-Whitney (Wilcoxon rank-sum) test for the small seed counts of our sweeps.

scipy is not a dependency, and its normal approximation would be wrong at 2 to 10 seeds per arm
anyway. The null distribution is the exact one: every way of choosing which n_a of the pooled
values belong to the first arm is equally likely, and ties (censored runs are +inf, so all tie)
get their mid-ranks. Counted by dynamic programming over the pooled values, so it is exact for
any size a sweep produces, not only the sizes that brute-force enumeration reaches.
"""
from __future__ import annotations

import math

import numpy as np


def mann_whitney_exact(a, b) -> float:
    """Two-sided p-value of the rank-sum statistic of ``a`` against ``b`` (NaN if either is
    empty): the probability, under exchangeability, of a rank sum at least as far from its mean
    as the observed one."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n_a, n = len(a), len(a) + len(b)
    if not len(a) or not len(b):
        return math.nan
    pooled = np.concatenate([a, b])
    order = np.argsort(pooled, kind="stable")
    ranks2 = np.empty(n, dtype=np.int64)  # twice the mid-rank: integers even with ties
    i = 0
    sorted_vals = pooled[order]
    while i < n:
        j = i
        while j + 1 < n and sorted_vals[j + 1] == sorted_vals[i]:
            j += 1
        ranks2[order[i:j + 1]] = (i + 1) + (j + 1)  # 2 * mean of ranks i+1 .. j+1
        i = j + 1
    observed = int(ranks2[:n_a].sum())
    top = int(ranks2.sum())
    # ways[k, s]: subsets of k of the values seen so far whose doubled ranks sum to s
    ways = np.zeros((n_a + 1, top + 1))
    ways[0, 0] = 1.0
    for r in ranks2:
        ways[1:, r:] += ways[:-1, : top + 1 - r].copy()
    dist = ways[n_a]
    mean2 = n_a * (n + 1)  # the mean rank sum n_a (n + 1) / 2, doubled
    dev = abs(observed - mean2)
    sums = np.arange(top + 1)
    extreme = np.abs(sums - mean2) >= dev - 1e-9
    return float(min(1.0, dist[extreme].sum() / dist.sum()))
