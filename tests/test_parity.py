"""Rust core vs the independent torch reference (phirl_gym.reference) on random float32 data.

Tolerances. An element passes when ``|rust - torch| <= rtol * |torch| + atol_rel * scale``, where ``scale``
is the largest magnitude in the compared tensor (for gradients: in the layer, weight and bias together),
because float32 rounding of a sum is relative to its terms, not to its (possibly cancelled) result. Both
sides compute in float32 and sum in different orders, so neither is exact: against a float64 run of the
reference, Rust and torch float32 deviate by the same amount (measured on these cases: outputs and losses
<= 5e-7, gradients <= 5e-6 in the normalised metric above with atol_rel = rtol / 10).

* outputs and losses: rtol 1e-5, atol_rel 1e-6;
* gradients: rtol 3e-5, atol_rel 3e-6 (measured worst: 0.34 of this bound, i.e. right at rtol 1e-5;
  the shaping gradients sum over many segment and boundary pairs);
* Adam moments: as gradients (``v ~ g^2``: twice the rtol);
* parameters after Adam steps: rtol 1e-5, atol_rel 1e-6, plus the gradient tolerance propagated through
  the update: ``lr * m / (sqrt(v) + eps)`` changes by about ``lr * dg / (sqrt(v) + eps)`` for a gradient
  difference ``dg``, so an element whose ``sqrt(v)`` is tiny (e.g. a gradient cancelled by its weight
  decay) may differ by a visible share of ``lr`` (measured: 1.7e-6 with lr 1e-3 where ``g + wd * p`` was
  1.5e-8). The bound uses ``dg = 1e-5 * the layer's gradient scale`` and never exceeds ``lr`` per step.

A mutation check of the reference (wrong label smoothing, unbalanced mean, swapped pair signs, max instead
of min in the hinge, no weight decay, unbiased variance, a 1e-4 relative change of one loss, ...) makes
these tests fail, so the tolerances are tight enough to mean something.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import pytest
import torch
from torch import nn

from phirl_gym import AnnotatedDemo, ModelFileError, RewardNet, Trainer, TrainerConfig, Transitions
from phirl_gym.reference import TorchDemo, TorchRewardNet, TorchTrainer, TorchTransitions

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
        seed=11,
        disc_lr=1e-3,
        shape_lr=4e-4,
        adam_betas=(0.85, 0.995),
        adam_eps=1e-7,
        weight_decay=0.02,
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


def random_transitions(rng: np.random.Generator, n: int, dim: int, shift: float = 0.0):
    obs = random_obs(rng, n, dim) + np.float32(shift)
    next_obs = (obs + 0.3 * rng.standard_normal((n, dim))).astype(np.float32)
    terminated = rng.random(n) < 0.25
    terminated[0], terminated[-1] = True, False  # both kinds present
    log_pi = rng.normal(-2.0, 1.5, n).astype(np.float32)
    arrays = (obs, next_obs, terminated, log_pi)
    return Transitions(*arrays), TorchTransitions.from_numpy(*arrays)


def random_demo(
    rng: np.random.Generator, dim: int, length: int, n_segments: int, success: bool, inset: bool = False
) -> tuple[AnnotatedDemo, TorchDemo]:
    """A random-walk demo; ``inset`` puts b_0 > 0 and b_K < T. Progress is noisy (may go down)."""
    states = random_obs(rng, 1, dim) + np.cumsum(0.2 * rng.standard_normal((length + 1, dim)), axis=0)
    lo, hi = (2, length - 3) if inset else (0, length)
    inner = np.sort(rng.choice(np.arange(lo + 1, hi), n_segments - 1, replace=False))
    boundaries = np.array([lo, *inner, hi], dtype=np.int64)
    progress = np.clip(np.linspace(0, 80, n_segments + 1) + rng.normal(0, 12, n_segments + 1), 0, 100)
    progress[-1] = rng.uniform(90, 100) if success else rng.uniform(20, 85)
    arrays = (states.astype(np.float32), boundaries, progress.astype(np.float32))
    return AnnotatedDemo(*arrays), TorchDemo.from_numpy(*arrays)


# Demos of different lengths and K, b_0 > 0 / b_K < T in some, successful (S) and failed (F).
MIXED_DEMOS = [(40, 4, True, False), (63, 10, False, True), (25, 1, False, False), (80, 7, True, True),
               (33, 3, False, False), (50, 2, True, False)]  # fmt: skip
ALL_SUCCESS = [(40, 4, True, False), (30, 6, True, True), (22, 1, True, False)]
ALL_FAILED = [(40, 4, False, False), (30, 6, False, True)]
SINGLE_SEGMENT = [(20, 1, True, False), (31, 1, False, True)]


def make_demos(rng, dim, spec):
    pairs = [random_demo(rng, dim, *s) for s in spec]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def synced_pair(dim: int, cfg: TrainerConfig, warm_up: bool, seed: int = 0):
    """A Rust trainer and a torch trainer holding the same weights and normaliser.

    ``warm_up`` first runs one Rust discriminator step, so weights and normaliser statistics are
    non-trivial (the torch Adam states stay fresh: only the shaping optimiser may then be compared).
    """
    rng = np.random.default_rng(seed)
    rust = Trainer(dim, cfg)
    if warm_up:
        expert, _ = random_transitions(rng, 64, dim, shift=0.5)
        policy, _ = random_transitions(rng, 48, dim)
        rust.discriminator_step(expert, policy)
    ref = TorchTrainer(dim, cfg)
    ref.load_state_dict_from_numpy(rust.state_dict())
    return rust, ref, rng


def net_state(trainer: Trainer) -> dict[str, np.ndarray]:
    return {k: v for k, v in trainer.state_dict().items() if not k.startswith(("disc_adam.", "shape_adam."))}


def assert_same_state(rust: Trainer, ref: TorchTrainer, what: str, stepped: str | None = None) -> None:
    """Net tensors and normaliser; with ``stepped`` ("disc_adam" / "shape_adam") also that optimiser's
    moments, and the parameters under the Adam conditioning rule of the module docstring."""
    rust_state = rust.state_dict()
    ref_state = ref.state_numpy()
    assert set(net_state(rust)) == set(ref_state), f"{what}: tensor names differ"
    for name in ("obs_mean", "obs_var"):
        assert_close(rust_state[name], ref_state[name], f"{what}: {name}", rtol=1e-6, atol_rel=0.0)
    assert float(np.ravel(rust_state["obs_count"])[0]) == float(ref_state["obs_count"][0])
    cfg = ref.config
    if stepped is None:
        for name in dict(ref.net.named_parameters()):
            np.testing.assert_array_equal(rust_state[name], ref_state[name], err_msg=f"{what}: {name}")
        return
    moments = ref.optimizer_state_numpy()
    for kind, rtol in (("m", GRAD_RTOL), ("v", 2 * GRAD_RTOL)):  # v ~ g^2: twice the relative error
        keys = [k for k in moments if k.startswith(f"{stepped}.{kind}.")]
        assert_layers_close(
            {k: rust_state[k] for k in keys},
            {k: moments[k] for k in keys},
            what,
            rtol=rtol,
            atol_rel=rtol / 10,
        )
    # Adam's update lr * m / (sqrt(v) + eps) is as sensitive to a gradient difference dg as
    # lr * dg / (sqrt(v) + eps): propagate the gradient tolerance (1e-5 of the layer's gradient scale).
    steps = ref.adam_steps()[stepped]
    lr = cfg.disc_lr if stepped == "disc_adam" else cfg.shape_lr
    params = list(dict(ref.net.named_parameters()))
    root_v = {
        name: np.sqrt(moments[f"{stepped}.v.{name}"].astype(np.float64) / (1.0 - cfg.adam_betas[1] ** steps))
        for name in params
    }
    for name in params:
        grad_scale = max(float(np.max(r)) for k, r in root_v.items() if layer_of(k) == layer_of(name))
        propagated = np.minimum(
            2.0 * lr * steps * 1e-5 * grad_scale / (root_v[name] + cfg.adam_eps), lr * steps
        )
        a, e = rust_state[name].astype(np.float64), ref_state[name].astype(np.float64)
        err = np.abs(a - e)
        bound = RTOL * np.abs(e) + ATOL_REL * np.max(np.abs(e)) + propagated
        assert np.all(err <= bound), (
            f"{what}: {name}: max dev {err.max():.3e} ({np.sum(err > bound)} elements over the bound; "
            f"worst {np.max(err / bound):.2f}x of it)"
        )


# ------------------------------------------------------------------------------------------ the net


@pytest.mark.parametrize(("dim", "hidden"), NETS, ids=NET_IDS)
def test_g_h_f_match(dim, hidden):
    rust, ref, rng = synced_pair(dim, config(hidden), warm_up=True)
    assert not np.allclose(rust.state_dict()["obs_mean"], 0.0), "warm-up should move the normaliser"
    obs = random_obs(rng, 97, dim)
    next_obs = random_obs(rng, 97, dim)
    terminated = rng.random(97) < 0.3
    with torch.no_grad():
        expect_g = ref.net.g(torch.from_numpy(obs)).numpy()
        expect_h = ref.net.h(torch.from_numpy(obs)).numpy()
        expect_f = ref.net.f(torch.from_numpy(obs), torch.from_numpy(next_obs), torch.from_numpy(terminated))
    assert_close(rust.reward(obs), expect_g, "g")
    assert_close(rust.potential(obs), expect_h, "h")
    assert_close(rust.shaped(obs, next_obs, terminated), expect_f.numpy(), "f")
    snapshot = rust.reward_net()
    assert_close(snapshot.reward(obs), expect_g, "snapshot g")
    assert_close(snapshot.shaped(obs, next_obs, terminated), expect_f.numpy(), "snapshot f")


# -------------------------------------------------------------------------------- discriminator


@pytest.mark.parametrize(("dim", "hidden"), NETS, ids=NET_IDS)
@pytest.mark.parametrize("label_smoothing", [0.0, 0.2])
def test_discriminator_loss_and_gradients(dim, hidden, label_smoothing):
    cfg = config(hidden, label_smoothing=label_smoothing)
    rust, ref, rng = synced_pair(dim, cfg, warm_up=True)
    # Unequal batch sizes: the loss must still weigh the two halves equally.
    expert, expert_t = random_transitions(rng, 57, dim, shift=0.7)
    policy, policy_t = random_transitions(rng, 23, dim)
    metrics, grads = rust.discriminator_gradients(expert, policy)
    ref_metrics, ref_grads = ref.discriminator_gradients(expert_t, policy_t)

    assert_close(metrics["disc_loss"], ref_metrics["disc_loss"], "disc_loss")
    logits = ref.discriminator_loss(expert_t, policy_t)["logits"].numpy()
    assert np.min(np.abs(logits)) > 1e-4, "a logit this close to 0 makes the accuracy ill-posed"
    assert metrics["disc_acc_expert"] == pytest.approx(ref_metrics["disc_acc_expert"], abs=1e-12)
    assert metrics["disc_acc_policy"] == pytest.approx(ref_metrics["disc_acc_policy"], abs=1e-12)
    assert 0.0 < ref_metrics["disc_acc_expert"] < 1.0 or 0.0 < ref_metrics["disc_acc_policy"] < 1.0

    assert_layers_close(grads, ref_grads, "d disc_loss")
    # Nothing was updated.
    assert_same_state(rust, ref, "after discriminator_gradients")


@pytest.mark.parametrize(("dim", "hidden"), NETS[:2], ids=NET_IDS[:2])
@pytest.mark.parametrize("normalize_obs", [True, False])
def test_discriminator_steps(dim, hidden, normalize_obs):
    """Two steps from a fresh trainer: normaliser merge from count 0 and from count > 0, Adam t = 1, 2."""
    cfg = config(hidden, normalize_obs=normalize_obs)
    rust, ref, rng = synced_pair(dim, cfg, warm_up=False)
    for step, (n_e, n_p) in enumerate([(40, 31), (64, 64)]):
        expert, expert_t = random_transitions(rng, n_e, dim, shift=0.5 + step)
        policy, policy_t = random_transitions(rng, n_p, dim)
        metrics = rust.discriminator_step(expert, policy)
        ref_metrics = ref.discriminator_step(expert_t, policy_t)
        assert set(metrics) == set(ref_metrics)
        for key in ref_metrics:
            assert_close(metrics[key], ref_metrics[key], f"step {step}: {key}")
        assert_same_state(rust, ref, f"after discriminator step {step}", stepped="disc_adam")
    count = rust.state_dict()["obs_count"]
    assert float(np.ravel(count)[0]) == (2 * (40 + 31) + 2 * 128 if normalize_obs else 0.0)
    if not normalize_obs:
        np.testing.assert_array_equal(rust.state_dict()["obs_mean"], 0.0)
        np.testing.assert_array_equal(rust.state_dict()["obs_var"], 1.0)


# -------------------------------------------------------------------------------------- shaping


SHAPING_CASES = {
    "mixed": (MIXED_DEMOS, [0, 1, 2, 3, 4, 5]),
    "mixed-subset": (MIXED_DEMOS, [4, 1, 3]),
    "all-success": (ALL_SUCCESS, [0, 1, 2]),
    "all-failed": (ALL_FAILED, [1, 0]),
    "single-segment": (SINGLE_SEGMENT, [0, 1]),
}


@pytest.mark.parametrize(("dim", "hidden"), NETS, ids=NET_IDS)
@pytest.mark.parametrize("case", list(SHAPING_CASES))
def test_shaping_losses_and_gradients(dim, hidden, case):
    spec, indices = SHAPING_CASES[case]
    rust, ref, rng = synced_pair(dim, config(hidden), warm_up=True)
    demos, demos_t = make_demos(rng, dim, spec)
    rust.add_annotated_demos(demos)
    assert rust.n_annotated == len(demos)
    metrics, grads = rust.shaping_gradients(indices)
    ref_out = ref.shaping_losses([demos_t[i] for i in indices])
    ref_metrics, ref_grads = ref.shaping_gradients([demos_t[i] for i in indices])

    chosen = [spec[i] for i in indices]
    if case == "mixed":
        assert ref_metrics["loss_rank"] > 0.0, "pick data where the hinge is active"
    if all(s[2] for s in chosen) or not any(s[2] for s in chosen):
        assert metrics["loss_rank"] == 0.0
    if all(s[1] == 1 for s in chosen):
        assert metrics["loss_rr"] == 0.0  # no segment pairs at all

    # loss_rank is a hinge on differences of demo returns (sums of ~50 rewards): judge it against
    # their scale, not against the (possibly small) difference.
    return_scale = float(np.max(np.abs(ref_out["demo_returns"].numpy())))
    for key in ("loss_r", "loss_rr", "loss_phi", "loss_shape"):
        assert_close(metrics[key], ref_metrics[key], key)
    assert abs(metrics["loss_rank"] - ref_metrics["loss_rank"]) <= RTOL * max(return_scale, 1.0), (
        f"loss_rank: rust {metrics['loss_rank']!r} torch {ref_metrics['loss_rank']!r}"
    )

    # h enters the shaping losses only through differences h_j - h_i: its output bias has no gradient.
    out_bias = f"potential.{2 * len(hidden)}.bias"
    potential_scale = max(
        float(np.max(np.abs(v))) for k, v in ref_grads.items() if k.startswith("potential.")
    )
    assert abs(float(grads[out_bias][0])) <= 1e-5 * potential_scale, f"{out_bias}: {grads[out_bias]}"
    assert_layers_close(grads, ref_grads, "d loss_shape", skip=[out_bias])
    assert_same_state(rust, ref, "after shaping_gradients")


@pytest.mark.parametrize(("dim", "hidden"), NETS[:2], ids=NET_IDS[:2])
def test_shaping_steps(dim, hidden):
    """Two shaping steps on different demo subsets; the normaliser must stay where it was."""
    rust, ref, rng = synced_pair(dim, config(hidden), warm_up=True)
    demos, demos_t = make_demos(rng, dim, MIXED_DEMOS)
    rust.add_annotated_demos(demos)
    mean_before = rust.state_dict()["obs_mean"].copy()
    for step, indices in enumerate([[0, 1, 2, 3], [5, 2, 4, 1]]):
        metrics = rust.shaping_step(demo_indices=indices)
        ref_metrics = ref.shaping_step([demos_t[i] for i in indices])
        assert set(metrics) == set(ref_metrics)
        for key in ref_metrics:
            assert_close(metrics[key], ref_metrics[key], f"step {step}: {key}", atol_rel=1e-5)
        assert_same_state(rust, ref, f"after shaping step {step}", stepped="shape_adam")
    np.testing.assert_array_equal(rust.state_dict()["obs_mean"], mean_before)


@pytest.mark.parametrize("only", ["w_r", "w_rr", "w_phi", "w_rank"])
def test_each_weight_alone(only):
    """With one non-zero weight, loss_shape is exactly that weighted loss, and so are its gradients."""
    dim, hidden = 7, (32, 16)
    weights = {"w_r": 0.0, "w_rr": 0.0, "w_phi": 0.0, "w_rank": 0.0, only: 1.7}
    cfg = config(hidden, **weights)
    rust, ref, rng = synced_pair(dim, cfg, warm_up=True)
    demos, demos_t = make_demos(rng, dim, MIXED_DEMOS)
    rust.add_annotated_demos(demos)
    indices = list(range(len(demos)))
    metrics, grads = rust.shaping_gradients(indices)
    ref_metrics, ref_grads = ref.shaping_gradients(demos_t)

    loss_name = {"w_r": "loss_r", "w_rr": "loss_rr", "w_phi": "loss_phi", "w_rank": "loss_rank"}[only]
    assert metrics[loss_name] > 0.0
    assert metrics["loss_shape"] == pytest.approx(1.7 * metrics[loss_name], rel=1e-6)
    assert_close(metrics["loss_shape"], ref_metrics["loss_shape"], "loss_shape", atol_rel=0.0)
    # The other losses are still reported, unweighted.
    for key in ("loss_r", "loss_rr", "loss_phi"):
        assert metrics[key] > 0.0
        assert_close(metrics[key], ref_metrics[key], key)

    # Only the potential MLP enters loss_phi; only the reward MLP enters the other three.
    untouched = "reward." if only == "w_phi" else "potential."
    zero = [name for name in ref_grads if name.startswith(untouched)]
    for name in zero:
        np.testing.assert_array_equal(grads[name], 0.0, err_msg=name)
    if only == "w_phi":
        zero.append("potential.4.bias")  # h enters only through differences (see above)
    assert_layers_close(grads, ref_grads, "d loss_shape", skip=zero)


def test_shaping_step_with_only_rank_keeps_potential_moving_by_weight_decay_only():
    """A parameter with a zero gradient still takes the Adam step of its weight decay (torch semantics)."""
    dim, hidden = 7, (16,)
    cfg = config(hidden, w_r=0.0, w_rr=0.0, w_phi=0.0, w_rank=1.0)
    rust, ref, rng = synced_pair(dim, cfg, warm_up=True)
    demos, demos_t = make_demos(rng, dim, MIXED_DEMOS)
    rust.add_annotated_demos(demos)
    before = net_state(rust)
    rust.shaping_step(demo_indices=[0, 1, 2, 3, 4, 5])
    ref.shaping_step(demos_t)
    after = net_state(rust)
    assert not np.array_equal(after["potential.0.weight"], before["potential.0.weight"])
    assert_same_state(rust, ref, "after a rank-only shaping step", stepped="shape_adam")


# ------------------------------------------------------------------------------------------ files


def test_rust_file_loads_in_torch(tmp_path):
    rust, _, rng = synced_pair(19, config((32, 16)), warm_up=True)
    net = rust.reward_net()
    path = tmp_path / "rust.safetensors"
    net.save(path)
    torch_net = TorchRewardNet.load(path)
    expected = net.state_dict()
    got = {k: v.numpy() for k, v in torch_net.tensors().items()}
    assert set(got) == set(expected)
    for name in expected:
        np.testing.assert_array_equal(got[name], expected[name], err_msg=name)
    assert torch_net.hidden == tuple(net.hidden) and torch_net.obs_dim == net.obs_dim
    assert torch_net.gamma == pytest.approx(net.gamma)
    obs = random_obs(rng, 50, 19)
    with torch.no_grad():
        assert_close(net.reward(obs), torch_net.g(torch.from_numpy(obs)).numpy(), "g")
        assert_close(net.potential(obs), torch_net.h(torch.from_numpy(obs)).numpy(), "h")


def test_trainer_file_loads_in_torch(tmp_path):
    rust, _, _ = synced_pair(7, config((32, 16)), warm_up=True)
    path = tmp_path / "trainer.safetensors"
    rust.save(path)
    torch_net = TorchRewardNet.load(path)  # optimiser moments are ignored
    state = rust.state_dict()
    np.testing.assert_array_equal(torch_net.obs_mean.numpy(), state["obs_mean"])
    assert float(torch_net.obs_count) == float(np.ravel(state["obs_count"])[0]) == 64 * 2 + 48 * 2


def test_torch_file_loads_in_rust(tmp_path):
    rng = np.random.default_rng(5)
    torch_net = TorchRewardNet(7, (256, 256), gamma=0.95, obs_keys=["a", "b"], seed=3)
    torch_net.update_normalizer(torch.from_numpy(random_obs(rng, 300, 7)))
    path = tmp_path / "torch.safetensors"
    torch_net.save(path)
    net = RewardNet.load(path)
    assert net.obs_dim == 7 and tuple(net.hidden) == (256, 256) and net.obs_keys == ["a", "b"]
    assert net.gamma == pytest.approx(0.95)
    for name, tensor in torch_net.tensors().items():
        np.testing.assert_array_equal(net.state_dict()[name], tensor.numpy(), err_msg=name)
    obs, next_obs = random_obs(rng, 40, 7), random_obs(rng, 40, 7)
    terminated = rng.random(40) < 0.5
    with torch.no_grad():
        expect = torch_net.f(torch.from_numpy(obs), torch.from_numpy(next_obs), torch.from_numpy(terminated))
    assert_close(net.shaped(obs, next_obs, terminated), expect.numpy(), "f")
    # And the Rust bytes read back in torch are the same net.
    again = tmp_path / "again.safetensors"
    again.write_bytes(net.to_bytes())
    back = TorchRewardNet.load(again)
    for name, tensor in torch_net.tensors().items():
        torch.testing.assert_close(back.tensors()[name], tensor, rtol=0, atol=0)


def test_plain_sequential_loads_the_reward_mlp(tmp_path):
    dim, hidden = 19, (32, 16)
    rust, _, rng = synced_pair(dim, config(hidden), warm_up=True)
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


def test_reference_rejects_what_it_cannot_compare():
    """The oracle itself must notice a wrongly named or shaped tensor (else parity could pass vacuously)."""
    ref = TorchTrainer(7, config((8,)))
    state = {k: v.numpy() for k, v in ref.net.tensors().items()}
    bad = dict(state)
    bad["reward.0.weight"] = bad["reward.0.weight"].T.copy()
    with pytest.raises(ModelFileError, match=r"reward\.0\.weight"):
        ref.load_state_dict_from_numpy(bad)
    renamed = {k.replace("reward.", "r."): v for k, v in state.items()}
    with pytest.raises(ModelFileError, match="missing"):
        ref.load_state_dict_from_numpy(renamed)


def test_config_fields_are_all_exercised():
    """Guard against a field added to TrainerConfig that the parity config leaves at its default."""
    cfg, default = config((8,)), TrainerConfig()
    same = {f.name for f in dataclasses.fields(cfg) if getattr(cfg, f.name) == getattr(default, f.name)}
    allowed = {
        "normalize_obs",
        "n_disc",
        "n_shape",
        "disc_batch_size",
        "demos_per_step",
        "success_threshold",
        "w_r",
    }
    assert same <= allowed, f"parity config leaves these at their defaults: {sorted(same - allowed)}"
