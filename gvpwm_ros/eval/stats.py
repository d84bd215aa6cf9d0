"""How much a success count on 50 tasks says: intervals for one rate, and paired tests between two runs.

A Push-T count on 50 tasks moves by about 3 with the planner seed alone, so "38 against 40" needs an interval
before it means anything. Two runs on the same tasks are compared task by task (McNemar's exact test): only the
tasks one run solved and the other did not carry information about which is better, and pairing removes the
spread of task difficulty that an unpaired comparison of two rates keeps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Z95 = 1.959963984540054
"""The standard normal's 97.5 % quantile: a two-sided 95 % interval."""


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial rate. Unlike the normal (Wald) interval it stays inside [0, 1] and
    does not collapse to a point at 0/n or n/n, which small Push-T runs (0/10 for CEM) hit."""
    if n <= 0:
        raise ValueError(f"an interval needs at least one episode, got n={n}")
    if not 0 <= successes <= n:
        raise ValueError(f"successes must lie in [0, {n}], got {successes}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def sign_test_p(a_only: int, b_only: int) -> float:
    """Two-sided exact p-value of McNemar's test: under "neither run is better" each discordant task is a fair
    coin, so min(a_only, b_only) is binomial(a_only + b_only, 1/2) in its lower tail."""
    if a_only < 0 or b_only < 0:
        raise ValueError(f"counts must be >= 0, got {a_only} and {b_only}")
    n = a_only + b_only
    if n == 0:
        return 1.0
    k = min(a_only, b_only)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


@dataclass(frozen=True)
class Paired:
    """Two runs' successes on the tasks both ran."""

    tasks: int
    both: int
    a_only: int
    b_only: int
    neither: int

    @property
    def p_value(self) -> float:
        return sign_test_p(self.a_only, self.b_only)


def paired_outcomes(a: dict[str, bool], b: dict[str, bool]) -> Paired:
    """Task id -> success of run A and of run B, compared on their shared tasks."""
    shared = sorted(set(a) & set(b))
    if not shared:
        raise ValueError("the two runs share no task")
    counts = {(True, True): 0, (True, False): 0, (False, True): 0, (False, False): 0}
    for task in shared:
        counts[(bool(a[task]), bool(b[task]))] += 1
    return Paired(len(shared), counts[(True, True)], counts[(True, False)], counts[(False, True)],
                  counts[(False, False)])


def task_difference(diffs: list[float] | np.ndarray, resamples: int = 100_000, seed: int = 0) -> dict:
    """Per-task differences d_t = (share of A's planner seeds that solved task t) - (B's share), tested with the
    task as the unit: the mean difference, its 95 % bootstrap interval over tasks, and the two-sided p of the
    sign-flip test (under "neither is better" each task's difference is as likely negated). Seeded Monte Carlo,
    so a report is reproducible. Why not McNemar on the seeds' pooled discordant pairs: a deterministic baseline's
    outcome on a task would count once per seed, as if every seed met a fresh task, and its p would be too small."""
    d = np.asarray(diffs, dtype=float)
    if d.ndim != 1 or len(d) == 0:
        raise ValueError(f"task_difference needs a non-empty list of per-task differences, got shape {d.shape}")
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, len(d), size=(resamples, len(d)))].mean(1)
    signs = rng.choice(np.array([-1.0, 1.0]), size=(resamples, len(d)))
    observed = abs(d.sum())
    p = float(((np.abs(signs @ d) >= observed - 1e-9).sum() + 1) / (resamples + 1)) if observed > 0 else 1.0
    lo, hi = np.percentile(means, [2.5, 97.5])
    return {"difference": float(d.mean()), "ci95": [float(lo), float(hi)], "p_value": p}
