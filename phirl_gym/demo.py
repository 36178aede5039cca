"""``phirl demo``: the whole pipeline on a built-in default, in about six minutes on two cores.

1. collect a PH-like dataset (one proficient operator) and an MH-like dataset (six operators of graded
   skill, with failed demos) on PointLift with the scripted operators;
2. annotate 10% of each with simulated annotators (progress at 10 segment boundaries);
3. train PHIRL and AIRL (the same run with the shaping weights at 0) with SAC, the same budget and seed;
4. evaluate every policy with the paper's protocol and print the comparison (Welch's t-test on env reward,
   two-proportion test on success);
5. write plots under ``runs/demo/``: learning curves, and the learned reward and potential along
   annotated demos against their progress.

PointLift stands in for Lift here because the comparison needs trained policies and robosuite steps
at ~80/s on this machine; ``--env lift`` in each command runs the same pipeline on Lift at full scale.
"""

from __future__ import annotations

import functools
import json
import multiprocessing
import shutil
import time
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn
from rich.table import Table

from phirl_gym._core import RewardNet
from phirl_gym.data import atomic_path, load_annotations, read_robomimic
from phirl_gym.data.annotate import annotate
from phirl_gym.data.collect import collect
from phirl_gym.evaluate import compare, evaluate_run, plot_learning_curves, plot_reward_along_demos
from phirl_gym.settings import RunConfig
from phirl_gym.train import train


@dataclass
class DemoSettings:
    """Scale of ``phirl demo`` (the defaults finish in about six minutes on two cores)."""

    out: str = "runs/demo"
    """Output folder."""
    env: str = "pointlift"
    """Environment of the whole pipeline."""
    ph_demos: int = 30
    """Demos of the PH-like dataset (the paper: 200)."""
    mh_demos: int = 60
    """Demos of the MH-like dataset (the paper: 300)."""
    timesteps: int = 30_000
    """Env steps per training run."""
    episodes: int = 50
    """Evaluation episodes (the paper: 50)."""
    seed: int = 0
    """One seed for every stage."""


FULL_SCALE = """At full scale (the paper's setting, hours of compute):
  phirl collect --env lift --preset ph --out data/lift_ph.hdf5 --workers 2
  phirl collect --env lift --preset mh --out data/lift_mh.hdf5 --workers 2
  phirl annotate --dataset data/lift_mh.hdf5 --fraction 0.1 --segments 10 --out data/lift_mh_ann.json
  phirl train --env lift --dataset data/lift_mh.hdf5 --annotations data/lift_mh_ann.json \\
      --method phirl --algo sac --timesteps 1000000 --seed 0 --out runs/lift_mh_phirl
  (the same with --method airl --out runs/lift_mh_airl)
  phirl evaluate runs/lift_mh_phirl --episodes 50 --horizon 300 --seed 0   (and runs/lift_mh_airl)
  phirl compare runs/lift_mh_phirl runs/lift_mh_airl"""


def run_demo(settings: DemoSettings | None = None, console: Console | None = None) -> dict[str, Any]:
    """Run the pipeline; returns every evaluation and comparison (also in ``<out>/summary.json``).

    The four training runs (PHIRL and AIRL on each dataset) run two at a time in worker processes, one per
    core, with a progress bar each. A run whose ``eval.json`` exists is reused, so an interrupted demo
    continues where it stopped.
    """
    s = settings or DemoSettings()
    console = console or Console()
    out = Path(s.out)
    out.mkdir(parents=True, exist_ok=True)
    presets = {"ph": s.ph_demos, "mh": s.mh_demos}
    for preset, n in presets.items():
        data, ann = _dataset_paths(s, preset)
        if not data.exists():
            console.rule(f"{preset.upper()}-like dataset: {n} demos")
            collect(s.env, preset, data, n_demos=n, seed=s.seed, workers=2, progress=console.is_terminal)
        if not ann.exists():
            annotate(data, ann, fraction=0.1, segments=10, annotators=3, seed=s.seed, progress=False)

    methods = ("phirl", "airl")
    runs = {(preset, method): out / f"{preset}_{method}" for preset in presets for method in methods}
    todo = {key: run for key, run in runs.items() if not (run / "eval.json").exists()}
    console.rule(f"training {len(todo)} runs ({s.timesteps} SAC steps each, two at a time)")
    _train_all(s, todo, console)

    summary: dict[str, Any] = {"settings": s.__dict__, "datasets": {}}
    for preset in presets:
        data, ann = _dataset_paths(s, preset)
        evals = {m: json.loads((runs[(preset, m)] / "eval.json").read_text()) for m in methods}
        summary["datasets"][preset] = {
            "phirl": _brief(evals["phirl"]),
            "airl": _brief(evals["airl"]),
            **compare(evals["phirl"], evals["airl"]),
        }
        plot_learning_curves(
            {f"{m.upper()} ({preset.upper()})": runs[(preset, m)] for m in methods},
            out / f"learning_curves_{preset}.png",
        )
        nets = {m.upper(): RewardNet.load(runs[(preset, m)] / "reward.safetensors") for m in methods}
        dataset = read_robomimic(data, obs_keys=nets["PHIRL"].obs_keys)
        plot = out / f"reward_along_demos_{preset}.png"
        plot_reward_along_demos(nets, dataset, load_annotations(ann), plot)

    _print_table(console, summary)
    console.print(f"plots and runs are in {out}/")
    console.print(FULL_SCALE)
    with atomic_path(out / "summary.json") as tmp:
        Path(tmp).write_text(json.dumps(summary, indent=2))
    return summary


def _dataset_paths(s: DemoSettings, preset: str) -> tuple[Path, Path]:
    out = Path(s.out)
    return out / f"{s.env}_{preset}.hdf5", out / f"{s.env}_{preset}_annotations.json"


def _train_all(s: DemoSettings, runs: dict[tuple[str, str], Path], console: Console) -> None:
    """Train and evaluate ``runs`` in two worker processes, showing one progress bar per run."""
    if not runs:
        return
    context = multiprocessing.get_context("spawn")  # robosuite/torch state must not be forked
    with context.Manager() as manager, ProcessPoolExecutor(max_workers=2, mp_context=context) as pool:
        status = manager.dict()
        futures = {}
        for (preset, method), run in runs.items():
            data, ann = _dataset_paths(s, preset)
            config = RunConfig(
                env=s.env,
                dataset=str(data),
                annotations=str(ann),
                method=method,
                algo="sac",
                timesteps=s.timesteps,
                seed=s.seed,
                checkpoint_every=0,
            )
            key = f"{method.upper()} on {preset.upper()}"
            futures[key] = pool.submit(_train_and_evaluate, config, str(run), s.episodes, status, key)
        columns = (
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total} steps"),
            TextColumn("{task.fields[state]}"),
            TimeElapsedColumn(),
        )
        with Progress(*columns, console=console, disable=not console.is_terminal) as bar:
            tasks = {key: bar.add_task(key, total=s.timesteps, state="waiting") for key in futures}
            reported: set[str] = set()
            while len(reported) < len(futures):
                for key, task in tasks.items():
                    _show(bar, task, status.get(key), futures[key])
                    if futures[key].done() and key not in reported:
                        reported.add(key)
                        _print_result(bar.console, key, futures[key])
                time.sleep(0.5)
        for future in futures.values():
            future.result()  # re-raises a worker's error


def _print_result(console: Console, key: str, future: Future) -> None:
    if future.exception() is not None:
        console.print(f"{key}: failed ({future.exception()})")
        return
    evaluation = future.result()
    console.print(
        f"{key}: {evaluation['success_count']}/{evaluation['episodes']} successes, "
        f"env reward {evaluation['env_reward_mean']:.1f}"
    )


def _show(bar: Progress, task: TaskID, state: tuple[int, float | None] | None, future: Future) -> None:
    if future.done():
        label = "failed" if future.exception() else "evaluated"
        bar.update(task, completed=bar.tasks[task].total, state=label)
    elif state is not None:
        steps, success = state
        bar.update(task, completed=steps, state="training" if success is None else f"success {success:.0%}")


def _train_and_evaluate(config: RunConfig, run: str, episodes: int, status: Any, key: str) -> dict[str, Any]:
    """Worker: a fresh training run, then the paper's evaluation of its policy."""
    shutil.rmtree(run, ignore_errors=True)  # a run interrupted before its evaluation starts over
    train(config, run, progress=False, report=functools.partial(_report, status, key))
    return evaluate_run(run, episodes=episodes, seed=config.seed)


def _report(status: Any, key: str, steps: int, success: float | None) -> None:
    status[key] = (steps, success)


def _brief(evaluation: dict[str, Any]) -> dict[str, Any]:
    keys = ("success_count", "success_rate", "env_reward_mean", "env_reward_std", "episodes")
    return {k: evaluation[k] for k in keys}


def _print_table(console: Console, summary: dict[str, Any]) -> None:
    table = Table(
        title=f"PHIRL vs AIRL ({summary['settings']['env']}, SAC, {summary['settings']['timesteps']} steps)"
    )
    for column in (
        "dataset",
        "method",
        "successes",
        "success rate",
        "env reward (mean ± std)",
        "Welch p",
        "success p",
    ):
        table.add_column(column, justify="right")
    for preset, row in summary["datasets"].items():
        for method in ("phirl", "airl"):
            e = row[method]
            tests = [f"{row['welch_p']:.3g}", f"{row['success_p']:.3g}"] if method == "phirl" else ["", ""]
            table.add_row(
                preset.upper(),
                method.upper(),
                f"{e['success_count']}/{e['episodes']}",
                f"{e['success_rate']:.0%}",
                f"{e['env_reward_mean']:.1f} ± {e['env_reward_std']:.1f}",
                *tests,
            )
    console.print(table)
