"""The callbacks on robosuite Lift: short PPO and SAC runs update the net and relabel rewards."""

import pickle

import numpy as np
import pytest
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.env_util import make_vec_env

import phirl_gym  # noqa: F401
from phirl_gym import AnnotatedDemo, Trainer, TrainerConfig
from phirl_gym.callbacks import ExpertData, PHIRLReplayBuffer, PPOPHIRLCallback, SACPHIRLCallback
from phirl_gym.wrappers import PHIRLVecReward, learned_reward


def lift_setup(seed=0):
    venv = make_vec_env("phirl_gym/Lift-v0", n_envs=1, seed=seed, env_kwargs={"horizon": 40})
    obs_dim = venv.observation_space.shape[0]
    rng = np.random.default_rng(seed)
    # Stand-in demonstrations: random observations around the env's own start observations.
    start = venv.reset()[0]
    obs = start + rng.normal(0, 0.02, (200, obs_dim)).astype(np.float32)
    expert = ExpertData(obs, rng.uniform(-1, 1, (200, 7)), obs + 0.01, np.zeros(200))
    trainer = Trainer(obs_dim, TrainerConfig(hidden=(32, 32), disc_batch_size=64, demos_per_step=1))
    boundaries = np.arange(0, 51, 10)
    trainer.add_annotated_demos([AnnotatedDemo(obs[:51], boundaries, np.linspace(0, 100, 6))])
    return PHIRLVecReward(venv, trainer), trainer, expert


def small_sac(env):
    """A small SAC on the PHIRL replay buffer that starts learning after 50 steps."""
    return SAC(
        "MlpPolicy",
        env,
        replay_buffer_class=PHIRLReplayBuffer,
        learning_starts=50,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
    )


def weights(trainer):
    return {k: v.copy() for k, v in trainer.reward_net().state_dict().items()}


def changed(before, trainer):
    after = trainer.reward_net().state_dict()
    return [
        k
        for k in before
        if k.startswith(("reward.", "potential.")) and not np.array_equal(before[k], after[k])
    ]


def test_ppo_rounds_update_the_net_and_relabel_the_rollout():
    env, trainer, expert = lift_setup()
    seen = []
    pop = env.pop_records
    env.pop_records = lambda: seen.append(pop()) or seen[-1]
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0)
    callback = PPOPHIRLCallback(trainer, expert, normalize_reward=False)
    before = weights(trainer)
    model.learn(64, callback=callback)
    assert len(callback.history) == 2  # one round per rollout
    assert callback.history[-1]["n_shape_steps"] == 1.0
    net_keys = [k for k in before if k.startswith(("reward.", "potential."))]
    assert changed(before, trainer) == net_keys
    # The last rollout's buffer holds the updated net's rewards (the horizon-40 truncation inside it
    # also carries SB3's bootstrap term, so that step is left out).
    records = seen[-1]
    obs = np.concatenate([r.obs for r in records])
    next_obs = np.concatenate([r.next_obs for r in records])
    expected = trainer.shaped(obs, next_obs, np.zeros(len(obs)))
    stored = model.rollout_buffer.rewards.reshape(-1)
    not_done = ~np.concatenate([r.dones for r in records])
    assert not_done.sum() == 31
    np.testing.assert_allclose(stored[not_done], expected[not_done], rtol=1e-5, atol=1e-6)
    emitted = np.concatenate([r.learned_reward for r in records])
    assert not np.allclose(emitted, expected)  # what the env emitted during the rollout was stale


def test_sac_rounds_update_the_net_and_the_buffer_relabels_at_sample_time():
    env, trainer, expert = lift_setup(1)
    model = small_sac(env)
    callback = SACPHIRLCallback(trainer, expert, update_every=50, policy_window=5000)
    before = weights(trainer)
    model.learn(200, callback=callback)
    assert len(callback.history) >= 3
    assert changed(before, trainer)
    batch = model.replay_buffer.sample(16)
    expected = trainer.shaped(
        batch.observations.numpy(), batch.next_observations.numpy(), batch.dones.numpy().ravel()
    )
    np.testing.assert_allclose(batch.rewards.numpy().ravel(), expected, rtol=1e-5)
    stored = model.replay_buffer.rewards[: model.replay_buffer.pos].ravel()
    assert not np.allclose(stored[:16], expected[:16])  # what was stored is stale by now


def test_callback_needs_the_reward_wrapper():
    venv = make_vec_env("phirl_gym/PointLift-v0", n_envs=1, seed=0)
    trainer = Trainer(venv.observation_space.shape[0], TrainerConfig(hidden=(8,)))
    expert = ExpertData(np.zeros((4, 11)), np.zeros((4, 4)), np.zeros((4, 11)), np.zeros(4))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16)
    with pytest.raises(TypeError, match="PHIRLVecReward"):
        model.learn(16, callback=PPOPHIRLCallback(trainer, expert))


def test_metrics_reach_tensorboard(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    venv = make_vec_env("phirl_gym/PointLift-v0", n_envs=1, seed=0)
    obs_dim = venv.observation_space.shape[0]
    trainer = Trainer(obs_dim, TrainerConfig.airl(hidden=(16, 16), disc_batch_size=32))
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((64, obs_dim)).astype(np.float32)
    expert = ExpertData(obs, rng.uniform(-1, 1, (64, 4)), obs, np.zeros(64))
    model = PPO(
        "MlpPolicy", PHIRLVecReward(venv, trainer), n_steps=64, batch_size=64, tensorboard_log=str(tmp_path)
    )
    model.learn(128, callback=PPOPHIRLCallback(trainer, expert))
    events = EventAccumulator(str(next(tmp_path.iterdir())))
    events.Reload()
    tags = events.Tags()["scalars"]
    assert {
        "phirl/disc_loss",
        "phirl/disc_acc_expert",
        "phirl/learned_reward_mean",
        "phirl/env_reward_mean",
    } <= set(tags)


def test_the_log_pi_floor_bounds_the_discriminator_input_only():
    env, trainer, expert = lift_setup(2)
    model = SAC("MlpPolicy", env, replay_buffer_class=PHIRLReplayBuffer, policy_kwargs={"net_arch": [32]})
    raw = SACPHIRLCallback(trainer, expert, update_every=50, policy_window=100)
    raw.init_callback(model)
    unbounded = raw._expert_batch(len(expert)).arrays()[3]
    floor = float(np.median(unbounded))  # half the demo actions fall below it
    floored = SACPHIRLCallback(trainer, expert, update_every=50, policy_window=100, log_pi_floor=floor)
    floored.init_callback(model)
    bounded = floored._expert_batch(len(expert)).arrays()[3]
    assert np.sort(bounded).tolist() == pytest.approx(np.sort(np.maximum(unbounded, floor)).tolist())
    assert (unbounded < floor).sum() >= len(expert) // 2 - 1
    assert floored._diagnostics["log_pi_demo_median"] == pytest.approx(raw._diagnostics["log_pi_demo_median"])


@pytest.mark.parametrize("kind", ["g", "f_neg"])
def test_ppo_relabels_the_rollout_with_the_reward_the_policy_is_trained_on(kind):
    venv = make_vec_env("phirl_gym/PointLift-v0", n_envs=1, seed=0)
    obs_dim = venv.observation_space.shape[0]
    rng = np.random.default_rng(0)
    obs = rng.uniform(-0.3, 0.3, (64, obs_dim)).astype(np.float32)
    expert = ExpertData(obs, rng.uniform(-1, 1, (64, 4)), obs, np.zeros(64))
    trainer = Trainer(obs_dim, TrainerConfig.airl(hidden=(16,), disc_batch_size=32))
    env = PHIRLVecReward(venv, trainer, reward=kind)
    seen = []
    pop = env.pop_records
    env.pop_records = lambda: seen.append(pop()) or seen[-1]
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0)
    model.learn(32, callback=PPOPHIRLCallback(trainer, expert, normalize_reward=False))
    records = seen[-1]
    o, o2 = np.concatenate([r.obs for r in records]), np.concatenate([r.next_obs for r in records])
    done = np.concatenate([r.terminated for r in records]).astype(np.float32)
    expected = learned_reward(trainer, kind, o, o2, done)
    np.testing.assert_allclose(model.rollout_buffer.rewards.reshape(-1), expected, rtol=1e-5, atol=1e-6)


def test_sac_trains_on_the_averaged_reward_when_its_rate_is_below_one():
    env, trainer, expert = lift_setup(3)
    initial = trainer.reward_net()
    model = small_sac(env)
    callback = SACPHIRLCallback(trainer, expert, update_every=50, policy_window=5000, reward_rate=0.5)
    model.learn(150, callback=callback)
    rounds = len(callback.history)
    assert rounds >= 2
    averaged = callback.policy_reward
    assert model.replay_buffer.reward_source is averaged
    batch = model.replay_buffer.sample(16)
    obs, next_obs = batch.observations.numpy(), batch.next_observations.numpy()
    done = batch.dones.numpy().ravel()
    np.testing.assert_allclose(batch.rewards.numpy().ravel(), averaged.shaped(obs, next_obs, done), rtol=1e-5)
    # Half-way after each round: neither the initial net nor the trainer's current one.
    for other in (initial, trainer.reward_net()):
        assert not np.allclose(averaged.shaped(obs, next_obs, done), other.shaped(obs, next_obs, done))
    restored = SACPHIRLCallback(trainer, expert, update_every=50, policy_window=5000, reward_rate=0.5)
    restored.load_state(pickle.loads(pickle.dumps(callback.state())))
    np.testing.assert_array_equal(restored.policy_reward.reward(obs), averaged.reward(obs))


def test_a_rate_of_one_trains_the_policy_on_the_trainers_own_reward():
    _, trainer, expert = lift_setup(4)
    assert SACPHIRLCallback(trainer, expert, update_every=50, policy_window=100).policy_reward is trainer
    with pytest.raises(ValueError, match="reward_rate"):
        SACPHIRLCallback(trainer, expert, update_every=50, policy_window=100, reward_rate=0.0)


def test_a_buffer_sampling_another_reward_than_the_env_pays_is_refused_by_name():
    env, trainer, expert = lift_setup()
    env = PHIRLVecReward(env.venv, trainer, reward="g")
    callback = SACPHIRLCallback(trainer, expert, update_every=50, policy_window=100)
    with pytest.raises(ValueError, match=r"replay_buffer_kwargs=.*'reward_kind': 'g'"):
        small_sac(env).learn(10, callback=callback)
    model = SAC(
        "MlpPolicy",
        env,
        replay_buffer_class=PHIRLReplayBuffer,
        replay_buffer_kwargs={"reward_kind": "g"},
        learning_starts=5,
        policy_kwargs={"net_arch": [8]},
    )
    model.learn(10, callback=SACPHIRLCallback(trainer, expert, update_every=50, policy_window=100))
    assert model.replay_buffer.reward_source is not None
