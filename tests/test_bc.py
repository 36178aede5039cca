"""Behaviour cloning into SAC's actor: before training (the BC baseline, BC-init) and beside SAC's loss."""

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

import phirl_gym  # noqa: F401
from phirl_gym.bc import BCTerm, clone
from phirl_gym.expert import ExpertData
from phirl_gym.sac import DemoSAC

ENV = "phirl_gym/PointLift-v0"


def demos(n=200, seed=0):
    """A linear expert: its actions are a fixed function of the state the actor can fit."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (n, 11)).astype(np.float32)
    actions = np.tanh(obs[:, :4] - obs[:, 4:8])
    return ExpertData(obs, actions, obs, np.zeros(n))


def bc_error(model, expert):
    with torch.no_grad():
        predicted, _ = model.predict(expert.obs, deterministic=True)
    return float(np.mean((predicted - expert.actions) ** 2))


def test_cloning_fits_the_actor_s_deterministic_action_to_the_demos():
    model, expert = SAC("MlpPolicy", ENV, seed=0), demos()
    before = bc_error(model, expert)
    losses = clone(model, expert, steps=1500, seed=0)
    assert bc_error(model, expert) < 0.1 * before and losses[-1] < losses[0]


def test_the_bc_term_pulls_sac_s_actor_toward_the_demos():
    errors = []
    for weight in (0.0, 10.0):
        model, expert = DemoSAC("MlpPolicy", ENV, seed=0, learning_starts=0), demos()
        model.learn(300)
        term = BCTerm(model, expert, weight, seed=0)
        model.use_bc_term(term)
        model.train(gradient_steps=300, batch_size=64)
        errors.append(bc_error(model, expert))
        assert np.isfinite(term.last_loss)
    assert errors[1] < 0.5 * errors[0]


def test_the_q_filter_follows_only_the_demo_actions_the_critic_values_above_the_actor_s():
    errors, kept = {}, {}
    for preferred in ("small", "large"):  # a critic that values actions near 0, or far from it
        model, expert = DemoSAC("MlpPolicy", ENV, seed=0), demos()
        sign = -1.0 if preferred == "small" else 1.0
        model.critic.forward = lambda obs, actions, s=sign: (s * (actions**2).sum(1, keepdim=True),) * 2
        before = bc_error(model, expert)
        term = BCTerm(model, expert, 1.0, q_filter=True, seed=0)
        model.use_bc_term(term)
        for step in range(200):
            model.actor.optimizer.zero_grad()
            model.actor.optimizer.step()
            if step == 0:
                kept[preferred] = term.last_kept
        errors[preferred] = bc_error(model, expert) / before
    # the untrained actor acts near 0: a critic preferring that keeps no demo, one preferring the demos'
    # larger actions keeps most at first, and only that one pulls the actor toward them
    assert kept["small"] == 0.0 and errors["small"] == 1.0
    assert kept["large"] > 0.8 and errors["large"] < 0.5


def _bc_gradients(weight, q_scale, q_value):
    """The actor's gradients after one BC term step under a critic that values every action ``q_value``."""
    model, expert = DemoSAC("MlpPolicy", ENV, seed=0), demos()
    model.critic.forward = lambda obs, actions: (torch.full((len(obs), 1), q_value),) * 2
    term = BCTerm(model, expert, weight, seed=0, q_scale=q_scale)
    model.actor.optimizer.zero_grad()
    term.add_gradient()
    return [p.grad.clone() for p in model.actor.parameters() if p.grad is not None], term


def test_the_q_scaled_bc_weight_is_the_weight_times_the_critic_s_mean_absolute_value():
    scaled, term = _bc_gradients(0.4, q_scale=True, q_value=-25.0)
    assert term.last_weight == pytest.approx(10.0)
    plain, _ = _bc_gradients(10.0, q_scale=False, q_value=-25.0)  # the same demo batch, weight 10
    for a, b in zip(scaled, plain, strict=True):
        torch.testing.assert_close(a, b)
    unscaled, term = _bc_gradients(0.4, q_scale=False, q_value=-25.0)
    assert term.last_weight == 0.4 and not torch.allclose(unscaled[0], plain[0])


def test_demo_sac_with_nothing_added_trains_exactly_as_sb3_s_sac():
    models = []
    for cls in (SAC, DemoSAC):  # each built and trained in turn: both seed torch's global RNG when built
        models.append(cls("MlpPolicy", ENV, seed=0, learning_starts=50))
        models[-1].learn(200)
    for a, b in zip(*(m.policy.parameters() for m in models), strict=True):
        assert torch.equal(a, b)


def test_a_held_actor_stays_the_clone_while_the_critic_learns():
    model = DemoSAC("MlpPolicy", ENV, seed=0, learning_starts=0)
    model.learn(300)
    actor = [p.detach().clone() for p in model.actor.parameters()]
    critic = [p.detach().clone() for p in model.critic.parameters()]
    state = model.actor.optimizer.state_dict()["state"]
    model.actor_hold = model._n_updates + 100  # learn() has already made updates

    def moved(before, module):
        return any(not torch.equal(a, b) for a, b in zip(before, module.parameters(), strict=True))

    model.train(gradient_steps=60, batch_size=64)
    model.train(gradient_steps=60, batch_size=64)  # starts 60 updates in, under the hold's 100
    assert not moved(actor, model.actor) and moved(critic, model.critic)
    held = model.actor.optimizer.state_dict()["state"]  # Adam's moments and step count did not move
    assert all(torch.equal(held[k]["exp_avg"], state[k]["exp_avg"]) for k in state)
    assert all(torch.equal(held[k]["step"], state[k]["step"]) for k in state)
    model.train(gradient_steps=5, batch_size=64)
    assert moved(actor, model.actor)


def test_the_bc_baseline_is_a_run_that_evaluates_like_any_other(tiny_data, tmp_path):
    from phirl_gym.evaluate import evaluate_run
    from phirl_gym.settings import BC_STEPS, RunConfig
    from phirl_gym.train import train

    data, _ = tiny_data
    config = RunConfig.of(env="pointlift", dataset=str(data), method="bc", eval_episodes=4)
    assert config.resolved().demos.bc_steps == BC_STEPS and config.resolved().online.every == 0
    run = train(RunConfig.of(**{**config.flat(), "bc_steps": 300}), tmp_path / "bc", progress=False)
    assert (run / "policy.zip").exists() and not (run / "reward.safetensors").exists()
    assert (run / "eval_curve.csv").read_text().splitlines()[1].startswith("0,")
    evaluation = evaluate_run(run, episodes=3)
    assert evaluation["method"] == "bc" and len(evaluation["episode_successes_at_end"]) == 3


def test_the_dense_baseline_trains_sac_on_the_env_reward_with_the_demos_recorded_rewards(tiny_data, tmp_path):
    from phirl_gym.expert import load_demonstrations
    from phirl_gym.settings import RunConfig
    from phirl_gym.train import _build, resolve
    from phirl_gym.training_stats import TrainingStatsCallback
    from phirl_gym.wrappers import RecordingVecEnv

    data, _ = tiny_data
    config = resolve(RunConfig.of(env="pointlift", dataset=str(data), method="dense", timesteps=300))
    assert config.reward.kind == "env" and config.online.every == 0
    config.validate()
    run = _build(config, tmp_path, None)
    # a plain SAC run: no trainer, an env that records its steps and pays the env's reward, no rounds
    assert run.trainer is None and type(run.env) is RecordingVecEnv and run.env.reward_kind is None
    assert type(run.rounds) is TrainingStatsCallback and run.rounds.every == config.rounds.update_every
    expert = load_demonstrations("phirl_gym/PointLift-v0", data, hold_until=config.episodes.horizon).expert
    buffer = run.model.replay_buffer
    stored = buffer.rewards[: buffer.expert_rows].reshape(-1)
    np.testing.assert_allclose(stored, expert.rewards[: len(stored)])
    assert np.ptp(stored) > 0  # the recorded env rewards, not zeros
    run.model.learn(300, callback=run.rounds)
    samples = buffer.sample(64)
    rows = buffer.rewards[: buffer.pos].reshape(-1)
    assert np.isin(samples.rewards.numpy().reshape(-1), rows).all()  # stored rewards, not a net's
    steps = [row["timesteps"] for row in run.rounds.history]  # metrics.csv: a row every update_every
    assert steps == [float(config.rounds.update_every * (i + 1)) for i in range(len(steps))] and steps
    assert all(row["learned_reward_mean"] == row["env_reward_mean"] for row in run.rounds.history)
    run.env.close()


def test_a_cloned_actor_explores_with_the_clone_s_std_not_sb3_s_initial_one():
    from phirl_gym.bc import CLONE_STD

    model, expert = SAC("MlpPolicy", ENV, seed=0), demos()
    clone(model, expert, steps=1500, seed=0)
    with torch.no_grad():
        _, log_std, _ = model.actor.get_action_dist_params(torch.as_tensor(expert.obs))
    np.testing.assert_allclose(log_std.exp().numpy(), CLONE_STD, rtol=0.2)
    clone(model, expert, steps=1500, seed=0, std=0.3)  # a run's bc_std
    with torch.no_grad():
        _, log_std, _ = model.actor.get_action_dist_params(torch.as_tensor(expert.obs))
    np.testing.assert_allclose(log_std.exp().numpy(), 0.3, rtol=0.2)


def test_a_dense_run_leaves_no_reward_to_rank_and_its_sweep_cell_finishes(tiny_data, tmp_path):
    from phirl_gym.settings import RunConfig
    from phirl_gym.sweep.runner import Files, run_cell

    data, ann = tiny_data
    config = RunConfig.of(env="pointlift", dataset=str(data), method="dense", timesteps=300, eval_every=0)
    files = Files(str(data), str(ann), str(data), str(ann))  # a held-out set: PHIRL's cells get ranked
    result = run_cell(config.resolved().flat(), str(tmp_path / "dense"), 2, files)
    assert not (tmp_path / "dense" / "reward.safetensors").exists()
    assert "alignment" not in result and (tmp_path / "dense" / "cell.json").exists()


class _SumPotential:
    """A stand-in trainer whose potential is the sum of a state's values."""

    def potential(self, states):
        return np.asarray(states).sum(1)


def test_demos_rank_by_the_potential_they_gain_per_step_highest_first(tiny_data):
    from phirl_gym.bc import rank_demos
    from phirl_gym.expert import load_demonstrations

    demos = load_demonstrations("phirl_gym/PointLift-v0", tiny_data[0])
    ranking = rank_demos(demos, _SumPotential())
    rate = {}
    for d in demos.dataset.demos:
        first = demos.dataset.flat_obs(d, demos.obs_keys)[0].sum()
        last = demos.dataset.flat_next_obs(d, demos.obs_keys)[-1].sum()
        rate[d.name] = (last - first) / len(d.actions)
    scores = [score for _, score in ranking]
    assert sorted(name for name, _ in ranking) == sorted(rate) and scores == sorted(scores, reverse=True)
    np.testing.assert_allclose(scores, [rate[name] for name, _ in ranking], rtol=1e-4, atol=1e-8)
    assert np.ptp(scores) > 0.01  # the demos do differ, so the order is a real one


def test_bc_keep_clones_the_best_ranked_demos_and_a_resume_reads_its_choice_back(tiny_data, tmp_path):
    from phirl_gym.errors import ConfigError
    from phirl_gym.expert import load_demonstrations
    from phirl_gym.settings import RunConfig
    from phirl_gym.train import _build, resolve, train

    data, ann = tiny_data
    fields = {
        "env": "pointlift", "dataset": str(data), "annotations": str(ann), "timesteps": 400,
        "eval_every": 0, "checkpoint_every": 200, "bc_steps": 50, "bc_weight": 1.0, "shape_warmup": 20,
        "bc_keep": 0.5,
    }  # fmt: skip
    run = train(RunConfig.from_dict({**fields, "timesteps": 300}), tmp_path / "run", progress=False)
    chosen = json.loads((run / "bc_demos.json").read_text())
    scores = [row["score"] for row in chosen["ranking"]]
    assert len(chosen["kept"]) == 6 and scores == sorted(scores, reverse=True)
    assert chosen["kept"] == [row["demo"] for row in chosen["ranking"][:6]]

    dataset = load_demonstrations("phirl_gym/PointLift-v0", data).dataset
    states = {d.name: dataset.flat_obs(d, dataset.obs_keys) for d in dataset.demos}
    (tmp_path / "fresh").mkdir()
    built = _build(resolve(RunConfig.from_dict(fields)), tmp_path / "fresh", None)
    cloned = built.stateful["bc"].batches.obs.numpy()
    kept_rows = np.concatenate([states[n] for n in chosen["kept"]])
    assert all((kept_rows == row).all(1).any() for row in cloned)  # recorded states only, none held
    dropped = [states[row["demo"]][0] for row in chosen["ranking"][6:]]
    assert not any((cloned == first).all(1).any() for first in dropped)
    built.env.close()

    stored = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**stored, "timesteps": 400}))
    (run / "bc_demos.json").write_text(json.dumps({**chosen, "kept": ["demo_999"]}))
    with pytest.raises(ConfigError, match=r"bc_demos\.json: kept"):
        train(RunConfig.from_dict(fields), run, resume=True, progress=False)
    (run / "bc_demos.json").write_text(json.dumps(chosen))
    train(RunConfig.from_dict(fields), run, resume=True, progress=False)
    assert json.loads((run / "bc_demos.json").read_text()) == chosen


def test_a_whole_horizon_run_clones_the_demos_as_recorded_and_holds_their_ends_in_the_buffer_only(
    tiny_data, tmp_path
):
    from phirl_gym.expert import load_demonstrations
    from phirl_gym.settings import RunConfig
    from phirl_gym.train import _build, resolve

    data, _ = tiny_data
    fields = {"env": "pointlift", "dataset": str(data), "method": "airl", "terminate_on_success": False}
    config = resolve(RunConfig.from_dict({**fields, "bc_steps": 50, "bc_weight": 1.0}))
    assert config.data.hold_success
    built = _build(config, tmp_path, None)
    recorded = load_demonstrations("phirl_gym/PointLift-v0", data).expert
    np.testing.assert_array_equal(built.stateful["bc"].batches.obs.numpy(), recorded.obs)
    assert built.model.replay_buffer.expert_rows > len(recorded.obs)  # the held ends are the buffer's
    built.env.close()


def test_bc_of_the_ranked_demos_clones_those_phirl_s_run_of_the_seed_clones(tiny_data, tmp_path):
    from phirl_gym.settings import RunConfig
    from phirl_gym.train import _build, resolve, train

    data, ann = tiny_data
    ranked = {"dataset": str(data), "annotations": str(ann), "shape_warmup": 20, "bc_keep": 0.25, "seed": 3}
    bc_run = RunConfig.from_dict({**ranked, "method": "bc", "bc_steps": 50, "eval_episodes": 2})
    train(bc_run, tmp_path / "bc", progress=False)
    phirl_run = resolve(RunConfig.from_dict({**ranked, "bc_steps": 50}))
    (tmp_path / "phirl").mkdir()
    _build(phirl_run, tmp_path / "phirl", None).env.close()
    kept = [json.loads((tmp_path / run / "bc_demos.json").read_text())["kept"] for run in ("bc", "phirl")]
    assert len(kept[0]) == 3 and kept[0] == kept[1]
