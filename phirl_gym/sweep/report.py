"""Aggregate a sweep's finished cells into ``report.md``, ``report.json`` and learning-curve plots.

Per group (one dataset, variant and method, every seed): the **final policy's** success over the
evaluation episodes (mean over seeds with a 95% t-interval), its env reward, the seeds whose every
evaluation in the last third of training reached 0.8 ("stable"), the steps to the first evaluation at
or above 0.8 success, the mean success of the evaluations from that one on ("held": 1 for a run that
never drops again), the reward's alignment with progress on the held-out set, and, labelled as such,
the best evaluation during training (best-of-run). Per PHIRL/AIRL pair: Welch's t-test over the seeds'
final success rates and the two-proportion z-test over their pooled episodes.

A tuning or test grid's report (``phase``) gives each group's per-seed means of final success at any
step, at the episode's end and env reward, each with a seed-level bootstrap 95% interval, and compares
every PHIRL group with every other group of its dataset: the difference of the means with its bootstrap
interval (seeds resampled within each group) and Welch's test over the seed means. A tuning report ranks
each method's configurations by the grid's ``select`` rule and names the winners; a test report names the
commit it was registered at and leaves out, by name, every cell :func:`~phirl_gym.sweep.prereg.refused_cells`
refuses. Both add, for groups whose runs start from a clone, what the runs did to it
("From the clone"), and for the learned rewards the held-out segment returns split into the potential
part and the ``g`` part ("Where the segment ρ comes from"). The figures themselves are
:mod:`~phirl_gym.sweep.seed_stats`'.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from phirl_gym.data import atomic_path, write_atomic
from phirl_gym.evaluate import two_proportion_test
from phirl_gym.run_files import REWARD_FILE
from phirl_gym.sweep.grid import FILES_FILE, Cell, Grid
from phirl_gym.sweep.prereg import PREREGISTRATION_FILE, refused_cells
from phirl_gym.sweep.runner import CELL_FILE, FAILED_FILE
from phirl_gym.sweep.seed_stats import (
    CLONE_TOLERANCE,
    HOLD_FRACTION,
    METRICS,
    SOLVED,
    difference_ci,
    group_stats,
    seed_stats,
    welch_p,
)
from phirl_gym.sweep.tables import write_tables


def _comparisons(groups: dict[str, Any], contrasts: Sequence[tuple[str, str]] = ()) -> dict[str, Any]:
    """Every PHIRL group against every other group of its dataset, then the grid's contrasts.

    ``contrasts`` name groups after their dataset (``variant/method``); each is compared on every
    dataset, on each of :data:`METRICS`.
    """
    pairs = []
    for a, ga in groups.items():
        for b, gb in groups.items():
            same_data = a.split("/", 1)[0] == b.split("/", 1)[0]
            if a == b or not same_data or not a.endswith("/phirl") or not ga["seeds"] or not gb["seeds"]:
                continue
            if b.endswith("/phirl") and b < a:  # each PHIRL pair once
                continue
            pairs.append((a, b))
    for dataset in dict.fromkeys(name.split("/", 1)[0] for name in groups):
        for a, b in contrasts:
            a, b = f"{dataset}/{a}", f"{dataset}/{b}"
            if groups.get(a, {}).get("seeds") and groups.get(b, {}).get("seeds") and (a, b) not in pairs:
                pairs.append((a, b))
    return {f"{a} vs {b}": _difference(groups[a], groups[b]) for a, b in pairs}


def _difference(ga: dict[str, Any], gb: dict[str, Any]) -> dict[str, Any]:
    """Group ``ga`` minus ``gb`` on each of :data:`METRICS`.

    Each: the difference of the seed means, its bootstrap interval, and Welch's p over the seed means.
    """
    pair = {}
    for metric in METRICS:
        va = [s[metric] for s in ga["per_seed"] if s[metric] is not None]
        vb = [s[metric] for s in gb["per_seed"] if s[metric] is not None]
        pair[metric] = {
            "difference": float(np.mean(va) - np.mean(vb)) if va and vb else None,
            "ci95": difference_ci(va, vb),
            "welch_p": welch_p(va, vb),
        }
    return pair


def _contrast_groups(grid: Grid) -> list[tuple[str, str]]:
    """The grid's contrasts as group names after the dataset (``variant/method``)."""

    def group(variant: str) -> str:
        return f"{variant}/{grid.variants[variant].get('methods', grid.methods)[0]}"

    return [(group(a), group(b)) for a, b in grid.contrasts]


def _tuning(grid: Grid, groups: dict[str, Any]) -> dict[str, Any]:
    """Each dataset's and method's configurations ranked by ``select``; the first is the winner."""
    out: dict[str, Any] = {}
    for data in grid.datasets:
        for method, configs in grid.search.items():
            rows = []
            for name in configs:
                g = groups.get(f"{data}/{name}/{method}")
                means = [None if g is None else g[metric] for metric in grid.select]
                rows.append({"config": name, "seeds": 0 if g is None else g["seeds"], "means": means})
            complete = [r for r in rows if r["seeds"] == len(grid.seeds)]
            ranked = sorted(
                complete, key=lambda r: [-(m if m is not None else -math.inf) for m in r["means"]]
            )
            winner = ranked[0]["config"] if ranked and len(complete) == len(rows) else None
            out[f"{data}/{method}"] = {
                "select": grid.select,
                "ranking": ranked + [r for r in rows if r not in complete],
                "winner": winner,
                "winner_fields": configs[winner] if winner else None,
                "budget": len(configs),
            }
    return out


def _pair(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    fa = [s["final_success"] for s in a["per_seed"]]
    fb = [s["final_success"] for s in b["per_seed"]]
    _, success_p = two_proportion_test(a["successes"], a["episodes"], b["successes"], b["episodes"])
    return {
        "difference": float(np.mean(fa) - np.mean(fb)),
        "welch_p": welch_p(fa, fb),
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
    """Every group's statistics and every PHIRL/AIRL pair's tests; with a phase, its own parts."""
    seeds: dict[str, list[dict[str, Any]]] = defaultdict(list)
    failed: dict[str, int] = defaultdict(int)
    curves: dict[str, list[dict[str, Any]]] = defaultdict(list)
    finished = {
        cell: json.loads((root / cell.path / CELL_FILE).read_text())
        for cell in grid.cells()
        if (root / cell.path / CELL_FILE).exists()
    }
    refused = refused_cells(grid, root, finished) if grid.phase == "test" else {}
    for cell in grid.cells():
        if cell in finished and cell not in refused:
            seeds[cell.group].append({"seed": cell.seed, **seed_stats(finished[cell])})
            curves[cell.group].append(finished[cell]["curve"])
        elif (root / cell.path / FAILED_FILE).exists():
            failed[cell.group] += 1
    groups = {g: group_stats(seeds[g], failed[g]) for g in sorted(set(seeds) | set(failed))}
    phase: dict[str, Any] = {}
    if grid.phase:
        phase["comparisons"] = _comparisons(groups, _contrast_groups(grid))
        phase["refused"] = {cell.path: reason for cell, reason in refused.items()}
    if grid.phase == "tune":
        phase["tuning"] = _tuning(grid, groups)
    if grid.phase == "test":
        record = root / PREREGISTRATION_FILE
        phase["preregistration"] = json.loads(record.read_text()) if record.exists() else None
    pairs = {}
    for cell in grid.cells():
        phirl, airl = _swap(cell, "phirl"), _swap(cell, "airl")
        if phirl in groups and airl in groups and groups[phirl]["seeds"] and groups[airl]["seeds"]:
            pairs[phirl.rsplit("/", 1)[0]] = _pair(groups[phirl], groups[airl])
    return {"groups": groups, "pairs": {} if grid.phase else pairs, "curves": curves, **phase}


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


def _with_ci(value: float | None, ci: list[float] | None, spec: str = ".2f") -> str:
    if value is None:
        return "-"
    return format(value, spec) + ("" if ci is None else f" [{ci[0]:{spec}}, {ci[1]:{spec}}]")


def _phase_table(groups: dict[str, Any]) -> list[str]:
    lines = [
        "| group | seeds | success at any step [95% CI] | **success at the end** [95% CI] | "
        "env reward [95% CI] | at the end, per seed | segment ρ (oracle) | potential ρ (oracle) | S>F |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, g in groups.items():
        seeds = f"{g['seeds']}" + (f" (+{g['failed']} failed)" if g["failed"] else "")
        per_seed = ", ".join(
            f"{s['success_at_end']:.2f}" for s in g["per_seed"] if s["success_at_end"] is not None
        )
        ci = g["ci95"]
        lines.append(
            f"| {name} | {seeds} | {_with_ci(g['final_success'], ci['final_success'])} | "
            f"**{_with_ci(g['success_at_end'], ci['success_at_end'])}** | "
            f"{_with_ci(g['env_reward'], ci['env_reward'], '.1f')} | {per_seed} | "
            f"{_fmt(g['segment_rho_oracle'])} | {_fmt(g['potential_rho_oracle'])} | "
            f"{_fmt(g['success_over_failure'])} |"
        )
    return lines


def _comparison_table(comparisons: dict[str, Any]) -> list[str]:
    lines = [
        "| comparison | Δ success at any step [95% CI], Welch p | Δ at the end [95% CI], Welch p | "
        "Δ env reward [95% CI], Welch p |",
        "|---|---|---|---|",
    ]
    for name, pair in comparisons.items():
        cells = [
            f"{_with_ci(pair[m]['difference'], pair[m]['ci95'], '+.1f' if m == 'env_reward' else '+.2f')}, "
            f"p {_fmt(pair[m]['welch_p'], '.3g')}"
            for m in METRICS
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def _clone_table(groups: dict[str, Any]) -> list[str]:
    """Each RL group's final policy against the clone it started from, in at-end success."""
    started = {name: g for name, g in groups.items() if g["clone_seeds"]}
    if not started:
        return []
    lines = [
        "## From the clone",
        "",
        "The clone is evaluated as the final policy is, on the same episodes (cells run before clones were "
        "kept: the curve's evaluation at step 0, the run's evaluation episodes; the last column counts "
        "the seeds evaluated the first way). Not below: final at-end success at least the clone's minus "
        f"{CLONE_TOLERANCE:g}. Holding: every evaluation of the last third of training at or above "
        f"{HOLD_FRACTION:g} of the run's best (at the end).",
        "",
        "| group | clone at the end | final at the end | final − clone [95% CI] | seeds not below their "
        "clone | seeds holding their best | clone evaluated as the final |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, g in started.items():
        lines.append(
            f"| {name} | {_fmt(g['clone_at_end'])} | {_fmt(g['success_at_end'])} | "
            f"{_with_ci(g['from_clone'], g['from_clone_ci95'], '+.2f')} | "
            f"{g['seeds_not_below_clone']}/{g['clone_seeds']} | "
            f"{g['seeds_holding_best']}/{g['clone_seeds']} | {g['clone_as_final_seeds']}/{g['clone_seeds']} |"
        )
    return [*lines, ""]


def _parts_table(groups: dict[str, Any]) -> list[str]:
    """Each learned reward's held-out segment returns split into the potential part and the ``g`` part."""
    split = {name: g for name, g in groups.items() if g["g_over_potential_spread"] is not None}
    if not split:
        return []
    lines = [
        "## Where the segment ρ comes from",
        "",
        "Each held-out segment's return is the potential part `Σ γh' − h` plus the `g` part (the rest); "
        "the segment ρ follows the wider one. ρ is against the oracle's progress gained.",
        "",
        "| group | segment ρ | potential part ρ | `g` part ρ | `g` part's spread / potential part's |",
        "|---|---|---|---|---|",
    ]
    for name, g in split.items():
        lines.append(
            f"| {name} | {_fmt(g['segment_rho_oracle'])} | {_fmt(g['potential_part_rho_oracle'])} | "
            f"{_fmt(g['g_part_rho_oracle'])} | {_fmt(g['g_over_potential_spread'], '.1f')} |"
        )
    return [*lines, ""]


def _tuning_table(tuning: dict[str, Any]) -> list[str]:
    lines = []
    for name, t in tuning.items():
        lines += [
            f"**{name}**: {t['budget']} configurations, ranked by the mean over seeds of "
            f"{', then '.join(t['select'])}; winner: **{t['winner'] or 'not yet (cells missing)'}**",
            "",
            "| configuration | seeds | " + " | ".join(t["select"]) + " |",
            "|---|---|" + "---|" * len(t["select"]),
        ]
        for row in t["ranking"]:
            mark = "**" if row["config"] == t["winner"] else ""
            lines.append(
                f"| {mark}{row['config']}{mark} | {row['seeds']} | "
                + " | ".join(_fmt(m, ".3g") for m in row["means"])
                + " |"
            )
        lines.append("")
    return lines


def _phase_markdown(grid: Grid, results: dict[str, Any]) -> str:
    lines = [
        f"# {'Tuning' if grid.phase == 'tune' else 'Test'} report",
        "",
        f"env {grid.env}, {grid.timesteps} env steps per run after any clone, seeds {grid.seeds}; the final "
        f"policy of each run is evaluated on {grid.episodes} deterministic episodes from evaluation seed "
        f"{grid.eval_seed}. Each figure is the mean over seeds of the per-seed result, with a seed-level "
        "bootstrap 95% interval; comparisons give the difference of the means with its bootstrap interval "
        "and Welch's test over the seed means. Success at the end: the task is done at the episode's last "
        "step (on Lift: the cube is still lifted). Alignment is measured on the held-out set against the "
        "env's oracle progress.",
        "",
    ]
    record = results.get("preregistration")
    if grid.phase == "test":
        lines += [
            f"Pre-registered: the grid was committed at {record['grid_commit']}; its cells ran at "
            f"{record['code_commit']}."
            if record
            else "Pre-registration: no record (no cell has run).",
            "",
        ]
    groups = results["groups"]
    lines += [*_phase_table(groups), "", *_clone_table(groups), *_parts_table(groups)]
    if results.get("tuning"):
        lines += ["## Winners", "", *_tuning_table(results["tuning"])]
    if results["comparisons"]:
        lines += ["## PHIRL against every other group", "", *_comparison_table(results["comparisons"]), ""]
    if results["refused"]:
        lines += ["## Refused cells", ""] + [f"- {path}: {why}" for path, why in results["refused"].items()]
    return "\n".join(lines) + "\n"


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

    columns = [
        c
        for c in ("success_rate", "success_at_end_rate")
        if all(c in r for rs in curves.values() for r in rs)
    ]
    fig, axes = plt.subplots(1, len(columns), figsize=(6.4 * len(columns), 3.6), squeeze=False)
    for ax, column in zip(axes[0], columns, strict=True):
        for group, runs in sorted(curves.items()):
            length = min(len(r["timesteps"]) for r in runs)
            steps = np.asarray(runs[0]["timesteps"][:length])
            values = np.asarray([r[column][:length] for r in runs])
            label = f"{group.rsplit('/', 1)[-1]} ({len(runs)} seeds)"
            (line,) = ax.plot(steps, values.mean(axis=0), label=label)
            ax.fill_between(steps, values.min(axis=0), values.max(axis=0), color=line.get_color(), alpha=0.2)
        what = "success at any step" if column == "success_rate" else "success at the end"
        ax.set(title=f"{name}: {what} (mean, band: min-max over seeds)", xlabel="env steps")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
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
    plots, done = [], set()
    for key, f in files.items():
        name = key.split("@")[0]  # a dataset drawn per seed: its first seed's runs (one held-out set)
        if name in done:
            continue
        done.add(name)
        nets = {}
        for cell in grid.cells():
            run = root / cell.path
            # BC learns no reward; GAIL's reads actions, not the demos' states alone
            has_net = (run / CELL_FILE).exists() and (run / REWARD_FILE).exists() and cell.method != "gail"
            if grid.files_key(cell) == key and cell.method.upper() not in nets and has_net:
                nets[cell.method.upper()] = RewardNet.load(run / REWARD_FILE)
        if not nets or not f.get("heldout_dataset"):
            continue
        data = read_robomimic(f["heldout_dataset"], obs_keys=next(iter(nets.values())).obs_keys)
        out = root / f"reward_along_heldout_{name}.png"
        plot_reward_along_demos(nets, data, load_annotations(f["heldout_annotations"]), out)
        plots.append(out.name)
    return plots


def write_report(grid: Grid, out: str | Path, plots: bool = True) -> dict[str, Any]:
    """Write ``report.md``, ``report.json``, the tables and the plots; returns the results.

    The tables are :func:`~phirl_gym.sweep.tables.write_tables`'; the plots are
    ``curves_<dataset>[_<variant>].png`` and the learned rewards along the held-out demos (``plots=False``:
    none, and the report names none).
    """
    root = Path(out)
    results = collect_results(grid, root)
    drawn = _plots(grid, root, results["curves"]) if plots else []
    report = {
        "grid": {
            "env": grid.env,
            "timesteps": grid.timesteps,
            "episodes": grid.episodes,
            "seeds": grid.seeds,
            "phase": grid.phase,
            "eval_seed": grid.eval_seed,
        },
        "groups": results["groups"],
        "pairs": results["pairs"],
        **{k: results[k] for k in ("comparisons", "refused", "tuning", "preregistration") if k in results},
        "plots": drawn,
        "tables": write_tables(grid, root),
    }
    write_atomic(root / "report.json", json.dumps(report, indent=2))
    text = _phase_markdown(grid, results) if grid.phase else _markdown(grid, results)
    write_atomic(root / "report.md", text + "".join(f"\n![{p}]({p})\n" for p in drawn))
    return report


def _plots(grid: Grid, root: Path, curves: dict[str, list[dict[str, Any]]]) -> list[str]:
    """The learning-curve plots (one per dataset and variant) and the held-out reward plots; their names."""
    by_plot: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(dict)
    for group, runs in curves.items():
        by_plot[group.rsplit("/", 1)[0]][group] = runs
    names = [
        str(_plot(name, runs, root / f"curves_{name.replace('/', '_')}.png").name)
        for name, runs in by_plot.items()
    ]
    return names + _reward_plots(grid, root)


__all__ = ["collect_results", "write_report"]
