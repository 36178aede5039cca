"""Collect robomimic-format demonstration datasets with scripted operators.

Three presets, the first two shaped like robomimic's Lift datasets:

* ``ph`` (proficient human): 200 *successful* demos by one proficient operator, ``better_1``. An
  episode that fails anyway is discarded and the slot retried with the next seed (attr ``attempt``).
* ``mh`` (multi-human): 300 demos by six operators, 50 each: ``worse_1``, ``worse_2``, ``okay_1``,
  ``okay_2``, ``better_1``, ``better_2`` (stored in that order). Failed demos are kept: they end when
  the operator gives up, or at the horizon.
* ``lq`` (low quality): 200 demos by the four weaker operators of ``mh`` (``worse_1``, ``worse_2``,
  ``okay_1``, ``okay_2``), failures kept: a dataset on which imitation alone should struggle.

``n_demos`` scales a preset down (or up) keeping the proportions: every operator gets ``n_demos // k``
demos and the first ``n_demos % k`` operators one more (``k`` = number of operators, so mh needs at
least 6).

Masks (``mask/<key>``, robomimic filter keys): ``train`` and ``valid`` (a seeded random 90/10 split of
all demos, at least one validation demo when there are two or more demos), and for mh ``worse``,
``okay``, ``better`` (by skill) and ``worse_okay``, ``worse_better``, ``okay_better`` (unions).

Each demo records, for its ``N`` actions: ``obs/<key>`` and ``next_obs/<key>`` for every key of
``env.unwrapped.raw_observation()`` (float64), ``actions`` (float64, the clipped action applied),
``rewards`` (``info["env_reward"]``, robosuite's shaped reward on Lift), ``dones`` (robomimic's
``done_mode=2`` convention of its released datasets: 1 where the next state is a success state and at
the last step; the envs themselves never terminate) and ``states`` (``env.unwrapped.get_state()``
before each action: restoring ``states[t]`` with ``set_state`` reproduces ``obs[t]``) plus, as a
phirl_gym extension that robomimic's loaders ignore, ``final_state`` ``(S,)``: the state after the last
action, which reproduces ``next_obs[N - 1]`` (robomimic's layout has no row for it, and replaying the
last action from ``states[N - 1]`` is not exact on Lift: robosuite's gripper controller keeps an
internal command that the simulator state does not hold). Demo attributes:
``operator``, ``skill``, ``success`` (the success condition holds at the last state), ``failure``
(``""``, ``"missed_grasp"``, ``"dropped"`` or ``"timeout"``), ``first_success`` (steps until success
first held, -1 if never), ``seed`` (env reset seed), ``operator_seed`` (the episode's operator seed),
``persona_seed``, ``attempt``, ``misses``, ``drops``, ``pauses``; plus robomimic's ``num_samples`` and
``model_file`` (the MJCF xml on Lift, ``""`` on PointLift).

Episodes stop ``done_after - 1`` steps after success first holds (7 on Lift, 2 on PointLift; see
:mod:`phirl_gym.data.operators`), or when the operator gives up, or at the horizon (Lift 300,
PointLift 50).

Determinism: demo ``i`` of a collection uses seeds derived from ``(seed, i, attempt)`` only, and each
operator's persona from ``(seed, operator index)``, so the file's content does not depend on
``workers``. Workers are ``spawn`` processes, each with its own env.

The file is written atomically (:func:`write_demos`): an interrupted collection never leaves a partial
file at ``out``. :class:`EpisodeRecorder` (the per-step recorder) and :func:`write_demos` also record and
write a training run's policy rollouts (:mod:`phirl_gym.rollouts`), so those files have this layout too.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from phirl_gym.data.operators import ENV_KINDS, EnvKind, ScriptedOperator, Skill, run_episode
from phirl_gym.data.robomimic import DemoRecord
from phirl_gym.envs import ENV_IDS
from phirl_gym.errors import ConfigError, PhirlError

if TYPE_CHECKING:
    from rich.progress import Progress

Preset = Literal["ph", "mh", "lq"]
PRESETS: tuple[Preset, ...] = ("ph", "mh", "lq")

#: Operators (id, skill) and total demos of each preset.
PRESET_OPERATORS: dict[Preset, tuple[tuple[str, Skill], ...]] = {
    "ph": (("better_1", "better"),),
    "mh": (
        ("worse_1", "worse"),
        ("worse_2", "worse"),
        ("okay_1", "okay"),
        ("okay_2", "okay"),
        ("better_1", "better"),
        ("better_2", "better"),
    ),
    "lq": (("worse_1", "worse"), ("worse_2", "worse"), ("okay_1", "okay"), ("okay_2", "okay")),
}
PRESET_DEMOS: dict[Preset, int] = {"ph": 200, "mh": 300, "lq": 200}
#: Episodes tried per ph slot before giving up on a successful demo.
PH_MAX_ATTEMPTS = 20
#: Per-demo dataset holding the simulator state after the last action (a phirl_gym extension).
FINAL_STATE = "final_state"
#: Share of demos in the ``valid`` mask.
VALID_FRACTION = 0.1


@dataclass(frozen=True)
class DemoJob:
    """One demo slot of a collection plan.

    Attributes:
        index: Demo index ``i`` (the demo is stored as ``demo_<i>``).
        operator_id: Operator id, e.g. ``"okay_2"``.
        skill: The operator's skill.
        persona_seed: Seed of the operator's persona.
        seed: Collection seed (episode seeds derive from it, the index and the attempt).
        require_success: Retry with new seeds until the episode succeeds (ph).
    """

    index: int
    operator_id: str
    skill: Skill
    persona_seed: int
    seed: int
    require_success: bool


@dataclass
class CollectSummary:
    """What :func:`collect` wrote.

    Attributes:
        path: The dataset file.
        env: Env kind.
        preset: Preset name.
        n_demos: Demos written.
        total_steps: Sum of the demo lengths.
        seconds: Wall time of the collection (simulation and writing).
        workers: Worker processes used.
        by_operator: Operator id -> ``(successes, demos)``.
        failures: Failure kind -> count over all demos.
        discarded: Failed episodes discarded by ph retries.
        masks: Filter key -> number of demos.
    """

    path: Path
    env: str
    preset: str
    n_demos: int
    total_steps: int
    seconds: float
    workers: int
    by_operator: dict[str, tuple[int, int]] = field(default_factory=dict)
    failures: dict[str, int] = field(default_factory=dict)
    discarded: int = 0
    masks: dict[str, int] = field(default_factory=dict)


def derive_seed(*words: int) -> int:
    """A 32-bit seed drawn from ``words`` (each taken modulo 2**32): the same words, the same seed."""
    return int(np.random.SeedSequence([int(w) & 0xFFFFFFFF for w in words]).generate_state(1)[0])


def plan_jobs(env: EnvKind, preset: Preset, n_demos: int | None = None, seed: int = 0) -> list[DemoJob]:
    """The demo slots of a collection, in storage order.

    Args:
        env: ``"lift"`` or ``"pointlift"``.
        preset: ``"ph"``, ``"mh"`` or ``"lq"``.
        n_demos: Total demos; default the preset's (200 ph, 300 mh).
        seed: Collection seed.

    Returns:
        One job per demo.

    Raises:
        ConfigError: Unknown env or preset, or ``n_demos`` smaller than the number of operators.
    """
    if env not in ENV_KINDS:
        raise ConfigError(f"env: {env!r} is not one of {list(ENV_KINDS)}")
    if preset not in PRESETS:
        raise ConfigError(f"preset: {preset!r} is not one of {list(PRESETS)}")
    operators = PRESET_OPERATORS[preset]
    total = PRESET_DEMOS[preset] if n_demos is None else int(n_demos)
    if total < len(operators):
        raise ConfigError(
            f"n_demos: {total} is too few for preset {preset!r}, which needs at least {len(operators)} "
            f"(one per operator)"
        )
    base, extra = divmod(total, len(operators))
    jobs = []
    for k, (operator_id, skill) in enumerate(operators):
        persona = derive_seed(seed, 0x0BE4A70, k)
        for _ in range(base + (1 if k < extra else 0)):
            jobs.append(DemoJob(len(jobs), operator_id, skill, persona, int(seed), preset == "ph"))
    return jobs


def split_masks(
    names: Sequence[str], skills: Sequence[str], preset: Preset, seed: int
) -> dict[str, list[str]]:
    """The filter-key masks of a collection (see the module docstring).

    Args:
        names: Demo names in storage order.
        skills: Skill of each demo.
        preset: ``"ph"``, ``"mh"`` or ``"lq"`` (mh and lq add the skill masks).
        seed: Seed of the train/valid split.

    Returns:
        Filter key -> demo names (in storage order).
    """
    n = len(names)
    n_valid = max(1, round(VALID_FRACTION * n)) if n >= 2 else 0
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x5B117])
    valid_idx = set(rng.permutation(n)[:n_valid].tolist())
    masks: dict[str, list[str]] = {
        "train": [m for i, m in enumerate(names) if i not in valid_idx],
        "valid": [m for i, m in enumerate(names) if i in valid_idx],
    }
    if preset != "ph":
        groups = ("worse", "okay", "better")
        for g in groups:
            masks[g] = [m for m, s in zip(names, skills, strict=True) if s == g]
        for a, b in (("worse", "okay"), ("worse", "better"), ("okay", "better")):
            masks[f"{a}_{b}"] = [m for m, s in zip(names, skills, strict=True) if s in (a, b)]
    return masks


# -- workers -----------------------------------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def _worker_env(env_kind: EnvKind) -> Any:
    """The process's env of ``env_kind`` (created on first use and kept)."""
    if _WORKER.get("kind") != env_kind:
        import gymnasium as gym

        import phirl_gym  # noqa: F401 - registers the environments

        if "env" in _WORKER:
            _WORKER["env"].close()
        env = gym.make(ENV_IDS[env_kind], disable_env_checker=True)
        _WORKER.update(kind=env_kind, env=env, model_xml=env.unwrapped.model_xml(), env_args=None)
        _WORKER["env_args"] = env.unwrapped.env_args()
    return _WORKER["env"]


def _init_worker(env_kind: EnvKind) -> None:
    # Ctrl-C reaches the whole process group: let the parent handle it (it terminates the pool) instead
    # of every worker printing a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker_env(env_kind)


@dataclass
class RecordedDemo:
    """One recorded episode: the demo as robomimic stores it, and the state after its last action.

    Attributes:
        demo: The ``data/<name>`` group's content.
        final_state: ``(S,)`` float64 simulator state after the last action (the ``final_state`` dataset).
    """

    demo: DemoRecord
    final_state: np.ndarray


class EpisodeRecorder:
    """Records everything robomimic stores of one episode; pass it as the ``on_step`` callback.

    It follows :func:`~phirl_gym.data.operators.run_episode`'s ``on_step`` protocol: called once right
    after the reset with ``(None, None, None)`` and after every applied action with ``(action, reward,
    info)``; each call reads the env's raw observation and simulator state.

    Args:
        env: A phirl_gym env (``env.unwrapped`` has ``raw_observation`` and ``get_state``).
    """

    def __init__(self, env: Any) -> None:
        self._env = env.unwrapped
        self._raws: list[dict[str, np.ndarray]] = []
        self._states: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._rewards: list[float] = []
        self._successes: list[bool] = []

    def __call__(self, action: np.ndarray | None, reward: float | None, info: dict[str, Any] | None) -> None:
        """Record the current state, and the action that led to it (None right after the reset)."""
        self._raws.append(self._env.raw_observation())
        self._states.append(self._env.get_state())
        if action is not None and info is not None:
            self._actions.append(np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0))
            self._rewards.append(float(info.get("env_reward", reward)))
            self._successes.append(bool(info["is_success"]))

    def record(self, name: str, model_file: str, attrs: dict[str, Any]) -> RecordedDemo:
        """The recorded episode as demo ``name``.

        Args:
            name: Demo group name, ``demo_<i>``.
            model_file: robomimic's ``model_file`` attribute (the MJCF xml; ``""`` on PointLift).
            attrs: Demo attributes.

        Returns:
            ``obs``, ``next_obs`` (float64 per key), ``actions`` (clipped to [-1, 1]), ``rewards``
            (``info["env_reward"]``), ``dones`` (1 where the next state is a success state and at the last
            step), ``states`` (before each action) and the final state.

        Raises:
            PhirlError: No action was recorded.
        """
        if not self._actions:
            raise PhirlError(f"{name}: the episode recorded no step")
        raws, keys = self._raws, list(self._raws[0])
        dones = np.array(self._successes, dtype=np.int64)
        dones[-1] = 1
        demo = DemoRecord(
            name=name,
            obs={k: np.stack([r[k] for r in raws[:-1]]).astype(np.float64) for k in keys},
            next_obs={k: np.stack([r[k] for r in raws[1:]]).astype(np.float64) for k in keys},
            actions=np.stack(self._actions),
            rewards=np.array(self._rewards, dtype=np.float64),
            dones=dones,
            states=np.stack(self._states[:-1]).astype(np.float64),
            model_file=model_file,
            attrs=attrs,
        )
        return RecordedDemo(demo, np.asarray(self._states[-1], dtype=np.float64))


def write_demos(
    out: str | os.PathLike[str],
    recorded: Sequence[RecordedDemo],
    env_args: dict[str, Any],
    masks: dict[str, list[str]] | None = None,
) -> None:
    """Write recorded demos in robomimic's layout plus each demo's ``final_state`` dataset, atomically.

    Args:
        out: Destination ``.hdf5`` file (replaced if it exists; never left partial).
        recorded: The demos, in storage order.
        env_args: robomimic ``env_args`` of the env they were recorded in.
        masks: Filter key -> demo names.

    Raises:
        DatasetError: Inconsistent demos or masks (see :func:`~phirl_gym.data.robomimic.write_robomimic`).
    """
    import h5py

    from phirl_gym.data._atomic import atomic_path
    from phirl_gym.data.robomimic import write_robomimic

    with atomic_path(out) as tmp:
        write_robomimic(tmp, [r.demo for r in recorded], env_args, masks)
        with h5py.File(tmp, "r+") as f:
            for rec in recorded:
                f[f"data/{rec.demo.name}"].create_dataset(FINAL_STATE, data=rec.final_state)


def _run_job(args: tuple[EnvKind, DemoJob]) -> tuple[int, RecordedDemo, dict[str, Any]]:
    env_kind, job = args
    env = _worker_env(env_kind)
    operator = ScriptedOperator(env_kind, job.skill, job.persona_seed)
    attempts = PH_MAX_ATTEMPTS if job.require_success else 1
    for attempt in range(attempts):
        env_seed = derive_seed(job.seed, job.index, attempt, 0)
        operator_seed = derive_seed(job.seed, job.index, attempt, 1)
        recorder = EpisodeRecorder(env)
        res = run_episode(env, operator, env_seed, operator_seed=operator_seed, on_step=recorder)
        if res["success"] or not job.require_success:
            break
    else:
        raise PhirlError(
            f"collect: demo_{job.index}: operator {job.operator_id} failed {attempts} episodes in a row"
        )
    attrs = {
        "operator": job.operator_id,
        "skill": job.skill,
        "success": bool(res["success"]),
        "failure": res["failure"] or "",
        "first_success": -1 if res["first_success"] is None else int(res["first_success"]),
        "seed": env_seed,
        "operator_seed": operator_seed,
        "persona_seed": job.persona_seed,
        "attempt": attempt,
        "misses": int(res["misses"]),
        "drops": int(res["drops"]),
        "pauses": int(res["pauses"]),
    }
    return job.index, recorder.record(f"demo_{job.index}", _WORKER["model_xml"], attrs), _WORKER["env_args"]


def _results(
    env: EnvKind, jobs: list[DemoJob], workers: int
) -> Iterator[tuple[int, RecordedDemo, dict[str, Any]]]:
    """Run the jobs, yielding ``(index, demo, env_args)`` as they complete (any order)."""
    tasks = [(env, job) for job in jobs]
    if workers <= 1:
        try:
            for task in tasks:
                yield _run_job(task)
        finally:  # do not keep a simulator alive in this process after the collection
            env_obj = _WORKER.pop("env", None)
            _WORKER.clear()
            if env_obj is not None:
                env_obj.close()
        return
    ctx = multiprocessing.get_context("spawn")
    pool = ctx.Pool(processes=workers, initializer=_init_worker, initargs=(env,))
    try:
        yield from pool.imap_unordered(_run_job, tasks, chunksize=1)
        pool.close()
    finally:
        pool.terminate()
        pool.join()


def check_output_path(out: Path) -> None:
    """Fail early (before minutes of work) when ``out`` cannot be written.

    Args:
        out: The destination file.

    Raises:
        ConfigError: ``out`` is a directory, or the closest existing parent directory is not writable.
    """
    if out.is_dir():
        raise ConfigError(f"{out}: out: is a directory, expected a .hdf5 file path")
    parent = out.parent if str(out.parent) else Path(".")
    existing = parent
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK):
        raise ConfigError(f"{out}: out: directory {existing} is not writable")


def progress_bar(enabled: bool) -> Progress:
    """The progress bar of a recording on stderr: episodes done, successes, time elapsed and remaining.

    Add its task with a ``successes`` field (``bar.add_task(text, total=n, successes=0)``).

    Args:
        enabled: Show it; it shows only when stderr is a terminal too.
    """
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[successes]} successful"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    console = Console(stderr=True)
    return Progress(*columns, console=console, disable=not (enabled and console.is_terminal))


def collect(
    env: EnvKind,
    preset: Preset,
    out: str | os.PathLike[str],
    n_demos: int | None = None,
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
) -> CollectSummary:
    """Collect a dataset with scripted operators and write it in robomimic's layout.

    Args:
        env: ``"lift"`` or ``"pointlift"``.
        preset: ``"ph"`` (200 successful demos of one proficient operator) or ``"mh"`` (300 demos of six
            operators of three skills); see the module docstring.
        out: Destination ``.hdf5`` file (written atomically; replaced if it exists).
        n_demos: Scale the preset to this many demos, keeping its proportions.
        seed: Collection seed; the same seed gives the same file whatever ``workers`` is.
        workers: Worker processes (``1`` runs in this process).
        progress: Show a rich progress bar (only when stderr is a terminal).

    Returns:
        A :class:`CollectSummary`.

    Raises:
        ConfigError: Bad env, preset, ``n_demos``, ``workers`` or ``out``.
        PhirlError: A ph slot kept failing (should not happen with the proficient operator).
    """
    if int(workers) < 1:
        raise ConfigError(f"workers: must be >= 1, got {workers}")
    if n_demos is not None and int(n_demos) < 1:
        raise ConfigError(f"n_demos: must be >= 1, got {n_demos}")
    target = Path(out)
    check_output_path(target)
    jobs = plan_jobs(env, preset, n_demos, seed)
    workers = min(int(workers), len(jobs))
    start = time.perf_counter()
    ordered, env_args = _record_jobs(env, preset, jobs, workers, progress)
    demos = [r.demo for r in ordered]
    names = [d.name for d in demos]
    masks = split_masks(names, [j.skill for j in jobs], preset, seed)
    write_demos(target, ordered, env_args, masks)
    summary = CollectSummary(
        path=target,
        env=env,
        preset=preset,
        n_demos=len(demos),
        total_steps=int(sum(d.num_samples for d in demos)),
        seconds=time.perf_counter() - start,
        workers=workers,
        discarded=int(sum(d.attrs["attempt"] for d in demos)),
        masks={k: len(v) for k, v in masks.items()},
    )
    _count_outcomes(summary, demos)
    return summary


def _record_jobs(
    env: EnvKind, preset: Preset, jobs: list[DemoJob], workers: int, progress: bool
) -> tuple[list[RecordedDemo], dict[str, Any]]:
    """Run every job under a progress bar; the recorded demos in job order and the env_args recorded in."""
    records: dict[int, RecordedDemo] = {}
    env_args: dict[str, Any] = {}
    successes = 0
    with progress_bar(progress) as bar:
        task = bar.add_task(f"collect {env} {preset}", total=len(jobs), successes=0)
        for index, rec, recorded_in in _results(env, jobs, workers):
            records[index], env_args = rec, recorded_in
            successes += bool(rec.demo.attrs["success"])
            bar.update(task, advance=1, successes=successes)
    return [records[j.index] for j in jobs], env_args


def _count_outcomes(summary: CollectSummary, demos: Sequence[DemoRecord]) -> None:
    """Add each demo's success to ``summary.by_operator`` and its failure kind to ``summary.failures``."""
    for d in demos:
        wins, count = summary.by_operator.get(d.attrs["operator"], (0, 0))
        summary.by_operator[d.attrs["operator"]] = (wins + int(d.attrs["success"]), count + 1)
        if d.attrs["failure"]:
            summary.failures[d.attrs["failure"]] = summary.failures.get(d.attrs["failure"], 0) + 1
