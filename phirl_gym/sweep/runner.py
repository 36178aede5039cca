"""Run a sweep's cells on Ray, one worker process per core, resumably.

A cell whose ``cell.json`` exists is finished and skipped; a cell with a checkpoint resumes from it; any
other cell starts afresh. A cell that raises, or whose worker process dies, is recorded as failed (in its
``failed.json`` and the report) and the others go on. Ctrl-C stops the running cells (they resume from
their last checkpoint next time) and leaves every finished cell intact.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from phirl_gym.checkpoints import POINTER
from phirl_gym.data import write_atomic
from phirl_gym.errors import ConfigError
from phirl_gym.run_files import ACTOR_FILE, CLONE_FILE, REWARD_FILE
from phirl_gym.sweep.grid import FILES_FILE, Cell, Grid
from phirl_gym.sweep.prereg import git, preregistration

CELL_FILE, FAILED_FILE = "cell.json", "failed.json"


@dataclass(frozen=True)
class Files:
    """A dataset's files: what the runs train on and the held-out set (None: no alignment)."""

    dataset: str
    annotations: str
    heldout_dataset: str | None = None
    heldout_annotations: str | None = None


def _collect_and_annotate(env: str, preset: str, stem: Path, n_demos: int | None, seed: int, fraction: float):
    from phirl_gym.data.annotate import annotate
    from phirl_gym.data.collect import collect

    data, ann = stem.with_suffix(".hdf5"), Path(f"{stem}_annotations.json")
    if not data.exists():
        collect(env, preset, data, n_demos=n_demos, seed=seed, workers=os.cpu_count() or 1, progress=False)
    if not ann.exists():
        annotate(data, ann, fraction=fraction, seed=seed, progress=False)
    return str(data), str(ann)


def print_now(line: str) -> None:
    """Prints a progress line at once, so a log file written under nohup keeps up."""
    print(line, flush=True)


def prepare_datasets(grid: Grid, out: Path, say: Callable[[str], None] = print_now) -> dict[str, Files]:
    """Collect and annotate every preset dataset (once: existing files are reused) under ``out/data``.

    Returns the files by :meth:`Grid.files_key`: a dataset drawn ``per_seed`` has one entry per seed.
    """
    folder = out / "data"
    folder.mkdir(parents=True, exist_ok=True)
    files = {}
    for name, spec in grid.datasets.items():
        if spec.preset is None:
            files[name] = Files(
                spec.dataset or "", spec.annotations or "", spec.heldout_dataset, spec.heldout_annotations
            )
            continue
        held: tuple[str | None, str | None] = (None, None)
        if spec.heldout_demos:
            seed = spec.heldout_data_seed
            stem = f"{name}_heldout" if spec.heldout_seed is None else f"{name}_heldout_seed{seed}"
            if spec.heldout_preset is not None:
                stem = f"heldout_{spec.heldout_preset}_{spec.heldout_demos}_seed{seed}"
            preset = spec.heldout_preset or spec.preset
            held = _collect_and_annotate(grid.env, preset, folder / stem, spec.heldout_demos, seed, 1.0)
        draws = (
            {f"{name}@{k}": spec.data_seed_of(k) for k in grid.seeds}
            if spec.per_seed
            else {name: spec.data_seed}
        )
        for key, seed in draws.items():
            say(f"dataset {key}: {spec.preset}, {spec.n_demos or 'all'} demos, data seed {seed}")
            stem = folder / (f"{name}_data{seed}" if spec.per_seed else name)
            data, ann = _collect_and_annotate(grid.env, spec.preset, stem, spec.n_demos, seed, spec.fraction)
            files[key] = Files(data, ann, *held)
    write_atomic(
        folder / FILES_FILE, json.dumps({k: dataclasses.asdict(v) for k, v in files.items()}, indent=2)
    )
    return files


#: What a finished cell of a tuning or test grid keeps beside its results (the rest is deleted, so the
#: folder can be committed): the reward net, and for a test cell the actor ``phirl evaluate`` replays.
_KEPT_WEIGHTS = {"tune": (REWARD_FILE,), "test": (REWARD_FILE, ACTOR_FILE)}
_WEIGHTS = ("policy.zip", "policy_best.zip", "trainer.safetensors", ACTOR_FILE, REWARD_FILE, CLONE_FILE)


def run_cell(
    config: dict[str, Any],
    run_dir: str,
    episodes: int,
    files: Files,
    eval_seed: int = 0,
    phase: str = "",
    commit: str | None = None,
) -> dict[str, Any]:
    """Train (or resume) one cell, evaluate its final policy and its reward's alignment; write cell.json.

    A run that started from a clone has the clone evaluated too, with the same episodes and seed
    (``clone`` in ``cell.json``), so the two compare start state for start state.

    Args:
        config: The cell's RunConfig fields.
        run_dir: Its run directory.
        episodes: Final-policy evaluation episodes.
        files: Its dataset's files (the held-out set for alignment).
        eval_seed: Seed of the final evaluation's start states.
        phase: The grid's phase: a tuning or test cell keeps only the weights ``_KEPT_WEIGHTS`` names.
        commit: The code's commit, recorded in ``cell.json`` (a test grid's report checks it).
    """
    import numpy as np

    from phirl_gym.alignment import run_alignment
    from phirl_gym.checkpoints import has_checkpoint
    from phirl_gym.evaluate import evaluate_run
    from phirl_gym.settings import RunConfig
    from phirl_gym.train import train

    run, start = Path(run_dir), time.perf_counter()
    train(RunConfig.from_dict(config), run, resume=has_checkpoint(run), progress=False)
    evaluation = evaluate_run(run, episodes=episodes, seed=eval_seed)
    fields = ("episodes", "success_count", "success_rate", "success_at_end_rate", "env_reward_mean")
    curve = np.genfromtxt(run / "eval_curve.csv", delimiter=",", names=True, ndmin=1)
    columns = [
        c for c in ("success_rate", "success_at_end_rate", "env_reward_mean") if c in curve.dtype.names
    ]
    result = {
        "final": {k: evaluation[k] for k in fields},
        "curve": {name: curve[name].tolist() for name in ("timesteps", *columns)},
        **({"eval_seed": eval_seed, "commit": commit} if phase else {}),
    }
    if (run / CLONE_FILE).exists():
        clone = evaluate_run(run, episodes=episodes, seed=eval_seed, clone=True)
        result["clone"] = {k: clone[k] for k in fields}
    # BC and SAC on the env's reward learn none; GAIL's reads actions, not the states progress is of
    ranks = (run / REWARD_FILE).exists() and config.get("method") != "gail"
    if files.heldout_dataset and files.heldout_annotations and ranks:
        result["alignment"] = run_alignment(run, files.heldout_dataset, files.heldout_annotations)
    result["seconds"] = round(time.perf_counter() - start, 1)
    write_atomic(run / CELL_FILE, json.dumps(result, indent=2))
    remove_checkpoints(run)
    if phase:
        for name in set(_WEIGHTS) - set(_KEPT_WEIGHTS[phase]):
            (run / name).unlink(missing_ok=True)
    return result


def remove_checkpoints(run: Path) -> None:
    """Delete a finished cell's checkpoint (~100 MB with SAC's replay buffer; cell.json marks it done)."""
    (run / POINTER).unlink(missing_ok=True)
    for folder in run.glob("checkpoint-*"):
        shutil.rmtree(folder, ignore_errors=True)


def _failed(run: Path, message: str) -> None:
    run.mkdir(parents=True, exist_ok=True)
    write_atomic(run / FAILED_FILE, json.dumps({"error": message}, indent=2))


def run_sweep(
    grid: Grid,
    out: str | os.PathLike[str],
    address: str | None = None,
    workers: int | None = None,
    cell_fn: Callable[..., dict[str, Any]] = run_cell,
    say: Callable[[str], None] = print_now,
    grid_file: str | os.PathLike[str] | None = None,
) -> dict[Cell, str]:
    """Run every unfinished cell; returns each cell's status (``done``, ``failed``, ``skipped``).

    Args:
        grid: The grid.
        out: The sweep's folder (cells in ``<out>/<dataset>/[<variant>/]<method>/seed<k>``).
        address: An existing Ray cluster (default: a local one with ``workers`` CPUs).
        workers: Parallel cells on a local cluster (default: the machine's cores).
        cell_fn: The function run per cell (tests replace it).
        say: Where progress lines go.
        grid_file: The grid's file: a test grid must be committed there (:func:`preregistration`).

    Raises:
        ConfigError: A test grid without its file, or whose checkout is not clean or not the one its
            first cells ran at.
    """
    import ray

    root = Path(out)
    commit = preregistration(grid_file, root) if grid.phase == "test" else None
    if grid.phase == "tune" and grid_file is not None:  # recorded where known, not required
        try:
            commit = git(Path(grid_file).resolve().parent, "rev-parse", "HEAD")
        except ConfigError:
            commit = None
    files = prepare_datasets(grid, root, say)
    status: dict[Cell, str] = {}
    todo = []
    for cell in grid.cells():
        run = root / cell.path
        if (run / CELL_FILE).exists():
            status[cell] = "skipped"
        else:
            (run / FAILED_FILE).unlink(missing_ok=True)
            todo.append(cell)
    say(f"{len(todo)} cells to run, {len(status)} finished before")
    if not todo:
        return status
    if address is None:
        ray.init(num_cpus=workers or os.cpu_count(), include_dashboard=False, log_to_driver=False)
    else:
        ray.init(address=address, log_to_driver=False)
    try:
        _dispatch(ray, grid, root, files, todo, cell_fn, status, say, commit)
    finally:
        ray.shutdown()
    return status


def _dispatch(
    ray: Any,
    grid: Grid,
    root: Path,
    files: dict[str, Files],
    todo: list[Cell],
    cell_fn,
    status,
    say,
    commit: str | None,
):
    remote = ray.remote(num_cpus=1, max_retries=0)(cell_fn)
    pending = {}
    for cell in todo:
        f = files[grid.files_key(cell)]
        config = json.loads(grid.run_config(cell, f.dataset, f.annotations).to_json())
        extra = {"eval_seed": grid.eval_seed, "phase": grid.phase, "commit": commit} if grid.phase else {}
        pending[remote.remote(config, str(root / cell.path), grid.episodes, f, **extra)] = cell
    total, start = len(pending), time.perf_counter()
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=60)
            for ref in ready:
                cell = pending.pop(ref)
                status[cell] = _collect(ray, ref, root / cell.path, cell, say)
            done = total - len(pending)
            if not ready:
                say(f"{done}/{total} cells finished, {time.perf_counter() - start:.0f} s")
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        say(f"interrupted: {len(status)} cells finished are kept; run the sweep again to continue")
        raise


def _collect(ray: Any, ref: Any, run: Path, cell: Cell, say: Callable[[str], None]) -> str:
    try:
        result = ray.get(ref)
    except Exception as err:  # a raised error or a dead worker: this cell failed, the sweep goes on
        cause = getattr(err, "cause", None) or err
        message = " ".join(f"{type(cause).__name__}: {cause}".split())[:500]
        _failed(run, message + "\n" + "".join(traceback.format_exception_only(type(err), err))[-2000:])
        say(f"{cell.path}: failed ({message[:200]})")
        return "failed"
    final = result["final"]
    say(f"{cell.path}: final policy {final['success_count']}/{final['episodes']} ({result['seconds']:.0f} s)")
    return "done"


__all__ = [
    "CELL_FILE",
    "FAILED_FILE",
    "Files",
    "prepare_datasets",
    "remove_checkpoints",
    "run_cell",
    "run_sweep",
]
