"""Results over several training seeds: the mean, a 95 % bootstrap interval and the interquartile mean.

One seed says little about a method (Agarwal et al., "Deep RL at the edge of the statistical
precipice", NeurIPS 2021). Each method's score is a ``[seeds, flocks]`` table: the per-episode
results of every training seed of the method on the same held-out flocks. Reported are:

- the mean over seeds and flocks;
- a 95 % interval from a two-level bootstrap: seeds drawn with replacement, then for each drawn seed
  its flocks with replacement, so the interval covers both the spread between training runs and
  the spread between test flocks;
- the interquartile mean (IQM) over all seeds x flocks, the mean of the middle 50 % (as rliable's
  ``aggregate_iqm``): robust to a few outlying flocks, and less noisy than the median.

rliable itself installs here but does not import (``arch`` 7.2 fails against pandas 3:
``deprecate_kwarg() missing 1 required positional argument``), so these few lines of NumPy follow
its definitions instead.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

LEVEL = 0.95
"""The coverage of the intervals."""
REPS = 2000
"""Bootstrap resamples (rliable's default)."""


def iqm(x: np.ndarray) -> float:
    """The interquartile mean: the mean of the middle 50 % of ``x`` (``int(n / 4)`` values cut from each
    end of the sorted values, as ``scipy.stats.trim_mean(x, 0.25)``)."""
    v = np.sort(np.asarray(x, dtype=float).ravel())
    cut = int(0.25 * v.size)
    return float(v[cut : v.size - cut].mean())


def bootstrap_interval(
    scores: np.ndarray,
    statistic: Callable[[np.ndarray], float] = np.mean,
    reps: int = REPS,
    level: float = LEVEL,
    seed: int = 0,
) -> tuple[float, float]:
    """A percentile bootstrap interval of ``statistic`` over a ``[seeds, flocks]`` table.

    Seeds are drawn with replacement, then each drawn seed's flocks with replacement. With one seed
    this is the ordinary bootstrap over flocks.
    """
    s = np.asarray(scores, dtype=float)
    if s.ndim != 2 or s.size == 0:
        raise ValueError(f"scores must be a non-empty [seeds, flocks] table (got shape {s.shape})")
    rng = np.random.default_rng(seed)
    n_s, n_f = s.shape
    rows = rng.integers(0, n_s, size=(reps, n_s))  # [reps, seeds]
    cols = rng.integers(0, n_f, size=(reps, n_s, n_f))  # [reps, seeds, flocks]
    resampled = s[rows[..., None], cols]  # [reps, seeds, flocks]
    stats = np.array([statistic(r) for r in resampled]) if statistic is not np.mean else resampled.mean(axis=(1, 2))
    lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def summarize_seeds(scores: np.ndarray, seed: int = 0) -> dict[str, float | int]:
    """Mean, its 95 % interval, IQM and its interval, and the per-seed means of a ``[seeds, flocks]`` table."""
    s = np.asarray(scores, dtype=float)
    lo, hi = bootstrap_interval(s, seed=seed)
    iqm_lo, iqm_hi = bootstrap_interval(s, iqm, reps=REPS // 4, seed=seed)
    return {
        "seeds": int(s.shape[0]),
        "flocks": int(s.shape[1]),
        "mean": float(s.mean()),
        "ci_low": lo,
        "ci_high": hi,
        "iqm": iqm(s),
        "iqm_ci_low": iqm_lo,
        "iqm_ci_high": iqm_hi,
        "seed_means": [float(m) for m in s.mean(axis=1)],
    }


__all__ = ["LEVEL", "REPS", "bootstrap_interval", "iqm", "summarize_seeds"]
