"""phirl_gym: PHIRL (progress-shaped adversarial inverse RL) with a Rust core.

The public API: :class:`RewardNet` (the learned reward), :class:`Trainer` with :class:`TrainerConfig`
(the alternating AIRL + progress-shaping update), :class:`Transitions` and :class:`AnnotatedDemo`
(validated inputs), and the exceptions of :mod:`phirl_gym.errors`. Importing it registers the gymnasium
environments ``"phirl_gym/Lift-v0"`` and ``"phirl_gym/PointLift-v0"`` (:mod:`phirl_gym.envs`);
``gymnasium.make(id, reward_model="runs/x/reward.safetensors")`` returns one in a learned reward.
"""

import gymnasium

from phirl_gym._core import FORMAT_VERSION, AnnotatedDemo, RewardNet, Transitions
from phirl_gym.config import TrainerConfig
from phirl_gym.envs import ENTRY_POINTS, ENV_IDS
from phirl_gym.errors import (
    AnnotationError,
    ConfigError,
    DatasetError,
    InvalidValueError,
    ModelFileError,
    PhirlError,
    ShapeError,
)
from phirl_gym.trainer import Trainer  # the backend-dispatching Trainer (phirl_gym._core.Trainer is Rust's)

__version__ = "0.1.0"

# Both environments truncate themselves at their `horizon` kwarg: no max_episode_steps (TimeLimit). The
# entry points take `reward_model=` (and `reward=`) to return the env wrapped in its learned reward.
for _kind, _env_id in ENV_IDS.items():
    if _env_id not in gymnasium.registry:
        gymnasium.register(id=_env_id, entry_point=ENTRY_POINTS[_kind])

__all__ = [
    "FORMAT_VERSION",
    "AnnotatedDemo",
    "AnnotationError",
    "ConfigError",
    "DatasetError",
    "InvalidValueError",
    "ModelFileError",
    "PhirlError",
    "RewardNet",
    "ShapeError",
    "Trainer",
    "TrainerConfig",
    "Transitions",
]
