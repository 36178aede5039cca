"""``phirl demo``: the whole pipeline on a built-in default, in about ten minutes on two cores.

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

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from phirl_gym._core import RewardNet
from phirl_gym.data import load_annotations, read_robomimic
from phirl_gym.data.annotate import annotate
from phirl_gym.data.collect import collect
from phirl_gym.evaluate import compare, evaluate_run, plot_learning_curves, plot_reward_along_demos
from phirl_gym.train import RunConfig, train


@dataclass
class DemoSettings:
    """Scale of ``phirl demo`` (the defaults finish in about ten minutes on two cores)."""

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
    """Run the pipeline; returns every evaluation and comparison (also in ``<out>/summary.json``)."""
    s = settings or DemoSettings()
    console = console or Console()
    out = Path(s.out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {"settings": s.__dict__, "datasets": {}}
    for preset, n in (("ph", s.ph_demos), ("mh", s.mh_demos)):
        data = out / f"{s.env}_{preset}.hdf5"
        ann = out / f"{s.env}_{preset}_annotations.json"
        console.rule(f"{preset.upper()}-like dataset: {n} demos")
        if not data.exists():
            collect(s.env, preset, data, n_demos=n, seed=s.seed, workers=2)
        if not ann.exists():
            annotate(data, ann, fraction=0.1, segments=10, annotators=3, seed=s.seed)
        evals = {}
        for method in ("phirl", "airl"):
            run = out / f"{preset}_{method}"
            if not (run / "eval.json").exists():
                console.print(f"training {method.upper()} on {preset.upper()} ({s.timesteps} steps, SAC)")
                if run.exists():
                    import shutil

                    shutil.rmtree(run)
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
                train(config, run)
                evals[method] = evaluate_run(run, episodes=s.episodes, seed=s.seed)
            else:
                evals[method] = json.loads((run / "eval.json").read_text())
        stats = compare(evals["phirl"], evals["airl"])
        summary["datasets"][preset] = {
            "phirl": _brief(evals["phirl"]),
            "airl": _brief(evals["airl"]),
            **stats,
        }
        plot_learning_curves(
            {f"{m.upper()} ({preset.upper()})": out / f"{preset}_{m}" for m in ("phirl", "airl")},
            out / f"learning_curves_{preset}.png",
        )
        nets = {
            m.upper(): RewardNet.load(out / f"{preset}_{m}" / "reward.safetensors") for m in ("phirl", "airl")
        }
        annotations = load_annotations(ann)
        dataset = read_robomimic(data, obs_keys=next(iter(nets.values())).obs_keys)
        plot_reward_along_demos(nets, dataset, annotations, out / f"reward_along_demos_{preset}.png")

    _print_table(console, summary)
    console.print(f"plots and runs are in {out}/")
    console.print(FULL_SCALE)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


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
