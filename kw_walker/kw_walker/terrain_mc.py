"""Monte Carlo of steps before a fall on rough terrain (thesis Fig. 3-5; its proposed future work,
the mean first-passage time).

A trial starts at the fixed point on footstep 0 and walks on :class:`~.model.RandomTerrain`: the
height of each next footstep is drawn from a normal distribution of standard deviation
``sigma`` (m, vertical offset from the nominal slope line), independently per footstep, from a
counter-based stream seeded per trial. It stops at the first fall or after ``cap`` steps. Trial
``j`` uses the same seed at every roughness (common random numbers: the footstep heights are
``sigma`` times the same standard normal draws), which makes the comparison across roughness
far less noisy than independent draws.

Per roughness the result holds the steps of every trial and:

- ``mean_steps``: the mean number of steps before a fall, a trial reaching the cap counted as
  ``cap`` (a lower bound of the mean first-passage time when some trials reach the cap), with a
  95 % Student-t confidence interval;
- ``mfpt``: the mean first-passage time (mean steps before a fall) under a constant per-step
  fall probability p, from the maximum-likelihood p of the censored trials: (1 - p) / p =
  (steps walked) / falls; it equals ``mean_steps`` when no trial reaches the cap, inf without falls.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Sequence

import numpy as np

from .model import RandomTerrain, SimConfig, StepMapper, state_from_reduced
from .params import WalkerParams
from .figures import pyplot, save_figure
from .sweep import run_tasks

__all__ = ["trial_seed", "steps_before_fall", "RoughnessStats", "RoughTerrainResult", "rough_terrain",
           "plot_rough_terrain"]


def trial_seed(seed: int, trial: int) -> int:
    """The terrain seed of trial ``trial`` of a run seeded ``seed`` (independent streams per trial)."""
    return int(np.random.SeedSequence([int(seed), int(trial)]).generate_state(1, np.uint64)[0])


def steps_before_fall(mapper: StepMapper, x0: np.ndarray, terrain: RandomTerrain, cap: int) -> int:
    """Steps walked from the reduced state x0 on ``terrain`` before the first fall (at most ``cap``).

    Footstep heights z_k: z_0 = 0 (the start), the swing foot's old footstep z_-1 = 0; step k goes
    from footstep k to k + 1 with the heights relative to the stance foot.
    """
    z = np.concatenate([[0.0], terrain.heights(0, cap + 1)])  # z[k + 1] = height of footstep k
    y = state_from_reduced(x0, mapper.params.slope)
    for k in range(cap):
        res = mapper.step(y, dz_next=z[k + 2] - z[k + 1], dz_prev=z[k] - z[k + 1])
        if not res.ok:
            return k
        y = res.y
    return cap


@lru_cache(maxsize=8)
def _mapper(params: WalkerParams, config: SimConfig) -> StepMapper:
    return StepMapper(params, config)


def _trials_task(task: tuple) -> np.ndarray:
    """Worker: steps before a fall of trials [first, first + n) at one roughness."""
    params, config, x0, sigma, seed, first, n, cap = task
    mapper = _mapper(params, config)
    return np.array([steps_before_fall(mapper, x0, RandomTerrain(sigma, trial_seed(seed, j)), cap)
                     for j in range(first, first + n)], dtype=np.int64)


@dataclass(frozen=True)
class RoughnessStats:
    """Statistics of the trials at one roughness."""

    sigma: float
    trials: int
    mean_steps: float
    ci_low: float
    ci_high: float
    std: float
    reached_cap: int
    falls: int
    mfpt: float

    def as_dict(self) -> dict:
        """JSON-friendly form (inf as the string "inf")."""
        d = dict(self.__dict__)
        d["mfpt"] = self.mfpt if math.isfinite(self.mfpt) else "inf"
        return d


def _stats(sigma: float, steps: np.ndarray, cap: int, confidence: float = 0.95) -> RoughnessStats:
    from scipy import stats

    n = steps.size
    mean = float(np.mean(steps))
    std = float(np.std(steps, ddof=1)) if n > 1 else 0.0
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1) * std / math.sqrt(n)) if n > 1 and std > 0 else 0.0
    falls = int(np.sum(steps < cap))
    # Geometric law with per-step fall probability p, right-censored at the cap: the maximum
    # likelihood p is falls / steps attempted (the falling ones included), and the mean number
    # of steps before a fall (1 - p) / p is then (steps walked) / falls.
    mfpt = float(np.sum(steps)) / falls if falls else math.inf
    return RoughnessStats(sigma=float(sigma), trials=int(n), mean_steps=mean, ci_low=mean - half, ci_high=mean + half,
                          std=std, reached_cap=int(n - falls), falls=falls, mfpt=mfpt)


@dataclass(frozen=True)
class RoughTerrainResult:
    """Steps before a fall, steps[s, j] for roughness sigmas[s] and trial j, and the statistics per roughness."""

    sigmas: np.ndarray
    steps: np.ndarray
    cap: int
    seed: int
    stats: tuple[RoughnessStats, ...]
    model: str
    integrator: str
    scuff: str

    def as_dict(self) -> dict:
        """JSON-friendly form."""
        return {"cap": self.cap, "seed": self.seed, "trials": int(self.steps.shape[1]), "model": self.model,
                "integrator": self.integrator, "scuff": self.scuff, "sigma_unit": "m",
                "rows": [s.as_dict() for s in self.stats], "steps": self.steps.tolist()}


def rough_terrain(params: WalkerParams, config: SimConfig, sigmas: Sequence[float], *, trials: int = 100,
                  cap: int = 100, seed: int = 0, x0: np.ndarray | None = None, workers: int | None = None,
                  scheduler: str | None = None, progress: bool = False, chunk: int = 25) -> RoughTerrainResult:
    """Run ``trials`` trials per roughness (m) from x0 (default: the fixed point), ``chunk`` trials a task.

    Same ``seed`` -> same result on every engine and worker count. ValueError for a bad argument.
    """
    from .analysis import fixed_point

    sig = np.asarray(list(sigmas), dtype=np.float64)
    if sig.size == 0 or np.any(~np.isfinite(sig)) or np.any(sig < 0):
        raise ValueError(f"roughness: expected non-negative standard deviations in m, got {list(sigmas)}")
    if trials < 1 or cap < 1 or chunk < 1:
        raise ValueError(f"trials, cap and chunk must be >= 1, got {trials}, {cap}, {chunk}")
    x = fixed_point(params, config).x if x0 is None else np.asarray(x0, dtype=np.float64)
    tasks, where = [], []
    for s, sigma in enumerate(sig):
        for first in range(0, trials, chunk):
            n = min(chunk, trials - first)
            tasks.append((params, config, x, float(sigma), int(seed), first, n, int(cap)))
            where.append((s, first, n))
    out = run_tasks(_trials_task, tasks, workers=workers, scheduler=scheduler, progress=progress,
                    desc="rough terrain", weights=[w[2] for w in where], unit="trial")
    steps = np.empty((sig.size, trials), dtype=np.int64)
    for (s, first, n), r in zip(where, out):
        steps[s, first:first + n] = r
    return RoughTerrainResult(sigmas=sig, steps=steps, cap=int(cap), seed=int(seed),
                              stats=tuple(_stats(sg, steps[s], cap) for s, sg in enumerate(sig)),
                              model=config.model, integrator=config.integrator, scuff=config.scuff)


def plot_rough_terrain(result: RoughTerrainResult, path: str | Path) -> Path:
    """Mean steps before a fall (95 % CI) and the censored MFPT estimate against roughness; PNG at ``path``."""
    plt = pyplot()
    mm = result.sigmas * 1e3
    mean = np.array([s.mean_steps for s in result.stats])
    lo = np.array([s.ci_low for s in result.stats])
    hi = np.array([s.ci_high for s in result.stats])
    mfpt = np.array([s.mfpt for s in result.stats])
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    ax.fill_between(mm, lo, hi, color="#9ecae1", alpha=0.7, label="95 % confidence interval")
    ax.plot(mm, mean, "o-", color="#08519c", label=f"mean steps before a fall (capped at {result.cap})")
    finite = np.isfinite(mfpt)
    ax.plot(mm[finite], mfpt[finite], "s--", color="#e6550d", label="MFPT estimate (censored, geometric)")
    ax.axhline(result.cap, color="grey", linewidth=0.8, linestyle=":")
    ax.set_yscale("log")
    ax.set_xlabel("terrain roughness: std. dev. of footstep height (mm)")
    ax.set_ylabel("steps")
    ax.set_title(f"Steps before a fall on rough terrain ({result.steps.shape[1]} trials per point, "
                 f"{result.model}, scuff {result.scuff})", fontsize=9)
    ax.legend(fontsize=8)
    return save_figure(fig, path)
