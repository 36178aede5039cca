"""Configuration of the PHIRL reward trainer: the one definition of every trainer setting.

:class:`TrainerConfig` holds the name, default and documentation of each setting. The Rust core reads its
*core* fields (every field not marked :data:`PYTHON_ONLY`) from :meth:`TrainerConfig.core_json` into the
serde struct ``TrainerConfig`` of ``rust/trainer.rs``, which requires every one of them and refuses any
other by name. Adding a setting is one field here, plus (for a core field) the same field in the Rust
struct where the core uses it.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

from phirl_gym.errors import ConfigError

#: ``metadata`` of a :class:`TrainerConfig` field the Rust core does not read (left out of
#: :meth:`TrainerConfig.core_json`).
PYTHON_ONLY: dict[str, Any] = {"core": False}

#: The implementations that can run a trainer (:attr:`TrainerConfig.backend`).
BACKENDS = ("rust", "torch")


def check_fields(cls: type, data: dict[str, Any]) -> None:
    """Raise ConfigError naming every key of ``data`` that is not a field of the dataclass ``cls``."""
    unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise ConfigError(f"unknown {cls.__name__} field(s): {', '.join(unknown)}")


@dataclass
class TrainerConfig:
    """Hyper-parameters of :class:`phirl_gym.Trainer` (reward net, optimisers, AIRL and shaping losses).

    The Rust core reads every field but the Python-only ones (``backend``, ``device``) by name, from
    :meth:`core_json`. ``method="airl"`` in the training loop is this config with every shaping weight set
    to 0 (see :meth:`airl`).

    Raises:
        ConfigError: ``backend`` is not one of :data:`BACKENDS`, or ``device`` is not a string or is set
            to something other than ``"cpu"`` for the Rust backend. The other fields are checked (by name)
            when a trainer is built from the config.
    """

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of both the reward MLP g(s) and the potential MLP h(s)."""
    gamma: float = 0.99
    """Discount in f(s, a, s') = g(s) + gamma * (1 - terminated) * h(s') - h(s)."""
    level_weight: float = 0.1
    """``w`` of the policy reward ``f_neg_level = log σ(g) + γĥ' − ĥ + w·ĥ'`` (``RunConfig.reward.kind``): how
    much the potential's level, the progress reached, pays per step; stored with the net. The potential is
    fitted to ``potential_scale · progress_scale · progress / 100``, so its level grows with both scales
    (docs/method.md, "Reward net")."""
    level_from: float = 0.8
    """Where the policy reward ``f_neg_top`` starts paying the level, in [0, 1): the fraction of the way
    from the mean potential of the demos' first states to that of the successful demos' last states,
    under the current ``h`` (no labels: AIRL's nets get it too). ``f_neg_top`` pays
    ``level_weight·max(ĥ' − t, 0)`` instead of ``level_weight·ĥ'``: staying near success, not hovering at
    intermediate progress (docs/method.md, "Reward net")."""
    seed: int = 0
    """Seed of the weight initialisation and of the trainer's minibatch / demo sampling."""
    normalize_obs: bool = True
    """Keep running mean/variance of every observation the discriminator sees and normalise inputs."""
    disc_lr: float = 3e-4
    """Adam learning rate of the discriminator steps."""
    shape_lr: float = 3e-4
    """Adam learning rate of the progress-shaping steps (a separate Adam state)."""
    adam_betas: tuple[float, float] = (0.9, 0.999)
    """Adam (beta1, beta2)."""
    adam_eps: float = 1e-8
    """Adam epsilon."""
    weight_decay: float = 0.0
    """L2 weight decay added to the gradient (torch.optim.Adam semantics)."""
    potential_decay: float = 0.0
    """L2 weight decay of the potential ``h`` in the shaping steps only (added to its gradient there, on
    top of ``weight_decay``): fitted to a few annotated demos, ``h`` otherwise overfits their labels the
    longer it is shaped (see docs/experiments/potential.md)."""
    disc_trains_potential: bool = True
    """Whether the discriminator's gradient reaches the potential ``h``. False: ``h`` is trained by the
    progress shaping alone (eq. 7 and any target-``f`` term), so ``f = g + γh' − h`` is AIRL's ``g`` plus
    a potential-based shaping learned from progress; the discriminator fits ``g`` only."""
    disc_sees_potential: bool = True
    """Whether ``γh' − h`` is part of the discriminator's logit. False: the logit is ``g − log π``, so ``g``
    does not learn to undo a potential the discriminator cannot train, and ``h`` shapes only the policy's
    reward. Needs ``disc_trains_potential = False``."""
    n_disc: int = 1
    """Discriminator steps per round."""
    n_shape: int = 1
    """Shaping steps per round (skipped when every shaping weight is 0)."""
    disc_batch_size: int = 256
    """Transitions drawn from each of the demonstration and policy sets per discriminator step
    (without replacement; the whole set when it is smaller or when this is 0)."""
    label_smoothing: float = 0.0
    """Soft labels for the discriminator: targets become 1 - eps/2 (demos) and eps/2 (policy)."""
    grad_penalty: float = 0.0
    """Weight of a zero-centred gradient penalty on the discriminator (as in DAC): ``λ·mean ‖∇ logit‖²``
    over the batch's demo and policy rows, the gradient of the part of the logit the discriminator trains
    taken with respect to the normalised states; 0: none."""
    demos_per_step: int = 8
    """Annotated demos sampled (without replacement) for each shaping step."""
    w_r: float = 0.0
    """Weight of eq. 5, positive progress -> positive reward. 0 (the default) switches it off: fitted to
    segment returns of ``g``, eq. 5 and 6 make ``g`` follow progress *rate* and cost stability
    (docs/experiments/shaping_losses.md); :meth:`paper` turns them on."""
    w_rr: float = 0.0
    """Weight of eq. 6, more progress -> more reward (segment pairs of one demo); off by default, as eq. 5."""
    w_phi: float = 1.0
    """Weight of eq. 7, high progress -> high potential (boundary pairs of one demo)."""
    w_rank: float = 1.0
    """Weight of eq. 8, successful demos out-earn failed ones (hinge on demo returns)."""
    progress_scale: float = 10.0
    """kappa: each loss is minimised when a segment's return equals kappa * (progress delta / 100)."""
    potential_scale: float = 1.0
    """tau: eq. 7 compares ``(h_j − h_i) / tau`` with kappa's targets, so ``h`` is fitted to ``tau * kappa *
    progress / 100`` (plus a constant) with the targets' sharpness unchanged: a larger potential in the
    policy reward, where a larger kappa would also saturate eq. 7 (docs/method.md, "Progress shaping")."""
    success_threshold: float = 90.0
    """A demo whose final progress is at least this counts as successful in eq. 8."""
    rank_margin: float = 0.0
    """Margin of the eq. 8 hinge."""
    phi_pairs: str = "demo"
    """Boundary pairs eq. 7 compares: ``demo`` (pairs within one demo, the paper's reading: each demo's
    offset of h stays free) or ``all`` (every pair of the step's boundaries, across demos: one global
    order of h by progress)."""
    shape_target: str = "g"
    """What the segment returns of eq. 5, 6 and 8 sum: ``g`` (the reward term alone, the paper's reading of
    the equations) or ``f`` (AIRL's per-step reward ``g + γh' − h`` without ``log π``, as Algorithm 1 line
    8 aligns the discriminator's reward with progress)."""
    shape_form: str = "bce"
    """The form of eq. 5 and 7: ``bce`` (the paper's: BCE against ``σ(κ·progress)``, which fits the values
    to the scale ``κ`` sets) or ``corr`` (``1 − ρ``, Pearson's correlation of the segment returns with
    progress gained and of the boundary potentials with progress, each pooled over the step's demos: free
    of scale, so the discriminator keeps its own; ``phi_pairs`` does not apply)."""
    backend: str = field(default="rust", metadata=PYTHON_ONLY)
    """Which implementation runs the trainer: ``"rust"`` (the core) or ``"torch"``."""
    device: str = field(default="cpu", metadata=PYTHON_ONLY)
    """Torch device of the torch backend (``"cpu"``, ``"cuda"``, ...); the Rust backend runs on the CPU."""

    def __post_init__(self) -> None:
        """Check the Python-only fields (the core checks its own when a trainer is built)."""
        if self.backend not in BACKENDS:
            choices = " or ".join(repr(b) for b in BACKENDS)
            raise ConfigError(f"TrainerConfig.backend must be {choices}, got {self.backend!r}")
        if not isinstance(self.device, str) or not self.device:
            raise ConfigError(f"TrainerConfig.device must be a torch device name, got {self.device!r}")
        if self.backend == "rust" and self.device != "cpu":
            raise ConfigError(
                f"TrainerConfig.device {self.device!r} needs backend 'torch' (the Rust backend runs on CPU)"
            )

    @classmethod
    def core_fields(cls) -> tuple[str, ...]:
        """Names of the fields the Rust core reads, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.metadata.get("core", True))

    @classmethod
    def paper(cls, **overrides: Any) -> TrainerConfig:
        """The paper's reading: all four progress losses at weight 1, eq. 7 within demos, target ``g``."""
        literal = {
            "w_r": 1.0,
            "w_rr": 1.0,
            "w_phi": 1.0,
            "w_rank": 1.0,
            "phi_pairs": "demo",
            "shape_target": "g",
            "shape_form": "bce",
        }
        return cls(**{**literal, **overrides})

    @classmethod
    def airl(cls, **overrides: Any) -> TrainerConfig:
        """Plain AIRL: the same trainer with every shaping weight 0."""
        weights = {"w_r": 0.0, "w_rr": 0.0, "w_phi": 0.0, "w_rank": 0.0}
        return cls(**{**weights, **overrides})

    @property
    def shaping_enabled(self) -> bool:
        """Whether any progress-shaping loss has a non-zero weight."""
        return any(w != 0.0 for w in (self.w_r, self.w_rr, self.w_phi, self.w_rank))

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict of every field."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainerConfig:
        """Build from a dict (such as :meth:`to_dict` or JSON gives), refusing unknown fields by name.

        Lists become tuples where the field's default is a tuple; the values' types are checked, by
        name, when a trainer is built.
        """
        check_fields(cls, data)
        values = dict(data)
        for f in dataclasses.fields(cls):
            if isinstance(f.default, tuple) and isinstance(values.get(f.name), list):
                values[f.name] = tuple(values[f.name])
        return cls(**values)

    def python_only(self) -> dict[str, Any]:
        """The values of the fields the Rust core does not read (``backend``, ``device``)."""
        core = set(self.core_fields())
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in core}

    def core_json(self) -> str:
        """The core fields as the JSON object the Rust core reads (and stores in trainer files).

        Raises:
            ConfigError: a float field is NaN or infinite, or a value JSON cannot hold (the field is named).
        """
        data = {name: getattr(self, name) for name in self.core_fields()}
        for name, value in data.items():
            values = value if isinstance(value, (list, tuple)) else [value]
            if any(isinstance(v, float) and not math.isfinite(v) for v in values):
                raise ConfigError(f"TrainerConfig.{name} must be finite, got {value}")
            try:
                json.dumps(value)
            except TypeError:
                raise ConfigError(
                    f"TrainerConfig.{name} cannot be written as JSON: {value!r} ({type(value).__name__})"
                ) from None
        return json.dumps(data, sort_keys=True)


__all__ = ["BACKENDS", "PYTHON_ONLY", "TrainerConfig"]
