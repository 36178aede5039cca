"""The replay buffer owns its demonstration rows; the env and reward wrapper expose their resume state."""

import numpy as np
import pytest
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.env_util import make_vec_env

import phirl_gym  # noqa: F401
from phirl_gym import Trainer, TrainerConfig
from phirl_gym.callbacks import PHIRLCallback, PPOPHIRLCallback, SACPHIRLCallback
from phirl_gym.expert import ExpertData
from phirl_gym.replay import PHIRLReplayBuffer
from phirl_gym.wrappers import PHIRLVecReward

ENV = "phirl_gym/PointLift-v0"


def setup(n_envs=1, n_expert=30):
    venv = make_vec_env(ENV, n_envs=n_envs, seed=0, env_kwargs={"horizon": 10})
    dim = venv.observation_space.shape[0]
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((n_expert, dim)).astype(np.float32)
    expert = ExpertData(obs, rng.uniform(-1, 1, (n_expert, 4)), obs + 1, np.zeros(n_expert))
    trainer = Trainer(dim, TrainerConfig.airl(hidden=(8,), disc_batch_size=16))
    return PHIRLVecReward(venv, trainer), trainer, expert


def test_demonstration_rows_are_never_drawn_as_policy_samples():
    env, trainer, expert = setup(n_envs=2)
    model = SAC("MlpPolicy", env, replay_buffer_class=PHIRLReplayBuffer, learning_starts=10, seed=0)
    buffer = model.replay_buffer
    assert buffer.add_expert(expert) == 15 and buffer.expert_rows == 15  # 30 transitions over 2 envs
    np.testing.assert_array_equal(buffer.observations[:15].reshape(30, -1), expert.obs)
    assert buffer.n_policy_rows() == 0
    model.learn(40, callback=SACPHIRLCallback(trainer, expert, update_every=10, policy_window=1000))
    obs, next_obs, actions, terminated = buffer.recent_policy_transitions(1000)
    assert len(obs) == 2 * buffer.n_policy_rows() == 40  # 20 steps of 2 envs, no demonstration among them
    assert not np.isin(obs[:, 0], expert.obs[:, 0]).any()
    assert terminated.shape == (40,) and actions.shape == (40, 4) and next_obs.shape == obs.shape
    with pytest.raises(ValueError, match="empty"):
        buffer.add_expert(expert)


def test_each_algorithm_gets_its_own_callback():
    env, trainer, expert = setup()
    sac = SAC("MlpPolicy", env, replay_buffer_class=PHIRLReplayBuffer)
    ppo = PPO("MlpPolicy", env, n_steps=16, batch_size=16)
    made = PHIRLCallback.for_model(sac, trainer, expert, update_every=5, policy_window=50)
    assert isinstance(made, SACPHIRLCallback)
    assert isinstance(PHIRLCallback.for_model(ppo, trainer, expert), PPOPHIRLCallback)
    with pytest.raises(TypeError, match="drives PPO"):
        ppo_on_sac = PPOPHIRLCallback(trainer, expert)
        sac.learn(1, callback=ppo_on_sac)
    plain = SAC("MlpPolicy", env)
    with pytest.raises(TypeError, match="PHIRLReplayBuffer"):
        plain.learn(1, callback=SACPHIRLCallback(trainer, expert, update_every=5, policy_window=50))


def test_the_reward_wrapper_restores_its_envs_mid_episode():
    env, _, _ = setup(n_envs=2)
    env.reset()
    actions = np.full((2, 4), 0.5, np.float32)
    env.step(actions)
    saved = env.resume_state()
    after = [env.step(actions)[0] for _ in range(3)]
    other, _, _ = setup(n_envs=2)
    other.reset()
    other.load_resume_state(saved)
    again = [other.step(actions)[0] for _ in range(3)]
    np.testing.assert_array_equal(np.stack(after), np.stack(again))
    assert [s["t"] for s in saved["envs"]] == [1, 1]


def test_kept_terminal_potential_treats_no_transition_as_terminal():
    env, trainer, _ = setup()
    model = SAC("MlpPolicy", env, replay_buffer_class=PHIRLReplayBuffer, seed=0)
    buffer = model.replay_buffer
    obs = np.ones((1, env.observation_space.shape[0]), np.float32)
    for done in (0.0, 1.0):
        buffer.add(obs, obs * 2, np.zeros((1, 4), np.float32), np.zeros(1), np.array([done]), [{}])
    buffer.reward_source = trainer
    np.testing.assert_array_equal(buffer.recent_policy_transitions(10)[3], [0.0, 1.0])
    zeroed = buffer._get_samples(np.array([1])).rewards.numpy().ravel()
    np.testing.assert_allclose(zeroed, trainer.shaped(obs, obs * 2, np.ones(1)), rtol=1e-6)
    buffer.keep_terminal_potential = True
    np.testing.assert_array_equal(buffer.recent_policy_transitions(10)[3], [0.0, 0.0])
    kept = buffer._get_samples(np.array([1])).rewards.numpy().ravel()
    np.testing.assert_allclose(kept, trainer.shaped(obs, obs * 2, np.zeros(1)), rtol=1e-6)
    assert not np.allclose(kept, zeroed)  # the potential of the terminal state is in the kept reward


@pytest.mark.parametrize("fraction", [0.0, 0.5])
def test_a_demo_fraction_draws_that_share_of_every_batch_from_the_demonstrations(fraction):
    env, _, expert = setup(n_expert=300)
    model = SAC("MlpPolicy", env, replay_buffer_class=PHIRLReplayBuffer, learning_starts=10, seed=0)
    buffer = model.replay_buffer
    buffer.add_expert(expert)
    buffer.demo_fraction = fraction
    model.learn(100)  # 100 policy rows against 300 demo rows
    demos = np.isin(buffer.sample(1000).observations[:, 0].numpy(), expert.obs[:, 0]).mean()
    assert demos == pytest.approx(0.5 if fraction else 0.75, abs=0.05)
