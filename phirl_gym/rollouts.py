"""``phirl rollouts``: save a training run's policy rollouts as a dataset that a person can label.

This is the first half of PHIRL's online step (Algorithm 1, line 10) with people instead of the
simulated annotators of :class:`~phirl_gym.periodic.OnlineAnnotationCallback`: the run's current policy
plays episodes, they are written as a robomimic HDF5 file with simulator states, someone labels their
progress (``phirl annotate`` for simulated annotators, ``phirl label`` for people), and
``phirl train --resume --online-demos FILE LABELS`` hands the labelled rollouts to the run
(:attr:`~phirl_gym.settings.RunConfig.online.demos`).

* **Policy**: the run's latest. When the run's checkpoint (:func:`~phirl_gym.checkpoints.load_checkpoint`)
  is further along than its ``policy.zip`` (or there is no ``policy.zip``: a run interrupted during
  training, to be resumed with the labels), the checkpoint's policy; otherwise ``policy.zip``.
* **Episodes**: in a separate env of the run's kind and horizon
  (:func:`~phirl_gym.periodic.make_eval_env`), each to the horizon (or termination). Actions are
  sampled by default, as in training and in the online step; ``deterministic=True`` takes the policy's
  mean action instead. Episode ``i`` resets with a seed derived from ``(seed, i)`` and the policy's
  sampling is seeded from ``seed``, so the same seed gives the same file.
* **File**: ``phirl collect``'s layout (:class:`~phirl_gym.data.collect.EpisodeRecorder` and
  :func:`~phirl_gym.data.collect.write_demos`: ``states``, the per-demo ``final_state``, ``env_args``,
  ``model_file``; no masks), written atomically, so ``phirl annotate``, ``phirl inspect`` and
  :func:`~phirl_gym.data.read_robomimic` read it. Demo attributes: ``source`` (``"rollout"``), ``run``
  (the run directory), ``policy`` (the policy file played), ``timesteps`` (the policy's env steps),
  ``deterministic``, ``success`` (the success condition holds at the last state), ``first_success``
  (steps until success first held, -1 if never) and ``seed`` (the env reset seed).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm

from phirl_gym.checkpoints import load_checkpoint
from phirl_gym.data.collect import (
    EpisodeRecorder,
    RecordedDemo,
    check_output_path,
    derive_seed,
    progress_bar,
    write_demos,
)
from phirl_gym.errors import ConfigError
from phirl_gym.periodic import make_eval_env
from phirl_gym.run_files import CONFIG_FILE, read_run_config, run_choice
from phirl_gym.settings import RunConfig, choices

#: Mixed into the episode seeds, apart from the other seed streams derived from the same seed.
ROLLOUT_SEED_TAG = 0x0B011

#: ``on_step(action, reward, info)``: :class:`~phirl_gym.data.collect.EpisodeRecorder`'s protocol.
OnStep = Callable[[Any, float | None, dict[str, Any] | None], None]


@dataclass
class RolloutSummary:
    """What :func:`save_rollouts` wrote.

    Attributes:
        path: The dataset file.
        run: The run directory.
        policy: The policy file that played.
        timesteps: The policy's env steps of training.
        n_demos: Episodes written.
        successes: Episodes whose last state is a success.
        total_steps: Sum of the episode lengths.
        seconds: Wall time (playing and writing).
    """

    path: Path
    run: Path
    policy: Path
    timesteps: int
    n_demos: int
    successes: int
    total_steps: int
    seconds: float


def load_latest_policy(run_dir: Path, algo: type[BaseAlgorithm]) -> tuple[BaseAlgorithm, Path]:
    """The run's latest policy and its file: the checkpoint's when further along than ``policy.zip``.

    Args:
        run_dir: Run directory of ``phirl train``.
        algo: The run's SB3 algorithm class.

    Raises:
        ConfigError: The run has neither a ``policy.zip`` nor a checkpoint.
    """
    files = [run_dir / "policy.zip"]
    checkpoint = load_checkpoint(run_dir)
    if checkpoint is not None:
        files.append(checkpoint.folder / "policy.zip")
    found = [(algo.load(path, device="cpu"), path) for path in files if path.exists()]
    if not found:
        raise ConfigError(f"{run_dir}: no policy.zip and no checkpoint (has the run trained yet?)")
    return max(found, key=lambda pair: pair[0].num_timesteps)  # ties: the first, policy.zip


def read_stored_config(run_dir: Path) -> RunConfig:
    """A run's ``config.json`` as a :class:`~phirl_gym.settings.RunConfig` (env and algo checked).

    Raises:
        ConfigError: Not a run directory, or a bad stored field (naming the file and the field).
    """
    data = read_run_config(run_dir)
    for name in ("env", "algo"):
        run_choice(data, run_dir, name, choices()[name])
    try:
        return RunConfig.from_stored(data)
    except ConfigError as err:
        raise ConfigError(f"{run_dir / CONFIG_FILE}: {err}") from None


def play_episode(
    env: Any, policy: BaseAlgorithm, seed: int, deterministic: bool, on_step: OnStep
) -> dict[str, Any]:
    """One episode of ``policy`` from ``env.reset(seed=seed)`` to termination or truncation.

    Args:
        env: A gymnasium env whose observations the policy reads.
        policy: Anything with SB3's ``predict``.
        seed: Seed of the reset.
        deterministic: Take the policy's mean action instead of sampling.
        on_step: Called with ``(None, None, None)`` after the reset and ``(action, reward, info)`` after
            each step.

    Returns:
        ``success`` (``info["is_success"]`` of the last step) and ``first_success`` (the number of steps
        after which it first held, -1 if never).
    """
    obs, _ = env.reset(seed=int(seed))
    on_step(None, None, None)
    first_success, steps, success, done = -1, 0, False, False
    while not done:
        action, _ = policy.predict(obs, deterministic=deterministic)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        on_step(action, float(reward), info)
        success = bool(info.get("is_success", False))
        if success and first_success < 0:
            first_success = steps
        done = bool(terminated or truncated)
    return {"success": success, "first_success": first_success}


def _record_episodes(
    env: Any, policy: BaseAlgorithm, attrs: dict[str, Any], episodes: int, seed: int, progress: bool
) -> list[RecordedDemo]:
    """Play and record ``episodes`` episodes (demo ``i`` seeded from ``(seed, i)``)."""
    model_file = env.unwrapped.model_xml()
    recorded: list[RecordedDemo] = []
    successes = 0
    with progress_bar(progress) as bar, torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        task = bar.add_task(f"rollouts {attrs['run']}", total=episodes, successes=0)
        for i in range(episodes):
            env_seed = derive_seed(seed, ROLLOUT_SEED_TAG, i)
            recorder = EpisodeRecorder(env)
            result = play_episode(env, policy, env_seed, bool(attrs["deterministic"]), recorder)
            recorded.append(recorder.record(f"demo_{i}", model_file, {**attrs, **result, "seed": env_seed}))
            successes += result["success"]
            bar.update(task, advance=1, successes=successes)
    return recorded


def save_rollouts(
    run: str | os.PathLike[str],
    out: str | os.PathLike[str],
    episodes: int,
    seed: int = 0,
    deterministic: bool = False,
    progress: bool = True,
) -> RolloutSummary:
    """Play ``episodes`` episodes of a run's latest policy and write them as a dataset to label.

    Args:
        run: Run directory of ``phirl train``.
        out: Destination ``.hdf5`` file (written atomically; replaced if it exists).
        episodes: Episodes to play (``>= 1``).
        seed: Seed of the episodes and of the policy's sampling.
        deterministic: Take the policy's mean action instead of sampling.
        progress: Show a rich progress bar (only when stderr is a terminal).

    Returns:
        A :class:`RolloutSummary`.

    Raises:
        ConfigError: ``run`` is no training run or has no policy yet, ``episodes`` < 1, or a bad ``out``.
    """
    if int(episodes) < 1:
        raise ConfigError(f"episodes: must be >= 1, got {episodes}")
    start = time.perf_counter()
    run_dir, target = Path(run), Path(out)
    check_output_path(target)
    config = read_stored_config(run_dir)
    policy, policy_file = load_latest_policy(run_dir, SAC if config.algo == "sac" else PPO)
    attrs = {
        "source": "rollout",
        "run": str(run_dir),
        "policy": str(policy_file),
        "timesteps": int(policy.num_timesteps),
        "deterministic": bool(deterministic),
    }
    env = make_eval_env(config)
    try:
        recorded = _record_episodes(env, policy, attrs, int(episodes), int(seed), progress)
        env_args = env.unwrapped.env_args()
    finally:
        env.close()
    write_demos(target, recorded, env_args)
    return RolloutSummary(
        path=target,
        run=run_dir,
        policy=policy_file,
        timesteps=attrs["timesteps"],
        n_demos=len(recorded),
        successes=sum(bool(r.demo.attrs["success"]) for r in recorded),
        total_steps=sum(r.demo.num_samples for r in recorded),
        seconds=time.perf_counter() - start,
    )


__all__ = ["RolloutSummary", "load_latest_policy", "play_episode", "read_stored_config", "save_rollouts"]
