"""Human-readable summaries of a dataset or an annotation file (``phirl inspect FILE``)."""

from __future__ import annotations

import os
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from phirl_gym.config import TrainerConfig
from phirl_gym.data.annotations import AnnotationSet, load_annotations
from phirl_gym.data.robomimic import RobomimicDataset, demo_sort_key, read_robomimic
from phirl_gym.errors import DatasetError

__all__ = ["SUCCESS_THRESHOLD", "PartialKey", "describe", "describe_annotations", "describe_dataset"]

#: Final progress at or above which an annotated demo counts as successful: the trainer's own default.
SUCCESS_THRESHOLD = TrainerConfig.success_threshold


def _stats(values: list[float] | np.ndarray) -> str:
    arr = np.asarray(values, dtype=np.float64)
    if arr.size == 0:
        return "n/a"
    return f"min {arr.min():g}, mean {arr.mean():.1f}, median {np.median(arr):g}, max {arr.max():g}"


def _success_table(groups: dict[str, list[Any]]) -> list[str]:
    lines = []
    for key in sorted(groups):
        flags = groups[key]
        known = [bool(v) for v in flags if v is not None]
        if known:
            lines.append(
                f"    {key}: {sum(known)}/{len(known)} successful ({100.0 * sum(known) / len(known):.0f}%)"
            )
        else:
            lines.append(f"    {key}: {len(flags)} demos, success unknown")
    return lines


@dataclass(frozen=True)
class PartialKey:
    """An observation key that some demos of a file have and others lack.

    Attributes:
        shape: Per-step shape, in the first demo that has the key.
        dtype: Its dtype there.
        present: How many demos have it.
        missing: The demos that lack it, in robomimic's order.
    """

    shape: tuple[int, ...]
    dtype: str
    present: int
    missing: list[str]

    @property
    def demos(self) -> int:
        """How many demos the file has."""
        return self.present + len(self.missing)


def _scan_obs_keys(path: Path) -> tuple[list[str], dict[str, PartialKey]] | None:
    """The obs keys in every demo of a file, and those only in some; None if the file cannot be scanned.

    A file that cannot be scanned (not HDF5, no ``data`` group, ...) is left to :func:`read_robomimic`,
    which names what is wrong.
    """
    try:
        with h5py.File(path, "r") as f:
            names = sorted(f["data"].keys(), key=demo_sort_key)
            holders: dict[str, list[str]] = defaultdict(list)
            first: dict[str, h5py.Dataset] = {}
            for name in names:
                for key, node in f[f"data/{name}/obs"].items():
                    holders[key].append(name)
                    first.setdefault(key, node)
            partial = {}
            for key, have in sorted(holders.items()):
                if len(have) < len(names):
                    missing = sorted(set(names) - set(have), key=demo_sort_key)
                    shape, dtype = tuple(first[key].shape[1:]), str(first[key].dtype)
                    partial[key] = PartialKey(shape, dtype, len(have), missing)
    except (OSError, KeyError, TypeError, ValueError, AttributeError):
        return None
    return sorted(set(holders) - set(partial)), partial


def _partial_lines(partial: Mapping[str, PartialKey], shown: int = 5) -> list[str]:
    lines = ["  obs keys missing from some demos:"]
    for key, info in partial.items():
        names = ", ".join(info.missing[:shown])
        more = f" and {len(info.missing) - shown} more" if len(info.missing) > shown else ""
        width = int(np.prod(info.shape, dtype=np.int64))
        lines.append(
            f"    {key}: {width} {info.shape} {info.dtype}; in {info.present} of {info.demos} demos, "
            f"missing from {names}{more}"
        )
    return lines


def describe_dataset(dataset: RobomimicDataset, partial: Mapping[str, PartialKey] | None = None) -> str:
    """Summary of a loaded robomimic dataset.

    Lists the env, demo count and length statistics, success by operator and by skill (from the demo
    attrs ``operator``, ``skill``, ``success`` when present), the observation keys with their widths, the
    masks with their sizes, and the other demo attrs present.

    Args:
        dataset: The dataset, loaded with the obs keys every demo has.
        partial: Obs keys of the file that only some demos have (listed with the demos lacking them).
    """
    lengths = [d.num_samples for d in dataset.demos]
    lines = [
        f"dataset {dataset.path}",
        f"  env: {dataset.env_name or '?'} (env_type {dataset.env_args.get('env_type', '?')})",
        f"  demos: {len(dataset.demos)}, samples: {sum(lengths)}"
        + (f" (filter key {dataset.filter_key!r})" if dataset.filter_key else ""),
        f"  length: {_stats(lengths)}",
    ]
    if dataset.demos:
        first = dataset.demos[0]
        lines.append(f"  actions: dim {first.actions.shape[1]}, dtype {first.actions.dtype}")
        lines.append(
            f"  states: dim {first.states.shape[1]}" + (" (none stored)" if not first.states.shape[1] else "")
        )
        if any(d.next_obs_derived for d in dataset.demos):
            lines.append("  next_obs: missing in the file, derived by shifting obs")
    dims = dataset.obs_key_dims
    lines.append(f"  obs keys{' in every demo' if partial else ''} ({sum(dims.values())} values):")
    for key in dataset.obs_keys:
        shape = dataset.demos[0].obs[key].shape[1:] if dataset.demos else ()
        dtype = dataset.demos[0].obs[key].dtype if dataset.demos else "?"
        lines.append(f"    {key}: {dims.get(key, 0)} {tuple(shape)} {dtype}")
    if partial:
        lines.extend(_partial_lines(partial))
    success = [d.attrs.get("success") for d in dataset.demos]
    if any(s is not None for s in success):
        known = [bool(s) for s in success if s is not None]
        lines.append(f"  success: {sum(known)}/{len(known)} ({100.0 * sum(known) / len(known):.0f}%)")
    for attr in ("operator", "skill"):
        groups: dict[str, list[Any]] = defaultdict(list)
        for d in dataset.demos:
            if attr in d.attrs:
                groups[str(d.attrs[attr])].append(d.attrs.get("success"))
        if groups:
            lines.append(f"  by {attr}:")
            lines.extend(_success_table(groups))
    if dataset.masks:
        lines.append("  masks:")
        lines.extend(f"    {key}: {len(names)} demos" for key, names in sorted(dataset.masks.items()))
    else:
        lines.append("  masks: none")
    other = sorted({k for d in dataset.demos for k in d.attrs} - {"operator", "skill", "success"})
    if other:
        lines.append(f"  other demo attrs: {', '.join(other)}")
    return "\n".join(lines)


def describe_annotations(annotations: AnnotationSet, threshold: float = SUCCESS_THRESHOLD) -> str:
    """Summary of an annotation set: demos, segments, annotators, progress statistics, success share.

    Args:
        annotations: The set.
        threshold: Final progress counting as success.
    """
    demos = list(annotations.demos.values())
    finals = [a.final_progress for a in demos]
    n_seg = [a.n_segments for a in demos]
    spans = [int(a.boundaries()[-1] - a.boundaries()[0]) for a in demos]
    lines = [
        f"annotations {annotations.source or '(in memory)'}",
        f"  dataset: {annotations.dataset or 'unknown'}",
        f"  demos: {len(demos)}",
        f"  segments per demo: {_stats(n_seg)}",
        f"  annotated steps per demo: {_stats(spans)}",
        f"  annotators: {', '.join(annotations.annotator_ids) or 'none (mean progress only)'}",
        f"  final progress: {_stats(finals)}",
    ]
    if demos:
        n_success = sum(f >= threshold for f in finals)
        lines.append(
            f"  successful (final progress >= {threshold:g}): {n_success}/{len(demos)} "
            f"({100.0 * n_success / len(demos):.0f}%)"
        )
        all_p = np.concatenate([a.progress() for a in demos])
        lines.append(f"  boundary progress: {_stats(all_p)}")
    if annotations.annotator_ids:
        lines.append("  labels by annotator:")
    for aid in annotations.annotator_ids:
        vals = [v for a in demos for v in a.labels.get(aid, [])]
        diffs = [
            v - m for a in demos if aid in a.labels for v, m in zip(a.labels[aid], a.progress(), strict=True)
        ]
        lines.append(
            f"    {aid}: {len(vals)} labels, mean {np.mean(vals):.1f}, "
            f"mean minus consensus {np.mean(diffs):+.1f}"
        )
    return "\n".join(lines)


def describe(path: str | os.PathLike[str]) -> str:
    """Describe a robomimic HDF5 dataset or an annotation file or folder.

    A directory or a file that is not HDF5 (a ``.json``) is read as annotations; an HDF5 file as a dataset.
    A dataset's obs keys are those of every demo; keys that only some demos have are listed apart, with
    the demos that lack them.

    Args:
        path: The file or folder.

    Returns:
        A multi-line summary.

    Raises:
        DatasetError: If an HDF5 dataset is invalid, or no obs key is in every demo.
        AnnotationError: If an annotation file is invalid.
    """
    p = Path(path)
    if p.is_dir() or p.suffix.lower() == ".json" or (p.is_file() and not h5py.is_hdf5(p) and _looks_json(p)):
        return describe_annotations(load_annotations(p))
    scan = _scan_obs_keys(p) if p.is_file() and h5py.is_hdf5(p) else None
    if scan is None:
        return describe_dataset(read_robomimic(p))  # the reader names what is wrong with the file
    common, partial = scan
    if not common and partial:
        counts = ", ".join(f"{key} in {info.present}" for key, info in partial.items())
        demos = next(iter(partial.values())).demos
        raise DatasetError(f"{p}: obs: no observation key is in every demo (of {demos} demos: {counts})")
    return describe_dataset(read_robomimic(p, obs_keys=common or None), partial)


def _looks_json(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            head = fh.read(64).lstrip()
    except OSError:
        return False
    return head[:1] in (b"{", b"[")
