"""Overhead of PHIRL on SB3 training in robosuite Lift, measured in one run.

For PPO and for SAC: env steps per second of training with the env reward, against the same training
(same algorithm, seed and budget) with the PHIRL VecEnv wrapper, the callback (one round per rollout for
PPO, every ``update_every`` steps for SAC) and, for SAC, the relabelling replay buffer. The reward net is
the default (256, 256). Each repeat uses its own seed for both runs of its pair, alternating them; the
overhead is the median of the pairs' ratios. Speeds are per CPU second of this process (``process_time``),
so other load on the machine does not count; ``--wall`` uses wall time instead. Different seeds matter:
once the rewards differ the two runs' trajectories differ, and robosuite's cost per step depends on
contacts, so one seed's pair carries a bias that repeating it cannot average out (measured here: PPO
pairs from -5% to +20%). ``overhead_<algo>_attributed`` avoids that: inside each PHIRL run, the CPU time
of PHIRL's own code (the VecEnv wrapper without the env step it wraps, the callback's hooks, the replay
buffer's relabelling without SB3's sampling) over the rest of the run.

Usage: python benches/bench_loop.py [--json] [--ppo-steps N] [--sac-steps N] [--repeats R] [--wall]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import time
from collections.abc import Callable
from typing import Any
from unittest import mock

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import phirl_gym  # noqa: F401  (registers the environments)
from phirl_gym import AnnotatedDemo, Trainer, TrainerConfig
from phirl_gym.callbacks import ExpertData, PHIRLReplayBuffer, PPOPHIRLCallback, SACPHIRLCallback
from phirl_gym.overlap import TrainWhileStepping
from phirl_gym.wrappers import PHIRLVecReward

ENV = "phirl_gym/Lift-v0"


def synthetic_expert(obs_dim: int, rng: np.random.Generator) -> tuple[ExpertData, list[AnnotatedDemo]]:
    obs = rng.standard_normal((2000, obs_dim)).astype(np.float32)
    expert = ExpertData(obs, rng.uniform(-1, 1, (2000, 7)), obs + 0.01, np.zeros(2000))
    demos = [
        AnnotatedDemo(obs[i * 61 : (i + 1) * 61], np.arange(0, 61, 6), np.linspace(0, 100, 11))
        for i in range(20)
    ]
    return expert, demos


class PhirlClock:
    """Seconds spent in PHIRL's own code while patched in (``with PhirlClock() as clock``).

    ``clock`` is CPU time by default.
    """

    #: (class, method, the SB3 calls it wraps): the wrapped calls' time is not PHIRL's.
    OUTER = (
        (
            PHIRLVecReward,
            "step_wait",
            ((DummyVecEnv, "step_wait"), (SubprocVecEnv, "step_wait"), (TrainWhileStepping, "step_wait")),
        ),
        (PHIRLReplayBuffer, "_get_samples", ((ReplayBuffer, "_get_samples"),)),
        (SACPHIRLCallback, "_on_step", ()),
        (PPOPHIRLCallback, "_on_rollout_end", ()),
    )

    def __init__(self, clock: Callable[[], float] = time.process_time) -> None:
        self.clock = clock
        self.seconds = 0.0
        self._stack = contextlib.ExitStack()
        self._depth = 0

    def _timed(self, method: Callable[..., Any], sign: float) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if sign < 0 and self._depth == 0:  # an SB3 call outside PHIRL's code: not ours to count
                return method(*args, **kwargs)
            depth = self._depth
            self._depth = depth + 1 if sign > 0 else 0  # inside an SB3 call, PHIRL's code counts afresh
            start = self.clock()
            try:
                return method(*args, **kwargs)
            finally:
                self.seconds += sign * (self.clock() - start)
                self._depth = depth

        return wrapper

    def __enter__(self) -> PhirlClock:
        for cls, name, inner in self.OUTER:
            self._stack.enter_context(mock.patch.object(cls, name, self._timed(getattr(cls, name), 1.0)))
            for inner_cls, inner_name in inner:
                timed = self._timed(getattr(inner_cls, inner_name), -1.0)
                self._stack.enter_context(mock.patch.object(inner_cls, inner_name, timed))
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()


def run(algo: str, steps: int, with_phirl: bool, seed: int = 0, wall: bool = False) -> tuple[float, float]:
    """Env steps per (CPU or wall) second of one training run, and the share of PHIRL's own code."""
    venv = make_vec_env(ENV, n_envs=1, seed=seed)
    kwargs: dict = {"seed": seed}
    if algo == "ppo":
        kwargs.update(n_steps=steps // 2, batch_size=64, n_epochs=2)
    else:
        kwargs.update(learning_starts=steps // 4, batch_size=256)
    callback = None
    if with_phirl:
        expert, demos = synthetic_expert(venv.observation_space.shape[0], np.random.default_rng(seed))
        trainer = Trainer(venv.observation_space.shape[0], TrainerConfig(seed=seed))
        trainer.add_annotated_demos(demos)
        venv = PHIRLVecReward(venv, trainer)
        if algo == "sac":
            kwargs["replay_buffer_class"] = PHIRLReplayBuffer
            callback = SACPHIRLCallback(trainer, expert, update_every=500, policy_window=5000)
        else:
            callback = PPOPHIRLCallback(trainer, expert)
    model = (PPO if algo == "ppo" else SAC)("MlpPolicy", venv, **kwargs)
    clock = time.perf_counter if wall else time.process_time
    with PhirlClock() as phirl:
        start = clock()
        model.learn(steps, callback=callback)
        elapsed = clock() - start
    venv.close()
    return steps / elapsed, phirl.seconds / (elapsed - phirl.seconds)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--ppo-steps", type=int, default=2048)
    parser.add_argument("--sac-steps", type=int, default=1200)
    parser.add_argument("--repeats", type=int, default=3, help="pairs of runs, seeds 0..R-1")
    parser.add_argument("--wall", action="store_true", help="wall-clock instead of CPU time")
    args = parser.parse_args()
    torch.set_num_threads(1)
    result: dict[str, Any] = {}
    for algo, steps in (("ppo", args.ppo_steps), ("sac", args.sac_steps)):
        base, phirl, attributed = [], [], []
        for seed in range(args.repeats):
            base.append(run(algo, steps, with_phirl=False, seed=seed, wall=args.wall)[0])
            speed, share = run(algo, steps, with_phirl=True, seed=seed, wall=args.wall)
            phirl.append(speed)
            attributed.append(share)
        result[f"steps_per_s_{algo}_env_reward"] = statistics.median(base)
        result[f"steps_per_s_{algo}_phirl"] = statistics.median(phirl)
        overheads = [b / p - 1.0 for b, p in zip(base, phirl, strict=True)]
        result[f"overhead_{algo}"] = statistics.median(overheads)
        result[f"overhead_{algo}_per_seed"] = overheads
        result[f"overhead_{algo}_attributed"] = statistics.median(attributed)
    if args.json:
        print(json.dumps(result))
        return
    for algo in ("ppo", "sac"):
        overhead = result[f"overhead_{algo}"]
        base = result[f"steps_per_s_{algo}_env_reward"]
        phirl = result[f"steps_per_s_{algo}_phirl"]
        print(
            f"{algo.upper()}: env reward {base:.1f} steps/s, PHIRL {phirl:.1f} steps/s, "
            f"overhead {overhead:+.1%} (per seed: "
            + ", ".join(f"{o:+.1%}" for o in result[f"overhead_{algo}_per_seed"])
            + f"); PHIRL's own code {result[f'overhead_{algo}_attributed']:.1%} of the rest"
        )


if __name__ == "__main__":
    main()
