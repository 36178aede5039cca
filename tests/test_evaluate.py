import json

import numpy as np
import pytest
from scipy import stats

from phirl_gym.cli import main
from phirl_gym.evaluate import compare, evaluate_policy, two_proportion_test


def fake_eval(rewards, successes):
    return {
        "episodes": len(rewards),
        "success_count": int(sum(successes)),
        "success_rate": float(np.mean(successes)),
        "env_reward_mean": float(np.mean(rewards)),
        "env_reward_std": float(np.std(rewards, ddof=1)),
        "episode_env_rewards": list(rewards),
        "episode_successes": list(successes),
    }


def test_compare_uses_welch_and_a_two_proportion_test():
    rng = np.random.default_rng(0)
    a = fake_eval(rng.normal(10, 1, 50), [True] * 32 + [False] * 18)
    b = fake_eval(rng.normal(8, 3, 50), [True] * 5 + [False] * 45)
    result = compare(a, b)
    welch = stats.ttest_ind(a["episode_env_rewards"], b["episode_env_rewards"], equal_var=False)
    assert result["welch_t"] == pytest.approx(welch.statistic)
    assert result["welch_p"] == pytest.approx(welch.pvalue)
    # 32/50 against 5/50: pooled p = 0.37, z = 0.54 / sqrt(0.37 * 0.63 * 0.04)
    assert result["success_z"] == pytest.approx(0.54 / np.sqrt(0.37 * 0.63 * 0.04))
    assert result["success_p"] < 1e-6
    assert two_proportion_test(0, 50, 0, 50) == (0.0, 1.0)


def test_evaluate_policy_counts_success_at_any_step():
    import gymnasium as gym

    import phirl_gym  # noqa: F401

    class Lifter:
        """Goes straight for the block, closes, lifts (a scripted PointLift policy)."""

        def __init__(self, env):
            self.env = env

        def predict(self, obs, deterministic=True):
            s = self.env.unwrapped.task_state()
            if s.grasped:
                return np.array([0, 0, 1, 1], np.float32), None
            d = s.object_pos - s.eef_pos
            grip = 1.0 if np.linalg.norm(d) < 0.05 else -1.0
            return np.r_[np.clip(d / 0.1, -1, 1), grip].astype(np.float32), None

    env = gym.make("phirl_gym/PointLift-v0")
    result = evaluate_policy(Lifter(env), env, episodes=5, seed=0, horizon=30)
    assert result["success_count"] == 5 and result["episode_lengths"] == [30] * 5
    assert len(result["episode_env_rewards"]) == 5


def test_evaluate_policy_on_several_envs_plays_each_envs_episodes_in_lockstep():
    import gymnasium as gym

    import phirl_gym  # noqa: F401

    weights = np.random.default_rng(0).normal(size=(11, 4))
    calls = []

    class Linear:
        def predict(self, obs, deterministic=True):
            calls.append(obs.shape)
            return np.tanh(obs @ weights).astype(np.float32), None

    horizons = (10, 20, 30)
    envs = [gym.make("phirl_gym/PointLift-v0", horizon=h) for h in horizons]
    result = evaluate_policy(Linear(), envs, episodes=5, seed=3)
    # env i plays episodes i and i + 3, first reset seeded with 3 + i; one predict per lockstep step
    assert result["episode_lengths"] == [10, 20, 30, 10, 20]
    assert [calls.count((n, 11)) for n in (3, 2, 1)] == [10, 10 + 10, 10 + 10]
    for i, h in enumerate(horizons):
        env = gym.make("phirl_gym/PointLift-v0", horizon=h)
        alone = evaluate_policy(Linear(), env, episodes=2, seed=3 + i)
        mine = result["episode_env_rewards"][i::3]
        np.testing.assert_allclose(mine, alone["episode_env_rewards"][: len(mine)], rtol=1e-6)


def test_cli_compare_prints_both_runs_and_refuses_unevaluated_runs(tmp_path, capsys):
    for name, successes in (("a", [True] * 30 + [False] * 20), ("b", [True] * 10 + [False] * 40)):
        run = tmp_path / name
        run.mkdir()
        (run / "eval.json").write_text(json.dumps(fake_eval(np.linspace(0, 10, 50) * len(name), successes)))
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "Welch" in out and "two-proportion" in out and "60%" in out and "20%" in out
    (tmp_path / "c").mkdir()
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "c")]) == 2
    assert "no eval.json" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"env": "pointlift", "method": "phirl"}, "algo must be one of \\['sac', 'ppo'\\], missing"),
        ({"algo": "dqn", "env": "pointlift", "method": "phirl"}, "algo must be one of .*got 'dqn'"),
        ({"algo": "sac", "env": "mujoco", "method": "phirl"}, "env must be one of"),
        ({"algo": "sac", "env": "pointlift"}, "method must be one of"),
    ],
)
def test_a_run_whose_config_lacks_a_field_is_refused_naming_the_file(tmp_path, config, message):
    from phirl_gym.errors import ConfigError
    from phirl_gym.evaluate import evaluate_run

    (tmp_path / "config.json").write_text(json.dumps(config))
    with pytest.raises(ConfigError, match=f"config.json: {message}"):
        evaluate_run(tmp_path)


# the fine-tuning candidates: the clone proposing actions (the final policy acts with the clone and the
# critic too), an ensemble's subset in the target, LayerNorm critics
CANDIDATES = {
    "bc_steps": 50,
    "algo_kwargs": {
        "critic_subset": 2,
        "policy_kwargs": {"net_arch": [32], "n_critics": 3, "critic_layer_norm": True, "clone_choice": True},
    },
}


@pytest.mark.parametrize("fields", [{}, CANDIDATES], ids=["sac", "candidates"])
def test_a_run_with_only_its_actor_left_evaluates_as_with_its_policy(tiny_data, tmp_path, fields):
    from phirl_gym.errors import ConfigError
    from phirl_gym.evaluate import evaluate_run
    from phirl_gym.settings import RunConfig
    from phirl_gym.train import train

    data, ann = tiny_data
    config = RunConfig.of(
        env="pointlift", dataset=str(data), annotations=str(ann), timesteps=400, eval_every=0, **fields
    )
    run = train(config, tmp_path / "run", progress=False)
    full = evaluate_run(run, episodes=4)
    (run / "policy.zip").unlink()
    assert evaluate_run(run, episodes=4)["episode_env_rewards"] == full["episode_env_rewards"]
    (run / "actor.safetensors").write_bytes(b"not a tensor file")
    with pytest.raises(ConfigError, match=r"actor\.safetensors"):
        evaluate_run(run, episodes=1)


def test_a_run_keeps_the_clone_it_started_from_and_evaluates_it_as_its_final_policy(
    tiny_data, tmp_path, capsys
):
    from safetensors.numpy import load_file

    from phirl_gym.cli import main
    from phirl_gym.errors import ConfigError
    from phirl_gym.evaluate import evaluate_run
    from phirl_gym.settings import RunConfig
    from phirl_gym.train import train

    data, ann = tiny_data
    base = {
        "env": "pointlift",
        "dataset": str(data),
        "annotations": str(ann),
        "timesteps": 400,
        "eval_every": 0,
    }
    # no gradient step before step 1000: the final actor is the clone itself
    frozen = train(
        RunConfig.of(**base, bc_steps=50, algo_kwargs={"learning_starts": 1000}),
        tmp_path / "f",
        progress=False,
    )
    clone, final = load_file(frozen / "clone.safetensors"), load_file(frozen / "actor.safetensors")
    assert clone.keys() == final.keys() and all((clone[k] == final[k]).all() for k in clone)
    played = evaluate_run(frozen, episodes=3, seed=5, clone=True)
    assert played["policy"] == "clone" and (frozen / "eval_clone.json").exists()
    assert played["episode_env_rewards"] == evaluate_run(frozen, episodes=3, seed=5)["episode_env_rewards"]
    assert main(["evaluate", str(frozen), "--clone", "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert "(its clone)" in out and "wrote eval_clone.json" in out
    # SAC's updates move the actor away from the clone kept at step 0
    trained = train(
        RunConfig.of(**base, bc_steps=50, algo_kwargs={"learning_starts": 100}),
        tmp_path / "t",
        progress=False,
    )
    clone, final = load_file(trained / "clone.safetensors"), load_file(trained / "actor.safetensors")
    assert any((clone[k] != final[k]).any() for k in clone)
    bare = train(RunConfig.of(**base), tmp_path / "bare", progress=False)
    with pytest.raises(ConfigError, match=r"bare: no clone\.safetensors"):
        evaluate_run(bare, episodes=1, clone=True)
