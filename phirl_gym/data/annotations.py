"""Progress annotations of demonstrations: one Python object for two file formats.

Convention (docs/method.md, "Notation and inputs"). A demo of ``N`` steps has ``N + 1`` states: state
``t < N`` is ``obs[t]`` (before action ``t``) and state ``N`` is the last ``next_obs`` (see
:meth:`phirl_gym.data.robomimic.RobomimicDataset.demo_states`). It is cut into ``K`` contiguous segments
with boundaries ``b_0 < b_1 < ... < b_K``; segment ``k`` covers actions ``b_{k-1} .. b_k - 1`` and the
annotator gives the progress in [0, 100] of each boundary state. In a :class:`Segment`, ``start_step`` and
``end_step`` are state indices and segment ``k + 1`` starts exactly where segment ``k`` ends (a shared
boundary state, so ``end_progress`` of ``k`` equals ``start_progress`` of ``k + 1``). Boundaries satisfy
``0 <= b_0`` and ``b_K <= N``: the boundary may be ``N`` so a whole demo can be annotated up to its final
state (not allowed when the dataset has no ``next_obs`` for that demo, since state ``N`` is then unknown).

File formats, both loaded by :func:`load_annotations` into an :class:`AnnotationSet`:

* Project format: one versioned JSON file::

    {"format": "phirl_gym.annotations", "version": 1, "dataset": "lift_mh.hdf5",
     "annotators": ["a0", "a1", "a2"],
     "demos": {"demo_3": {"segments": [{"start_step": 0, "end_step": 30,
                                        "start_progress": 0.0, "end_progress": 12.3}, ...],
                          "labels": {"a0": [0, 11, ...], ...}}}}

  ``labels[a]`` holds annotator ``a``'s progress at each of the ``K + 1`` boundaries; the segment
  progresses are their mean (checked to 1e-6). ``labels`` may be omitted (``{}``). Segments always use
  shared ends.

* The paper authors' format: a directory of ``demo_<i>.json`` files (or one such file), each a JSON list
  of ``{"start_step", "end_step", "start_progress", "end_progress"}``. Authors' files may use *inclusive*
  end steps, where ``end_step`` is the last step inside the segment and the next segment starts at
  ``end_step + 1``. The convention is detected per file from consecutive segments: every
  ``start_{k+1} == end_k`` means shared ends (kept as is); every ``start_{k+1} == end_k + 1`` means
  inclusive ends, converted by ``end_step += 1`` for every segment (the segment's end state is the state
  after its last action); a mix of the two, a gap or an overlap is an error. A single-segment file has no
  evidence and is read as shared ends. Authors' files carry no per-annotator labels.

Every inconsistency raises :class:`~phirl_gym.errors.AnnotationError` naming the file and the field, e.g.
``ann.json: demos.demo_3.segments[2].end_progress: 120.0 outside [0, 100]``.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from phirl_gym.data._atomic import atomic_path
from phirl_gym.errors import AnnotationError

if TYPE_CHECKING:
    from phirl_gym import AnnotatedDemo
    from phirl_gym.data.robomimic import RobomimicDataset

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "AnnotationSet",
    "DemoAnnotation",
    "Segment",
    "check_progress",
    "load_annotations",
    "save_annotations",
    "to_annotated_demos",
]

FORMAT_NAME = "phirl_gym.annotations"
FORMAT_VERSION = 1
_MEAN_TOL = 1e-6
_DEMO_FILE = re.compile(r"^demo_(\d+)\.json$")
_SEGMENT_KEYS = ("start_step", "end_step", "start_progress", "end_progress")


@dataclass(frozen=True)
class Segment:
    """One annotated segment: state indices and progress at its two boundary states.

    Attributes:
        start_step: Index of the segment's first state (the state before its first action).
        end_step: Index of its end state (the state after its last action); ``> start_step``.
        start_progress: Progress in [0, 100] at ``start_step``.
        end_progress: Progress in [0, 100] at ``end_step``.
    """

    start_step: int
    end_step: int
    start_progress: float
    end_progress: float

    def to_json(self) -> dict[str, Any]:
        """The segment as a JSON object."""
        return {
            "start_step": int(self.start_step),
            "end_step": int(self.end_step),
            "start_progress": float(self.start_progress),
            "end_progress": float(self.end_progress),
        }


def check_progress(value: Any, where: str) -> float:
    """``value`` as a float when it is a finite progress in [0, 100]; else an AnnotationError at ``where``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise AnnotationError(f"{where}: expected a number, got {value!r}")
    value = float(value)
    if math.isnan(value) or math.isinf(value):
        raise AnnotationError(f"{where}: {value} is not a finite progress")
    if not 0.0 <= value <= 100.0:
        raise AnnotationError(f"{where}: {value} outside [0, 100]")
    return value


def _check_step(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise AnnotationError(f"{where}: expected an integer step, got {value!r}")
    if value < 0:
        raise AnnotationError(f"{where}: step {value} is negative")
    return int(value)


@dataclass
class DemoAnnotation:
    """The annotation of one demo.

    Attributes:
        demo: Demo name, ``"demo_<i>"``.
        segments: Contiguous segments (shared boundary states), in order.
        annotator_ids: Annotators who labelled this demo (keys of ``labels``, in order).
        labels: Annotator id -> progress at each of the ``K + 1`` boundaries. The segment progresses are
            the mean over annotators. Empty when only the mean is known (authors' files).
    """

    demo: str
    segments: list[Segment]
    annotator_ids: list[str] = field(default_factory=list)
    labels: dict[str, list[float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.validate()

    @classmethod
    def from_boundaries(
        cls,
        demo: str,
        boundaries: Sequence[int] | np.ndarray,
        progress: Sequence[float] | np.ndarray | None = None,
        labels: Mapping[str, Sequence[float]] | None = None,
    ) -> DemoAnnotation:
        """Build from ``K + 1`` boundaries and either the progress or per-annotator labels.

        Args:
            demo: Demo name.
            boundaries: ``(K + 1,)`` strictly increasing state indices.
            progress: ``(K + 1,)`` progress at each boundary; default the mean of ``labels``.
            labels: Annotator id -> ``(K + 1,)`` progress.

        Returns:
            The validated annotation.

        Raises:
            AnnotationError: On inconsistent lengths or values.
        """
        b = [int(x) for x in np.asarray(boundaries).ravel()]
        labels = {str(a): [float(v) for v in vals] for a, vals in (labels or {}).items()}
        if progress is None:
            if not labels:
                raise AnnotationError(f"{demo}: progress: give progress or labels")
            for a, vals in labels.items():
                if len(vals) != len(b):
                    raise AnnotationError(f"{demo}: labels.{a}: {len(vals)} values for {len(b)} boundaries")
            p = [float(v) for v in np.mean(np.array(list(labels.values()), dtype=np.float64), axis=0)]
        else:
            p = [float(v) for v in np.asarray(progress, dtype=np.float64).ravel()]
        if len(b) < 2 or len(p) != len(b):
            raise AnnotationError(
                f"{demo}: boundaries: need K + 1 >= 2 boundaries and as many progress values"
            )
        segments = [Segment(b[k], b[k + 1], p[k], p[k + 1]) for k in range(len(b) - 1)]
        return cls(demo, segments, list(labels), labels)

    @property
    def n_segments(self) -> int:
        """Number of segments ``K``."""
        return len(self.segments)

    def boundaries(self) -> np.ndarray:
        """``(K + 1,)`` int64 state indices ``b_0 < ... < b_K``."""
        return np.array([s.start_step for s in self.segments] + [self.segments[-1].end_step], dtype=np.int64)

    def progress(self) -> np.ndarray:
        """``(K + 1,)`` float64 (mean) progress at each boundary."""
        return np.array(
            [s.start_progress for s in self.segments] + [self.segments[-1].end_progress], dtype=np.float64
        )

    @property
    def final_progress(self) -> float:
        """Progress at the last boundary."""
        return float(self.segments[-1].end_progress)

    def validate(self, where: str | None = None) -> None:
        """Check the segment and label invariants.

        Args:
            where: Prefix of error messages (file and field); default the demo name.

        Raises:
            AnnotationError: On empty, non-contiguous or non-increasing segments, progress outside [0, 100]
                or NaN, labels of the wrong length, or segment progresses that are not the label means.
        """
        where = where or self.demo
        self._validate_segments(where)
        self._validate_labels(where)

    def _validate_segments(self, where: str) -> None:
        """Check that the segments exist, are contiguous, increase and have progress in [0, 100]."""
        if not self.segments:
            raise AnnotationError(f"{where}.segments: no segments")
        for k, seg in enumerate(self.segments):
            at = f"{where}.segments[{k}]"
            _check_step(seg.start_step, f"{at}.start_step")
            _check_step(seg.end_step, f"{at}.end_step")
            check_progress(seg.start_progress, f"{at}.start_progress")
            check_progress(seg.end_progress, f"{at}.end_progress")
            if seg.end_step <= seg.start_step:
                raise AnnotationError(
                    f"{at}.end_step: {seg.end_step} not after start_step {seg.start_step} "
                    "(steps must increase)"
                )
            if k:
                prev = self.segments[k - 1]
                if seg.start_step < prev.end_step:
                    raise AnnotationError(
                        f"{at}.start_step: {seg.start_step} overlaps segment {k - 1} "
                        f"ending at {prev.end_step}"
                    )
                if seg.start_step > prev.end_step:
                    raise AnnotationError(
                        f"{at}.start_step: {seg.start_step} leaves a gap after segment {k - 1} ending at "
                        f"{prev.end_step} (segments share boundary states)"
                    )
                if abs(seg.start_progress - prev.end_progress) > _MEAN_TOL:
                    raise AnnotationError(
                        f"{at}.start_progress: {seg.start_progress} differs from end_progress "
                        f"{prev.end_progress} of segment {k - 1} at the shared state {seg.start_step}"
                    )

    def _validate_labels(self, where: str) -> None:
        """Check that the labels match the annotator ids and boundaries and average to the progress."""
        if list(self.annotator_ids) != list(self.labels):
            raise AnnotationError(
                f"{where}.labels: annotator ids {list(self.labels)} differ from {list(self.annotator_ids)}"
            )
        if self.labels:
            mean = self.progress()
            stack = []
            for a, vals in self.labels.items():
                if len(vals) != len(mean):
                    raise AnnotationError(
                        f"{where}.labels.{a}: {len(vals)} values for {len(mean)} boundaries"
                    )
                stack.append([check_progress(v, f"{where}.labels.{a}[{i}]") for i, v in enumerate(vals)])
            label_mean = np.mean(np.array(stack, dtype=np.float64), axis=0)
            worst = int(np.argmax(np.abs(label_mean - mean)))
            if abs(label_mean[worst] - mean[worst]) > _MEAN_TOL:
                raise AnnotationError(
                    f"{where}.labels: mean label {label_mean[worst]:.6g} at boundary {worst} differs "
                    f"from the segment progress {mean[worst]:.6g}"
                )


@dataclass
class AnnotationSet:
    """Annotations of several demos of one dataset.

    Attributes:
        dataset: File name of the annotated dataset (project format), or None when unknown.
        demos: Demo name -> annotation, in file order.
        source: Where the set came from: the path it was loaded from, or a free-form description (e.g.
            ``"simulated"``) for a set built in memory. Not stored by :func:`save_annotations`.
    """

    dataset: str | None
    demos: dict[str, DemoAnnotation]
    source: str = ""

    def __len__(self) -> int:
        return len(self.demos)

    def __iter__(self) -> Iterator[DemoAnnotation]:
        return iter(self.demos.values())

    def __getitem__(self, demo: str) -> DemoAnnotation:
        return self._get(demo)

    @property
    def annotator_ids(self) -> list[str]:
        """Every annotator id, in order of first appearance."""
        ids: list[str] = []
        for ann in self.demos.values():
            ids.extend(a for a in ann.annotator_ids if a not in ids)
        return ids

    def _get(self, demo: str | DemoAnnotation) -> DemoAnnotation:
        if isinstance(demo, DemoAnnotation):
            return demo
        try:
            return self.demos[demo]
        except KeyError:
            raise AnnotationError(f"{self.source or 'annotations'}: demos.{demo}: not annotated") from None

    def boundaries(self, demo: str | DemoAnnotation) -> np.ndarray:
        """``(K + 1,)`` int64 boundary state indices of ``demo``."""
        return self._get(demo).boundaries()

    def progress(self, demo: str | DemoAnnotation) -> np.ndarray:
        """``(K + 1,)`` float64 mean progress at the boundaries of ``demo``."""
        return self._get(demo).progress()

    def validate_against(self, dataset: RobomimicDataset, *, check_name: bool = False) -> None:
        """Check that every annotated demo exists in ``dataset`` and fits its length.

        A boundary may be any state index ``0 .. N`` of a demo of ``N`` steps (``N`` is the state after
        the last action, the last ``next_obs``), except ``N`` when that demo's ``next_obs`` was derived.

        Args:
            dataset: The loaded dataset (only its loaded demos count, so a ``filter_key`` matters).
            check_name: Also require ``self.dataset`` to equal the dataset's file name.

        Raises:
            AnnotationError: Naming the annotation source and the demo field.
        """
        src = self.source or "annotations"
        if check_name and self.dataset is not None and self.dataset != dataset.path.name:
            raise AnnotationError(
                f"{src}: dataset: annotations are for {self.dataset!r}, not {dataset.path.name!r}"
            )
        by_name = {d.name: d for d in dataset.demos}
        for name, ann in self.demos.items():
            record = by_name.get(name)
            if record is None:
                where = f" with filter key {dataset.filter_key!r}" if dataset.filter_key else ""
                raise AnnotationError(
                    f"{src}: demos.{name}: demo absent from dataset {dataset.path}{where} "
                    f"({len(by_name)} demos loaded)"
                )
            n = record.num_samples
            last = ann.segments[-1].end_step
            if last > n:
                raise AnnotationError(
                    f"{src}: demos.{name}.segments[{ann.n_segments - 1}].end_step: {last} beyond the demo "
                    f"({n} steps, state indices 0..{n}) in {dataset.path}"
                )
            if last == n and record.next_obs_derived:
                raise AnnotationError(
                    f"{src}: demos.{name}.segments[{ann.n_segments - 1}].end_step: {last} is the state after "
                    f"the last action, which {dataset.path} does not store (no next_obs)"
                )


def to_annotated_demos(
    annotations: AnnotationSet, dataset: RobomimicDataset, obs_keys: Sequence[str] | None = None
) -> list[AnnotatedDemo]:
    """Build the Rust core's :class:`phirl_gym.AnnotatedDemo` inputs.

    Args:
        annotations: The set (validated against ``dataset`` first).
        dataset: The annotated dataset.
        obs_keys: Observation keys of the states; default ``dataset.obs_keys``.

    Returns:
        One AnnotatedDemo per annotated demo, in the set's order: states from
        :meth:`~phirl_gym.data.robomimic.RobomimicDataset.demo_states`, the boundaries and the mean progress.
    """
    from phirl_gym import AnnotatedDemo

    annotations.validate_against(dataset)
    out = []
    for name, ann in annotations.demos.items():
        states = dataset.demo_states(name, obs_keys)
        out.append(AnnotatedDemo(states, ann.boundaries(), ann.progress()))
    return out


# ------------------------------------------------------------------------------------------ saving


def annotations_to_json(annotations: AnnotationSet) -> dict[str, Any]:
    """The project-format JSON object of a set."""
    demos: dict[str, Any] = {}
    for name, ann in annotations.demos.items():
        demos[name] = {
            "segments": [s.to_json() for s in ann.segments],
            "labels": {a: [float(v) for v in vals] for a, vals in ann.labels.items()},
        }
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "dataset": annotations.dataset,
        "annotators": annotations.annotator_ids,
        "demos": demos,
    }


def save_annotations(path: str | os.PathLike[str], annotations: AnnotationSet) -> Path:
    """Write ``annotations`` in the project JSON format, atomically (temp file, fsync, rename).

    Args:
        path: Destination ``.json`` file.
        annotations: The set; every demo is re-validated first.

    Returns:
        The destination path.

    Raises:
        AnnotationError: If the set is empty or a demo is invalid.
    """
    where = os.fspath(path)
    if not annotations.demos:
        raise AnnotationError(f"{where}: demos: no annotated demos to save")
    for name, ann in annotations.demos.items():
        if ann.demo != name:
            raise AnnotationError(f"{where}: demos.{name}: holds the annotation of {ann.demo!r}")
        ann.validate(f"{where}: demos.{name}")
    text = json.dumps(annotations_to_json(annotations), indent=1)
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(target) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.write("\n")
    return target


# ------------------------------------------------------------------------------------------ loading


def _read_json(path: Path) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise AnnotationError(f"{path}: file: not UTF-8 text ({exc})") from None
    if not text.strip():
        raise AnnotationError(f"{path}: file: empty file, expected JSON")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise AnnotationError(
            f"{path}: JSON: bad JSON at line {exc.lineno} column {exc.colno}: {exc.msg}"
        ) from None


def _segment_fields(raw: Any, where: str) -> tuple[int, int, float, float]:
    if not isinstance(raw, dict):
        raise AnnotationError(f"{where}: expected an object with {', '.join(_SEGMENT_KEYS)}")
    for key in _SEGMENT_KEYS:
        if key not in raw:
            raise AnnotationError(f"{where}.{key}: missing")
    return (
        _check_step(raw["start_step"], f"{where}.start_step"),
        _check_step(raw["end_step"], f"{where}.end_step"),
        check_progress(raw["start_progress"], f"{where}.start_progress"),
        check_progress(raw["end_progress"], f"{where}.end_progress"),
    )


def _load_project(path: Path, obj: dict[str, Any]) -> AnnotationSet:
    if obj.get("format") != FORMAT_NAME:
        raise AnnotationError(f"{path}: format: {obj.get('format')!r}, expected {FORMAT_NAME!r}")
    version = obj.get("version")
    if version != FORMAT_VERSION or isinstance(version, bool):
        raise AnnotationError(
            f"{path}: version: unknown format version {version!r} (this reader: {FORMAT_VERSION})"
        )
    dataset = obj.get("dataset")
    if dataset is not None and not isinstance(dataset, str):
        raise AnnotationError(f"{path}: dataset: expected a file name or null, got {dataset!r}")
    annotators = obj.get("annotators", [])
    if not isinstance(annotators, list) or not all(isinstance(a, str) for a in annotators):
        raise AnnotationError(f"{path}: annotators: expected a list of ids")
    if len(set(annotators)) != len(annotators):
        raise AnnotationError(f"{path}: annotators: duplicate ids in {annotators}")
    if "demos" not in obj:
        raise AnnotationError(f"{path}: demos: missing")
    raw_demos = obj["demos"]
    if not isinstance(raw_demos, dict):
        raise AnnotationError(f"{path}: demos: expected an object demo name -> annotation")
    if not raw_demos:
        raise AnnotationError(f"{path}: demos: no annotated demos")
    demos: dict[str, DemoAnnotation] = {}
    for name, raw in raw_demos.items():
        where = f"{path}: demos.{name}"
        if not _is_demo_name(name):
            raise AnnotationError(f"{where}: demo names must be demo_<integer>")
        if not isinstance(raw, dict):
            raise AnnotationError(f"{where}: expected an object with segments and labels")
        if "segments" not in raw:
            raise AnnotationError(f"{where}.segments: missing")
        raw_segments = raw["segments"]
        if not isinstance(raw_segments, list) or not raw_segments:
            raise AnnotationError(f"{where}.segments: expected a non-empty list")
        segments = [
            Segment(*_segment_fields(s, f"{where}.segments[{k}]")) for k, s in enumerate(raw_segments)
        ]
        labels_raw = raw.get("labels", {})
        if not isinstance(labels_raw, dict):
            raise AnnotationError(f"{where}.labels: expected an object annotator id -> list of progress")
        labels: dict[str, list[float]] = {}
        for a in annotators:  # file order of the top-level list
            if a in labels_raw:
                labels[a] = _label_list(labels_raw[a], f"{where}.labels.{a}")
        for a in labels_raw:
            if a not in labels:
                raise AnnotationError(f"{where}.labels.{a}: annotator not listed in annotators")
        ann = DemoAnnotation.__new__(DemoAnnotation)
        ann.demo, ann.segments, ann.annotator_ids, ann.labels = name, segments, list(labels), labels
        ann.validate(where)
        demos[name] = ann
    return AnnotationSet(dataset=dataset, demos=demos, source=str(path))


def _label_list(raw: Any, where: str) -> list[float]:
    if not isinstance(raw, list):
        raise AnnotationError(f"{where}: expected a list of progress values")
    return [check_progress(v, f"{where}[{i}]") for i, v in enumerate(raw)]


def _is_demo_name(name: str) -> bool:
    return re.match(r"^demo_\d+$", name) is not None


def _load_authors_file(path: Path, obj: Any) -> DemoAnnotation:
    name = path.stem
    if not isinstance(obj, list):
        raise AnnotationError(f"{path}: segments: expected a JSON list of segments")
    if not obj:
        raise AnnotationError(f"{path}: segments: empty list")
    rows = [_segment_fields(s, f"{path}: segments[{k}]") for k, s in enumerate(obj)]
    gaps = [rows[k + 1][0] - rows[k][1] for k in range(len(rows) - 1)]
    inclusive = bool(gaps) and all(g == 1 for g in gaps)
    if not inclusive:
        for k, g in enumerate(gaps):
            if g != 0:
                kind = "overlaps" if g < 0 else "leaves a gap after"
                mixed = " (mixes shared and inclusive end steps)" if g == 1 else ""
                raise AnnotationError(
                    f"{path}: segments[{k + 1}].start_step: {rows[k + 1][0]} {kind} segment {k} ending at "
                    f"{rows[k][1]}{mixed}"
                )
    segments = []
    for k, (start, end, p0, p1) in enumerate(rows):
        if inclusive:
            if end < start:
                raise AnnotationError(f"{path}: segments[{k}].end_step: {end} before start_step {start}")
            end += 1
        segments.append(Segment(start, end, p0, p1))
    ann = DemoAnnotation.__new__(DemoAnnotation)
    ann.demo, ann.segments, ann.annotator_ids, ann.labels = name, segments, [], {}
    ann.validate(f"{path}: {name}")
    return ann


def load_annotations(path: str | os.PathLike[str]) -> AnnotationSet:
    """Load annotations from a project JSON file or an authors' folder of ``demo_<i>.json`` files.

    Args:
        path: A ``.json`` file in the project format (or a single authors' ``demo_<i>.json``), or a
            directory of authors' ``demo_<i>.json`` files (other files in it are ignored; demos are
            ordered by their integer).

    Returns:
        The set; ``source`` is ``path`` as a string.

    Raises:
        AnnotationError: Naming the file and field, for a missing/empty file or folder, bad JSON, an
            unknown format or version, missing keys, progress outside [0, 100] or NaN, overlapping,
            gapped or non-increasing segments, or labels that disagree with the segment progress.
    """
    p = Path(path)
    if not p.exists():
        raise AnnotationError(f"{p}: file: no such file or directory")
    if p.is_dir():
        files = sorted(
            (f for f in p.iterdir() if f.is_file() and _DEMO_FILE.match(f.name)),
            key=lambda f: int(_DEMO_FILE.match(f.name).group(1)),  # type: ignore[union-attr]
        )
        if not files:
            raise AnnotationError(f"{p}: folder: no demo_<i>.json annotation files")
        demos = {}
        for f in files:
            ann = _load_authors_file(f, _read_json(f))
            demos[ann.demo] = ann
        return AnnotationSet(dataset=None, demos=demos, source=str(p))
    obj = _read_json(p)
    if isinstance(obj, dict):
        return _load_project(p, obj)
    if isinstance(obj, list) and _DEMO_FILE.match(p.name):
        ann = _load_authors_file(p, obj)
        return AnnotationSet(dataset=None, demos={ann.demo: ann}, source=str(p))
    raise AnnotationError(
        f"{p}: format: expected a {FORMAT_NAME!r} JSON object (or an authors' demo_<i>.json list), "
        f"got a JSON {type(obj).__name__}"
    )
