"""The paper's evaluation protocol, the statistics of a comparison, and plots.

Protocol (PHIRL paper, section IV-B): a fixed seed, 50 rounds of 300 steps with the trained policy
acting deterministically; an episode succeeds if the cube is lifted at any step; the environment's
shaped reward is summed per episode. Comparisons use Welch's t-test on the per-episode env rewards
(``scipy.stats.ttest_ind(equal_var=False)``) and a two-proportion z-test on success counts.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from scipy import stats
from stable_baselines3 import PPO, SAC

from phirl_gym.data import atomic_path
from phirl_gym.errors import ConfigError
from phirl_gym.presets import preset
from phirl_gym.run_files import ACTOR_FILE, CLONE_EVAL_FILE, CLONE_FILE, read_run_config, run_choice
from phirl_gym.sac import DemoSAC
from phirl_gym.sac_policy import kept_clone
from phirl_gym.settings import choices


def evaluate_policy(
    policy: Any,
    env: gym.Env | Sequence[gym.Env],
    episodes: int = 50,
    seed: int = 0,
    horizon: int | None = None,
) -> dict[str, Any]:
    """Run ``episodes`` episodes; success = ``info["is_success"]`` at any step.

    ``success_at_end`` is ``info["is_success"]`` at the episode's last step (on Lift: the cube is still
    lifted then).

    Args:
        policy: Anything with SB3's ``predict(obs, deterministic=True)``.
        env: The environment (its own horizon truncates episodes unless ``horizon`` is given), or several
            copies of it: then they run in lockstep, one batched ``predict`` per step, env ``i`` playing
            episodes ``i, i + n, ...`` (a different but equally fixed set of episodes than one env gives).
        episodes: Number of episodes.
        seed: The first reset (of env ``i``: ``seed + i``) is seeded with it; later resets continue the
            generator.
        horizon: Maximum steps per episode.

    Returns:
        Success count and rate, mean and std env reward, and the per-episode values.
    """
    batched = not isinstance(env, gym.Env)
    envs = list(env) if batched else [env]
    tally = _EpisodeTally.zeros(episodes)
    observations = [e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]
    for first in range(0, episodes, len(envs)):
        wave = range(first, min(first + len(envs), episodes))
        active = list(range(len(wave)))
        while active:
            actions = _predict(policy, observations, active, batched)
            still_active = []
            for i, action in zip(active, actions, strict=True):
                observations[i], finished = _step_episode(envs[i], action, wave[i], tally, horizon)
                if not finished:
                    still_active.append(i)
            active = still_active
    return tally.summary(episodes, seed)


@dataclass
class _EpisodeTally:
    """Per-episode env rewards, successes (at any step and at the last step) and lengths."""

    rewards: np.ndarray
    successes: np.ndarray
    at_end: np.ndarray
    lengths: np.ndarray

    @classmethod
    def zeros(cls, episodes: int) -> _EpisodeTally:
        """An empty tally of ``episodes`` episodes."""
        return cls(
            np.zeros(episodes),
            np.zeros(episodes, dtype=bool),
            np.zeros(episodes, dtype=bool),
            np.zeros(episodes, dtype=int),
        )

    def summary(self, episodes: int, seed: int) -> dict[str, Any]:
        """The result of :func:`evaluate_policy` over the ``episodes`` episodes of ``seed``."""
        rewards, successes, at_end = self.rewards, self.successes, self.at_end
        return {
            "episodes": episodes,
            "seed": seed,
            "success_count": int(successes.sum()),
            "success_rate": float(successes.mean()),
            "success_at_end_count": int(at_end.sum()),
            "success_at_end_rate": float(at_end.mean()),
            "env_reward_mean": float(rewards.mean()),
            "env_reward_std": float(np.std(rewards, ddof=1)) if episodes > 1 else 0.0,
            "episode_env_rewards": rewards.tolist(),
            "episode_successes": successes.tolist(),
            "episode_successes_at_end": at_end.tolist(),
            "episode_lengths": self.lengths.tolist(),
        }


def _predict(policy: Any, observations: list[Any], active: list[int], batched: bool) -> Any:
    """The deterministic actions of the active envs: one batched ``predict``, or one for the single env."""
    if batched:
        actions, _ = policy.predict(np.stack([observations[i] for i in active]), deterministic=True)
        return actions
    return [policy.predict(observations[0], deterministic=True)[0]]


def _step_episode(
    env: gym.Env, action: Any, episode: int, tally: _EpisodeTally, horizon: int | None
) -> tuple[Any, bool]:
    """Apply ``action`` and tally it for ``episode``; the next observation and whether the episode ended.

    An ended episode's env is reset, so the observation is then the first of its next episode.
    """
    observation, reward, terminated, truncated, info = env.step(action)
    tally.rewards[episode] += float(info.get("env_reward", reward))
    tally.at_end[episode] = bool(info.get("is_success", False))
    tally.successes[episode] |= tally.at_end[episode]
    tally.lengths[episode] += 1
    if terminated or truncated or (horizon is not None and tally.lengths[episode] >= horizon):
        return env.reset()[0], True
    return observation, False


def evaluate_run(
    run: str | os.PathLike[str],
    episodes: int = 50,
    horizon: int | None = None,
    seed: int = 0,
    clone: bool = False,
) -> dict[str, Any]:
    """Evaluate a run's ``policy.zip`` with the paper's protocol and write ``eval.json`` into the run.

    Args:
        run: Run directory written by ``phirl train``.
        episodes: Episodes (the paper: 50).
        horizon: Steps per episode (the paper: 300; default the run's env horizon).
        seed: Evaluation seed.
        clone: Evaluate the actor the run started from after its behaviour cloning (``clone.safetensors``)
            instead of the final policy, into ``eval_clone.json``.

    Returns:
        The evaluation (also in ``<run>/eval.json``, or ``eval_clone.json``).

    Raises:
        ConfigError: Not a finished run, or (``clone``) a run that kept no clone.
    """
    run_dir = Path(run)
    config = read_run_config(run_dir)
    if clone and not (run_dir / CLONE_FILE).exists():
        why = "the run cloned no demos, or ran before clones were kept"
        raise ConfigError(f"{run_dir}: no {CLONE_FILE} ({why})")
    algo_name, env_name, method = (
        run_choice(config, run_dir, name, choices()[name]) for name in ("algo", "env", "method")
    )
    env_horizon = horizon if horizon is not None else config.get("horizon")
    kwargs = {} if env_horizon is None else {"horizon": env_horizon}
    env = gym.make(preset(env_name).env_id, **kwargs)
    model = _load_policy(run_dir, config, algo_name, env, CLONE_FILE if clone else None)
    try:
        result = evaluate_policy(model, env, episodes=episodes, seed=seed, horizon=env_horizon)
    finally:
        env.close()
    result.update({"run": str(run_dir), "method": method, "algo": algo_name, "env": env_name})
    if clone:
        result["policy"] = "clone"
    with atomic_path(run_dir / (CLONE_EVAL_FILE if clone else "eval.json")) as tmp:
        tmp.write_text(json.dumps(result, indent=2))
    return result


def _load_policy(
    run_dir: Path, config: dict[str, Any], algo_name: str, env: gym.Env, actor: str | None = None
) -> Any:
    """The run's ``policy.zip``, or a SAC actor rebuilt from ``actor.safetensors`` and the stored config.

    ``actor`` names another actor file of the run to rebuild instead (the clone's).
    """
    policy_path, actor_path = run_dir / "policy.zip", run_dir / (actor or ACTOR_FILE)
    if policy_path.exists() and actor is None:
        return (SAC if algo_name == "sac" else PPO).load(policy_path, device="cpu")
    if algo_name != "sac" or not actor_path.exists():
        raise ConfigError(f"{run_dir}: no policy.zip (has the run finished?)")
    kwargs = config.get("algo_kwargs") or {}
    model = DemoSAC("MlpPolicy", env, buffer_size=1, policy_kwargs=kwargs.get("policy_kwargs"), device="cpu")
    try:
        state = load_file(actor_path)
        parts = _acting_parts(model)
        for prefix, module in parts.items():
            own = {k[len(prefix) :]: v for k, v in state.items() if _owner(k, parts) == prefix}
            module.load_state_dict(own)
    except (OSError, RuntimeError, SafetensorError) as err:
        raise ConfigError(f"{actor_path}: not this run's actor ({str(err).splitlines()[0]})") from None
    return model


def _acting_parts(model: SAC) -> dict[str, torch.nn.Module]:
    """What the final policy acts with, by its keys' prefix in the actor file.

    The actor (no prefix); with the clone's proposals also the clone (``clone_actor.``) and the critic
    (``critic.``).
    """
    parts: dict[str, torch.nn.Module] = {"": model.actor}
    clone = kept_clone(model.policy)
    if clone is not None:
        parts.update({"clone_actor.": clone, "critic.": model.critic})
    return parts


def _owner(key: str, parts: dict[str, torch.nn.Module]) -> str:
    """The prefix of the part a key of the actor file belongs to ("" for the actor's own keys)."""
    return next((prefix for prefix in parts if prefix and key.startswith(prefix)), "")


def save_actor(model: SAC, path: Path) -> None:
    """Write what SAC's final policy acts with to ``path`` (safetensors), atomically.

    That is the actor's weights; a policy that lets the critic choose the clone's action
    (``policy_kwargs.clone_choice``) also writes the clone's (``clone_actor.*``) and the critic's
    (``critic.*``).
    """
    tensors = {
        prefix + k: v.detach().contiguous()
        for prefix, module in _acting_parts(model).items()
        for k, v in module.state_dict().items()
    }
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp))


def two_proportion_test(successes_a: int, n_a: int, successes_b: int, n_b: int) -> tuple[float, float]:
    """Two-sided two-proportion z-test with pooled variance; returns (z, p). p = 1 when both are 0 or 1."""
    pooled = (successes_a + successes_b) / (n_a + n_b)
    se = math.sqrt(pooled * (1 - pooled) * (1 / n_a + 1 / n_b))
    if se == 0.0:
        return 0.0, 1.0
    z = (successes_a / n_a - successes_b / n_b) / se
    return z, float(2 * stats.norm.sf(abs(z)))


def compare(eval_a: dict[str, Any], eval_b: dict[str, Any]) -> dict[str, float]:
    """Welch's t-test on per-episode env rewards and a two-proportion test on success."""
    a, b = np.asarray(eval_a["episode_env_rewards"]), np.asarray(eval_b["episode_env_rewards"])
    if np.ptp(np.concatenate([a, b])) == 0.0:
        t, p = 0.0, 1.0
    else:
        welch = stats.ttest_ind(a, b, equal_var=False)
        t, p = float(welch.statistic), float(welch.pvalue)
    z, p_success = two_proportion_test(eval_a["success_count"], len(a), eval_b["success_count"], len(b))
    return {"welch_t": t, "welch_p": p, "success_z": z, "success_p": p_success}


def load_eval(run: str | os.PathLike[str]) -> dict[str, Any]:
    """A run's ``eval.json`` (ConfigError if it has not been evaluated)."""
    path = Path(run) / "eval.json"
    if not path.exists():
        raise ConfigError(f"{run}: no eval.json; run `phirl evaluate {run}` first")
    return json.loads(path.read_text())


def comparison_table(name_a: str, eval_a: dict[str, Any], name_b: str, eval_b: dict[str, Any]) -> str:
    """Plain-text side-by-side table with the test results."""
    s = compare(eval_a, eval_b)
    rows = [
        ("", name_a, name_b),
        ("episodes", str(eval_a["episodes"]), str(eval_b["episodes"])),
        ("successes", str(eval_a["success_count"]), str(eval_b["success_count"])),
        ("success rate", f"{eval_a['success_rate']:.0%}", f"{eval_b['success_rate']:.0%}"),
        ("env reward mean", f"{eval_a['env_reward_mean']:.2f}", f"{eval_b['env_reward_mean']:.2f}"),
        ("env reward std", f"{eval_a['env_reward_std']:.2f}", f"{eval_b['env_reward_std']:.2f}"),
    ]
    width = max(len(r[0]) for r in rows) + 2
    col = max(len(c) for r in rows for c in r[1:]) + 2
    lines = [f"{r[0]:<{width}}{r[1]:>{col}}{r[2]:>{col}}" for r in rows]
    lines.append(f"Welch's t-test on env reward: t = {s['welch_t']:.2f}, p = {s['welch_p']:.3g}")
    lines.append(f"two-proportion z-test on success: z = {s['success_z']:.2f}, p = {s['success_p']:.3g}")
    return "\n".join(lines)


def _read_metrics(path: Path) -> dict[str, np.ndarray]:
    import csv

    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    keys = rows[0].keys() if rows else []
    return {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows]) for k in keys}


def plot_reward_along_demos(
    reward_nets: dict[str, Any],
    dataset: Any,
    annotations: Any,
    out: str | os.PathLike[str],
    max_demos: int = 3,
) -> Path:
    """Learned reward ``g`` (cumulative) and potential ``h`` along annotated demos, against progress.

    Args:
        reward_nets: Label -> :class:`~phirl_gym.RewardNet`.
        dataset: The :class:`~phirl_gym.data.RobomimicDataset` the annotations refer to.
        annotations: The :class:`~phirl_gym.data.AnnotationSet`.
        out: PNG path.
        max_demos: How many annotated demos to draw.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(annotations.demos)[:max_demos]
    fig, axes = plt.subplots(len(names), 2, figsize=(10, 2.8 * len(names)), squeeze=False)
    for row, name in enumerate(names):
        any_net = next(iter(reward_nets.values()))
        states = dataset.demo_states(name, any_net.obs_keys)
        b, p = annotations.boundaries(name), annotations.progress(name)
        for label, net in reward_nets.items():
            g, h = net.reward(states[:-1]), net.potential(states)
            cum = np.concatenate([[0.0], np.cumsum(g)])
            axes[row, 0].plot(cum - cum[b[0]], label=f"{label}: cumulative g")
            axes[row, 1].plot(h - h[b[0]], label=f"{label}: h - h(s_0)")
        for ax in axes[row]:
            twin = ax.twinx()
            twin.plot(b, p, "k--o", markersize=3, label="progress")
            twin.set_ylim(-5, 105)
            twin.set_ylabel("progress")
            ax.set_xlabel(f"{name}: step")
            ax.grid(alpha=0.3)
        axes[row, 0].legend(fontsize=7, loc="upper left")
        axes[row, 1].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return Path(out)
