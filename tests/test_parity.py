"""The backend contract: the Rust core and the torch backend give the same outputs on the same inputs.

Both backends of ``phirl_gym.Trainer`` take the same ``Transitions`` and ``AnnotatedDemo`` objects on
random float32 data and must agree on outputs, losses, gradients, Adam steps, sampled minibatches and
demos (the online-demo rule included), errors and files. The torch backend (``phirl_gym.torch_backend``)
is written from the equations with autograd instead of hand-written gradients, so the agreement also
checks the core's derivatives.

Tolerances. An element passes when ``|rust - torch| <= rtol * |torch| + atol_rel * scale``, where ``scale``
is the largest magnitude in the compared tensor (for gradients: in the layer, weight and bias together),
because float32 rounding of a sum is relative to its terms, not to its (possibly cancelled) result. Both
sides compute in float32 and sum in different orders, so neither is exact: against a float64 run of the
torch backend (``TorchTrainer(..., dtype=torch.float64)``), Rust and torch float32 deviate by the same
amount (measured on these cases: outputs and losses <= 5e-7, gradients <= 5e-6 in the normalised metric
above with atol_rel = rtol / 10).

* outputs and losses: rtol 1e-5, atol_rel 1e-6;
* gradients: rtol 3e-5, atol_rel 3e-6 (measured worst: 0.34 of this bound, i.e. right at rtol 1e-5;
  the shaping gradients sum over many segment and boundary pairs);
* Adam moments: as gradients (``v ~ g^2``: twice the rtol);
* parameters after Adam steps: rtol 1e-5, atol_rel 1e-6, plus the gradient tolerance propagated through
  the update: ``lr * m / (sqrt(v) + eps)`` changes by about ``lr * dg / (sqrt(v) + eps)`` for a gradient
  difference ``dg``, so an element whose ``sqrt(v)`` is tiny (e.g. a gradient cancelled by its weight
  decay) may differ by a visible share of ``lr`` (measured: 1.7e-6 with lr 1e-3 where ``g + wd * p`` was
  1.5e-8). The bound uses ``dg = 1e-5 * the layer's gradient scale`` and never exceeds ``lr`` per step.

A mutation check of the torch backend (wrong label smoothing, unbalanced mean, swapped pair signs, max
instead of min in the hinge, no weight decay, unbiased variance, a 1e-4 relative change of one loss, ...)
makes these tests fail, so the tolerances are tight enough to mean something.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
import safetensors
import torch
from torch import nn

import phirl_gym
from phirl_gym import (
    AnnotatedDemo,
    ConfigError,
    InvalidValueError,
    ModelFileError,
    RewardNet,
    ShapeError,
    TrainerConfig,
    Transitions,
)
from phirl_gym._core import Trainer as RustTrainer
from phirl_gym.torch_backend import TorchTrainer
from phirl_gym.torch_backend.inputs import TransitionTensors
from phirl_gym.torch_backend.losses import discriminator_loss

RTOL, ATOL_REL = 1e-5, 1e-6
GRAD_RTOL, GRAD_ATOL_REL = 3e-5, 3e-6

# (obs_dim, hidden): the Lift width and a small odd one, narrow, single-layer and default-size nets.
NETS = [(19, (32, 16)), (7, (256, 256)), (19, (256, 256)), (7, (13,))]
NET_IDS = [f"d{d}-h{'x'.join(map(str, h))}" for d, h in NETS]


def assert_close(actual, expected, what: str, rtol: float = RTOL, atol_rel: float = ATOL_REL) -> None:
    a = np.asarray(actual, dtype=np.float64)
    e = np.asarray(expected, dtype=np.float64)
    assert a.shape == e.shape, f"{what}: shape {a.shape} != {e.shape}"
    assert np.all(np.isfinite(a)), f"{what}: non-finite values"
    scale = float(np.max(np.abs(e))) if e.size else 0.0
    err = np.abs(a - e)
    bound = rtol * np.abs(e) + atol_rel * scale + 1e-30
    if not np.all(err <= bound):
        worst = int(np.argmax(err / bound))
        rel = np.max(err / np.maximum(np.abs(e), 1e-30))
        raise AssertionError(
            f"{what}: max abs dev {err.max():.3e}, max rel dev {rel:.3e}, "
            f"worst element {np.unravel_index(worst, e.shape) if e.ndim else ()}: "
            f"rust {a.flat[worst]!r} torch {e.flat[worst]!r} (scale {scale:.3e})"
        )


def layer_of(name: str) -> str:
    return name.rsplit(".", 1)[0]  # "reward.2.weight" -> "reward.2"


def assert_layers_close(
    actual, expected, what: str, rtol: float = GRAD_RTOL, atol_rel: float = GRAD_ATOL_REL, skip=()
) -> None:
    """Dicts of per-parameter tensors (gradients, moments), the noise floor set by the scale of the layer."""
    assert set(actual) == set(expected), f"{what}: names differ"
    for name in sorted(expected):
        assert actual[name].dtype == np.float32, name
        if name in skip:
            continue
        layer = layer_of(name)
        scale = max(float(np.max(np.abs(v))) for k, v in expected.items() if layer_of(k) == layer)
        assert scale > 0.0, f"{name}: an all-zero layer tests nothing"
        own = max(float(np.max(np.abs(expected[name]))), 1e-30)
        assert_close(
            actual[name], expected[name], f"{what} / {name}", rtol=rtol, atol_rel=atol_rel * scale / own
        )


def config(hidden: Sequence[int], **overrides) -> TrainerConfig:
    """A deliberately non-default config: every term of every loss and of Adam is exercised."""
    base = dict(
        hidden=tuple(hidden),
        gamma=0.97,
        level_weight=0.37,
        level_from=0.55,
        seed=11,
        disc_lr=1e-3,
        shape_lr=4e-4,
        adam_betas=(0.85, 0.995),
        adam_eps=1e-7,
        weight_decay=0.02,
        potential_decay=0.05,
        potential_scale=1.7,
        label_smoothing=0.2,
        progress_scale=8.0,
        success_threshold=90.0,
        rank_margin=0.5,
        w_r=1.0,
        w_rr=0.7,
        w_phi=1.3,
        w_rank=0.4,
    )
    base.update(overrides)
    return TrainerConfig(**base)


def random_obs(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    # Offsets and scales far from (0, 1) per dimension, so the normaliser matters.
    loc = np.linspace(-3.0, 4.0, dim)
    scale = np.linspace(0.2, 3.0, dim)[::-1]
    return (loc + scale * rng.standard_normal((n, dim))).astype(np.float32)


def random_transitions(rng: np.random.Generator, n: int, dim: int, shift: float = 0.0) -> Transitions:
    obs = random_obs(rng, n, dim) + np.float32(shift)
    next_obs = (obs + 0.3 * rng.standard_normal((n, dim))).astype(np.float32)
    terminated = rng.random(n) < 0.25
    terminated[0], terminated[-1] = True, False  # both kinds present
    log_pi = rng.normal(-2.0, 1.5, n).astype(np.float32)
    return Transitions(obs, next_obs, terminated, log_pi)


def random_demo(
    rng: np.random.Generator, dim: int, length: int, n_segments: int, success: bool, inset: bool = False
) -> AnnotatedDemo:
    """A random-walk demo; ``inset`` puts b_0 > 0 and b_K < T. Progress is noisy (may go down)."""
    states = random_obs(rng, 1, dim) + np.cumsum(0.2 * rng.standard_normal((length + 1, dim)), axis=0)
    lo, hi = (2, length - 3) if inset else (0, length)
    inner = np.sort(rng.choice(np.arange(lo + 1, hi), n_segments - 1, replace=False))
    boundaries = np.array([lo, *inner, hi], dtype=np.int64)
    progress = np.clip(np.linspace(0, 80, n_segments + 1) + rng.normal(0, 12, n_segments + 1), 0, 100)
    progress[-1] = rng.uniform(90, 100) if success else rng.uniform(20, 85)
    return AnnotatedDemo(states.astype(np.float32), boundaries, progress.astype(np.float32))


# Demos of different lengths and K, b_0 > 0 / b_K < T in some, successful (S) and failed (F).
MIXED_DEMOS = [(40, 4, True, False), (63, 10, False, True), (25, 1, False, False), (80, 7, True, True),
               (33, 3, False, False), (50, 2, True, False)]  # fmt: skip
ALL_SUCCESS = [(40, 4, True, False), (30, 6, True, True), (22, 1, True, False)]
ALL_FAILED = [(40, 4, False, False), (30, 6, False, True)]
SINGLE_SEGMENT = [(20, 1, True, False), (31, 1, False, True)]


def make_demos(rng, dim, spec) -> list[AnnotatedDemo]:
    return [random_demo(rng, dim, *s) for s in spec]


def torch_twin(rust: RustTrainer, tmp_dir: Path) -> TorchTrainer:
    """A torch trainer holding exactly the Rust trainer's state (through a trainer file)."""
    path = tmp_dir / f"twin-{id(rust)}.safetensors"
    rust.save(path)
    return TorchTrainer.load(path)


def synced_pair(dim: int, cfg: TrainerConfig, warm_up: bool, tmp_dir: Path, seed: int = 0):
    """A Rust trainer and a torch trainer holding the same weights, normaliser, Adam states and RNG.

    ``warm_up`` first runs one Rust discriminator step, so weights, normaliser statistics and the
    discriminator's Adam moments are non-trivial. Without it both are built from ``cfg`` alone: the torch
    backend starts from the core's initialisation, which is asserted here.
    """
    rng = np.random.default_rng(seed)
    rust = RustTrainer(dim, cfg)
    if warm_up:
        rust.discriminator_step(random_transitions(rng, 64, dim, shift=0.5), random_transitions(rng, 48, dim))
        return rust, torch_twin(rust, tmp_dir), rng
    twin = TorchTrainer(dim, cfg)
    assert_same_state(rust, twin, "freshly built")
    return rust, twin, rng


def is_moment(name: str) -> bool:
    return name.startswith(("disc_adam.", "shape_adam."))


def net_state(trainer) -> dict[str, np.ndarray]:
    return {k: v for k, v in trainer.state_dict().items() if not is_moment(k)}


def param_names(trainer) -> list[str]:
    return [k for k in net_state(trainer) if not k.startswith("obs_")]


def assert_same_state(
    rust: RustTrainer,
    twin: TorchTrainer,
    what: str,
    stepped: str | None = None,
    carried: dict[str, np.ndarray] | None = None,
) -> None:
    """Net tensors and normaliser; with ``stepped`` ("disc_adam" / "shape_adam") also that optimiser's
    moments, and the parameters under the Adam conditioning rule of the module docstring.

    A caller that checks after every step passes the same ``carried`` dict each time: the parameters'
    propagated bound then adds up step by step, each step's with that step's ``sqrt(v)`` (a deviation made
    while an element's gradient was cancelled stays when its gradient grows). Without it, the bound is
    ``steps`` times the one of the last ``sqrt(v)``."""
    rust_state = rust.state_dict()
    twin_state = twin.state_dict()
    assert list(rust_state) == list(twin_state), f"{what}: tensor names differ"
    assert twin_state["obs_count"].dtype == rust_state["obs_count"].dtype == np.float64
    for name in ("obs_mean", "obs_var"):
        assert_close(rust_state[name], twin_state[name], f"{what}: {name}", rtol=1e-6, atol_rel=0.0)
    assert float(rust_state["obs_count"][0]) == float(twin_state["obs_count"][0])
    assert rust.adam_steps == twin.adam_steps, f"{what}: Adam steps"
    cfg = twin.config
    params = param_names(rust)
    if stepped is None:
        for name in rust_state:
            if name in params or is_moment(name):
                np.testing.assert_array_equal(rust_state[name], twin_state[name], err_msg=f"{what}: {name}")
        return
    for kind, rtol in (("m", GRAD_RTOL), ("v", 2 * GRAD_RTOL)):  # v ~ g^2: twice the relative error
        keys = [k for k in twin_state if k.startswith(f"{stepped}.{kind}.")]
        assert_layers_close(
            {k: rust_state[k] for k in keys},
            {k: twin_state[k] for k in keys},
            what,
            rtol=rtol,
            atol_rel=rtol / 10,
        )
    # Adam's update lr * m / (sqrt(v) + eps) is as sensitive to a gradient difference dg as
    # lr * dg / (sqrt(v) + eps): propagate the gradient tolerance (1e-5 of the layer's gradient scale).
    steps = twin.adam_steps[0 if stepped == "disc_adam" else 1]
    lr = cfg.disc_lr if stepped == "disc_adam" else cfg.shape_lr
    root_v = {
        name: np.sqrt(
            twin_state[f"{stepped}.v.{name}"].astype(np.float64) / (1.0 - cfg.adam_betas[1] ** steps)
        )
        for name in params
    }
    per_call = 1 if carried is not None else steps
    for name in params:
        grad_scale = max(float(np.max(r)) for k, r in root_v.items() if layer_of(k) == layer_of(name))
        propagated = np.minimum(
            2.0 * lr * per_call * 1e-5 * grad_scale / (root_v[name] + cfg.adam_eps), lr * per_call
        )
        if carried is not None:
            propagated = carried[name] = carried.get(name, 0.0) + propagated
        a, e = rust_state[name].astype(np.float64), twin_state[name].astype(np.float64)
        err = np.abs(a - e)
        bound = RTOL * np.abs(e) + ATOL_REL * np.max(np.abs(e)) + propagated
        assert np.all(err <= bound), (
            f"{what}: {name}: max dev {err.max():.3e} ({np.sum(err > bound)} elements over the bound; "
            f"worst {np.max(err / bound):.2f}x of it)"
        )


# ------------------------------------------------------------------------------------------ the net


@pytest.mark.parametrize(("dim", "hidden"), NETS, ids=NET_IDS)
def test_g_h_f_match(dim, hidden, tmp_path):
    rust, twin, rng = synced_pair(dim, config(hidden), warm_up=True, tmp_dir=tmp_path)
    assert not np.allclose(rust.state_dict()["obs_mean"], 0.0), "warm-up should move the normaliser"
    obs = random_obs(rng, 97, dim)
    next_obs = random_obs(rng, 97, dim)
    terminated = rng.random(97) < 0.3
    expect_g, expect_h = twin.reward(obs), twin.potential(obs)
    expect_f = twin.shaped(obs, next_obs, terminated)
    assert expect_g.dtype == expect_f.dtype == np.float32
    assert_close(rust.reward(obs), expect_g, "g")
    assert_close(rust.potential(obs), expect_h, "h")
    assert_close(rust.shaped(obs, next_obs, terminated), expect_f, "f")
    for name, snapshot in (("rust", rust.reward_net()), ("torch", twin.reward_net())):
        assert isinstance(snapshot, RewardNet)
        assert_close(snapshot.reward(obs), expect_g, f"{name} snapshot g")
        assert_close(snapshot.shaped(obs, next_obs, terminated), expect_f, f"{name} snapshot f")


@pytest.mark.parametrize(("dim", "hidden"), NETS, ids=NET_IDS)
def test_clipped_potential_matches_and_the_range_is_kept(dim, hidden, tmp_path):
    rust, twin, rng = synced_pair(dim, config(hidden), warm_up=True, tmp_dir=tmp_path)
    assert rust.demo_range is None and twin.demo_range is None
    states = random_obs(rng, 40, dim)
    for trainer in (rust, twin):
        trainer.set_demo_range(states)
    obs = 3 * random_obs(rng, 97, dim)  # most rows beyond the range
    expect = twin.potential(np.clip(obs, states.min(axis=0), states.max(axis=0)))
    assert not np.allclose(expect, twin.potential(obs))
    twin.save(tmp_path / "torch.safetensors")
    sources = {
        "rust": rust,
        "torch": twin,
        "rust snapshot": rust.reward_net(),
        "torch snapshot": twin.reward_net(),
        "torch file": RewardNet.load(tmp_path / "torch.safetensors"),
        "torch file in torch": TorchTrainer.load(tmp_path / "torch.safetensors"),
    }
    for name, source in sources.items():
        assert_close(source.clipped_potential(obs), expect, name)
        np.testing.assert_array_equal(source.demo_range[0], states.min(axis=0), err_msg=name)
        np.testing.assert_array_equal(source.demo_range[1], states.max(axis=0), err_msg=name)


@pytest.mark.parametrize("kind", phirl_gym._core.REWARD_KINDS)
def test_policy_rewards_match_in_every_backend_snapshot_and_file(kind, tmp_path):
    dim = 5
    rust, twin, rng = synced_pair(dim, config((16, 8)), warm_up=True, tmp_dir=tmp_path)
    states = random_obs(rng, 40, dim)
    start, end = random_obs(rng, 6, dim), random_obs(rng, 4, dim)
    for trainer in (rust, twin):
        trainer.set_demo_range(states)
        trainer.set_level_anchors(start, end)
    obs, next_obs = 3 * random_obs(rng, 97, dim), 3 * random_obs(rng, 97, dim)
    terminated = (rng.random(97) < 0.3).astype(np.float32)
    g = twin.reward(obs).astype(np.float64)
    clipped = kind in ("f_neg_level", "f_neg_top")
    h, h_next = (twin.clipped_potential(x) if clipped else twin.potential(x) for x in (obs, next_obs))
    h0, h1 = (float(twin.clipped_potential(x).astype(np.float64).mean()) for x in (start, end))
    threshold = h0 + twin.config.level_from * (h1 - h0)
    assert rust.level_threshold == pytest.approx(threshold, rel=1e-5, abs=1e-6)
    potential_part = twin.config.gamma * (1 - terminated) * h_next - h
    log_sigmoid = -np.log1p(np.exp(-g))
    expect = {
        "f": g + potential_part,
        "g": g,
        "f_neg": log_sigmoid + potential_part,
        "f_neg_level": log_sigmoid + potential_part + twin.config.level_weight * h_next,
        "f_neg_top": log_sigmoid
        + potential_part
        + twin.config.level_weight * np.maximum(h_next - threshold, 0),
        "gail": np.log1p(np.exp(g)),
    }[kind]
    twin.save(tmp_path / "torch.safetensors")
    sources = {
        "rust": rust,
        "torch": twin,
        "rust snapshot": rust.reward_net(),
        "torch file": RewardNet.load(tmp_path / "torch.safetensors"),
    }
    for name, source in sources.items():
        assert_close(source.policy_reward(kind, obs, next_obs, terminated), expect, f"{name} {kind}")


# -------------------------------------------------------------------------------- discriminator


@pytest.mark.parametrize(("dim", "hidden"), NETS, ids=NET_IDS)
@pytest.mark.parametrize("label_smoothing", [0.0, 0.2])
def test_discriminator_loss_and_gradients(dim, hidden, label_smoothing, tmp_path):
    cfg = config(hidden, label_smoothing=label_smoothing)
    rust, twin, rng = synced_pair(dim, cfg, warm_up=True, tmp_dir=tmp_path)
    # Unequal batch sizes: the loss must still weigh the two halves equally.
    expert = random_transitions(rng, 57, dim, shift=0.7)
    policy = random_transitions(rng, 23, dim)
    metrics, grads = rust.discriminator_gradients(expert, policy)
    twin_metrics, twin_grads = twin.discriminator_gradients(expert, policy)

    assert set(metrics) == set(twin_metrics)
    assert_close(metrics["disc_loss"], twin_metrics["disc_loss"], "disc_loss")
    e, p = (TransitionTensors.from_core(b, "batch", dim, twin.device) for b in (expert, policy))
    logits = discriminator_loss(twin.net, e, p, label_smoothing).logits.numpy()
    assert np.min(np.abs(logits)) > 1e-4, "a logit this close to 0 makes the accuracy ill-posed"
    assert metrics["disc_acc_expert"] == pytest.approx(twin_metrics["disc_acc_expert"], abs=1e-12)
    assert metrics["disc_acc_policy"] == pytest.approx(twin_metrics["disc_acc_policy"], abs=1e-12)
    assert 0.0 < twin_metrics["disc_acc_expert"] < 1.0 or 0.0 < twin_metrics["disc_acc_policy"] < 1.0

    assert_layers_close(grads, twin_grads, "d disc_loss")
    # Nothing was updated.
    assert_same_state(rust, twin, "after discriminator_gradients")


@pytest.mark.parametrize(("dim", "hidden"), NETS[:2], ids=NET_IDS[:2])
@pytest.mark.parametrize(("trains_h", "sees_h"), [(True, True), (False, True), (False, False)])
def test_gradient_penalty(dim, hidden, trains_h, sees_h, tmp_path):
    """The penalty's value and gradient, hand-derived in the core, against autograd's double backward."""
    cfg = config(hidden, disc_trains_potential=trains_h, disc_sees_potential=sees_h, grad_penalty=0.7)
    rust, twin, rng = synced_pair(dim, cfg, warm_up=True, tmp_dir=tmp_path)
    expert = random_transitions(rng, 41, dim, shift=0.7)
    policy = random_transitions(rng, 19, dim)
    metrics, grads = rust.discriminator_gradients(expert, policy)
    twin_metrics, twin_grads = twin.discriminator_gradients(expert, policy)
    assert set(metrics) == set(twin_metrics)
    assert_close(metrics["disc_grad_sq"], twin_metrics["disc_grad_sq"], "disc_grad_sq")
    assert_close(metrics["disc_loss"], twin_metrics["disc_loss"], "disc_loss")
    trained = {k for k in grads if trains_h or not k.startswith("potential.")}
    assert all(not np.any(grads[k]) and not np.any(twin_grads[k]) for k in set(grads) - trained)
    assert_layers_close(
        {k: grads[k] for k in trained}, {k: twin_grads[k] for k in trained}, "d disc_loss with the penalty"
    )
    e, p = (TransitionTensors.from_core(b, "batch", dim, twin.device) for b in (expert, policy))
    unpenalised = discriminator_loss(twin.net, e, p, cfg.label_smoothing, trains_h, sees_h)
    assert unpenalised.grad_sq is None
    expected = float(unpenalised.loss) + 0.7 * metrics["disc_grad_sq"]
    assert metrics["disc_loss"] == pytest.approx(expected, rel=1e-5)
    assert metrics["disc_grad_sq"] > 0.0


@pytest.mark.parametrize(("dim", "hidden"), NETS[:2], ids=NET_IDS[:2])
@pytest.mark.parametrize(
    ("normalize_obs", "trains_h", "sees_h"),
    [(True, True, True), (False, True, True), (True, False, True), (True, False, False)],
)
def test_discriminator_steps(dim, hidden, normalize_obs, trains_h, sees_h, tmp_path):
    """Two steps from a fresh trainer: normaliser merge from count 0 and from count > 0, Adam t = 1, 2."""
    cfg = config(
        hidden, normalize_obs=normalize_obs, disc_trains_potential=trains_h, disc_sees_potential=sees_h
    )
    rust, twin, rng = synced_pair(dim, cfg, warm_up=False, tmp_dir=tmp_path)
    carried: dict[str, np.ndarray] = {}
    for step, (n_e, n_p) in enumerate([(40, 31), (64, 64)]):
        expert = random_transitions(rng, n_e, dim, shift=0.5 + step)
        policy = random_transitions(rng, n_p, dim)
        for trainer in (rust, twin):
            _, grads = trainer.discriminator_gradients(expert, policy)
            h_grads = [v for k, v in grads.items() if k.startswith("potential.")]
            assert all(np.any(v != 0) for v in h_grads) == trains_h
        metrics = rust.discriminator_step(expert, policy)
        twin_metrics = twin.discriminator_step(expert, policy)
        assert list(metrics) == list(twin_metrics)
        for key in twin_metrics:
            assert_close(metrics[key], twin_metrics[key], f"step {step}: {key}")
        assert_same_state(
            rust, twin, f"after discriminator step {step}", stepped="disc_adam", carried=carried
        )
    count = rust.state_dict()["obs_count"]
    assert float(np.ravel(count)[0]) == (2 * (40 + 31) + 2 * 128 if normalize_obs else 0.0)
    if not normalize_obs:
        np.testing.assert_array_equal(rust.state_dict()["obs_mean"], 0.0)
        np.testing.assert_array_equal(rust.state_dict()["obs_var"], 1.0)


# -------------------------------------------------------------------------------------- shaping


SHAPING_CASES = {
    "mixed": (MIXED_DEMOS, [0, 1, 2, 3, 4, 5]),
    "mixed-subset": (MIXED_DEMOS, [4, 1, 3]),
    "repeated": (MIXED_DEMOS, [3, 1, 3]),
    "all-success": (ALL_SUCCESS, [0, 1, 2]),
    "all-failed": (ALL_FAILED, [1, 0]),
    "single-segment": (SINGLE_SEGMENT, [0, 1]),
}


def demo_returns(rust: RustTrainer, demos: Sequence[AnnotatedDemo]) -> np.ndarray:
    """Sum of g over each demo's annotated steps."""
    spans = [(states[b[0] : b[-1]]) for states, b, _ in (d.arrays() for d in demos)]
    return np.array([rust.reward(span).sum() for span in spans])


def with_demos(rust: RustTrainer, twin: TorchTrainer, demos, online=()) -> None:
    for trainer in (rust, twin):
        trainer.add_annotated_demos(demos)
        if online:
            trainer.add_annotated_demos(online, online=True)
    assert rust.n_annotated == twin.n_annotated


@pytest.mark.parametrize(("dim", "hidden"), NETS, ids=NET_IDS)
@pytest.mark.parametrize("case", list(SHAPING_CASES))
@pytest.mark.parametrize(
    ("phi_pairs", "shape_target", "shape_form"),
    [("demo", "g", "bce"), ("all", "f", "bce"), ("demo", "f", "corr")],
)
def test_shaping_losses_and_gradients(dim, hidden, case, phi_pairs, shape_target, shape_form, tmp_path):
    spec, indices = SHAPING_CASES[case]
    if shape_form == "corr" and case == "single-segment":
        pytest.skip("two segments correlate perfectly (ρ = ±1): the gradient of 1 − ρ is rounding noise")
    cfg = config(hidden, phi_pairs=phi_pairs, shape_target=shape_target, shape_form=shape_form)
    rust, twin, rng = synced_pair(dim, cfg, warm_up=True, tmp_dir=tmp_path)
    demos = make_demos(rng, dim, spec)
    with_demos(rust, twin, demos)
    metrics, grads = rust.shaping_gradients(indices)
    twin_metrics, twin_grads = twin.shaping_gradients(indices)
    assert list(metrics) == list(twin_metrics)

    chosen = [spec[i] for i in indices]
    if case == "mixed":
        assert twin_metrics["loss_rank"] > 0.0, "pick data where the hinge is active"
    if all(s[2] for s in chosen) or not any(s[2] for s in chosen):
        assert metrics["loss_rank"] == twin_metrics["loss_rank"] == 0.0
    if all(s[1] == 1 for s in chosen):
        assert metrics["loss_rr"] == twin_metrics["loss_rr"] == 0.0  # no segment pairs at all

    # loss_rank is a hinge on differences of demo returns (sums of ~50 rewards): judge it against
    # their scale, not against the (possibly small) difference.
    return_scale = float(np.max(np.abs(demo_returns(rust, [demos[i] for i in indices]))))
    for key in ("loss_r", "loss_rr", "loss_phi", "loss_shape"):
        if shape_form == "corr" and key != "loss_rr":  # 1 − ρ lies in [0, 2]: near 0, judge it absolutely
            gap = abs(metrics[key] - twin_metrics[key])
            assert gap <= 1e-5, f"{key}: rust {metrics[key]} torch {twin_metrics[key]}"
        else:
            assert_close(metrics[key], twin_metrics[key], key)
    assert abs(metrics["loss_rank"] - twin_metrics["loss_rank"]) <= RTOL * max(return_scale, 1.0), (
        f"loss_rank: rust {metrics['loss_rank']!r} torch {twin_metrics['loss_rank']!r}"
    )

    # With target g, h enters the shaping losses only through differences h_j - h_i: its output bias has
    # no gradient (with target f it also enters as γh' − h, whose bias gradient is (γ − 1) times others).
    out_bias = f"potential.{2 * len(hidden)}.bias"
    potential_scale = max(
        float(np.max(np.abs(v))) for k, v in twin_grads.items() if k.startswith("potential.")
    )
    if shape_target == "g":
        for g in (grads, twin_grads):
            assert abs(float(g[out_bias][0])) <= 1e-5 * potential_scale, f"{out_bias}: {g[out_bias]}"
    assert_layers_close(grads, twin_grads, "d loss_shape", skip=[out_bias] if shape_target == "g" else [])
    assert_same_state(rust, twin, "after shaping_gradients")


@pytest.mark.parametrize(("dim", "hidden"), NETS[:2], ids=NET_IDS[:2])
def test_shaping_steps(dim, hidden, tmp_path):
    """Two shaping steps on different demo subsets; the normaliser must stay where it was."""
    rust, twin, rng = synced_pair(dim, config(hidden), warm_up=True, tmp_dir=tmp_path)
    with_demos(rust, twin, make_demos(rng, dim, MIXED_DEMOS))
    mean_before = rust.state_dict()["obs_mean"].copy()
    carried: dict[str, np.ndarray] = {}
    for step, indices in enumerate([[0, 1, 2, 3], [5, 2, 4, 1]]):
        metrics = rust.shaping_step(demo_indices=indices)
        twin_metrics = twin.shaping_step(demo_indices=indices)
        assert list(metrics) == list(twin_metrics)
        for key in twin_metrics:
            assert_close(metrics[key], twin_metrics[key], f"step {step}: {key}", atol_rel=1e-5)
        assert_same_state(rust, twin, f"after shaping step {step}", stepped="shape_adam", carried=carried)
    np.testing.assert_array_equal(rust.state_dict()["obs_mean"], mean_before)
    np.testing.assert_array_equal(twin.state_dict()["obs_mean"], mean_before)


def test_warm_up_sets_the_normaliser_from_the_demos_then_shapes(tmp_path):
    """The warm-up: normaliser update with every demo's annotated span, then sampled shaping steps."""
    dim, hidden = 7, (16, 8)
    rust, twin, rng = synced_pair(dim, config(hidden), warm_up=True, tmp_dir=tmp_path)
    with_demos(rust, twin, make_demos(rng, dim, MIXED_DEMOS))
    mean_before = rust.state_dict()["obs_mean"].copy()
    metrics, twin_metrics = rust.warm_up(3), twin.warm_up(3)
    assert list(metrics) == list(twin_metrics)
    for key in twin_metrics:
        assert_close(metrics[key], twin_metrics[key], key, atol_rel=1e-5)
    assert not np.allclose(rust.state_dict()["obs_mean"], mean_before)
    assert_same_state(rust, twin, "after the warm-up", stepped="shape_adam")
    for trainer in (rust, twin):
        with pytest.raises(ConfigError, match="n_steps"):
            trainer.warm_up(-1)
        with pytest.raises(InvalidValueError, match="annotated demos"):
            type(trainer)(dim, config(hidden)).warm_up(1)


@pytest.mark.parametrize("only", ["w_r", "w_rr", "w_phi", "w_rank"])
def test_each_weight_alone(only, tmp_path):
    """With one non-zero weight, loss_shape is exactly that weighted loss, and so are its gradients."""
    dim, hidden = 7, (32, 16)
    weights = {"w_r": 0.0, "w_rr": 0.0, "w_phi": 0.0, "w_rank": 0.0, only: 1.7}
    rust, twin, rng = synced_pair(dim, config(hidden, **weights), warm_up=True, tmp_dir=tmp_path)
    with_demos(rust, twin, make_demos(rng, dim, MIXED_DEMOS))
    indices = list(range(len(MIXED_DEMOS)))
    metrics, grads = rust.shaping_gradients(indices)
    twin_metrics, twin_grads = twin.shaping_gradients(indices)

    loss_name = {"w_r": "loss_r", "w_rr": "loss_rr", "w_phi": "loss_phi", "w_rank": "loss_rank"}[only]
    for m in (metrics, twin_metrics):
        assert m[loss_name] > 0.0
        assert m["loss_shape"] == pytest.approx(1.7 * m[loss_name], rel=1e-6)
    assert_close(metrics["loss_shape"], twin_metrics["loss_shape"], "loss_shape", atol_rel=0.0)
    # The other losses are still reported, unweighted.
    for key in ("loss_r", "loss_rr", "loss_phi"):
        assert metrics[key] > 0.0
        assert_close(metrics[key], twin_metrics[key], key)

    # Only the potential MLP enters loss_phi; only the reward MLP enters the other three.
    untouched = "reward." if only == "w_phi" else "potential."
    zero = [name for name in twin_grads if name.startswith(untouched)]
    for name in zero:
        np.testing.assert_array_equal(grads[name], 0.0, err_msg=name)
        np.testing.assert_array_equal(twin_grads[name], 0.0, err_msg=name)
    if only == "w_phi":
        zero.append("potential.4.bias")  # h enters only through differences (see above)
    assert_layers_close(grads, twin_grads, "d loss_shape", skip=zero)


def test_shaping_step_with_only_rank_keeps_potential_moving_by_weight_decay_only(tmp_path):
    """A parameter with a zero gradient still takes the Adam step of its weight decay (torch semantics)."""
    dim, hidden = 7, (16,)
    cfg = config(hidden, w_r=0.0, w_rr=0.0, w_phi=0.0, w_rank=1.0)
    rust, twin, rng = synced_pair(dim, cfg, warm_up=True, tmp_dir=tmp_path)
    with_demos(rust, twin, make_demos(rng, dim, MIXED_DEMOS))
    before = net_state(rust)
    rust.shaping_step(demo_indices=[0, 1, 2, 3, 4, 5])
    twin.shaping_step(demo_indices=[0, 1, 2, 3, 4, 5])
    after = net_state(rust)
    assert not np.array_equal(after["potential.0.weight"], before["potential.0.weight"])
    assert_same_state(rust, twin, "after a rank-only shaping step", stepped="shape_adam")


# ------------------------------------------------------------------------------ rounds and sampling


def rng_metadata(trainer, path: Path) -> dict[str, str]:
    """The trainer file's RNG state and counters (which differ when the backends drew differently)."""
    trainer.save(path)
    with safetensors.safe_open(str(path), framework="np") as f:
        meta = f.metadata()
    keys = ("rng_seed", "rng_stream", "rng_word_pos", "n_rounds", "disc_adam_step", "shape_adam_step")
    return {k: meta[k] for k in keys}


@pytest.mark.parametrize("online", [False, True], ids=["dataset-demos", "with-online-demos"])
def test_train_rounds_draw_the_same_minibatches_and_demos(online, tmp_path):
    """Whole rounds, minibatches and sampled demos included, from one seed: the same draws, so the same
    metrics up to float32 noise. With online demos, each step's demos follow the same at-most-half rule.

    Tolerance: the single-step one; three rounds of 2 + 3 Adam steps do not compound the rounding beyond it
    (measured worst 8e-7 relative over five seeds, both cases). Drawing the same rows in another order, or
    ignoring where online demos sit among the indices, fails this test (mutation check).
    """
    dim = 7
    cfg = config((32, 16), n_disc=2, n_shape=3, disc_batch_size=24, demos_per_step=3)
    rust, twin, rng = synced_pair(dim, cfg, warm_up=False, tmp_dir=tmp_path)
    demos = make_demos(rng, dim, MIXED_DEMOS)
    with_demos(rust, twin, demos[:4], online=demos[4:] if online else ())
    if online:
        with_demos(rust, twin, demos[:1])  # dataset demos added after online ones shift their indices
    expert = random_transitions(rng, 60, dim, shift=0.6)
    policy = random_transitions(rng, 45, dim)
    for round_ in range(3):
        metrics, twin_metrics = rust.train_round(expert, policy), twin.train_round(expert, policy)
        assert list(metrics) == list(twin_metrics)
        assert metrics["n_shape_steps"] == twin_metrics["n_shape_steps"] == 3.0
        for key, value in twin_metrics.items():
            assert_close(metrics[key], value, f"round {round_}: {key}")
    assert rust.n_rounds == twin.n_rounds == 3
    assert rng_metadata(rust, tmp_path / "r.safetensors") == rng_metadata(twin, tmp_path / "t.safetensors")


def test_online_demos_fill_at_most_half_of_each_torch_shaping_step():
    """The rule of the core's sampler, observed through the torch backend's shaping steps."""
    dim, n_data, n_online, k = 5, 4, 10, 4
    twin = TorchTrainer(dim, config((8,), demos_per_step=k))
    rng = np.random.default_rng(3)
    twin.add_annotated_demos(make_demos(rng, dim, [(12, 2, True, False)] * n_data))
    seen: list[list[int]] = []
    select = twin._demos.select
    twin._demos.select = lambda indices: (seen.append(list(indices)), select(indices))[1]
    twin.shaping_step()
    assert sorted(seen[-1]) == list(range(n_data)), "without online demos: the dataset's, as before"
    twin.add_annotated_demos(make_demos(rng, dim, [(10, 1, False, False)] * n_online), online=True)
    for _ in range(30):
        twin.shaping_step()
        indices = seen[-1]
        assert len(indices) == k == len(set(indices))
        assert sum(i < n_data for i in indices) == math.ceil(k / 2), indices
        assert all(0 <= i < n_data + n_online for i in indices)
    assert len({tuple(sorted(i)) for i in seen[1:]}) > 5, "the online half should vary"


# -------------------------------------------------------------------------------------------- errors


def error_of(call: Callable[[], object]) -> BaseException:
    with pytest.raises(Exception) as info:  # any class: the caller compares both backends' errors
        call()
    return info.value


def bad_calls(dim: int, demo: AnnotatedDemo, wide: AnnotatedDemo) -> dict[str, Callable]:
    """Calls that must fail, by name; each takes a trainer."""
    rng = np.random.default_rng(4)
    ok, narrow = random_transitions(rng, 9, dim), random_transitions(rng, 9, dim - 1)
    obs = random_obs(rng, 5, dim)
    nan = obs.copy()
    nan[2, 1] = np.nan
    return {
        "round without demos": lambda t: t.train_round(ok, ok),
        "shaping step without demos": lambda t: t.shaping_step(),
        "shaping gradients without demos": lambda t: t.shaping_gradients([0]),
        "demo of another width": lambda t: t.add_annotated_demos([demo, wide]),
        "expert of another width": lambda t: t.train_round(narrow, ok),
        "policy of another width": lambda t: t.discriminator_step(ok, narrow),
        "gradients of another width": lambda t: t.discriminator_gradients(ok, narrow),
        "not transitions": lambda t: t.discriminator_step(obs, ok),
        "index out of range": lambda t: (t.add_annotated_demos([demo]), t.shaping_step([0, 1])),
        "negative index": lambda t: t.shaping_gradients([-1]),
        "no indices": lambda t: (t.add_annotated_demos([demo]), t.shaping_step([])),
        "float index": lambda t: t.shaping_step([0.5]),
        "obs of another width": lambda t: t.reward(obs[:, 1:]),
        "1-D obs": lambda t: t.potential(obs[0]),
        "NaN obs": lambda t: t.reward(nan),
        "NaN clipped obs": lambda t: t.clipped_potential(nan),
        "empty demo range": lambda t: t.set_demo_range(obs[:0]),
        "NaN demo range": lambda t: t.set_demo_range(nan),
        "demo range of another width": lambda t: t.set_demo_range(obs[:, 1:]),
        "NaN next_obs": lambda t: t.shaped(obs, nan, np.zeros(5)),
        "unconvertible obs": lambda t: t.reward([["a", "b"]]),
        "mismatched lengths": lambda t: t.shaped(obs, obs[:4], np.zeros(5)),
        "NaN terminated": lambda t: t.shaped(obs, obs, np.full(5, np.nan)),
        "unknown reward kind": lambda t: t.policy_reward("f_pos", obs, obs, np.zeros(5)),
        "short terminated, level": lambda t: t.policy_reward("f_neg_level", obs, obs, np.zeros(4)),
        "NaN terminated, f_neg": lambda t: t.policy_reward("f_neg", obs, obs, np.full(5, np.nan)),
        "NaN next_obs, g": lambda t: t.policy_reward("g", obs, nan, np.zeros(5)),
        "top level without anchors": lambda t: t.policy_reward("f_neg_top", obs, obs, np.zeros(5)),
        "empty level anchors": lambda t: t.set_level_anchors(obs[:0], obs),
        "NaN level anchors": lambda t: t.set_level_anchors(obs, nan),
        "level anchors of another width": lambda t: t.set_level_anchors(obs[:, 1:], obs),
    }


def test_errors_match():
    """The same bad input raises the same error class with the same message in both backends, and
    leaves both unchanged (no demo of a refused batch is kept)."""
    dim = 6
    rng = np.random.default_rng(8)
    demo, wide = random_demo(rng, dim, 20, 3, True), random_demo(rng, dim + 1, 20, 3, True)
    cfg = config((8,))
    for name, call in bad_calls(dim, demo, wide).items():
        rust, twin = RustTrainer(dim, cfg), TorchTrainer(dim, cfg)
        expected, got = error_of(lambda: call(rust)), error_of(lambda: call(twin))  # noqa: B023
        assert type(got) is type(expected), f"{name}: torch {got!r}, rust {expected!r}"
        if name not in ("float index", "not transitions", "unconvertible obs"):
            assert str(got) == str(expected), name  # (pyo3's and numpy's wording differ in those)
        assert rust.n_annotated == twin.n_annotated, name
    assert error_of(lambda: RustTrainer(dim, cfg).shaping_step()).__class__ is InvalidValueError


@pytest.mark.parametrize(
    ("make", "error"),
    [
        (lambda backend: phirl_gym.Trainer(0, TrainerConfig(backend=backend)), ConfigError),
        (lambda backend: phirl_gym.Trainer(3, TrainerConfig(disc_lr=-1.0, backend=backend)), ConfigError),
        (lambda backend: phirl_gym.Trainer(3, TrainerConfig(hidden=(), backend=backend)), ConfigError),
        (lambda backend: phirl_gym.Trainer.load("/nonexistent/trainer.safetensors"), ModelFileError),
    ],
    ids=["obs_dim 0", "negative lr", "no hidden layer", "missing file"],
)
@pytest.mark.parametrize("backend", ["rust", "torch"])
def test_construction_errors_match(make, error, backend):
    with pytest.raises(error):
        make(backend)


def test_torch_device_errors_are_config_errors():
    with pytest.raises(ConfigError, match="nonsense"):
        TorchTrainer(3, TrainerConfig(backend="torch", device="nonsense"))
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="cuda"):
            phirl_gym.Trainer(3, TrainerConfig(backend="torch", device="cuda"))


def test_airl_rounds_need_no_demos_in_either_backend():
    cfg = TrainerConfig.airl(hidden=(8,), disc_batch_size=4)
    batch = random_transitions(np.random.default_rng(1), 10, 3)
    for trainer in (RustTrainer(3, cfg), TorchTrainer(3, cfg)):
        metrics = trainer.train_round(batch, batch)
        assert metrics["n_shape_steps"] == 0.0 and "loss_r" not in metrics


# ------------------------------------------------------------------------------------------ files


def test_dispatch_builds_the_backend_of_the_config():
    rust = phirl_gym.Trainer(5, TrainerConfig(hidden=(8,)))
    twin = phirl_gym.Trainer(5, TrainerConfig(hidden=(8,), backend="torch"), obs_keys=["a", "b"])
    assert type(rust) is RustTrainer and type(twin) is TorchTrainer
    assert isinstance(rust, phirl_gym.Trainer) and isinstance(twin, phirl_gym.Trainer)
    assert phirl_gym.Trainer(5).config.backend == "rust"
    assert twin.config.backend == "torch" and twin.config.device == "cpu"
    assert twin.reward_net().obs_keys == ["a", "b"]
    assert twin.obs_dim == 5 and twin.n_rounds == 0 and twin.n_annotated == 0


def trained_torch_trainer(dim: int = 7) -> tuple[TorchTrainer, np.random.Generator]:
    rng = np.random.default_rng(6)
    twin = TorchTrainer(dim, config((32, 16), disc_batch_size=16, demos_per_step=2), obs_keys=["x"] * dim)
    twin.add_annotated_demos(make_demos(rng, dim, MIXED_DEMOS[:3]))
    twin.add_annotated_demos(make_demos(rng, dim, MIXED_DEMOS[3:]), online=True)
    for _ in range(2):
        twin.train_round(random_transitions(rng, 30, dim, shift=0.4), random_transitions(rng, 20, dim))
    return twin, rng


def test_torch_save_loads_in_rust_as_the_same_net(tmp_path):
    twin, rng = trained_torch_trainer()
    path = tmp_path / "trainer.safetensors"
    twin.save(path)
    rust, net = RustTrainer.load(path), RewardNet.load(path)
    state = twin.state_dict()
    for name, value in rust.state_dict().items():
        np.testing.assert_array_equal(value, state[name], err_msg=name)
    assert rust.n_rounds == twin.n_rounds == 2 and rust.adam_steps == twin.adam_steps == (2, 2)
    snapshot = twin.reward_net()
    assert net.obs_keys == snapshot.obs_keys == ["x"] * 7
    for name, value in net.state_dict().items():
        np.testing.assert_array_equal(value, snapshot.state_dict()[name], err_msg=name)
    assert net.to_bytes() == snapshot.to_bytes()
    obs = random_obs(rng, 20, 7)
    assert_close(net.reward(obs), twin.reward(obs), "g")
    assert_close(net.shaped(obs, obs[::-1], np.zeros(20)), twin.shaped(obs, obs[::-1], np.zeros(20)), "f")


def test_rust_save_loads_in_torch_and_both_continue_alike(tmp_path):
    rng = np.random.default_rng(7)
    cfg = config((32, 16), disc_batch_size=16, demos_per_step=2)
    rust = RustTrainer(7, cfg)
    demos = make_demos(rng, 7, MIXED_DEMOS)
    rust.add_annotated_demos(demos)
    batches = (random_transitions(rng, 30, 7, shift=0.4), random_transitions(rng, 20, 7))
    rust.train_round(*batches)
    twin = torch_twin(rust, tmp_path)
    assert twin.n_rounds == 1 and twin.n_annotated == 0  # demos are not stored in files
    assert_same_state(rust, twin, "loaded")
    twin.add_annotated_demos(demos)
    for _ in range(2):
        metrics, twin_metrics = rust.train_round(*batches), twin.train_round(*batches)
        for key, value in twin_metrics.items():
            assert_close(metrics[key], value, key)


def test_trainer_load_returns_the_backend_that_saved(tmp_path):
    twin, _ = trained_torch_trainer()
    twin.save(tmp_path / "torch.safetensors")
    RustTrainer(7, config((8,))).save(tmp_path / "rust.safetensors")
    loaded = phirl_gym.Trainer.load(tmp_path / "torch.safetensors")
    assert type(loaded) is TorchTrainer, "the file's config names the torch backend"
    assert loaded.config == twin.config
    assert type(phirl_gym.Trainer.load(tmp_path / "rust.safetensors")) is RustTrainer
    # Either backend reads either file.
    assert type(TorchTrainer.load(tmp_path / "rust.safetensors")) is TorchTrainer
    assert type(RustTrainer.load(tmp_path / "torch.safetensors")) is RustTrainer
    with pytest.raises(ModelFileError):
        TorchTrainer.load(tmp_path / "missing.safetensors")
    twin.reward_net().save(tmp_path / "net.safetensors")
    with pytest.raises(ModelFileError):
        phirl_gym.Trainer.load(tmp_path / "net.safetensors")  # a reward net is not a trainer


def test_plain_sequential_loads_the_reward_mlp(tmp_path):
    dim, hidden = 19, (32, 16)
    rust, _, rng = synced_pair(dim, config(hidden), warm_up=True, tmp_dir=tmp_path)
    net = rust.reward_net()
    state = net.state_dict()

    def sequential():
        return nn.Sequential(
            nn.Linear(dim, hidden[0]), nn.ReLU(), nn.Linear(hidden[0], hidden[1]), nn.ReLU(),
            nn.Linear(hidden[1], 1),
        )  # fmt: skip

    reward, potential = sequential(), sequential()
    reward.load_state_dict(
        {k[len("reward.") :]: torch.from_numpy(v) for k, v in state.items() if k.startswith("reward.")}
    )
    potential.load_state_dict(
        {k[len("potential.") :]: torch.from_numpy(v) for k, v in state.items() if k.startswith("potential.")}
    )
    obs = random_obs(rng, 30, dim)
    mean, var = torch.from_numpy(state["obs_mean"]), torch.from_numpy(state["obs_var"])
    obs_hat = (torch.from_numpy(obs) - mean) / torch.sqrt(var + 1e-8)
    with torch.no_grad():
        assert_close(net.reward(obs), reward(obs_hat).squeeze(-1).numpy(), "g via nn.Sequential")
        assert_close(net.potential(obs), potential(obs_hat).squeeze(-1).numpy(), "h via nn.Sequential")


def test_core_refuses_a_state_it_cannot_take():
    """The core must notice a wrongly named or shaped tensor (else the torch state could be saved wrong)."""
    rust = RustTrainer(7, config((8,)))
    state = rust.state_dict()
    before = {k: v.copy() for k, v in state.items()}
    bad = dict(state, **{"reward.0.weight": state["reward.0.weight"].T.copy()})
    with pytest.raises(ShapeError, match=r"reward\.0\.weight"):
        rust.load_state_dict(bad, (0, 0), 0)
    with pytest.raises(InvalidValueError, match="lacks tensor 'obs_var'"):
        rust.load_state_dict({k: v for k, v in state.items() if k != "obs_var"}, (0, 0), 0)
    with pytest.raises(InvalidValueError, match=r"unknown tensor 'r\.0\.weight'"):
        rust.load_state_dict(dict(state, **{"r.0.weight": state["reward.0.weight"]}), (0, 0), 0)
    nan = dict(state, **{"potential.0.bias": np.full_like(state["potential.0.bias"], np.nan)})
    with pytest.raises(InvalidValueError, match="non-finite"):
        rust.load_state_dict(nan, (3, 1), 2)
    after = rust.state_dict()
    assert all(np.array_equal(after[k], before[k]) for k in before) and rust.adam_steps == (0, 0)
    changed = dict(state, obs_count=np.array([5.0]))
    rust.load_state_dict(changed, (3, 1), 2)
    assert rust.adam_steps == (3, 1) and rust.n_rounds == 2 and rust.state_dict()["obs_count"][0] == 5.0


def test_float64_torch_backend_runs_the_same_equations(tmp_path):
    """The float64 torch backend (the exact-arithmetic reference of the tolerances above) agrees too."""
    rust, _, rng = synced_pair(7, config((32, 16)), warm_up=True, tmp_dir=tmp_path)
    rust.save(tmp_path / "t.safetensors")
    exact = TorchTrainer.load(tmp_path / "t.safetensors", dtype=torch.float64)
    demos = make_demos(rng, 7, MIXED_DEMOS)
    rust.add_annotated_demos(demos)
    exact.add_annotated_demos(demos)
    metrics, grads = rust.shaping_gradients([0, 1, 2])
    exact_metrics, exact_grads = exact.shaping_gradients([0, 1, 2])
    assert_close(metrics["loss_shape"], exact_metrics["loss_shape"], "loss_shape")
    assert_layers_close(grads, exact_grads, "d loss_shape", skip=["potential.4.bias"])


def test_config_fields_are_all_exercised():
    """Guard against a core field added to TrainerConfig that the parity config leaves at its default."""
    cfg, default = config((8,)), TrainerConfig()
    core = TrainerConfig.core_fields()  # dataclasses.fields(TrainerConfig) less the Python-only ones
    same = {name for name in core if getattr(cfg, name) == getattr(default, name)}
    allowed = {
        "normalize_obs",
        "n_disc",
        "n_shape",
        "disc_batch_size",
        "demos_per_step",
        "success_threshold",
        "w_r",
        "phi_pairs",  # both values: test_shaping_losses_and_gradients
        "shape_target",  # both values: test_shaping_losses_and_gradients
        "shape_form",  # both values: test_shaping_losses_and_gradients
        "disc_trains_potential",  # both values: test_discriminator_steps
        "grad_penalty",  # both values: test_gradient_penalty
        "disc_sees_potential",  # both values: test_discriminator_steps
    }
    assert allowed <= set(core), f"not core fields: {sorted(allowed - set(core))}"
    assert same <= allowed, f"parity config leaves these at their defaults: {sorted(same - allowed)}"


def test_the_torch_twin_keeps_no_core_trainer_only_the_core_s_sampler(tmp_path):
    """A second implementation of the API: its state is torch's; its draws are the core's Sampler's."""
    from phirl_gym import _core

    dim, cfg = 5, config((8,), disc_batch_size=4, n_shape=0)
    rust, twin = RustTrainer(dim, cfg), TorchTrainer(dim, cfg)
    path = tmp_path / "twin.safetensors"
    twin.save(path)
    for trainer in (twin, TorchTrainer.load(path)):
        held = list(vars(trainer).values())
        assert not any(isinstance(v, _core.Trainer) for v in held)
        assert sum(isinstance(v, _core.Sampler) for v in held) == 1
    batch = random_transitions(np.random.default_rng(0), 20, dim)
    rust.train_round(batch, batch)
    twin.train_round(batch, batch)
    (sampler,) = (v for v in vars(twin).values() if isinstance(v, _core.Sampler))
    assert sampler.minibatch_indices(20, 4) == rust.sampler.minibatch_indices(20, 4)  # drawn alike
    assert rust.sampler.minibatch_indices(20, 4) != _core.Sampler(cfg.seed).minibatch_indices(20, 4)
