"""Throughput of `phirl train --env lift` on this machine, against plain SB3 SAC, measured in one run.

Both runs use Lift's defaults (:mod:`phirl_gym.settings`): ``n_envs`` training envs, each in its own
process with ``subproc_envs``, and SAC at ``updates_per_step`` gradient steps per env step. The PHIRL
run is :func:`phirl_gym.train.train` itself on a small scripted PH dataset (10% annotated, no
evaluations or checkpoints); the baseline is SB3's SAC with the same envs, schedule and networks on
robosuite's own reward. Speeds are env steps per wall-clock second between ``--warmup`` steps (past
SAC's ``learning_starts``) and the end, so a quiet machine matters; pairs of runs alternate and the
figures are the medians over ``--repeats`` pairs. ``phirl_share`` is the wall time inside PHIRL's own
code (the reward wrapper without the env step it wraps, the callback, the replay buffer's relabelling
without SB3's sampling) over the measured window of the PHIRL run. Lift's demo use (the clone, the BC
term, demos in every batch) belongs to SAC, not to PHIRL, and plain SB3 SAC has none, so both runs go
without it; ``--demo-use`` keeps Lift's in the PHIRL run, to see what a default run costs.

``--config JSON`` sets RunConfig fields for both runs, e.g. a fine-tuning candidate's
(``'{"algo_kwargs": {"critic_subset": 2, "policy_kwargs": {"n_critics": 10}}}'``), so its cost in
gradient time shows in both speeds.

Usage: python benches/bench_lift.py [--json] [--steps N] [--warmup N] [--repeats R] [--threads T]
    [--serial] [--updates-per-step U] [--demo-use] [--config JSON]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from stable_baselines3.common.callbacks import BaseCallback

from bench_loop import PhirlClock
from phirl_gym.data.annotate import annotate
from phirl_gym.data.collect import collect
from phirl_gym.overlap import TrainWhileStepping
from phirl_gym.sac import DemoSAC
from phirl_gym.settings import RunConfig
from phirl_gym.train import make_env, resolve, train


class StepTimes(BaseCallback):
    """Wall time at every ``every`` env steps (the ``report`` of ``train`` gives the same for PHIRL)."""

    def __init__(self, every: int = 500) -> None:
        super().__init__()
        self.every, self.times = every, []

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every < self.training_env.num_envs:
            self.times.append((self.num_timesteps, time.perf_counter()))
        return True


def rate(times: list[tuple[int, float]], warmup: int) -> float:
    """Env steps per second from the first time at or past ``warmup`` to the last."""
    window = [(steps, t) for steps, t in times if steps >= warmup]
    (first, start), (last, end) = window[0], window[-1]
    return (last - first) / (end - start)


def phirl_run(config: RunConfig, out: Path, warmup: int) -> tuple[float, float]:
    """Steps per second of a PHIRL training run and PHIRL's share of its measured window."""
    times: list[tuple[int, float]] = []
    marks: list[float] = []

    def report(steps: int, _: float | None) -> None:
        times.append((steps, time.perf_counter()))
        if steps >= warmup and not marks:
            marks.append(clock.seconds)

    with PhirlClock(time.perf_counter) as clock:
        train(config, out, progress=False, report=report)
    window = [t for steps, t in times if steps >= warmup]
    return rate(times, warmup), (clock.seconds - marks[0]) / (window[-1] - window[0])


def sac_run(config: RunConfig, warmup: int) -> float:
    """Steps per second of SB3's SAC on robosuite's reward with the same envs and schedule."""
    config = resolve(config)
    torch.set_num_threads(config.loop.torch_threads)
    venv = TrainWhileStepping(make_env(config)) if config.loop.overlap_updates else make_env(config)
    train_freq, gradient_steps = config.sac_schedule()
    # SB3's SAC with nothing added but the same overlapped updates (DemoSAC without a BC term or hold)
    schedule = {"train_freq": train_freq, "gradient_steps": gradient_steps}
    model = DemoSAC("MlpPolicy", venv, seed=config.seed, **schedule, **config.algo_kwargs)
    times = StepTimes()
    model.learn(config.timesteps, callback=times)
    venv.close()
    return rate(times.times, warmup)


def dataset(folder: Path) -> tuple[str, str]:
    """A small scripted Lift PH dataset, 10% annotated."""
    data, ann = folder / "ph.hdf5", folder / "ph_annotations.json"
    collect("lift", "ph", data, n_demos=20, seed=0, workers=2, progress=False)
    annotate(data, ann, fraction=0.1, seed=0, progress=False)
    return str(data), str(ann)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--steps", type=int, default=5000, help="env steps per run")
    parser.add_argument("--warmup", type=int, default=2000, help="steps before the measured window")
    parser.add_argument("--repeats", type=int, default=2, help="pairs of runs")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: Lift's)")
    parser.add_argument("--serial", action="store_true", help="gradient steps after the env step")
    parser.add_argument("--updates-per-step", type=float, default=None, help="default: Lift's")
    parser.add_argument("--demo-use", action="store_true", help="the PHIRL run keeps Lift's demo use")
    parser.add_argument("--config", type=json.loads, default={}, help="RunConfig fields for both runs")
    args = parser.parse_args()
    result: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        data, ann = dataset(Path(tmp))
        base = RunConfig.of(
            env="lift", dataset=data, annotations=ann, timesteps=args.steps, eval_every=0,
            eval_episodes=1, checkpoint_every=0, **args.config,
        )  # fmt: skip
        if not args.demo_use:
            base = base.replace(bc_steps=0, bc_weight=0.0, demo_batch_fraction=0.0)
        if args.threads is not None:
            base = base.replace(torch_threads=args.threads)
        if args.updates_per_step is not None:
            base = base.replace(updates_per_step=args.updates_per_step)
        if args.serial:
            base = base.replace(overlap_updates=False)
        sac, phirl, share = [], [], []
        for repeat in range(args.repeats):
            sac.append(sac_run(base, args.warmup))
            speed, part = phirl_run(base, Path(tmp) / f"run{repeat}", args.warmup)
            phirl.append(speed)
            share.append(part)
    resolved = resolve(base)
    result = {
        "n_envs": resolved.loop.n_envs,
        "subproc_envs": resolved.loop.subproc_envs,
        "updates_per_step": resolved.loop.updates_per_step,
        "torch_threads": resolved.loop.torch_threads,
        "overlap_updates": resolved.loop.overlap_updates,
        "demo_use": args.demo_use,
        "config": args.config,
        "steps_per_s_sac_env_reward": statistics.median(sac),
        "steps_per_s_phirl": statistics.median(phirl),
        "ratio": statistics.median(p / s for p, s in zip(phirl, sac, strict=True)),
        "phirl_share": statistics.median(share),
    }
    if args.json:
        print(json.dumps(result))
        return
    print(
        f"Lift, {result['n_envs']} envs (subprocess: {result['subproc_envs']}), "
        f"{result['updates_per_step']} gradient steps per env step (during the env step: "
        f"{result['overlap_updates']}), {result['torch_threads']} torch threads: "
        f"PHIRL + SAC {result['steps_per_s_phirl']:.1f} env steps/s, plain SAC "
        f"{result['steps_per_s_sac_env_reward']:.1f} (ratio {result['ratio']:.2f}); "
        f"PHIRL's own code {result['phirl_share']:.1%} of the PHIRL run's time"
    )


if __name__ == "__main__":
    main()
