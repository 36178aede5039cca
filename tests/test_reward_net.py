"""RewardNet and Trainer behaviour through the public API: shapes, files, pickling, seeding, snapshots."""

from __future__ import annotations

import itertools
import multiprocessing
import pickle

import numpy as np
import pytest

from phirl_gym import AnnotatedDemo, RewardNet, Trainer, TrainerConfig, Transitions

DIM = 6
HIDDEN = (16, 8)


def rand(shape, seed=0, loc=0.0, scale=1.0):
    return (loc + scale * np.random.default_rng(seed).standard_normal(shape)).astype(np.float32)


def batch(n: int, seed: int, shift: float = 0.0) -> Transitions:
    rng = np.random.default_rng(seed)
    obs = rand((n, DIM), seed, loc=shift + 1.0, scale=2.0)
    return Transitions(
        obs, obs + rand((n, DIM), seed + 100, scale=0.1), rng.random(n) < 0.2, rand(n, seed + 200)
    )


def demos(n: int, seed: int) -> list[AnnotatedDemo]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        length = 20 + 5 * i
        states = np.cumsum(rand((length + 1, DIM), seed + i, scale=0.3), axis=0)
        boundaries = np.linspace(0, length, 5).astype(np.int64)
        progress = np.sort(rng.uniform(0, 100, 5))
        progress[-1] = 95.0 if i % 2 == 0 else 50.0
        out.append(AnnotatedDemo(states, boundaries, progress))
    return out


def state_equal(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert set(a) == set(b)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


# -------------------------------------------------------------------------------------- RewardNet


def test_shapes_and_properties():
    net = RewardNet(DIM, HIDDEN, gamma=0.9, seed=1, obs_keys=["a", "b"])
    assert net.obs_dim == DIM and net.hidden == HIDDEN and net.obs_keys == ["a", "b"]
    assert net.gamma == pytest.approx(0.9)
    x = rand((11, DIM))
    for out in (net.reward(x), net.potential(x), net.shaped(x, x, np.zeros(11))):
        assert out.shape == (11,) and out.dtype == np.float32 and np.all(np.isfinite(out))
    assert net.reward(x[:1]).shape == (1,)
    expected = {}
    for prefix in ("reward", "potential"):
        widths = [DIM, *HIDDEN, 1]
        for layer, (fan_in, fan_out) in enumerate(itertools.pairwise(widths)):
            expected[f"{prefix}.{2 * layer}.weight"] = (fan_out, fan_in)
            expected[f"{prefix}.{2 * layer}.bias"] = (fan_out,)
    expected["obs_mean"] = expected["obs_var"] = (DIM,)
    state = net.state_dict()
    assert {k: v.shape for k, v in state.items()} == expected
    assert all(v.dtype == np.float32 for v in state.values())
    np.testing.assert_array_equal(net.obs_mean, 0.0)
    np.testing.assert_array_equal(net.obs_var, 1.0)


def test_default_arguments():
    net = RewardNet(DIM)
    assert net.hidden == (256, 256) and net.gamma == pytest.approx(0.99) and net.obs_keys is None


def test_torch_default_init():
    """Weights and biases uniform in ±1/sqrt(fan_in), as torch.nn.Linear initialises them."""
    net = RewardNet(40, (300, 50), seed=2)
    for name, tensor in net.state_dict().items():
        if name.startswith("obs_"):
            continue
        fan_in = {"0": 40, "2": 300, "4": 50}[name.split(".")[1]]
        bound = 1.0 / np.sqrt(fan_in)
        assert np.max(np.abs(tensor)) <= bound, name
        if tensor.size >= 50:
            assert np.max(np.abs(tensor)) > 0.9 * bound, name
            assert abs(float(np.mean(tensor))) < 0.2 * bound, name
            assert np.std(tensor) == pytest.approx(bound / np.sqrt(3), rel=0.15), name


def test_seed_determinism():
    a, b, c = RewardNet(DIM, HIDDEN, seed=5), RewardNet(DIM, HIDDEN, seed=5), RewardNet(DIM, HIDDEN, seed=6)
    state_equal(a.state_dict(), b.state_dict())
    for name in a.state_dict():
        if not name.startswith("obs_"):
            assert not np.array_equal(a.state_dict()[name], c.state_dict()[name]), name
    # g and h are not initialised identically.
    assert not np.array_equal(a.state_dict()["reward.0.weight"], a.state_dict()["potential.0.weight"])
    cfg = TrainerConfig(hidden=HIDDEN, seed=5)
    state_equal(Trainer(DIM, cfg).state_dict(), Trainer(DIM, cfg).state_dict())
    other = Trainer(DIM, TrainerConfig(hidden=HIDDEN, seed=7)).state_dict()["reward.0.weight"]
    assert not np.array_equal(Trainer(DIM, cfg).state_dict()["reward.0.weight"], other)


def test_f_uses_one_minus_terminated():
    net = RewardNet(DIM, HIDDEN, gamma=0.8, seed=3)
    x, y = rand((9, DIM), 1), rand((9, DIM), 2)
    g, h, h_next = net.reward(x), net.potential(x), net.potential(y)
    done = np.array([1, 0, 1, 0, 0, 1, 0, 0, 1], dtype=bool)
    f = net.shaped(x, y, done)
    np.testing.assert_allclose(f[done], (g - h)[done], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(f[~done], (g + np.float32(0.8) * h_next - h)[~done], rtol=1e-6, atol=1e-6)
    # The difference is real: these potentials do not vanish.
    assert np.min(np.abs(h_next[~done])) > 1e-4
    np.testing.assert_allclose(net.shaped(x, y, np.ones(9)), g - h, rtol=1e-6, atol=1e-6)


def test_outputs_are_row_independent():
    net = RewardNet(DIM, HIDDEN, seed=3)
    x = rand((30, DIM), 4)
    full = net.reward(x)
    np.testing.assert_allclose(np.concatenate([net.reward(x[:7]), net.reward(x[7:])]), full, rtol=1e-6)
    np.testing.assert_allclose(net.reward(x[::-1]), full[::-1], rtol=1e-6)


def test_save_load_roundtrip(tmp_path):
    trainer = Trainer(DIM, TrainerConfig(hidden=HIDDEN, gamma=0.93), obs_keys=[f"k{i}" for i in range(3)])
    trainer.discriminator_step(batch(32, 1, shift=2.0), batch(32, 2))  # non-trivial normaliser
    net = trainer.reward_net()
    assert not np.allclose(net.obs_mean, 0.0)
    x, y = rand((25, DIM), 8, loc=2.0), rand((25, DIM), 9, loc=2.0)
    done = np.arange(25) % 3 == 0
    for path in (tmp_path / "net.safetensors", str(tmp_path / "net2.safetensors")):
        net.save(path)
        back = RewardNet.load(path)
        state_equal(back.state_dict(), net.state_dict())
        assert back.hidden == net.hidden and back.obs_keys == net.obs_keys and back.gamma == net.gamma
        np.testing.assert_array_equal(back.shaped(x, y, done), net.shaped(x, y, done))
        np.testing.assert_array_equal(back.reward(x), trainer.reward(x))
    # Atomic save leaves no temporary file behind.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["net.safetensors", "net2.safetensors"]
    again = RewardNet.from_bytes(net.to_bytes())
    np.testing.assert_array_equal(again.reward(x), net.reward(x))
    state_equal(again.state_dict(), net.state_dict())


def test_saved_bytes_are_deterministic(tmp_path):
    """The same net gives the same file (content hashes, caches and diffs of checkpoints rely on it)."""
    net = RewardNet(DIM, HIDDEN, seed=1, obs_keys=["a"])
    first = net.to_bytes()
    assert all(net.to_bytes() == first for _ in range(5))
    net.save(tmp_path / "net.safetensors")
    assert (tmp_path / "net.safetensors").read_bytes() == first
    assert RewardNet.from_bytes(first).to_bytes() == first


def test_save_overwrites(tmp_path):
    path = tmp_path / "net.safetensors"
    RewardNet(DIM, HIDDEN, seed=1).save(path)
    second = RewardNet(DIM, HIDDEN, seed=2)
    second.save(path)
    state_equal(RewardNet.load(path).state_dict(), second.state_dict())


def test_state_dict_and_stats_are_copies():
    net = RewardNet(DIM, HIDDEN, seed=1)
    x = rand((5, DIM))
    before = net.reward(x)
    net.state_dict()["reward.0.weight"][:] = 0.0
    net.obs_mean[:] = 100.0
    net.obs_var[:] = 100.0
    np.testing.assert_array_equal(net.reward(x), before)


def test_pickle_roundtrip():
    net = Trainer(DIM, TrainerConfig(hidden=HIDDEN)).reward_net()
    x = rand((10, DIM), 3)
    for protocol in (2, pickle.HIGHEST_PROTOCOL):
        back = pickle.loads(pickle.dumps(net, protocol=protocol))
        assert isinstance(back, RewardNet)
        state_equal(back.state_dict(), net.state_dict())
        np.testing.assert_array_equal(back.reward(x), net.reward(x))
    # By value: the pickle holds the weights themselves, not a reference to this process's object.
    payload = pickle.dumps(net)
    assert net.state_dict()["potential.0.weight"].tobytes() in payload
    assert b"phirl_gym.reward_net" in payload


def _reward_in_child(net: RewardNet, x: np.ndarray) -> np.ndarray:
    return net.reward(x)


def test_pickle_to_a_spawned_process():
    """What a SubprocVecEnv does: send the net by value to a fresh interpreter and use it there."""
    net = RewardNet(DIM, HIDDEN, seed=4)
    x = rand((7, DIM), 5)
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        out = pool.apply(_reward_in_child, (net, x))
    np.testing.assert_array_equal(out, net.reward(x))


# ---------------------------------------------------------------------------------------- Trainer


def trained_trainer(config: TrainerConfig) -> Trainer:
    trainer = Trainer(DIM, config)
    trainer.add_annotated_demos(demos(5, seed=1))
    for r in range(2):
        trainer.train_round(batch(40, 10 + r, shift=1.0), batch(30, 20 + r))
    return trainer


CONFIG = TrainerConfig(
    hidden=HIDDEN, disc_batch_size=16, demos_per_step=3, n_disc=2, n_shape=2, weight_decay=1e-3, seed=9
)


def test_train_round_metrics_and_counters():
    trainer = Trainer(DIM, CONFIG)
    trainer.add_annotated_demos(demos(5, seed=1))
    assert trainer.n_annotated == 5 and trainer.n_rounds == 0
    before = trainer.state_dict()
    out = trainer.train_round(batch(40, 1, shift=1.0), batch(30, 2))
    expected = {
        "disc_loss",
        "disc_acc_expert",
        "disc_acc_policy",
        "loss_r",
        "loss_rr",
        "loss_phi",
        "loss_rank",
    }
    assert expected | {"loss_shape", "n_disc_steps", "n_shape_steps"} <= set(out)
    assert out["n_disc_steps"] == 2 and out["n_shape_steps"] == 2
    assert 0.0 <= out["disc_acc_expert"] <= 1.0 and out["disc_loss"] > 0.0
    assert trainer.n_rounds == 1
    after = trainer.state_dict()
    assert not np.array_equal(after["reward.0.weight"], before["reward.0.weight"])
    assert float(np.ravel(after["obs_count"])[0]) == 2 * 2 * (16 + 16)  # n_disc steps x 4 sets x minibatch
    assert trainer.config == CONFIG


def test_airl_round_skips_shaping():
    trainer = Trainer(DIM, TrainerConfig.airl(hidden=HIDDEN))
    out = trainer.train_round(batch(20, 1), batch(20, 2))
    assert out["n_shape_steps"] == 0
    np.testing.assert_array_equal(trainer.state_dict()["shape_adam.m.reward.0.weight"], 0.0)


def test_trainer_save_load_is_exact(tmp_path):
    trainer = trained_trainer(CONFIG)
    path = tmp_path / "trainer.safetensors"
    trainer.save(path)
    loaded = Trainer.load(path)
    state_equal(loaded.state_dict(), trainer.state_dict())
    assert loaded.config == trainer.config and loaded.n_rounds == trainer.n_rounds
    if loaded.n_annotated == 0:  # demos are data, not trainer state: hand them over again
        loaded.add_annotated_demos(demos(5, seed=1))
    assert loaded.n_annotated == trainer.n_annotated
    # disc_batch_size < batch and demos_per_step < n_annotated: a re-seeded (not restored) RNG would draw
    # other minibatches and demos, and the metrics and weights would differ.
    for r in range(3):
        e, p = batch(40, 50 + r, shift=1.0), batch(30, 60 + r)
        assert loaded.train_round(e, p) == trainer.train_round(e, p)
    state_equal(loaded.state_dict(), trainer.state_dict())
    x = rand((8, DIM), 3)
    np.testing.assert_array_equal(loaded.reward(x), trainer.reward(x))


def test_reward_net_snapshot_is_independent():
    trainer = trained_trainer(CONFIG)
    x = rand((12, DIM), 4, loc=1.0)
    snapshot = trainer.reward_net()
    at_snapshot = snapshot.reward(x)
    np.testing.assert_array_equal(at_snapshot, trainer.reward(x))
    np.testing.assert_array_equal(snapshot.potential(x), trainer.potential(x))
    stats = snapshot.obs_mean.copy()
    trainer.train_round(batch(40, 90, shift=3.0), batch(30, 91))
    assert not np.array_equal(trainer.reward(x), at_snapshot)
    np.testing.assert_array_equal(snapshot.reward(x), at_snapshot)
    np.testing.assert_array_equal(snapshot.obs_mean, stats)


def test_gradients_do_not_change_the_trainer():
    trainer = trained_trainer(CONFIG)
    before = trainer.state_dict()
    trainer.discriminator_gradients(batch(20, 1), batch(20, 2))
    trainer.shaping_gradients([0, 1, 2])
    state_equal(trainer.state_dict(), before)
    assert trainer.n_rounds == 2


def test_the_level_weight_setting_reaches_the_net_its_snapshot_and_both_files(tmp_path):
    trainer = Trainer(DIM, TrainerConfig(hidden=(8,), level_weight=0.25))
    trainer.save(tmp_path / "trainer.safetensors")
    trainer.reward_net().save(tmp_path / "reward.safetensors")
    for net in (
        trainer.reward_net(),
        Trainer.load(tmp_path / "trainer.safetensors").reward_net(),
        RewardNet.load(tmp_path / "reward.safetensors"),
    ):
        assert net.level_weight == 0.25
    x, x_next, live = rand((6, DIM), 1), rand((6, DIM), 2), np.zeros(6, np.float32)
    with_level, without = (trainer.policy_reward(kind, x, x_next, live) for kind in ("f_neg_level", "f_neg"))
    np.testing.assert_allclose(
        with_level - without, 0.25 * trainer.reward_net().potential(x_next), rtol=1e-5, atol=1e-6
    )
