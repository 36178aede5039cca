import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

import phirl_gym  # noqa: F401
from phirl_gym import RewardNet, ShapeError, Trainer, TrainerConfig
from phirl_gym.wrappers import PHIRLReward, PHIRLVecReward


def pointlift_net(**kwargs):
    env = gym.make("phirl_gym/PointLift-v0")
    keys = env.unwrapped.obs_keys
    return env, RewardNet(env.observation_space.shape[0], hidden=(16, 16), obs_keys=keys, **kwargs)


@pytest.mark.parametrize("kind", ["f", "g"])
def test_gym_wrapper_emits_the_learned_reward_and_keeps_the_env_reward(kind):
    env, net = pointlift_net(seed=3)
    wrapped = PHIRLReward(env, net, reward=kind)
    obs, _ = wrapped.reset(seed=0)
    raw = gym.make("phirl_gym/PointLift-v0")
    raw.reset(seed=0)
    for _ in range(5):
        action = wrapped.action_space.sample()
        next_obs, reward, terminated, _, info = wrapped.step(action)
        _, env_reward, _, _, _ = raw.step(action)
        expected = (
            net.shaped(obs[None], next_obs[None], [terminated])[0]
            if kind == "f"
            else net.reward(obs[None])[0]
        )
        assert reward == pytest.approx(float(expected), rel=1e-6)
        assert info["env_reward"] == pytest.approx(env_reward)
        obs = next_obs


def test_gym_wrapper_refuses_a_mismatched_model():
    env, _ = pointlift_net()
    with pytest.raises(ShapeError, match="obs_dim"):
        PHIRLReward(env, RewardNet(env.observation_space.shape[0] + 1, hidden=(8,)))
    wrong_keys = ["a"] * 3
    with pytest.raises(ShapeError, match="obs_keys"):
        PHIRLReward(env, RewardNet(env.observation_space.shape[0], hidden=(8,), obs_keys=wrong_keys))


def test_vec_wrapper_scores_all_envs_at_once_with_terminal_observations():
    venv = make_vec_env("phirl_gym/PointLift-v0", n_envs=3, seed=0, env_kwargs={"horizon": 4})
    obs_dim = venv.observation_space.shape[0]
    trainer = Trainer(obs_dim, TrainerConfig(hidden=(16, 16)), obs_keys=venv.get_attr("obs_keys", [0])[0])
    wrapped = PHIRLVecReward(venv, trainer)
    obs = wrapped.reset()
    saw_done = False
    for _ in range(6):
        actions = np.stack([wrapped.action_space.sample() for _ in range(3)])
        new_obs, rewards, dones, infos = wrapped.step(actions)
        next_obs = new_obs.copy()
        for i in np.flatnonzero(dones):
            saw_done = True
            next_obs[i] = infos[i]["terminal_observation"]
            assert not np.allclose(next_obs[i], new_obs[i])  # the reset obs is not the next state
        np.testing.assert_allclose(rewards, trainer.shaped(obs, next_obs, np.zeros(3)), rtol=1e-6)
        assert all("env_reward" in info for info in infos)
        record = wrapped.records[-1]
        np.testing.assert_array_equal(record.obs, obs)
        np.testing.assert_array_equal(record.next_obs, next_obs)
        assert not record.terminated.any()  # time limits are truncations
        obs = new_obs
    assert saw_done
    assert len(wrapped.pop_records()) == 6 and wrapped.records == []
