import json

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

import phirl_gym  # noqa: F401
from phirl_gym import ConfigError, ModelFileError, RewardNet, ShapeError, Trainer, TrainerConfig
from phirl_gym.wrappers import PHIRLReward, PHIRLVecReward, RecordingVecEnv, learned_reward


def pointlift_net(**kwargs):
    env = gym.make("phirl_gym/PointLift-v0")
    keys = env.unwrapped.obs_keys
    return env, RewardNet(env.observation_space.shape[0], hidden=(16, 16), obs_keys=keys, **kwargs)


def clipped_h(net, states):
    """``h`` at ``states`` clipped to the net's demonstrations' range, computed here."""
    low, high = (-np.inf, np.inf) if net.demo_range is None else net.demo_range
    return net.potential(np.clip(states, low, high))


def expected_reward(net, kind, obs, next_obs, terminated):
    f = net.shaped(obs, next_obs, terminated)
    g = net.reward(obs)
    log_sigmoid = -np.log1p(np.exp(-g.astype(np.float64)))
    f_neg = f - g + log_sigmoid
    h, h_next = clipped_h(net, obs), clipped_h(net, next_obs)
    potential_part = net.gamma * (1 - terminated) * h_next - h
    f_neg_level = log_sigmoid + potential_part + net.level_weight * h_next
    if kind == "f_neg_top":
        return log_sigmoid + potential_part + net.level_weight * np.maximum(h_next - net.level_threshold, 0)
    return {"f": f, "g": g, "f_neg": f_neg, "f_neg_level": f_neg_level}[kind]


def narrow_range(net, env):
    """``net`` with a demonstrations' range narrower than the states ``env`` visits."""
    states = np.stack([env.reset(seed=s)[0] for s in range(3)])
    return net.with_demo_range(states)


@pytest.mark.parametrize("kind", ["f", "g", "f_neg", "f_neg_level", "f_neg_top"])
def test_gym_wrapper_emits_the_learned_reward_and_keeps_the_env_reward(kind):
    env, net = pointlift_net(seed=3, level_weight=0.37)
    net = narrow_range(net, env)
    starts = np.stack([env.reset(seed=s)[0] for s in range(4)])
    net = net.with_level_anchors(starts, starts[:1] + 0.05, 0.5)
    wrapped = PHIRLReward(env, net, reward=kind)
    obs, _ = wrapped.reset(seed=0)
    raw = gym.make("phirl_gym/PointLift-v0")
    raw.reset(seed=0)
    for _ in range(5):
        action = wrapped.action_space.sample()
        next_obs, reward, terminated, _, info = wrapped.step(action)
        _, env_reward, _, _, _ = raw.step(action)
        done = np.array([terminated], np.float32)
        expected = expected_reward(net, kind, obs[None], next_obs[None], done)[0]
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


def test_the_recording_wrapper_pays_the_env_reward_and_the_learned_one_refuses_it():
    venv = make_vec_env("phirl_gym/PointLift-v0", n_envs=2, seed=0, env_kwargs={"horizon": 4})
    plain = RecordingVecEnv(venv)
    plain.reset()
    _, rewards, _, infos = plain.step(np.stack([plain.action_space.sample() for _ in range(2)]))
    np.testing.assert_array_equal(rewards, np.float32([info["env_reward"] for info in infos]))
    record = plain.pop_records()[0]
    np.testing.assert_array_equal(record.learned_reward, record.env_reward)
    assert plain.reward_kind is None
    trainer = Trainer(venv.observation_space.shape[0], TrainerConfig(hidden=(8,)))
    with pytest.raises(ValueError, match="RecordingVecEnv pays the env's own reward"):
        PHIRLVecReward(venv, trainer, reward="env")


# ------------------------------------------------------------------ specs, model paths, registered ids


def saved_net(tmp_path, env_id="phirl_gym/PointLift-v0", seed=5):
    env = gym.make(env_id)
    net = RewardNet(env.observation_space.shape[0], hidden=[8], seed=seed, obs_keys=env.unwrapped.obs_keys)
    path = tmp_path / "reward.safetensors"
    net.save(path)
    return env, net, path


def check_rewards(env, net, kind="f", steps=25, seed=0):
    """Step ``env`` and compare every reward with the net's on the same transition."""
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    for _ in range(steps):
        next_obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        expected = expected_reward(net, kind, obs[None], next_obs[None], np.array([terminated], np.float32))
        assert reward == pytest.approx(float(expected[0]), rel=1e-6, abs=1e-7)
        assert "env_reward" in info
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()


def phirl_wrappers(env):
    found = []
    while isinstance(env, gym.Wrapper):
        if isinstance(env, PHIRLReward):
            found.append(env)
        env = env.env
    return found


def test_a_model_path_is_recorded_and_the_spec_rebuilds_the_wrapped_env(tmp_path):
    env, net, path = saved_net(tmp_path)
    wrapped = PHIRLReward(gym.make("phirl_gym/PointLift-v0", horizon=20), path, reward="f")
    check_rewards(wrapped, net)
    spec = wrapped.spec
    assert spec.additional_wrappers[-1].kwargs == {"reward_model": str(path), "reward": "f"}
    for again in (gym.make(spec), gym.make(gym.envs.registration.EnvSpec.from_json(spec.to_json()))):
        assert len(phirl_wrappers(again)) == 1 and again.unwrapped.horizon == 20
        check_rewards(again, net)
    check_rewards(PHIRLReward(env, tmp_path), net)  # a run directory: its reward.safetensors


def test_a_models_run_sets_the_default_reward_kind(tmp_path):
    """A run's reward.safetensors is served as the run trained on it (its config.json's ``reward``)."""
    env, net, path = saved_net(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({"reward": "f_neg"}))
    for model in (tmp_path, path, str(path)):
        wrapped = PHIRLReward(env, model)
        assert (
            wrapped.reward_kind == "f_neg"
            and wrapped.spec.additional_wrappers[-1].kwargs["reward"] == "f_neg"
        )
        check_rewards(wrapped, net, "f_neg")
    assert PHIRLReward(env, path, reward="g").reward_kind == "g"
    made = gym.make("phirl_gym/PointLift-v0", reward_model=str(tmp_path))
    assert phirl_wrappers(made)[0].reward_kind == "f_neg"
    check_rewards(gym.make(made.spec), net, "f_neg")
    assert PHIRLReward(env, net).reward_kind == "f"  # no run: AIRL's f


@pytest.mark.parametrize("text", ['{"reward": "best"}', "{not json", "[1, 2]"])
def test_a_bad_run_config_beside_a_model_is_a_one_line_error(tmp_path, text):
    env, _, path = saved_net(tmp_path)
    (tmp_path / "config.json").write_text(text)
    with pytest.raises(ConfigError, match=r"config\.json") as err:
        PHIRLReward(env, path)
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="reward must be one of"):
        PHIRLReward(env, path, reward="best")


def test_wrappers_named_by_import_path_and_kwargs_work(tmp_path):
    """gymnasium's `additional_wrappers` (and rl-zoo's `env_wrapper`) name the class and its kwargs."""
    _, net, path = saved_net(tmp_path)
    wrapper = gym.envs.registration.WrapperSpec(
        "PHIRLReward", "phirl_gym.wrappers:PHIRLReward", {"reward_model": str(path), "reward": "g"}
    )
    spec = gym.spec("phirl_gym/PointLift-v0")
    env = gym.make(gym.envs.registration.EnvSpec(spec.id, spec.entry_point, additional_wrappers=(wrapper,)))
    check_rewards(env, net, kind="g")


def test_a_reward_net_object_is_recorded_by_value(tmp_path):
    env, net, _ = saved_net(tmp_path)
    for wrapped in (PHIRLReward(env, net), gym.make("phirl_gym/PointLift-v0", reward_model=net)):
        again = gym.make(wrapped.spec)
        assert len(phirl_wrappers(again)) == 1
        check_rewards(again, net)


@pytest.mark.parametrize("kind", ["f", "g"])
def test_registered_ids_take_a_reward_model(tmp_path, kind):
    _, net, path = saved_net(tmp_path)
    env = gym.make("phirl_gym/PointLift-v0", reward_model=str(path), reward=kind, horizon=15)
    assert len(phirl_wrappers(env)) == 1 and env.unwrapped.horizon == 15
    check_rewards(env, net, kind)
    assert env.spec.kwargs["reward_model"] == str(path)
    again = gym.make(gym.envs.registration.EnvSpec.from_json(env.spec.to_json()))
    assert len(phirl_wrappers(again)) == 1
    check_rewards(again, net, kind)
    plain = gym.make("phirl_gym/PointLift-v0")
    assert phirl_wrappers(plain) == [] and plain.spec.additional_wrappers == ()


def test_registered_lift_takes_a_reward_model(tmp_path):
    _, net, path = saved_net(tmp_path, "phirl_gym/Lift-v0")
    env = gym.make("phirl_gym/Lift-v0", reward_model=path, horizon=5)
    assert len(phirl_wrappers(env)) == 1
    check_rewards(env, net, steps=3)


def test_a_bad_model_path_is_a_one_line_model_file_error(tmp_path):
    env = gym.make("phirl_gym/PointLift-v0")
    missing = tmp_path / "nope.safetensors"
    junk = tmp_path / "junk.safetensors"
    junk.write_text("not a model\n")
    for bad in (missing, junk):
        with pytest.raises(ModelFileError, match=bad.name) as err:
            PHIRLReward(env, bad)
        assert "\n" not in str(err.value)
        with pytest.raises(ModelFileError, match=bad.name):
            gym.make("phirl_gym/PointLift-v0", reward_model=str(bad))
    with pytest.raises(TypeError, match="reward_model"):
        PHIRLReward(env, 42)
    with pytest.raises(ConfigError, match="reward_model"):
        gym.make("phirl_gym/PointLift-v0", reward="g")


def test_env_ids_have_one_definition():
    from phirl_gym.data import operators
    from phirl_gym.envs import ENV_IDS, pointlift

    assert operators.ENV_IDS is ENV_IDS and ENV_IDS["pointlift"] == pointlift._ENV_NAME
    assert all(env_id in gym.registry for env_id in ENV_IDS.values())


def test_the_never_positive_reward_keeps_the_order_of_g_and_the_potential_part_of_f():
    env, net = pointlift_net(seed=5)
    rng = np.random.default_rng(0)
    env.observation_space.seed(0)
    obs = np.stack([env.observation_space.sample() for _ in range(64)]).astype(np.float32)
    next_obs = obs[rng.permutation(64)]
    done = np.zeros(64, np.float32)
    g = net.reward(obs)
    state_part = learned_reward(net, "f_neg", obs, next_obs, done) - (net.shaped(obs, next_obs, done) - g)
    assert (state_part < 0).all()
    # monotone in g: ordered by g, it never falls (near-equal g may round to equal values in float32)
    assert (np.diff(state_part[np.argsort(g)]) >= -1e-5).all()
    assert np.corrcoef(state_part, g)[0, 1] > 0.9
