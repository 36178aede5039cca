"""Human-readable summaries of a dataset or an annotation file (``phirl inspect FILE``)."""

from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from phirl_gym.data.annotations import AnnotationSet, load_annotations
from phirl_gym.data.robomimic import RobomimicDataset, read_robomimic

__all__ = ["SUCCESS_THRESHOLD", "describe", "describe_annotations", "describe_dataset"]

#: Final progress at or above which an annotated demo counts as successful (ARCHITECTURE.md section 3).
SUCCESS_THRESHOLD = 90.0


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


def describe_dataset(dataset: RobomimicDataset) -> str:
    """Summary of a loaded robomimic dataset.

    Lists the env, demo count and length statistics, success by operator and by skill (from the demo
    attrs ``operator``, ``skill``, ``success`` when present), the observation keys with their widths, the
    masks with their sizes, and the other demo attrs present.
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
    lines.append(f"  obs keys ({sum(dims.values())} values):")
    for key in dataset.obs_keys:
        shape = dataset.demos[0].obs[key].shape[1:] if dataset.demos else ()
        dtype = dataset.demos[0].obs[key].dtype if dataset.demos else "?"
        lines.append(f"    {key}: {dims.get(key, 0)} {tuple(shape)} {dtype}")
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

    Args:
        path: The file or folder.

    Returns:
        A multi-line summary.

    Raises:
        DatasetError: If an HDF5 dataset is invalid.
        AnnotationError: If an annotation file is invalid.
    """
    p = Path(path)
    if p.is_dir() or p.suffix.lower() == ".json" or (p.is_file() and not h5py.is_hdf5(p) and _looks_json(p)):
        return describe_annotations(load_annotations(p))
    return describe_dataset(read_robomimic(p))


def _looks_json(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            head = fh.read(64).lstrip()
    except OSError:
        return False
    return head[:1] in (b"{", b"[")
