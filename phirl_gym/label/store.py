"""What people label and where it goes: the demos to annotate, their boundaries, and the annotation file.

A :class:`LabelStore` holds the demos of one labelling session (those picked by ``--fraction`` or named
by ``--demos``, plus every demo the annotation file already holds) and writes each saved label into the
project's annotation JSON (:mod:`phirl_gym.data.annotations`, the file ``phirl annotate`` writes and
``phirl train`` reads), atomically, under each annotator's name. A demo keeps the boundaries it was first
labelled with, so every annotator labels the same states; its progress is the mean over annotators.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from phirl_gym.data.annotate import DEFAULT_SEGMENTS, equal_boundaries, pick_demos, read_final_states
from phirl_gym.data.annotations import (
    AnnotationSet,
    DemoAnnotation,
    check_progress,
    load_annotations,
    save_annotations,
)
from phirl_gym.data.robomimic import RobomimicDataset
from phirl_gym.errors import AnnotationError, ConfigError

#: Annotator names: letters, digits, ``.``, ``_`` and ``-``, at most 40.
ANNOTATOR_NAME = re.compile(r"^[A-Za-z0-9._-]{1,40}$")


@dataclass(frozen=True)
class LabelTask:
    """One demo to label: its name and the state indices of its segment boundaries."""

    demo: str
    boundaries: tuple[int, ...]


def check_annotator(name: Any, where: str = "annotator") -> str:
    """``name`` if it is a valid annotator name, else a ConfigError naming ``where``."""
    if not isinstance(name, str) or not ANNOTATOR_NAME.match(name):
        raise ConfigError(f"{where}: {name!r} is not a name of 1-40 letters, digits, '.', '_' or '-'")
    return name


def check_values(values: Any, n_boundaries: int, where: str) -> list[float]:
    """One finite progress in [0, 100] per boundary, else an AnnotationError naming the entry."""
    if not isinstance(values, list) or len(values) != n_boundaries:
        count = len(values) if isinstance(values, list) else type(values).__name__
        raise AnnotationError(f"{where}: expected {n_boundaries} values (one per boundary), got {count}")
    return [check_progress(value, f"{where}[{i}]") for i, value in enumerate(values)]


def choose_demos(
    dataset: RobomimicDataset, fraction: float | None, demos: Sequence[str] | None, seed: int, where: str
) -> list[str]:
    """The demos named by ``demos``, else a skill-balanced ``fraction`` (as ``phirl annotate`` picks).

    Raises:
        ConfigError: Both or an unknown demo given, or ``fraction`` outside (0, 1].
    """
    if demos:
        if fraction is not None:
            raise ConfigError("--demos and --fraction: give one of them")
        unknown = [d for d in demos if d not in dataset.names]
        if unknown:
            raise ConfigError(f"{where}: --demos: {', '.join(unknown)} not in the dataset")
        return list(dict.fromkeys(demos))
    fraction = 0.1 if fraction is None else float(fraction)
    if not 0.0 < fraction <= 1.0:
        raise ConfigError(f"--fraction: {fraction} is outside (0, 1]")
    return pick_demos(dataset.names, dataset.masks, fraction, seed)[0]


class LabelStore:
    """The demos of a labelling session and their annotation file (see the module docstring).

    Args:
        dataset_path: The dataset file.
        dataset: The dataset, read from it.
        out: The annotation file; read first when it exists (resume), else created on the first save.
        demos: The demos to label, in order (the file's other demos are listed after them).
        segments: Equal segments of a demo that has no boundaries yet.

    Raises:
        AnnotationError: ``out`` is unreadable, annotates another dataset, or does not fit this one.
    """

    def __init__(
        self,
        dataset_path: Path,
        dataset: RobomimicDataset,
        out: Path,
        demos: Sequence[str],
        segments: int = DEFAULT_SEGMENTS,
    ) -> None:
        if int(segments) < 1:
            raise ConfigError(f"--segments: must be >= 1, got {segments}")
        self.dataset_path, self.dataset, self.out = dataset_path, dataset, out
        self._lock = threading.Lock()
        self._annotations = self._read_existing()
        finals = read_final_states(dataset_path, list(demos))
        names = list(dict.fromkeys([*demos, *self._annotations.demos]))
        self.tasks: dict[str, LabelTask] = {}
        for name in names:
            if name in self._annotations.demos:
                bounds = self._annotations.demos[name].boundaries()
            else:
                last = dataset.demo(name).num_samples - (0 if name in finals else 1)
                bounds = equal_boundaries(max(last, 1), int(segments))
            self.tasks[name] = LabelTask(name, tuple(int(b) for b in bounds))

    def _read_existing(self) -> AnnotationSet:
        name = self.dataset_path.name
        if not self.out.exists():
            return AnnotationSet(dataset=name, demos={}, source=str(self.out))
        existing = load_annotations(self.out)
        if existing.dataset not in (None, name):
            raise AnnotationError(f"{self.out}: dataset: annotates {existing.dataset!r}, not {name!r}")
        existing.validate_against(self.dataset)
        return AnnotationSet(dataset=name, demos=dict(existing.demos), source=str(self.out))

    def labels(self, demo: str) -> dict[str, list[float]]:
        """Annotator name -> progress at each boundary of ``demo`` (empty when nobody labelled it)."""
        with self._lock:
            ann = self._annotations.demos.get(demo)
            return {} if ann is None else {a: list(v) for a, v in ann.labels.items()}

    def summary(self) -> list[dict[str, Any]]:
        """Every demo with its boundaries and the annotators who labelled it, in session order."""
        with self._lock:
            rows = []
            for name, task in self.tasks.items():
                ann = self._annotations.demos.get(name)
                by = [] if ann is None else list(ann.annotator_ids)
                rows.append({"demo": name, "boundaries": list(task.boundaries), "labelled_by": by})
            return rows

    def save(self, demo: str, annotator: str, values: Any) -> DemoAnnotation:
        """Validate ``annotator``'s labels of ``demo`` and write the annotation file atomically.

        Raises:
            ConfigError: Unknown demo or bad annotator name.
            AnnotationError: Not one finite value in [0, 100] per boundary, or the demo's stored
                annotation has no per-annotator labels to add to.
        """
        if demo not in self.tasks:
            raise ConfigError(f"demo: {demo!r} is not one of this session's demos")
        check_annotator(annotator)
        task = self.tasks[demo]
        checked = check_values(values, len(task.boundaries), f"{demo}.labels.{annotator}")
        with self._lock:
            old = self._annotations.demos.get(demo)
            if old is not None and not old.labels:
                raise AnnotationError(f"{self.out}: demos.{demo}.labels: none stored, so no mean to add to")
            labels = {**(old.labels if old else {}), annotator: checked}
            ann = DemoAnnotation.from_boundaries(demo, task.boundaries, labels=labels)
            demos = {**self._annotations.demos, demo: ann}
            updated = AnnotationSet(dataset=self._annotations.dataset, demos=demos, source=str(self.out))
            save_annotations(self.out, updated)
            self._annotations = updated
            return ann

    def agreement(self) -> list[dict[str, Any]]:
        """For each demo with two or more annotators: the mean absolute difference per boundary.

        The difference at a boundary is averaged over every pair of annotators; ``mean`` averages it
        over the boundaries.
        """
        with self._lock:
            rows = []
            for name, ann in self._annotations.demos.items():
                if len(ann.labels) < 2:
                    continue
                values = np.array(list(ann.labels.values()))
                diffs = np.mean([np.abs(a - b) for a, b in combinations(values, 2)], axis=0)
                rows.append(
                    {
                        "demo": name,
                        "annotators": list(ann.labels),
                        "per_boundary": [round(float(d), 2) for d in diffs],
                        "mean": round(float(diffs.mean()), 2),
                    }
                )
            return rows


__all__ = ["ANNOTATOR_NAME", "LabelStore", "LabelTask", "check_annotator", "check_values", "choose_demos"]
