"""Simulated human annotators: biased, noisy, integer progress labels from an oracle.

A human annotator watching a demo reports progress in whole percent, with a personal bias (some compress
the scale, some are generous) and trial-to-trial noise. :class:`SimulatedAnnotator` models that as::

    label = clip(round(scale * oracle + offset + N(0, noise_std)), 0, 100)

These are pure functions of the oracle progress and the annotator's own seeded generator; no environment
is involved (the oracle comes from ``env.unwrapped.progress()`` at the boundary states).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from phirl_gym.errors import AnnotationError

__all__ = ["DEFAULT_BIASES", "SimulatedAnnotator", "annotate_demo", "default_annotators"]


@dataclass
class SimulatedAnnotator:
    """One simulated annotator with a fixed linear bias and Gaussian noise.

    Args:
        annotator_id: Id used as the key of its labels (e.g. ``"a0"``).
        scale: Multiplies the oracle progress (``< 1`` compresses, ``> 1`` stretches).
        offset: Added after scaling, in progress points.
        noise_std: Standard deviation of the Gaussian noise, in progress points (``>= 0``).
        seed: Seed of the annotator's own generator; successive calls draw fresh noise, so the same
            sequence of calls with the same seed gives the same labels.
    """

    annotator_id: str
    scale: float = 1.0
    offset: float = 0.0
    noise_std: float = 0.0
    seed: int | None = 0
    _rng: np.random.Generator = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.annotator_id:
            raise AnnotationError("annotator_id: must be a non-empty string")
        for name in ("scale", "offset", "noise_std"):
            value = float(getattr(self, name))
            if not np.isfinite(value):
                raise AnnotationError(f"annotator {self.annotator_id}: {name}: {value} is not finite")
        if self.noise_std < 0:
            raise AnnotationError(f"annotator {self.annotator_id}: noise_std: {self.noise_std} is negative")
        self._rng = np.random.default_rng(self.seed)

    def label(self, oracle_progress: Sequence[float] | np.ndarray) -> np.ndarray:
        """Labels of the given oracle progress values.

        Args:
            oracle_progress: ``(K + 1,)`` oracle progress in [0, 100].

        Returns:
            ``(K + 1,)`` float64 holding integers in [0, 100].

        Raises:
            AnnotationError: If an oracle value is NaN or outside [0, 100].
        """
        oracle = _check_oracle(oracle_progress)
        noise = self._rng.normal(0.0, self.noise_std, size=oracle.shape) if self.noise_std > 0 else 0.0
        return np.clip(np.round(self.scale * oracle + self.offset + noise), 0.0, 100.0)

    __call__ = label


def _check_oracle(oracle_progress: Sequence[float] | np.ndarray) -> np.ndarray:
    oracle = np.asarray(oracle_progress, dtype=np.float64)
    if oracle.ndim != 1 or oracle.size == 0:
        raise AnnotationError(f"oracle_progress: expected a non-empty 1-D array, got shape {oracle.shape}")
    if not np.all(np.isfinite(oracle)):
        raise AnnotationError("oracle_progress: contains NaN/Inf")
    if np.any((oracle < 0) | (oracle > 100)):
        raise AnnotationError(
            f"oracle_progress: values outside [0, 100]: min {oracle.min()}, max {oracle.max()}"
        )
    return oracle


#: (scale, offset, noise_std) of the default annotators, cycled when more than three are asked for:
#: a0 compresses the scale towards the middle and never reports 100 (scale 0.9, +4: 0 -> 4, 100 -> 94),
#: a1 is unbiased with little noise, a2 stretches it (scale 1.1, -5: low progress reads as 0, the top
#: saturates at 100) and is the noisiest.
DEFAULT_BIASES: tuple[tuple[float, float, float], ...] = (
    (0.9, 4.0, 4.0),
    (1.0, 0.0, 3.0),
    (1.1, -5.0, 5.0),
)


def default_annotators(n: int = 3, seed: int = 0) -> list[SimulatedAnnotator]:
    """``n`` annotators ``a0 .. a{n-1}`` with the distinct biases of :data:`DEFAULT_BIASES`.

    Beyond three, the biases cycle and each further round shifts the offset by +-2 points so no two
    annotators are identical. Each annotator's generator is seeded from ``seed`` and its index.

    Args:
        n: Number of annotators (``>= 1``).
        seed: Base seed.

    Returns:
        The annotators.
    """
    if n < 1:
        raise AnnotationError(f"annotators: n = {n}, need at least 1")
    seeds = np.random.SeedSequence(seed).spawn(n)
    out = []
    for i in range(n):
        scale, offset, noise = DEFAULT_BIASES[i % len(DEFAULT_BIASES)]
        cycle = i // len(DEFAULT_BIASES)
        offset += 2.0 * cycle * (1 if cycle % 2 else -1)
        sub_seed = int(seeds[i].generate_state(1)[0])
        out.append(SimulatedAnnotator(f"a{i}", scale=scale, offset=offset, noise_std=noise, seed=sub_seed))
    return out


def annotate_demo(
    oracle_progress: Sequence[float] | np.ndarray, annotators: Sequence[SimulatedAnnotator]
) -> dict[str, list[float]]:
    """Every annotator's labels of one demo's boundary states.

    Args:
        oracle_progress: ``(K + 1,)`` oracle progress at the boundaries.
        annotators: The annotators (ids must be unique).

    Returns:
        Annotator id -> ``K + 1`` integer-valued labels (as floats), ready for
        :meth:`phirl_gym.data.annotations.DemoAnnotation.from_boundaries`.
    """
    ids = [a.annotator_id for a in annotators]
    if not ids:
        raise AnnotationError("annotators: empty list")
    if len(set(ids)) != len(ids):
        raise AnnotationError(f"annotators: duplicate ids {ids}")
    oracle = _check_oracle(oracle_progress)
    return {a.annotator_id: [float(v) for v in a.label(oracle)] for a in annotators}
