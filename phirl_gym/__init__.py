"""phirl_gym: PHIRL (progress-shaped adversarial inverse RL) with a Rust core.

The public API: :class:`RewardNet` (the learned reward), :class:`Trainer` with :class:`TrainerConfig`
(the alternating AIRL + progress-shaping update), :class:`Transitions` and :class:`AnnotatedDemo`
(validated inputs), and the exceptions of :mod:`phirl_gym.errors`.
"""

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
