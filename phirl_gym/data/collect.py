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

The file is written atomically (:func:`phirl_gym.data.robomimic.write_robomimic`): an interrupted
collection never leaves a partial file at ``out``.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from phirl_gym.data.operators import ENV_KINDS, EnvKind, ScriptedOperator, Skill, run_episode
from phirl_gym.envs import ENV_IDS
from phirl_gym.errors import ConfigError, PhirlError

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


def _derive_seed(*words: int) -> int:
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
        persona = _derive_seed(seed, 0x0BE4A70, k)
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


def record_demo(env: Any, operator: ScriptedOperator, env_seed: int, operator_seed: int) -> dict[str, Any]:
    """Run one episode and record everything robomimic stores.

    Args:
        env: A phirl_gym env.
        operator: The operator (reset inside).
        env_seed: Seed of the env reset.
        operator_seed: Seed of the operator's episode.

    Returns:
        ``obs``, ``next_obs`` (key -> ``(N, d)`` float64), ``actions``, ``rewards``, ``dones``,
        ``states``, ``final_state`` (the state after the last action) and ``result`` (the
        :func:`~phirl_gym.data.operators.run_episode` summary).
    """
    u = env.unwrapped
    raws: list[dict[str, np.ndarray]] = []
    states: list[np.ndarray] = []
    actions: list[np.ndarray] = []
    rewards: list[float] = []
    successes: list[bool] = []

    def on_step(action: np.ndarray | None, reward: float | None, info: dict[str, Any] | None) -> None:
        raws.append(u.raw_observation())
        states.append(u.get_state())
        if action is not None and info is not None:
            actions.append(np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0))
            rewards.append(float(info.get("env_reward", reward)))
            successes.append(bool(info["is_success"]))

    result = run_episode(env, operator, env_seed, operator_seed=operator_seed, on_step=on_step)
    n = len(actions)
    if n == 0:
        raise PhirlError(f"{ENV_IDS[operator.env_kind]}: episode with seed {env_seed} recorded no step")
    keys = list(raws[0])
    dones = np.array(successes, dtype=np.int64)
    dones[-1] = 1
    return {
        "obs": {k: np.stack([r[k] for r in raws[:-1]]).astype(np.float64) for k in keys},
        "next_obs": {k: np.stack([r[k] for r in raws[1:]]).astype(np.float64) for k in keys},
        "actions": np.stack(actions),
        "rewards": np.array(rewards, dtype=np.float64),
        "dones": dones,
        "states": np.stack(states[:-1]).astype(np.float64),
        "final_state": np.asarray(states[-1], dtype=np.float64),
        "result": result,
    }


def _run_job(args: tuple[EnvKind, DemoJob]) -> dict[str, Any]:
    env_kind, job = args
    env = _worker_env(env_kind)
    operator = ScriptedOperator(env_kind, job.skill, job.persona_seed)
    attempts = PH_MAX_ATTEMPTS if job.require_success else 1
    for attempt in range(attempts):
        env_seed = _derive_seed(job.seed, job.index, attempt, 0)
        operator_seed = _derive_seed(job.seed, job.index, attempt, 1)
        rec = record_demo(env, operator, env_seed, operator_seed)
        if rec["result"]["success"] or not job.require_success:
            break
    else:
        raise PhirlError(
            f"collect: demo_{job.index}: operator {job.operator_id} failed {attempts} episodes in a row"
        )
    res = rec.pop("result")
    rec["attrs"] = {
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
    rec["index"] = job.index
    rec["model_file"] = _WORKER["model_xml"]
    rec["env_args"] = _WORKER["env_args"]
    return rec


def _results(env: EnvKind, jobs: list[DemoJob], workers: int) -> Iterator[dict[str, Any]]:
    """Run the jobs, yielding results as they complete (any order)."""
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
    import h5py
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from phirl_gym.data._atomic import atomic_path
    from phirl_gym.data.robomimic import DemoRecord, write_robomimic

    if int(workers) < 1:
        raise ConfigError(f"workers: must be >= 1, got {workers}")
    if n_demos is not None and int(n_demos) < 1:
        raise ConfigError(f"n_demos: must be >= 1, got {n_demos}")
    target = Path(out)
    check_output_path(target)
    jobs = plan_jobs(env, preset, n_demos, seed)
    workers = min(int(workers), len(jobs))
    start = time.perf_counter()
    console = Console(stderr=True)
    records: dict[int, dict[str, Any]] = {}
    successes = 0
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[successes]} successful"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console, disable=not (progress and console.is_terminal)) as bar:
        task = bar.add_task(f"collect {env} {preset}", total=len(jobs), successes=0)
        for rec in _results(env, jobs, workers):
            records[rec["index"]] = rec
            successes += bool(rec["attrs"]["success"])
            bar.update(task, advance=1, successes=successes)
    ordered = [records[j.index] for j in jobs]
    demos = [
        DemoRecord(
            name=f"demo_{r['index']}",
            obs=r["obs"],
            next_obs=r["next_obs"],
            actions=r["actions"],
            rewards=r["rewards"],
            dones=r["dones"],
            states=r["states"],
            model_file=r["model_file"],
            attrs=r["attrs"],
        )
        for r in ordered
    ]
    names = [d.name for d in demos]
    masks = split_masks(names, [j.skill for j in jobs], preset, seed)
    with atomic_path(target) as tmp:
        write_robomimic(tmp, demos, ordered[0]["env_args"], masks)
        with h5py.File(tmp, "r+") as f:
            for demo, rec in zip(demos, ordered, strict=True):
                f[f"data/{demo.name}"].create_dataset(FINAL_STATE, data=rec["final_state"])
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
    for d in demos:
        wins, count = summary.by_operator.get(d.attrs["operator"], (0, 0))
        summary.by_operator[d.attrs["operator"]] = (wins + int(d.attrs["success"]), count + 1)
        if d.attrs["failure"]:
            summary.failures[d.attrs["failure"]] = summary.failures.get(d.attrs["failure"], 0) + 1
    return summary
