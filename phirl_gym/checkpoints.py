"""Checkpoints of a training run: a matching :func:`save_checkpoint` / :func:`load_checkpoint` pair.

A checkpoint holds the trainer, the policy with its optimisers, the replay buffer (SAC, with its
demonstration rows), every RNG state, the environments' resume state and the state of every stateful
callback, so a killed run resumes where the checkpoint left it. It is written into a fresh folder
``checkpoint-<steps>`` and becomes current by an atomic rewrite of the pointer file ``checkpoint.json``;
the previous checkpoint is then removed.
"""

from __future__ import annotations

import io
import json
import pickle
import random
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm

from phirl_gym.data import write_atomic
from phirl_gym.wrappers import RecordingVecEnv

POINTER = "checkpoint.json"


class Stateful(Protocol):
    """A callback whose state a checkpoint keeps."""

    def state(self) -> Any:
        """Picklable state."""
        ...

    def load_state(self, state: Any) -> None:
        """Restore :meth:`state`."""
        ...


@dataclass
class Checkpoint:
    """A checkpoint on disk: its folder and what ``state.pkl`` holds."""

    folder: Path
    state: dict[str, Any]

    @property
    def trainer_path(self) -> Path:
        """The trainer file."""
        return self.folder / "trainer.safetensors"

    def load_model(self, algo: type[BaseAlgorithm], env: RecordingVecEnv) -> BaseAlgorithm:
        """The policy (and for SAC its replay buffer) on ``env``, without resetting it."""
        model = algo.load(self.folder / "policy.zip", env=env, force_reset=False)
        if isinstance(model, SAC):
            model.load_replay_buffer(self.folder / "replay_buffer.pkl")
        return model

    def restore(self, model: BaseAlgorithm, env: RecordingVecEnv, callbacks: dict[str, Stateful]) -> None:
        """Put the environments, the callbacks and every RNG back where the checkpoint left them."""
        env.reset()  # gymnasium's order enforcement; the resume state below overwrites its effects
        env.load_resume_state(self.state["env"])
        for name, callback in callbacks.items():
            callback.load_state(self.state["callbacks"][name])
        np.random.set_state(self.state["rng"]["numpy"])
        random.setstate(self.state["rng"]["python"])
        torch.set_rng_state(torch.tensor(self.state["rng"]["torch"], dtype=torch.uint8))
        model.action_space.np_random.bit_generator.state = self.state["action_space_rng"]


def save_checkpoint(
    run_dir: Path, model: BaseAlgorithm, trainer: Any, env: RecordingVecEnv, callbacks: dict[str, Stateful]
) -> Path:
    """Write a complete checkpoint into a new folder, then point ``checkpoint.json`` at it.

    Args:
        run_dir: The run directory.
        model: The SB3 model.
        trainer: The PHIRL trainer (anything with ``save(path)``); None for a run on the env's reward.
        env: The training env (its resume state is kept).
        callbacks: Stateful callbacks by name (their ``state()`` is kept).

    Returns:
        The checkpoint folder.
    """
    steps = model.num_timesteps
    folder = run_dir / f"checkpoint-{steps}"
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    if trainer is not None:
        trainer.save(folder / "trainer.safetensors")
    buffer = io.BytesIO()
    model.save(buffer)
    write_atomic(folder / "policy.zip", buffer.getvalue())
    if isinstance(model, SAC):
        model.save_replay_buffer(folder / "replay_buffer.pkl")
    state = {
        "num_timesteps": steps,
        "rng": {
            "numpy": np.random.get_state(),
            "python": random.getstate(),
            "torch": torch.get_rng_state().numpy().tolist(),
        },
        "action_space_rng": model.action_space.np_random.bit_generator.state,
        "env": env.resume_state(),
        "callbacks": {name: callback.state() for name, callback in callbacks.items()},
    }
    write_atomic(folder / "state.pkl", pickle.dumps(state))
    pointer = run_dir / POINTER
    previous = json.loads(pointer.read_text())["folder"] if pointer.exists() else None
    write_atomic(pointer, json.dumps({"folder": folder.name, "num_timesteps": steps}))
    if previous and previous != folder.name:
        shutil.rmtree(run_dir / previous, ignore_errors=True)
    return folder


def load_checkpoint(run_dir: Path) -> Checkpoint | None:
    """The run's current checkpoint, or None when it has none."""
    pointer = run_dir / POINTER
    if not pointer.exists():
        return None
    folder = run_dir / json.loads(pointer.read_text())["folder"]
    return Checkpoint(folder, pickle.loads((folder / "state.pkl").read_bytes()))


def has_checkpoint(run_dir: Path) -> bool:
    """Whether the run directory holds a checkpoint."""
    return (run_dir / POINTER).exists()


__all__ = ["POINTER", "Checkpoint", "Stateful", "has_checkpoint", "load_checkpoint", "save_checkpoint"]
