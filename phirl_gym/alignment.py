"""``phirl alignment``: how well a learned reward agrees with progress on demos it was not trained on.

For each annotated demo of a dataset, the reward the policy is trained on (``f``, or ``g`` for runs that
train on ``g``) is summed over each annotated segment; the potential ``h`` is read at each boundary. Three
numbers summarise the agreement:

- ``segment_rho``: Spearman's ρ between segment returns and the progress gained over the segments
  (pooled over demos);
- ``potential_rho``: Spearman's ρ between ``h`` and the progress at the boundaries (pooled over demos:
  a global order, not one per demo);
- ``segment_rho_oracle`` and ``potential_rho_oracle``: the same two against the env's oracle progress at
  the same boundaries instead of the annotators' labels. :func:`run_alignment` replays the demos' stored
  states to read it; when they cannot be replayed both are None and ``oracle_unavailable`` says why. The
  labels are noisy, so these measure the reward against the truth the labels estimate; the labels' own
  agreement with the oracle bounds the first two (``experiments/alignment_ceiling.py``);
- ``success_over_failure``: the fraction of (successful, failed) demo pairs in which the successful demo
  earns the higher return over its annotated span (None without both kinds). A demo is successful when
  its ``success`` attribute says so, else when its final progress is at least 90;
- ``parts``: the segment returns split in two, the potential part ``Σ γh' − h`` (unclipped; zero for
  the kinds that pay no shaping, ``g`` and ``gail``) and the rest (the ``g`` part: ``Σ g`` or
  ``Σ log σ(g)``, with any level the kind pays), each with its spread over the segments (standard
  deviation) and its ρ with the progress gained, by the labels and by the oracle. The segment ρ follows
  the wider part, so this says which part holds it down.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from phirl_gym._core import RewardNet
from phirl_gym.config import TrainerConfig
from phirl_gym.data import load_annotations, read_robomimic, write_atomic
from phirl_gym.data.annotate import oracle_at_boundaries
from phirl_gym.errors import ConfigError, DatasetError
from phirl_gym.reward_kinds import SHAPED_KINDS
from phirl_gym.run_files import REWARD_FILE, read_run_config
from phirl_gym.wrappers import learned_reward, run_reward_kind


def demo_terms(net: RewardNet, kind: str, states: np.ndarray, boundaries: np.ndarray) -> tuple[Any, Any]:
    """Segment returns and boundary potentials of one demo."""
    return _segment_returns(net, kind, states, boundaries), net.potential(states[boundaries])


def _segment_returns(net: RewardNet, kind: str, states: np.ndarray, boundaries: np.ndarray) -> Any:
    span = states[boundaries[0] : boundaries[-1] + 1]
    per_step = learned_reward(net, kind, span[:-1], span[1:], np.zeros(len(span) - 1, np.float32))
    edges = boundaries - boundaries[0]
    return np.add.reduceat(per_step, edges[:-1]) if len(per_step) else np.zeros(0)


def _potential_part(net: RewardNet, kind: str, states: np.ndarray, boundaries: np.ndarray) -> Any:
    """Each segment's ``Σ γh' − h`` (``f``'s return less ``g``'s), or zero if ``kind`` pays no shaping."""
    if kind not in SHAPED_KINDS:
        return np.zeros(len(boundaries) - 1)
    return _segment_returns(net, "f", states, boundaries) - _segment_returns(net, "g", states, boundaries)


def _parts(
    returns: list[float], potential: list[float], gains: list[float], true_gains: list[float] | None
) -> dict[str, dict[str, float | None]]:
    """The spread and ρ (labels, oracle) of the potential part and of the rest of the segment returns."""
    split = {"potential": np.asarray(potential), "g": np.asarray(returns) - np.asarray(potential)}
    return {
        name: {
            "spread": float(np.std(values)) if len(values) else None,
            "rho": _spearman(list(values), gains),
            "rho_oracle": _spearman(list(values), true_gains) if true_gains is not None else None,
        }
        for name, values in split.items()
    }


def alignment(
    net: RewardNet,
    dataset: Any,
    annotations: Any,
    kind: str = "f",
    obs_keys: list[str] | None = None,
    oracle: dict[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """The agreement of ``net`` with ``annotations`` on ``dataset`` (see the module docstring).

    Args:
        net: The learned reward.
        dataset: A :class:`~phirl_gym.data.RobomimicDataset`.
        annotations: An :class:`~phirl_gym.data.AnnotationSet` of (some of) its demos.
        kind: The reward summed (a policy reward kind, e.g. ``f``).
        obs_keys: Observation keys of the net (default: the net's).
        oracle: Demo name -> oracle progress at its annotated boundaries, for the ``_oracle`` measures.
    """
    annotations.validate_against(dataset)
    keys = obs_keys or net.obs_keys
    threshold = TrainerConfig.success_threshold
    seg_returns, gains, potentials, levels, totals, outcomes = [], [], [], [], [], []
    true_gains, true_levels, potential_part = [], [], []
    for name, ann in annotations.demos.items():
        states = dataset.demo_states(name, keys)
        boundaries, progress = np.asarray(ann.boundaries()), np.asarray(ann.progress(), np.float64)
        returns, h = demo_terms(net, kind, states, boundaries)
        seg_returns.extend(returns)
        potential_part.extend(_potential_part(net, kind, states, boundaries))
        gains.extend(np.diff(progress))
        potentials.extend(h)
        levels.extend(progress)
        if oracle is not None:
            true_gains.extend(np.diff(oracle[name]))
            true_levels.extend(oracle[name])
        totals.append(float(np.sum(returns)))
        flag = dataset.demo(name).attrs.get("success")
        outcomes.append(bool(flag) if flag is not None else bool(progress[-1] >= threshold))
    won = [t for t, ok in zip(totals, outcomes, strict=True) if ok]
    lost = [t for t, ok in zip(totals, outcomes, strict=True) if not ok]
    pairs = [w > f for w in won for f in lost]
    return {
        "demos": len(totals),
        "successful": len(won),
        "failed": len(lost),
        "reward": kind,
        "segment_rho": _spearman(seg_returns, gains),
        "potential_rho": _spearman(potentials, levels),
        "segment_rho_oracle": _spearman(seg_returns, true_gains) if oracle is not None else None,
        "potential_rho_oracle": _spearman(potentials, true_levels) if oracle is not None else None,
        "success_over_failure": float(np.mean(pairs)) if pairs else None,
        "worst_success_minus_best_failure": (min(won) - max(lost)) if won and lost else None,
        "parts": _parts(seg_returns, potential_part, gains, true_gains if oracle is not None else None),
    }


def _spearman(a: list[float], b: list[float]) -> float | None:
    if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return None
    return float(stats.spearmanr(a, b).statistic)


def run_alignment(
    run: str | os.PathLike[str],
    dataset: str | os.PathLike[str],
    annotations: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """:func:`alignment` of a run's ``reward.safetensors`` (with the run's reward kind); JSON to ``out``.

    Raises:
        ConfigError: ``run`` is not a finished training run.
        DatasetError, AnnotationError, ModelFileError: Unreadable inputs (named in the message).
    """
    run_dir = Path(run)
    kind, model = run_reward_kind(read_run_config(run_dir), run_dir), run_dir / REWARD_FILE
    if not model.exists():
        raise ConfigError(f"{run_dir}: not a finished training run (no {REWARD_FILE})")
    net = RewardNet.load(model)
    data, labels = read_robomimic(dataset), load_annotations(annotations)
    labels.validate_against(data)
    oracle, why_not = None, None
    try:  # the oracle needs the demos' states to replay in a rebuilt env
        oracle = oracle_at_boundaries(dataset, data, {a.demo: a.boundaries() for a in labels})
    except DatasetError as err:
        why_not = str(err)
    result = alignment(net, data, labels, kind=kind, obs_keys=net.obs_keys, oracle=oracle)
    result.update({"run": str(run_dir), "dataset": str(dataset), "annotations": str(annotations)})
    if why_not is not None:
        result["oracle_unavailable"] = why_not
    if out is not None:
        write_atomic(out, json.dumps(result, indent=2))
    return result


__all__ = ["alignment", "demo_terms", "run_alignment"]
