"""A finished cell's figures, and a group's statistics over its seeds.

Per seed (:func:`seed_stats`): the final policy's success at any step and at the episode's end, its env
reward, the learning curve's stability and speed, the reward's alignment on the held-out set, and what
the run did to its clone (:func:`from_clone`). Per group (:func:`group_stats`): the means over seeds,
with a 95% t-interval of final success and seed-level bootstrap intervals of :data:`METRICS`. Between
groups: :func:`difference_ci` and :func:`welch_p` over the seed means.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import stats

#: Success an evaluation must reach to count as solved (steps to 80%, stability).
SOLVED = 0.8
#: How far below its clone a run's final at-end success may end and still count as not worse: 2 of 50.
CLONE_TOLERANCE = 0.04
#: The share of its best evaluation every evaluation of a run's last third must keep to count as holding.
HOLD_FRACTION = 0.8
#: The per-seed figures a tuning or test report gives with intervals, and compares between groups.
METRICS = ("final_success", "success_at_end", "env_reward")
#: Bootstrap resamples, and the generator's seed (so a report is the same each time it is written).
BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED = 10_000, 0
#: The alignment measures a group reports (``phirl alignment`` on the held-out set), averaged over seeds.
_ALIGNMENT = (
    "segment_rho",
    "potential_rho",
    "segment_rho_oracle",
    "potential_rho_oracle",
    "success_over_failure",
)
#: The split of the segment returns a group reports, averaged over seeds (:func:`_parts`).
_PARTS = ("potential_part_rho_oracle", "g_part_rho_oracle", "g_over_potential_spread")


def _ci95(values: list[float]) -> tuple[float, float]:
    """Half-width of the 95% t-interval of the mean (0 for one value), and the standard deviation."""
    if len(values) < 2:
        return 0.0, 0.0
    sd = float(np.std(values, ddof=1))
    half = float(stats.t.ppf(0.975, len(values) - 1)) * sd / math.sqrt(len(values))
    return half, sd


def from_clone(result: dict[str, Any]) -> dict[str, Any]:
    """What a run did to the clone it started from, in at-end success.

    The clone's figure is its evaluation with the final policy's episodes and seed (``clone`` in
    ``cell.json``), or, for cells run before clones were kept, the curve's evaluation at step 0 (the run's
    ``eval_episodes``, from another seed). A run with neither, or with nothing after step 0 (a clone
    alone), gets None for every figure.

    Returns:
        ``clone_at_end``: the clone's at-end success; ``from_clone``: the final policy's at-end success
        minus it; ``holds_best``: whether every evaluation of the last third of training kept
        :data:`HOLD_FRACTION` of the run's best one; ``clone_as_final``: whether the clone's figure is
        from the final policy's protocol.
    """
    none = {"clone_at_end": None, "from_clone": None, "holds_best": None, "clone_as_final": None}
    curve = result["curve"]
    steps = np.asarray(curve["timesteps"], float)
    at_end = curve.get("success_at_end_rate")
    final = result["final"].get("success_at_end_rate")
    if at_end is None or final is None or len(steps) < 2 or steps[0] != 0:
        return none
    at_end = np.asarray(at_end, float)
    kept = (result.get("clone") or {}).get("success_at_end_rate")
    clone = float(at_end[0]) if kept is None else float(kept)
    last_third = at_end[steps >= steps.max() * 2 / 3]
    return {
        "clone_at_end": clone,
        "from_clone": float(final - clone),
        "holds_best": bool(last_third.min() >= HOLD_FRACTION * at_end.max()),
        "clone_as_final": kept is not None,
    }


def _parts(align: dict[str, Any]) -> dict[str, Any]:
    """The held-out split of the segment returns (``phirl alignment``'s ``parts``), None where absent.

    Each part's ρ against the oracle, and the ratio of the ``g`` part's spread to the potential part's.
    """
    parts = align.get("parts") or {}
    g, potential = parts.get("g") or {}, parts.get("potential") or {}
    wide, narrow = g.get("spread"), potential.get("spread")
    return {
        "potential_part_rho_oracle": potential.get("rho_oracle"),
        "g_part_rho_oracle": g.get("rho_oracle"),
        "g_over_potential_spread": wide / narrow if wide is not None and narrow else None,
    }


def seed_stats(result: dict[str, Any]) -> dict[str, Any]:
    """One finished cell's figures (its ``cell.json``)."""
    steps = np.asarray(result["curve"]["timesteps"], float)
    success = np.asarray(result["curve"]["success_rate"], float)
    last_third = success[steps >= steps.max() * 2 / 3] if len(steps) else success
    solved = np.flatnonzero(success >= SOLVED)
    align = result.get("alignment") or {}
    return {
        "final_success": result["final"]["success_rate"],
        "successes": result["final"]["success_count"],
        "episodes": result["final"]["episodes"],
        "success_at_end": result["final"].get("success_at_end_rate"),
        "env_reward": result["final"]["env_reward_mean"],
        "best_of_run": float(success.max()) if len(success) else None,
        "stable": bool(len(last_third) and last_third.min() >= SOLVED),
        "steps_to_solved": float(steps[solved[0]]) if len(solved) else None,
        "held_after_solved": float(success[solved[0] :].mean()) if len(solved) else None,
        **from_clone(result),
        **{k: align.get(k) for k in _ALIGNMENT},
        **_parts(align),
    }


def bootstrap_ci(values: list[float]) -> list[float] | None:
    """The seed-level bootstrap 95% interval of the mean (percentile method); None below two seeds."""
    if len(values) < 2:
        return None
    data = np.asarray(values, float)
    if np.ptp(data) == 0:
        return [float(data[0]), float(data[0])]
    result = stats.bootstrap(
        (data,),
        np.mean,
        n_resamples=BOOTSTRAP_RESAMPLES,
        confidence_level=0.95,
        method="percentile",
        random_state=np.random.default_rng(BOOTSTRAP_SEED),
    )
    return [float(result.confidence_interval.low), float(result.confidence_interval.high)]


def difference_ci(a: list[float], b: list[float]) -> list[float] | None:
    """The bootstrap 95% interval of ``mean(a) − mean(b)``, each group's seeds resampled on their own."""
    if len(a) < 2 or len(b) < 2:
        return None
    if np.ptp(a) == 0 and np.ptp(b) == 0:
        return [float(a[0] - b[0])] * 2
    result = stats.bootstrap(
        (np.asarray(a, float), np.asarray(b, float)),
        lambda x, y, axis=-1: np.mean(x, axis=axis) - np.mean(y, axis=axis),
        n_resamples=BOOTSTRAP_RESAMPLES,
        confidence_level=0.95,
        method="percentile",
        random_state=np.random.default_rng(BOOTSTRAP_SEED),
    )
    return [float(result.confidence_interval.low), float(result.confidence_interval.high)]


def welch_p(a: list[float], b: list[float]) -> float | None:
    """Welch's t-test over two groups' seed means (0 or 1 when neither varies); None below two seeds."""
    if len(a) < 2 or len(b) < 2:
        return None
    if np.ptp(a) == 0 and np.ptp(b) == 0:
        return 1.0 if np.mean(a) == np.mean(b) else 0.0
    return float(stats.ttest_ind(a, b, equal_var=False).pvalue)


def _mean(values: list[Any]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


def _clone_group(seeds: list[dict[str, Any]]) -> dict[str, Any]:
    """The group's :func:`from_clone` figures: means, the gain's interval and the seeds that pass."""
    started = [s for s in seeds if s["clone_at_end"] is not None]
    gains = [s["from_clone"] for s in started]
    return {
        "clone_seeds": len(started),
        "clone_as_final_seeds": sum(bool(s["clone_as_final"]) for s in started),
        "clone_at_end": _mean([s["clone_at_end"] for s in started]),
        "from_clone": _mean(gains),
        "from_clone_ci95": bootstrap_ci(gains),
        # the rates are multiples of 1/episodes: a tolerance of rounding, so 2 of 50 below counts as not below
        "seeds_not_below_clone": sum(g >= -CLONE_TOLERANCE - 1e-9 for g in gains),
        "seeds_holding_best": sum(bool(s["holds_best"]) for s in started),
    }


def group_stats(seeds: list[dict[str, Any]], failed: int) -> dict[str, Any]:
    """A group's statistics over the :func:`seed_stats` of its seeds (``failed``: cells that failed)."""
    finals = [s["final_success"] for s in seeds]
    half, sd = _ci95(finals)
    reached = [s["steps_to_solved"] for s in seeds if s["steps_to_solved"] is not None]
    return {
        "seeds": len(seeds),
        "failed": failed,
        "final_success": _mean(finals),
        "final_success_ci95": half,
        "final_success_sd": sd,
        "successes": sum(s["successes"] for s in seeds),
        "episodes": sum(s["episodes"] for s in seeds),
        "success_at_end": _mean([s["success_at_end"] for s in seeds]),
        "env_reward": _mean([s["env_reward"] for s in seeds]),
        "stable_seeds": sum(s["stable"] for s in seeds),
        "steps_to_solved": _mean(reached),
        "solved_seeds": len(reached),
        "best_of_run": _mean([s["best_of_run"] for s in seeds]),
        **{k: _mean([s[k] for s in seeds]) for k in ("held_after_solved", *_ALIGNMENT, *_PARTS)},
        **_clone_group(seeds),
        "ci95": {k: bootstrap_ci([s[k] for s in seeds if s[k] is not None]) for k in METRICS},
        "per_seed": seeds,
    }


__all__ = [
    "CLONE_TOLERANCE",
    "HOLD_FRACTION",
    "METRICS",
    "SOLVED",
    "bootstrap_ci",
    "difference_ci",
    "from_clone",
    "group_stats",
    "seed_stats",
    "welch_p",
]
