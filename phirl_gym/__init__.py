"""phirl_gym: PHIRL (progress-shaped adversarial inverse RL) with a Rust core.

The public API: :class:`RewardNet` (the learned reward), :class:`Trainer` with :class:`TrainerConfig`
(the alternating AIRL + progress-shaping update), :class:`Transitions` and :class:`AnnotatedDemo`
(validated inputs), and the exceptions of :mod:`phirl_gym.errors`. Importing it registers the gymnasium
environments ``"phirl_gym/Lift-v0"`` and ``"phirl_gym/PointLift-v0"`` (:mod:`phirl_gym.registration`);
``gymnasium.make(id, reward_model="runs/x/reward.safetensors")`` returns one in a learned reward.
"""

from phirl_gym import registration
from phirl_gym._core import FORMAT_VERSION, AnnotatedDemo, RewardNet, Transitions
from phirl_gym._version import __version__ as __version__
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
from phirl_gym.trainer import Trainer  # the backend-dispatching Trainer (phirl_gym._core.Trainer is Rust's)

# Both environments truncate themselves at their `horizon` kwarg: no max_episode_steps (TimeLimit). The
# entry points take `reward_model=` (and `reward=`) to return the env wrapped in its learned reward.
registration.register()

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
