"""The ``"torch"`` backend of :class:`phirl_gym.Trainer`: the PHIRL math in torch, on any torch device.

Choose it with ``TrainerConfig(backend="torch", device="cuda")`` (or ``"cpu"``); ``phirl_gym.Trainer``
then returns a :class:`TorchTrainer`, with the Rust trainer's API, files, errors and random draws. Modules
by job: :mod:`~phirl_gym.torch_backend.net` (the reward net), :mod:`~phirl_gym.torch_backend.losses`
(discriminator and the four progress losses), :mod:`~phirl_gym.torch_backend.demos` (annotated demos
packed for batched shaping steps), :mod:`~phirl_gym.torch_backend.inputs` (input checks as the core makes
them) and :mod:`~phirl_gym.torch_backend.trainer` (the trainer). The file format is the Rust core's: a
torch trainer saves and loads through it.
"""

from phirl_gym.torch_backend.net import TorchRewardNet
from phirl_gym.torch_backend.trainer import TorchTrainer

__all__ = ["TorchRewardNet", "TorchTrainer"]
