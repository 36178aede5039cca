"""Wrappers that replace an environment's reward with a learned PHIRL reward.

- :class:`PHIRLReward`: a gymnasium wrapper serving a fixed :class:`~phirl_gym.RewardNet` or a saved
  ``reward.safetensors`` (deployment, evaluation, reuse of a learned reward anywhere); its gymnasium spec
  rebuilds it.
- :class:`PHIRLVecReward`: an SB3 ``VecEnvWrapper`` used during training. It computes the rewards of all
  sub-environments in one Rust call per step from the live :class:`~phirl_gym.Trainer` (so the reward
  follows every update) and records the transitions the callbacks need.
- :class:`EndAtSuccess`: ends training episodes at their first success
  (``RunConfig.episodes.terminate_on_success``).

All keep the environment's own reward in ``info["env_reward"]``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from phirl_gym._core import RewardNet
from phirl_gym.errors import ConfigError, ShapeError
from phirl_gym.reward_kinds import REWARD_KINDS, RewardKind
from phirl_gym.run_files import CONFIG_FILE, REWARD_FILE, read_run_config, run_choice
from phirl_gym.trainer import Trainer

RewardSource = RewardNet | Trainer


#: The last obs key of a reward net that reads the action too (GAIL's discriminator ``D(s, a)``): it reads
#: each observation followed by the action taken there.
ACTION_KEY = "action"


def reward_inputs(source: RewardSource, obs: np.ndarray, actions: np.ndarray | None) -> np.ndarray:
    """What ``source`` reads of a batch: the observations, followed by the actions if it reads them.

    A net reads the actions when its ``obs_dim`` is wider than the observations (``method = "gail"``).

    Raises:
        ShapeError: The net reads actions and none (or actions of the wrong width) are given.
    """
    obs = np.asarray(obs, np.float32)
    if obs.ndim != 2 or source.obs_dim == obs.shape[1]:
        return obs
    if actions is None:
        raise ShapeError(
            f"the reward model reads {source.obs_dim} values per step, observations and actions; the "
            f"observations have {obs.shape[1]} and no actions were given"
        )
    return np.ascontiguousarray(
        np.concatenate([obs, np.asarray(actions, np.float32).reshape(len(obs), -1)], 1)
    )


def _env_obs_keys(env: gym.Env | VecEnv) -> list[str] | None:
    base = env.unwrapped if isinstance(env, gym.Env) else None
    if base is None and isinstance(env, VecEnv):
        keys = env.get_attr("obs_keys", indices=[0])
        return list(keys[0]) if keys and keys[0] is not None else None
    keys = getattr(base, "obs_keys", None)
    return list(keys) if keys is not None else None


def check_compatible(
    source: RewardSource,
    observation_space: gym.Space,
    obs_keys: list[str] | None,
    action_space: gym.Space | None = None,
) -> None:
    """Raise ShapeError when a reward model cannot score this environment's observations (and actions).

    Args:
        source: The reward net or trainer.
        observation_space: The environment's observation space (a flat Box).
        obs_keys: The environment's observation keys, when it has them.
        action_space: The environment's action space: a net that reads actions (its last obs key
            :data:`ACTION_KEY`) reads its observations followed by the actions.
    """
    shape = getattr(observation_space, "shape", None)
    if shape is None or len(shape) != 1:
        raise ShapeError(f"PHIRL rewards need a flat Box observation space, got {observation_space}")
    model_keys = source.reward_net().obs_keys if isinstance(source, Trainer) else source.obs_keys
    reads_actions = bool(model_keys) and list(model_keys)[-1] == ACTION_KEY
    width = shape[0] + (int(np.prod(getattr(action_space, "shape", ()) or (0,))) if reads_actions else 0)
    if width != source.obs_dim:
        what = "observations and actions" if reads_actions else "observations"
        raise ShapeError(
            f"the reward model expects obs_dim {source.obs_dim} but the environment's {what} have "
            f"{width} values"
        )
    if reads_actions:
        model_keys = list(model_keys)[:-1]
    if model_keys is not None and obs_keys is not None and list(model_keys) != list(obs_keys):
        raise ShapeError(
            f"the reward model was trained on obs_keys {model_keys} but the environment has {obs_keys}"
        )


def learned_reward(
    source: RewardSource,
    kind: RewardKind,
    obs: np.ndarray,
    next_obs: np.ndarray,
    terminated: np.ndarray,
    actions: np.ndarray | None = None,
) -> np.ndarray:
    """The policy's reward for a batch (``RunConfig.reward.kind``), computed by the core in one call.

    ``f(s, a, s')`` (``kind="f"``), ``g(s)`` (``"g"``), ``f`` with ``g`` replaced by ``log σ(g) ≤ 0``
    (``"f_neg"``: ``log σ(g) + γ h(s') − h(s)``), or that with ``h`` taken at states clipped to the
    demonstrations' range, plus the potential's level (``"f_neg_level"``: ``log σ(g) + γ ĥ(s') − ĥ(s) +
    w · ĥ(s')``, ``ĥ = clipped_potential``, ``w`` the net's ``level_weight``), or GAIL's
    ``−log(1 − D) = softplus(g)`` (``"gail"``). A net that reads actions gets ``actions`` after both the
    observations and the next ones (:func:`reward_inputs`).

    Raises:
        ConfigError: ``kind`` is not one of :data:`REWARD_KINDS`.
        ShapeError, InvalidValueError: Inputs of the wrong shape or lengths, or non-finite values.
    """
    obs, next_obs = reward_inputs(source, obs, actions), reward_inputs(source, next_obs, actions)
    return source.policy_reward(kind, obs, next_obs, terminated)


RewardModel = RewardNet | str | os.PathLike[str]


def load_reward_model(reward_model: RewardModel) -> RewardNet:
    """The reward net itself, or the net of a model file (``reward.safetensors``) or of a run directory.

    Raises:
        ModelFileError: The file is missing, unreadable or not a model file (one line naming it).
        TypeError: ``reward_model`` is neither a RewardNet nor a path.
    """
    if isinstance(reward_model, RewardNet):
        return reward_model
    if not isinstance(reward_model, (str, os.PathLike)):
        raise TypeError(
            f"reward_model must be a RewardNet or the path of a reward.safetensors file, got "
            f"{type(reward_model).__name__}"
        )
    path = Path(reward_model)
    return RewardNet.load(path / REWARD_FILE if path.is_dir() else path)


def default_reward_kind(reward_model: RewardModel) -> RewardKind:
    """The reward kind a model was trained with: its run's ``reward`` setting, else ``"f"``.

    The run is the directory given, or the one holding the given model file, when it has a ``config.json``.

    Raises:
        ConfigError: That ``config.json`` is unreadable or its ``reward`` is not a reward kind.
    """
    if not isinstance(reward_model, (str, os.PathLike)):
        return "f"
    path = Path(reward_model)
    run_dir = path if path.is_dir() else path.parent
    if not (run_dir / CONFIG_FILE).exists():
        return "f"
    return run_reward_kind(read_run_config(run_dir), run_dir)


def run_reward_kind(config: dict[str, Any], run_dir: str | os.PathLike[str]) -> RewardKind:
    """The ``reward`` of a run's stored config (``"f"`` if it has none).

    Raises:
        ConfigError: It is not a reward kind (naming the run's ``config.json``).
    """
    return run_choice(config, run_dir, "reward", REWARD_KINDS, default="f")  # type: ignore[return-value]


class PHIRLReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replace the reward with a learned one: by default the kind its training run used (``f`` otherwise).

    The environment's reward goes to ``info["env_reward"]`` (kept if the env already sets it).

    The wrapper's gymnasium spec records ``reward_model`` and ``reward``, so ``gym.make(env.spec)`` rebuilds
    the wrapped env, and configs that name wrappers by import path and keyword arguments
    (``"phirl_gym.wrappers:PHIRLReward"`` with ``{"reward_model": "runs/x/reward.safetensors"}``, as
    gymnasium's ``additional_wrappers`` and rl-zoo's ``env_wrapper`` do) work. Given a path, the spec holds
    the path (as a string) and survives ``spec.to_json()``; given a RewardNet, it holds a copy of the net,
    which ``gym.make(spec)`` reuses in this process, but JSON cannot store it (save the net and pass its
    path for that). ``gymnasium.make("phirl_gym/Lift-v0", reward_model=...)`` builds env and wrapper in
    one call (:class:`phirl_gym.registration.EnvFactory`).

    Example:
        >>> env = PHIRLReward(gym.make("phirl_gym/Lift-v0"), "runs/x/reward.safetensors")
        >>> obs, info = env.reset(seed=0)
        >>> obs, learned, terminated, truncated, info = env.step(env.action_space.sample())

    Args:
        env: The environment; its observations must be flat vectors of the model's ``obs_dim``.
        reward_model: A fixed learned reward: a :class:`~phirl_gym.RewardNet`, the path of its
            ``reward.safetensors`` file, or a run directory of ``phirl train`` (its ``reward.safetensors``).
        reward: ``"f"`` (AIRL's shaped training reward), ``"g"`` (the disentangled state reward),
            ``"f_neg"`` or ``"f_neg_level"`` (``RunConfig.reward.kind``). None: the ``reward`` of the run the
            model comes from (a run directory, or a model file beside a run's ``config.json``), else
            ``"f"``.

    Raises:
        ConfigError: ``reward`` is not a reward kind, or the run's ``config.json`` is unreadable.
        ModelFileError: ``reward_model`` names a missing or unreadable file.
        ShapeError: the model's ``obs_dim`` or ``obs_keys`` do not match the environment.
    """

    def __init__(self, env: gym.Env, reward_model: RewardModel, reward: RewardKind | None = None) -> None:
        if reward is None:
            reward = default_reward_kind(reward_model)
        if reward not in REWARD_KINDS:
            raise ConfigError(f"reward must be one of {REWARD_KINDS}, got {reward!r}")
        # The spec records a path as a string (JSON-ready), a RewardNet by value (a copy).
        recorded = os.fspath(reward_model) if isinstance(reward_model, os.PathLike) else reward_model
        gym.utils.RecordConstructorArgs.__init__(self, reward_model=recorded, reward=reward)
        gym.Wrapper.__init__(self, env)
        self.reward_net = load_reward_model(reward_model)
        check_compatible(self.reward_net, env.observation_space, _env_obs_keys(env), env.action_space)
        self.reward_kind = reward
        self._last_obs: np.ndarray | None = None
        self._spec_is_the_envs = False

    @classmethod
    def from_entry_point(
        cls, env: gym.Env, reward_model: RewardModel, reward: RewardKind | None
    ) -> PHIRLReward:
        """The wrapper built by a registered id's entry point, whose kwargs already record the model.

        Its spec is the env's (``reward_model`` is among the env kwargs), so rebuilding from the spec does
        not wrap twice.
        """
        wrapper = cls(env, reward_model, reward)
        wrapper._spec_is_the_envs = True
        return wrapper

    @property
    def spec(self) -> EnvSpec | None:
        """The env's spec with this wrapper (its ``reward_model`` and ``reward``) added."""
        return self.env.spec if self._spec_is_the_envs else super().spec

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
            np.asarray(action, dtype=np.float32)[None],
        )
        self._last_obs = np.asarray(obs, dtype=np.float32)
        return obs, float(reward[0]), terminated, truncated, info


class EndAtSuccess(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Ends an episode (``terminated``) at its first success, as demonstrations that stop there do."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        super().__init__(env)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Step; ``terminated`` also when ``info["is_success"]``."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated or bool(info.get("is_success", False)), truncated, info


@dataclass
class StepRecord:
    """What :class:`RecordingVecEnv` saw on one vectorised step (arrays over the sub-environments)."""

    obs: np.ndarray
    actions: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    learned_reward: np.ndarray
    env_reward: np.ndarray
    dones: np.ndarray
    successes: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


class RecordingVecEnv(VecEnvWrapper):
    """SB3 VecEnv wrapper that keeps the last ``keep`` steps in :attr:`records` for the callbacks.

    It pays the env's own reward (the SAC baselines, methods ``dense`` and ``sparse``);
    :class:`PHIRLVecReward` pays a learned one. At episode ends a record holds the true next observation
    (``info["terminal_observation"]``) and marks only a real termination (not ``TimeLimit.truncated``)
    as terminal. The env reward is kept in ``info["env_reward"]``.

    Args:
        venv: The vectorised environment.
        keep: How many recent steps to keep in :attr:`records`.
        keep_terminal_potential: Treat no step as terminal in ``f``: the potential of the state an episode
            terminates in is kept (``γ h(s')``) rather than zeroed
            (``RunConfig.reward.keep_terminal_potential``).
    """

    #: The learned reward kind it pays; None: the env's own.
    reward_kind: RewardKind | None = None

    def __init__(self, venv: VecEnv, keep: int = 100_000, keep_terminal_potential: bool = False) -> None:
        super().__init__(venv)
        self.keep_terminal_potential = keep_terminal_potential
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

    def rewards(self, next_obs: np.ndarray, terminated: np.ndarray, env_rewards: np.ndarray) -> np.ndarray:
        """The rewards paid for the step from the last observations and actions: the env's own."""
        return np.asarray(env_rewards, np.float32)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Receive the step, record it and pay :meth:`rewards`."""
        obs, env_rewards, dones, infos = self.venv.step_wait()
        if self._last_obs is None or self._actions is None:
            raise RuntimeError(f"{type(self).__name__}: step before reset")
        next_obs = np.array(obs, dtype=np.float32, copy=True)
        terminated = np.zeros(self.num_envs, dtype=np.float32)
        successes = np.zeros(self.num_envs, dtype=bool)
        for i, info in enumerate(infos):
            info.setdefault("env_reward", float(env_rewards[i]))
            successes[i] = bool(info.get("is_success", False))
            if dones[i]:
                next_obs[i] = info["terminal_observation"]
                truncated = info.get("TimeLimit.truncated", False)
                terminated[i] = 0.0 if truncated or self.keep_terminal_potential else 1.0
        rewards = self.rewards(next_obs, terminated, env_rewards)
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

    def resume_state(self) -> dict[str, Any]:
        """What a checkpoint needs to continue stepping: each sub-environment's and this wrapper's state.

        The sub-environments must provide ``resume_state()`` (both phirl_gym envs do).
        """
        return {"envs": self.venv.env_method("resume_state"), "last_obs": self._last_obs}

    def load_resume_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`resume_state` (after a reset, which gymnasium requires before stepping)."""
        for i, env_state in enumerate(state["envs"]):
            self.venv.env_method("load_resume_state", env_state, indices=[i])
        self._last_obs = state["last_obs"]


class PHIRLVecReward(RecordingVecEnv):
    """SB3 VecEnv wrapper computing every sub-environment's learned reward in one Rust call per step.

    The records and the episode ends are :class:`RecordingVecEnv`'s (PPO relabels its rollout from
    them).

    Args:
        venv: The vectorised environment.
        source: A live :class:`~phirl_gym.Trainer` (training) or a fixed :class:`~phirl_gym.RewardNet`.
        reward: A reward kind (:data:`REWARD_KINDS`, ``RunConfig.reward.kind``).
        keep: How many recent steps to keep in :attr:`records`.
        keep_terminal_potential: Treat no step as terminal in ``f``: the potential of the state an episode
            terminates in is kept (``γ h(s')``) rather than zeroed.

    Raises:
        ValueError: ``reward`` is not a learned reward kind (the env's own is :class:`RecordingVecEnv`'s).
    """

    def __init__(
        self,
        venv: VecEnv,
        source: RewardSource,
        reward: RewardKind = "f",
        keep: int = 100_000,
        keep_terminal_potential: bool = False,
    ) -> None:
        super().__init__(venv, keep, keep_terminal_potential)
        if reward not in REWARD_KINDS:
            raise ValueError(
                f"reward must be one of {', '.join(REWARD_KINDS)}, got {reward!r} "
                "(RecordingVecEnv pays the env's own reward)"
            )
        check_compatible(source, venv.observation_space, _env_obs_keys(venv), venv.action_space)
        self.source = source
        self.reward_kind = reward

    def rewards(self, next_obs: np.ndarray, terminated: np.ndarray, env_rewards: np.ndarray) -> np.ndarray:
        """The learned reward of the step (one Rust call for every sub-environment)."""
        if self._last_obs is None or self._actions is None:
            raise RuntimeError("PHIRLVecReward: step before reset")
        return learned_reward(
            self.source, self.reward_kind, self._last_obs, next_obs, terminated, self._actions
        )
