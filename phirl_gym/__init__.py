"""phirl_gym: PHIRL (progress-shaped adversarial inverse RL) with a Rust core.

The public API: :class:`RewardNet` (the learned reward), :class:`Trainer` with :class:`TrainerConfig`
(the alternating AIRL + progress-shaping update), :class:`Transitions` and :class:`AnnotatedDemo`
(validated inputs), and the exceptions of :mod:`phirl_gym.errors`. Importing it registers the gymnasium
environments ``"phirl_gym/Lift-v0"`` and ``"phirl_gym/PointLift-v0"`` (:mod:`phirl_gym.envs`).
"""

import gymnasium

from phirl_gym._core import FORMAT_VERSION, AnnotatedDemo, RewardNet, Trainer, Transitions
from phirl_gym.config import TrainerConfig
from phirl_gym.errors import (
    AnnotationError,
    ConfigError,
    DatasetError,
    InvalidValueError,
    ModelFileError,
    PhirlError,
    ShapeError,
)

__version__ = "0.1.0"

# Both environments truncate themselves at their `horizon` kwarg: no max_episode_steps (TimeLimit).
for _env_id, _entry_point in (
    ("phirl_gym/Lift-v0", "phirl_gym.envs.lift:LiftEnv"),
    ("phirl_gym/PointLift-v0", "phirl_gym.envs.pointlift:PointLiftEnv"),
):
    if _env_id not in gymnasium.registry:
        gymnasium.register(id=_env_id, entry_point=_entry_point)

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
