"""Wrappers that replace an environment's reward with a learned PHIRL reward.

- :class:`PHIRLReward`: a gymnasium wrapper serving a fixed :class:`~phirl_gym.RewardNet` (deployment,
  evaluation, reuse of a learned reward anywhere).
- :class:`PHIRLVecReward`: an SB3 ``VecEnvWrapper`` used during training. It computes the rewards of all
  sub-environments in one Rust call per step from the live :class:`~phirl_gym.Trainer` (so the reward
  follows every update) and records the transitions the callbacks need.

Both keep the environment's own reward in ``info["env_reward"]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from phirl_gym._core import RewardNet, Trainer
from phirl_gym.errors import ShapeError

RewardKind = Literal["f", "g"]
RewardSource = RewardNet | Trainer


def _env_obs_keys(env: gym.Env | VecEnv) -> list[str] | None:
    base = env.unwrapped if isinstance(env, gym.Env) else None
    if base is None and isinstance(env, VecEnv):
        keys = env.get_attr("obs_keys", indices=[0])
        return list(keys[0]) if keys and keys[0] is not None else None
    keys = getattr(base, "obs_keys", None)
    return list(keys) if keys is not None else None


def check_compatible(source: RewardSource, observation_space: gym.Space, obs_keys: list[str] | None) -> None:
    """Raise ShapeError when a reward model cannot score this environment's observations.

    Args:
        source: The reward net or trainer.
        observation_space: The environment's observation space (a flat Box).
        obs_keys: The environment's observation keys, when it has them.
    """
    shape = getattr(observation_space, "shape", None)
    if shape is None or len(shape) != 1:
        raise ShapeError(f"PHIRL rewards need a flat Box observation space, got {observation_space}")
    if shape[0] != source.obs_dim:
        raise ShapeError(
            f"the reward model expects obs_dim {source.obs_dim} but the environment's observations have "
            f"{shape[0]} values"
        )
    model_keys = source.reward_net().obs_keys if isinstance(source, Trainer) else source.obs_keys
    if model_keys is not None and obs_keys is not None and list(model_keys) != list(obs_keys):
        raise ShapeError(
            f"the reward model was trained on obs_keys {model_keys} but the environment has {obs_keys}"
        )


def learned_reward(
    source: RewardSource, kind: RewardKind, obs: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray
) -> np.ndarray:
    """``f(s, a, s')`` (``kind="f"``) or ``g(s)`` (``kind="g"``) for a batch, in one Rust call."""
    if kind == "f":
        return source.shaped(obs, next_obs, terminated)
    if kind == "g":
        return source.reward(obs)
    raise ValueError(f"reward kind must be 'f' or 'g', got {kind!r}")


class PHIRLReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replace the reward with a learned one: ``f(s, a, s')`` by default, ``g(s)`` with ``reward="g"``.

    The environment's reward goes to ``info["env_reward"]`` (kept if the env already sets it).

    Example:
        >>> env = PHIRLReward(gym.make("phirl_gym/Lift-v0"), RewardNet.load("runs/x/reward.safetensors"))
        >>> obs, info = env.reset(seed=0)
        >>> obs, learned, terminated, truncated, info = env.step(env.action_space.sample())

    Args:
        env: The environment; its observations must be flat vectors of the model's ``obs_dim``.
        reward_net: A fixed learned reward.
        reward: ``"f"`` (AIRL's shaped training reward) or ``"g"`` (the disentangled state reward).

    Raises:
        ShapeError: the model's ``obs_dim`` or ``obs_keys`` do not match the environment.
    """

    def __init__(self, env: gym.Env, reward_net: RewardNet, reward: RewardKind = "f") -> None:
        gym.utils.RecordConstructorArgs.__init__(self, reward=reward)
        gym.Wrapper.__init__(self, env)
        if reward not in ("f", "g"):
            raise ValueError(f"reward must be 'f' or 'g', got {reward!r}")
        check_compatible(reward_net, env.observation_space, _env_obs_keys(env))
        self.reward_net = reward_net
        self.reward_kind: RewardKind = reward
        self._last_obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the env and remember the first observation."""
        obs, info = self.env.reset(**kwargs)
        self._last_obs = np.asarray(obs, dtype=np.float32)
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Step the env; the reward is the learned one, the env's goes to ``info["env_reward"]``."""
        if self._last_obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        info.setdefault("env_reward", float(env_reward))
        reward = learned_reward(
            self.reward_net,
            self.reward_kind,
            self._last_obs[None],
            np.asarray(obs, dtype=np.float32)[None],
            np.array([terminated], dtype=np.float32),
        )
        self._last_obs = np.asarray(obs, dtype=np.float32)
        return obs, float(reward[0]), terminated, truncated, info


@dataclass
class StepRecord:
    """What :class:`PHIRLVecReward` saw on one vectorised step (arrays over the sub-environments)."""

    obs: np.ndarray
    actions: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    learned_reward: np.ndarray
    env_reward: np.ndarray
    dones: np.ndarray
    successes: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


class PHIRLVecReward(VecEnvWrapper):
    """SB3 VecEnv wrapper computing every sub-environment's learned reward in one Rust call per step.

    At episode ends it scores the transition with ``info["terminal_observation"]`` (the true next
    observation), and treats only a real termination (not ``TimeLimit.truncated``) as terminal for the
    potential term. The env reward is kept in ``info["env_reward"]``. The last ``keep`` steps are kept in
    :attr:`records` for the callbacks (PPO relabels its rollout from them).

    Args:
        venv: The vectorised environment.
        source: A live :class:`~phirl_gym.Trainer` (training) or a fixed :class:`~phirl_gym.RewardNet`.
        reward: ``"f"`` or ``"g"``.
        keep: How many recent steps to keep in :attr:`records`.
    """

    def __init__(
        self, venv: VecEnv, source: RewardSource, reward: RewardKind = "f", keep: int = 100_000
    ) -> None:
        super().__init__(venv)
        check_compatible(source, venv.observation_space, _env_obs_keys(venv))
        self.source = source
        self.reward_kind: RewardKind = reward
        self.keep = keep
        self.records: list[StepRecord] = []
        self._last_obs: np.ndarray | None = None
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        """Reset every sub-environment."""
        obs = self.venv.reset()
        self._last_obs = np.asarray(obs, dtype=np.float32)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Send actions (remembered for the step record)."""
        self._actions = np.asarray(actions)
        self.venv.step_async(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Receive the step and replace the rewards by the learned ones (one Rust call)."""
        obs, env_rewards, dones, infos = self.venv.step_wait()
        if self._last_obs is None or self._actions is None:
            raise RuntimeError("PHIRLVecReward: step before reset")
        next_obs = np.array(obs, dtype=np.float32, copy=True)
        terminated = np.zeros(self.num_envs, dtype=np.float32)
        successes = np.zeros(self.num_envs, dtype=bool)
        for i, info in enumerate(infos):
            info.setdefault("env_reward", float(env_rewards[i]))
            successes[i] = bool(info.get("is_success", False))
            if dones[i]:
                next_obs[i] = info["terminal_observation"]
                terminated[i] = 0.0 if info.get("TimeLimit.truncated", False) else 1.0
        rewards = learned_reward(self.source, self.reward_kind, self._last_obs, next_obs, terminated)
        self.records.append(
            StepRecord(
                self._last_obs,
                self._actions,
                next_obs,
                terminated,
                rewards,
                np.asarray(env_rewards, np.float32),
                np.asarray(dones),
                successes,
            )
        )
        if len(self.records) > self.keep:
            del self.records[: len(self.records) - self.keep]
        self._last_obs = np.asarray(obs, dtype=np.float32)
        return obs, rewards.astype(np.float32), dones, infos

    def pop_records(self) -> list[StepRecord]:
        """Return and forget the recorded steps."""
        records, self.records = self.records, []
        return records
