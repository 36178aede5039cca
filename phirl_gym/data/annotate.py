"""Annotate a fraction of a dataset's demos with progress labels from simulated annotators.

:func:`annotate` does what a lab does with human annotators, with the oracle standing in for the human's
judgement:

1. **Pick demos** at random, ``round(fraction * number of demos)`` of them (at least one). When the
   dataset has the skill masks ``worse``, ``okay`` and ``better`` (a ``phirl collect --preset mh``
   dataset, or robomimic's mh datasets), the pick is balanced across those groups: each gets an equal
   share (the remainder goes to randomly chosen groups; a group with too few demos gives its unused
   share to the others).
2. **Cut** each picked demo of ``N`` steps into ``K`` equal segments: boundaries
   ``round(linspace(0, N, K + 1))`` (state indices; ``N`` is the state after the last action, see
   :mod:`phirl_gym.data.annotations`). A demo shorter than ``K`` steps gets ``N`` one-step segments.
3. **Label** every boundary state: restore it in the simulator (``env.unwrapped.set_state``) and read
   the oracle ``env.unwrapped.progress()``. State ``b < N`` is ``states[b]``; state ``N`` is the
   demo's ``final_state`` dataset, which ``phirl collect`` writes (robomimic's layout has no row for
   it). A dataset without ``final_state`` (e.g. one made by robomimic's tools) is cut over states
   ``0 .. N - 1`` instead, since replaying the last action is not exact on Lift (robosuite's gripper
   controller keeps a command outside the simulator state). Every restored state is checked against the
   stored observation (``obs[b]``, or ``next_obs[N - 1]`` for the final state): a dataset whose states
   do not reproduce its observations (another simulator model or version) is refused instead of
   annotated wrongly. Each simulated annotator
   (:func:`phirl_gym.data.annotators.default_annotators`) turns the oracle values into biased, noisy
   integer labels; the segment progress is their mean.
4. **Write** the project JSON format (:func:`phirl_gym.data.annotations.save_annotations`, atomic).

The env is rebuilt from the dataset's ``env_args``: robosuite ``Lift`` (``env_type`` 1) becomes
``phirl_gym/Lift-v0`` with the same ``horizon``, ``reward_shaping``, ``reward_scale`` and model seed
(``env_kwargs["seed"]``, which fixes the cube size); a gymnasium env (``env_type`` 2) is made with
``gymnasium.make(env_name, **env_kwargs)``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from phirl_gym.data.collect import FINAL_STATE, check_output_path
from phirl_gym.errors import ConfigError, DatasetError

if TYPE_CHECKING:
    from rich.progress import Progress

    from phirl_gym.data.annotations import DemoAnnotation
    from phirl_gym.data.annotators import SimulatedAnnotator

#: Skill masks that make the demo pick balanced.
SKILL_GROUPS: tuple[str, ...] = ("worse", "okay", "better")
#: Largest allowed difference between a restored state's observation and the stored one.
REPLAY_TOLERANCE = 1e-3


def make_env_from_args(env_args: dict[str, Any], where: str, render_mode: str | None = None) -> Any:
    """Rebuild the env a dataset was recorded in from its robomimic ``env_args``.

    Args:
        env_args: ``data.attrs["env_args"]`` of the dataset.
        where: File name for error messages.
        render_mode: The env's ``render_mode`` (``"rgb_array"`` to render its frames).

    Returns:
        A gymnasium env (phirl_gym's Lift or the named gymnasium env).

    Raises:
        DatasetError: Unsupported env name or type, or kwargs the env rejects.
    """
    import gymnasium as gym

    import phirl_gym  # noqa: F401 - registers the environments

    name = env_args.get("env_name")
    env_type = env_args.get("env_type", env_args.get("type"))
    kwargs = dict(env_args.get("env_kwargs") or {})
    try:
        if env_type == 1 and name == "Lift":
            return gym.make(
                "phirl_gym/Lift-v0",
                disable_env_checker=True,
                horizon=int(kwargs.get("horizon", 300)),
                reward_shaping=bool(kwargs.get("reward_shaping", True)),
                reward_scale=float(kwargs.get("reward_scale", 1.0)),
                model_seed=int(kwargs.get("seed", 0) or 0),
                render_mode=render_mode,
            )
        if env_type == 2 and isinstance(name, str) and name in gym.registry:
            return gym.make(name, disable_env_checker=True, render_mode=render_mode, **kwargs)
    except (TypeError, ValueError) as exc:
        raise DatasetError(
            f"{where}: data.attrs[env_args].env_kwargs: the env rejects them ({exc})"
        ) from None
    raise DatasetError(
        f"{where}: data.attrs[env_args].env_name: {name!r} (env_type {env_type!r}) is not supported; "
        f"annotate needs robosuite Lift (env_type 1) or a registered gymnasium env (env_type 2)"
    )


#: Equal segments per annotated demo unless asked otherwise (``phirl annotate``, the online step).
DEFAULT_SEGMENTS = 10


def equal_boundaries(num_samples: int, segments: int) -> np.ndarray:
    """Boundaries of ``segments`` equal segments of the states ``0 .. num_samples``.

    Args:
        num_samples: Index of the last state (``N`` for a whole demo of ``N`` steps, ``>= 1``).
        segments: Wanted number of segments ``K``; at most ``num_samples`` are used.

    Returns:
        ``(K + 1,)`` int64 strictly increasing state indices from 0 to ``num_samples``.
    """
    k = min(int(segments), int(num_samples))
    return np.round(np.linspace(0, num_samples, k + 1)).astype(np.int64)


def pick_demos(
    names: Sequence[str], masks: dict[str, list[str]], fraction: float, seed: int
) -> tuple[list[str], dict[str, int]]:
    """Choose the demos to annotate (see the module docstring).

    Args:
        names: Every demo name, in dataset order.
        masks: The dataset's masks.
        fraction: Share of demos to pick, in ``(0, 1]``.
        seed: Seed of the random choice.

    Returns:
        The picked names (dataset order) and the count per group (``{"all": n}`` without skill masks).
    """
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0xA770])
    n_pick = min(len(names), max(1, round(fraction * len(names))))
    known = set(names)
    groups = {g: [m for m in masks.get(g, []) if m in known] for g in SKILL_GROUPS}
    if not all(groups.values()):
        groups = {"all": list(names)}
    order = list(groups)
    quota = dict.fromkeys(order, n_pick // len(order))
    for g in rng.permutation(order)[: n_pick % len(order)]:
        quota[str(g)] += 1
    # Hand the share of groups that are too small to the others.
    while True:
        spare = sum(max(0, quota[g] - len(groups[g])) for g in order)
        for g in order:
            quota[g] = min(quota[g], len(groups[g]))
        room = [g for g in order if quota[g] < len(groups[g])]
        if spare == 0 or not room:
            break
        for i in range(spare):
            quota[room[i % len(room)]] += 1
    picked: set[str] = set()
    for g in order:
        members = [m for m in groups[g] if m not in picked]
        chosen = rng.choice(len(members), size=min(quota[g], len(members)), replace=False)
        picked.update(members[int(i)] for i in chosen)
    counts = {g: sum(m in picked for m in groups[g]) for g in order}
    return [m for m in names if m in picked], counts


def read_final_states(path: str | os.PathLike[str], names: Sequence[str]) -> dict[str, np.ndarray]:
    """The ``final_state`` datasets of the named demos (those that have one).

    Args:
        path: The dataset file.
        names: Demo names.

    Returns:
        Demo name -> ``(S,)`` float64 state after the last action.
    """
    import h5py

    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        for name in names:
            node = f.get(f"data/{name}/{FINAL_STATE}")
            if isinstance(node, h5py.Dataset) and node.ndim == 1:
                out[name] = np.asarray(node[()], dtype=np.float64)
    return out


def replay_keys(env: Any, dataset: Any, where: str, seed: int = 0) -> list[str]:
    """Reset ``env`` and return the observation keys it shares with ``dataset`` (to check replays with).

    Raises:
        DatasetError: They share none.
    """
    env.reset(seed=int(seed))
    obs_keys = [k for k in env.unwrapped.obs_keys if k in dataset.obs_keys]
    if not obs_keys:
        raise DatasetError(
            f"{where}: obs: none of the env's observation keys {env.unwrapped.obs_keys} is in the file"
        )
    return obs_keys


def oracle_at_boundaries(
    dataset_path: str | os.PathLike[str], dataset: Any, boundaries: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """The env's oracle progress at given boundary states of a dataset's demos, by replaying them.

    Args:
        dataset_path: The dataset file (for its final states and error messages).
        dataset: The dataset, read from it.
        boundaries: Demo name -> state indices.

    Returns:
        Demo name -> oracle progress at each boundary, clipped to [0, 100].

    Raises:
        DatasetError: The env cannot be rebuilt, or a state is missing or does not reproduce its
            observation (see :func:`oracle_progress`).
    """
    where = Path(dataset_path).name
    final_states = read_final_states(dataset_path, list(boundaries))
    env = make_env_from_args(dataset.env_args, where)
    try:
        keys = replay_keys(env, dataset, where)
        return {
            name: np.clip(
                oracle_progress(env, dataset.demo(name), b, final_states.get(name), keys, where), 0, 100
            )
            for name, b in boundaries.items()
        }
    finally:
        env.close()


def restore_states(
    env: Any,
    record: Any,
    indices: Iterable[int],
    final_state: np.ndarray | None,
    obs_keys: list[str],
    where: str,
) -> Iterator[int]:
    """Restore each state ``t`` of ``record`` in turn (``N``: its final state), checking each one.

    Yields each index once the env holds that state, so the caller can read it (progress, a frame).

    Raises:
        DatasetError: The demo has no states, their width is not the simulator's, or a restored state
            does not reproduce its stored observation (another simulator model or version).
    """
    u = env.unwrapped
    states = np.asarray(record.states)
    n = record.num_samples
    prefix = f"{where}: data/{record.name}"
    if states.ndim != 2 or states.shape[1] == 0:
        raise DatasetError(f"{prefix}/states: missing; replaying the demo needs its simulator states")
    want = u.get_state().shape[0]
    for field, width in (
        ("states", states.shape[1]),
        (FINAL_STATE, None if final_state is None else final_state.size),
    ):
        if width is not None and width != want:
            raise DatasetError(
                f"{prefix}/{field}: width {width} does not match the simulator's state size {want} "
                f"(recorded with another model or simulator version)"
            )

    def stored(group: dict[str, np.ndarray], t: int) -> np.ndarray:
        return np.concatenate([np.asarray(group[k][t], dtype=np.float32).reshape(-1) for k in obs_keys])

    for t in (int(x) for x in indices):
        if t < n:
            state, expected, field = states[t], stored(record.obs, t), f"states[{t}]"
        elif final_state is not None:
            state, expected, field = final_state, stored(record.next_obs, n - 1), FINAL_STATE
        else:
            raise DatasetError(f"{prefix}/{FINAL_STATE}: missing for state {t}")
        obs = np.asarray(u.set_state(state), dtype=np.float32)
        err = float(np.max(np.abs(obs - expected)))
        if not np.isfinite(err) or err > REPLAY_TOLERANCE:
            observed = "next_obs" if field == FINAL_STATE else "obs"
            raise DatasetError(
                f"{prefix}/{field}: restoring it does not reproduce its {observed} (max difference "
                f"{err:.3g}); the dataset was recorded with another simulator model or version"
            )
        yield t


def oracle_progress(
    env: Any,
    record: Any,
    boundaries: np.ndarray,
    final_state: np.ndarray | None,
    obs_keys: list[str],
    where: str,
) -> np.ndarray:
    """Oracle progress at each boundary state of ``record``, checking each restored state."""
    restored = restore_states(env, record, boundaries, final_state, obs_keys, where)
    return np.array([float(env.unwrapped.progress()) for _ in restored])


def annotate(
    dataset_path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    fraction: float = 0.1,
    segments: int = DEFAULT_SEGMENTS,
    annotators: int = 3,
    seed: int = 0,
    progress: bool = True,
) -> Any:
    """Annotate a random, skill-balanced fraction of a dataset with simulated progress labels.

    Args:
        dataset_path: A robomimic HDF5 dataset with simulator states (e.g. from ``phirl collect``).
        out: Destination project JSON file (written atomically).
        fraction: Share of demos to annotate, in ``(0, 1]`` (at least one demo).
        segments: Equal segments per demo (``>= 1``).
        annotators: Simulated annotators (``>= 1``), with the distinct biases of
            :func:`~phirl_gym.data.annotators.default_annotators`.
        seed: Seed of the pick and of the annotators' noise.
        progress: Show a rich progress bar (only when stderr is a terminal).

    Returns:
        The :class:`~phirl_gym.data.annotations.AnnotationSet` written.

    Raises:
        ConfigError: ``fraction``, ``segments``, ``annotators`` or ``out`` out of range.
        DatasetError: The dataset is unreadable, lacks states, or its states do not reproduce its
            observations in the rebuilt env.
    """
    from phirl_gym.data.annotations import AnnotationSet, save_annotations
    from phirl_gym.data.annotators import default_annotators
    from phirl_gym.data.robomimic import read_robomimic

    fraction = _check_annotate_options(fraction, segments, annotators)
    target = Path(out)
    check_output_path(target)
    dataset = read_robomimic(dataset_path)
    where = Path(dataset_path).name
    picked, _ = pick_demos(dataset.names, dataset.masks, fraction, seed)
    final_states = read_final_states(dataset_path, picked)
    env = make_env_from_args(dataset.env_args, where)
    labelers = default_annotators(int(annotators), seed=seed)
    demos: dict[str, DemoAnnotation] = {}
    try:
        labeller = _Labeller(env, replay_keys(env, dataset, where, seed), labelers, int(segments), where)
        with _progress_bar(progress) as bar:
            task = bar.add_task(f"annotate {where}", total=len(picked))
            for name in picked:
                demos[name] = labeller.label(name, dataset.demo(name), final_states.get(name))
                bar.update(task, advance=1)
    finally:
        env.close()
    annotations = AnnotationSet(dataset=where, demos=demos, source="simulated")
    save_annotations(target, annotations)
    return annotations


def _check_annotate_options(fraction: float, segments: int, annotators: int) -> float:
    """Check :func:`annotate`'s numeric options; the fraction as a float."""
    fraction = float(fraction)
    if not (0.0 < fraction <= 1.0):
        raise ConfigError(f"fraction: {fraction} is outside (0, 1]")
    if int(segments) < 1:
        raise ConfigError(f"segments: must be >= 1, got {segments}")
    if int(annotators) < 1:
        raise ConfigError(f"annotators: must be >= 1, got {annotators}")
    return fraction


def _progress_bar(enabled: bool) -> Progress:
    """The progress bar of an annotation on stderr (shown only when ``enabled`` and stderr is a terminal)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    console = Console(stderr=True)
    return Progress(*columns, console=console, disable=not (enabled and console.is_terminal))


@dataclass
class _Labeller:
    """What labelling a demo needs: the env to replay it in, the keys to check, the simulated annotators."""

    env: Any
    obs_keys: list[str]
    annotators: list[SimulatedAnnotator]
    segments: int
    where: str

    def label(self, name: str, record: Any, final_state: np.ndarray | None) -> DemoAnnotation:
        """Cut demo ``name`` into equal segments and label each boundary from the oracle progress."""
        from phirl_gym.data.annotations import DemoAnnotation
        from phirl_gym.data.annotators import annotate_demo

        last = record.num_samples if final_state is not None else record.num_samples - 1
        if last < 1:
            raise DatasetError(
                f"{self.where}: data/{name}: one step and no {FINAL_STATE}: nothing to cut into segments"
            )
        boundaries = equal_boundaries(last, self.segments)
        oracle = oracle_progress(self.env, record, boundaries, final_state, self.obs_keys, self.where)
        labels = annotate_demo(np.clip(oracle, 0.0, 100.0), self.annotators)
        return DemoAnnotation.from_boundaries(name, boundaries, labels=labels)
