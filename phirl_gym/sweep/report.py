"""Aggregate a sweep's finished cells into ``report.md``, ``report.json`` and learning-curve plots.

Per group (one dataset, variant and method, every seed): the **final policy's** success over the
evaluation episodes (mean over seeds with a 95% t-interval), its env reward, the seeds whose every
evaluation in the last third of training reached 0.8 ("stable"), the steps to the first evaluation at
or above 0.8 success, the mean success of the evaluations from that one on ("held": 1 for a run that
never drops again), the reward's alignment with progress on the held-out set, and, labelled as such,
the best evaluation during training (best-of-run). Per PHIRL/AIRL pair: Welch's t-test over the seeds'
final success rates and the two-proportion z-test over their pooled episodes.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from phirl_gym.data import atomic_path, write_atomic
from phirl_gym.evaluate import two_proportion_test
from phirl_gym.run_files import REWARD_FILE
from phirl_gym.sweep.grid import Cell, Grid
from phirl_gym.sweep.runner import CELL_FILE, FAILED_FILE, FILES_FILE

#: Success an evaluation must reach to count as solved (steps to 80%, stability).
SOLVED = 0.8


def _ci95(values: list[float]) -> tuple[float, float]:
    """Half-width of the 95% t-interval of the mean (0 for one value)."""
    if len(values) < 2:
        return 0.0, 0.0
    sd = float(np.std(values, ddof=1))
    half = float(stats.t.ppf(0.975, len(values) - 1)) * sd / math.sqrt(len(values))
    return half, sd


#: The alignment measures a group reports (``phirl alignment`` on the held-out set), averaged over seeds.
_ALIGNMENT = (
    "segment_rho",
    "potential_rho",
    "segment_rho_oracle",
    "potential_rho_oracle",
    "success_over_failure",
)


def _seed_stats(result: dict[str, Any]) -> dict[str, Any]:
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
        **{k: align.get(k) for k in _ALIGNMENT},
    }


def _mean(values: list[Any]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


def _group(seeds: list[dict[str, Any]], failed: int) -> dict[str, Any]:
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
        **{k: _mean([s[k] for s in seeds]) for k in ("held_after_solved", *_ALIGNMENT)},
        "per_seed": seeds,
    }


def _pair(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    fa = [s["final_success"] for s in a["per_seed"]]
    fb = [s["final_success"] for s in b["per_seed"]]
    welch_p = None
    if len(fa) >= 2 and len(fb) >= 2 and (np.ptp(fa) > 0 or np.ptp(fb) > 0):
        welch_p = float(stats.ttest_ind(fa, fb, equal_var=False).pvalue)
    elif len(fa) >= 2 and len(fb) >= 2:
        welch_p = 1.0 if np.mean(fa) == np.mean(fb) else 0.0  # no spread on either side: a sure difference
    _, success_p = two_proportion_test(a["successes"], a["episodes"], b["successes"], b["episodes"])
    return {
        "difference": float(np.mean(fa) - np.mean(fb)),
        "welch_p": welch_p,
        "welch_p_episodes": _welch_over_episodes(a, b),
        "success_p": success_p,
    }


def _welch_over_episodes(a: dict[str, Any], b: dict[str, Any]) -> float | None:
    """Welch's t-test on the two groups' per-episode successes (0 or 1), every seed's episodes pooled."""
    sa, sb = (np.repeat([1.0, 0.0], [g["successes"], g["episodes"] - g["successes"]]) for g in (a, b))
    if len(sa) < 2 or len(sb) < 2:
        return None
    if np.ptp(sa) == 0 and np.ptp(sb) == 0:
        return 1.0 if sa[0] == sb[0] else 0.0
    return float(stats.ttest_ind(sa, sb, equal_var=False).pvalue)


def collect_results(grid: Grid, root: Path) -> dict[str, Any]:
    """Every group's statistics and every PHIRL/AIRL pair's tests."""
    seeds: dict[str, list[dict[str, Any]]] = defaultdict(list)
    failed: dict[str, int] = defaultdict(int)
    curves: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for cell in grid.cells():
        run = root / cell.path
        if (run / CELL_FILE).exists():
            result = json.loads((run / CELL_FILE).read_text())
            seeds[cell.group].append({"seed": cell.seed, **_seed_stats(result)})
            curves[cell.group].append(result["curve"])
        elif (run / FAILED_FILE).exists():
            failed[cell.group] += 1
    groups = {g: _group(seeds[g], failed[g]) for g in sorted(set(seeds) | set(failed))}
    pairs = {}
    for cell in grid.cells():
        phirl, airl = _swap(cell, "phirl"), _swap(cell, "airl")
        if phirl in groups and airl in groups and groups[phirl]["seeds"] and groups[airl]["seeds"]:
            pairs[phirl.rsplit("/", 1)[0]] = _pair(groups[phirl], groups[airl])
    return {"groups": groups, "pairs": pairs, "curves": curves}


def _swap(cell: Cell, method: str) -> str:
    return Cell(cell.dataset, cell.variant, method, cell.seed).group


def _fmt(value: float | None, spec: str = ".2f") -> str:
    return "-" if value is None else format(value, spec)


def _table(groups: dict[str, Any]) -> list[str]:
    lines = [
        "| group | seeds | **final success** (95% CI) | success at end | env reward | stable seeds | "
        "steps to 80% | held | segment ρ (labels / oracle) | potential ρ (labels / oracle) | S>F | "
        "best-of-run (eval max) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, g in groups.items():
        seeds = f"{g['seeds']}" + (f" (+{g['failed']} failed)" if g["failed"] else "")
        steps = (
            "-" if g["steps_to_solved"] is None else f"{g['steps_to_solved']:.0f} ({g['solved_seeds']} seeds)"
        )
        lines.append(
            f"| {name} | {seeds} | **{_fmt(g['final_success'])}** ± {g['final_success_ci95']:.2f} | "
            f"{_fmt(g['success_at_end'])} | {_fmt(g['env_reward'], '.1f')} | "
            f"{g['stable_seeds']}/{g['seeds']} | {steps} | "
            f"{_fmt(g['held_after_solved'])} | "
            f"{_fmt(g['segment_rho'])} / {_fmt(g['segment_rho_oracle'])} | "
            f"{_fmt(g['potential_rho'])} / {_fmt(g['potential_rho_oracle'])} | "
            f"{_fmt(g['success_over_failure'])} | "
            f"{_fmt(g['best_of_run'])} |"
        )
    return lines


def _markdown(grid: Grid, results: dict[str, Any]) -> str:
    lines = [
        "# Sweep report",
        "",
        f"env {grid.env}, {grid.timesteps} env steps per run, seeds {grid.seeds}; the final policy of each "
        f"run is evaluated on {grid.episodes} deterministic episodes: success at any step, and at the "
        "episode's last step (at end). Stable: every evaluation in the last "
        f"third of training reached {SOLVED}. Held: mean success of the evaluations from the first one at "
        f"{SOLVED} on (1: never dropped again). Segment ρ, potential ρ and S>F (successful demos out-earning "
        "failed ones) are measured on a held-out dataset, ρ against its annotators' labels and against the "
        "env's oracle progress at the same boundaries. Best-of-run is the best evaluation during training "
        "(fewer episodes; for reference only, not the result).",
        "",
        *_table(results["groups"]),
        "",
    ]
    if results["pairs"]:
        lines += [
            "| PHIRL vs AIRL | difference in final success | Welch p (seeds) | Welch p (episodes) | "
            "two-proportion p |",
            "|---|---|---|---|---|",
        ]
        for name, p in results["pairs"].items():
            lines.append(
                f"| {name} | {p['difference']:+.2f} | {_fmt(p['welch_p'], '.3g')} | "
                f"{_fmt(p.get('welch_p_episodes'), '.3g')} | {p['success_p']:.3g} |"
            )
    return "\n".join(lines) + "\n"


def _plot(name: str, curves: dict[str, list[dict[str, Any]]], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for group, runs in sorted(curves.items()):
        length = min(len(r["timesteps"]) for r in runs)
        steps = np.asarray(runs[0]["timesteps"][:length])
        values = np.asarray([r["success_rate"][:length] for r in runs])
        (line,) = ax.plot(steps, values.mean(axis=0), label=f"{group.rsplit('/', 1)[-1]} ({len(runs)} seeds)")
        ax.fill_between(steps, values.min(axis=0), values.max(axis=0), color=line.get_color(), alpha=0.2)
    ax.set(title=f"{name}: current policy's success (mean, band: min-max over seeds)", xlabel="env steps")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return out


def _reward_plots(grid: Grid, root: Path) -> list[str]:
    """Learned reward and potential along held-out demos, one plot per dataset (each method's first run)."""
    from phirl_gym._core import RewardNet
    from phirl_gym.data import load_annotations, read_robomimic
    from phirl_gym.evaluate import plot_reward_along_demos

    files_path = root / "data" / FILES_FILE
    files = json.loads(files_path.read_text()) if files_path.exists() else {}
    plots = []
    for name, f in files.items():
        nets = {}
        for cell in grid.cells():
            run = root / cell.path
            has_net = (run / CELL_FILE).exists() and (run / REWARD_FILE).exists()  # BC learns no reward
            if cell.dataset == name and cell.method.upper() not in nets and has_net:
                nets[cell.method.upper()] = RewardNet.load(run / REWARD_FILE)
        if not nets or not f.get("heldout_dataset"):
            continue
        data = read_robomimic(f["heldout_dataset"], obs_keys=next(iter(nets.values())).obs_keys)
        out = root / f"reward_along_heldout_{name}.png"
        plot_reward_along_demos(nets, data, load_annotations(f["heldout_annotations"]), out)
        plots.append(out.name)
    return plots


def write_report(grid: Grid, out: str | Path) -> dict[str, Any]:
    """Write ``report.md``, ``report.json`` and ``curves_<dataset>[_<variant>].png``; returns the results."""
    root = Path(out)
    results = collect_results(grid, root)
    by_plot: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(dict)
    for group, runs in results["curves"].items():
        by_plot[group.rsplit("/", 1)[0]][group] = runs
    plots = [
        str(_plot(name, curves, root / f"curves_{name.replace('/', '_')}.png").name)
        for name, curves in by_plot.items()
    ]
    plots += _reward_plots(grid, root)
    report = {
        "grid": {
            "env": grid.env,
            "timesteps": grid.timesteps,
            "episodes": grid.episodes,
            "seeds": grid.seeds,
        },
        "groups": results["groups"],
        "pairs": results["pairs"],
        "plots": plots,
    }
    write_atomic(root / "report.json", json.dumps(report, indent=2))
    write_atomic(root / "report.md", _markdown(grid, results) + "".join(f"\n![{p}]({p})\n" for p in plots))
    return report


__all__ = ["SOLVED", "collect_results", "write_report"]
