"""Run configs: per-env defaults, validation, and how `phirl train` reports a bad one."""

import dataclasses
import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from phirl_gym import Trainer, TrainerConfig
from phirl_gym.data.annotate import DEFAULT_SEGMENTS
from phirl_gym.errors import ConfigError
from phirl_gym.periodic import OnlineAnnotationCallback
from phirl_gym.presets import preset
from phirl_gym.settings import RunConfig


def config(**fields):
    return RunConfig.of(**{"env": "pointlift", "dataset": "d.hdf5", "annotations": "a.json", **fields})


def test_unset_loop_fields_take_the_env_defaults():
    for env in ("pointlift", "lift"):
        run = config(env=env).resolved()
        assert {name: run.flat()[name] for name in preset(env).run} == preset(env).run
    assert config(eval_episodes=3).resolved().eval.episodes == 3


def test_resolved_configs_hold_every_setting_and_resolve_to_themselves():
    run = config(method="airl", trainer={"n_disc": 3}, algo_kwargs={"batch_size": 64}).resolved()
    assert run.resolved() == run
    reward_weights = {"level_weight", "level_from"}  # the reward's settings, not the trainer table's
    assert set(run.trainer) == {f.name for f in dataclasses.fields(TrainerConfig)} - reward_weights
    assert run.trainer["n_disc"] == 3 and run.trainer["w_r"] == 0.0  # override kept, AIRL's weights
    assert run.trainer["hidden"] == list(preset("pointlift").trainer["hidden"])
    assert (
        run.algo_kwargs["batch_size"] == 64
        and run.algo_kwargs["learning_starts"] == preset("pointlift").algo_kwargs("sac")["learning_starts"]
    )
    assert RunConfig.from_dict(json.loads(run.to_json())) == run  # what config.json holds compares equal


@pytest.mark.parametrize(
    ("fields", "word"),
    [
        ({"env": "cartpole"}, "env"),
        ({"method": "nope"}, "method"),
        ({"timesteps": 0}, "timesteps"),
        ({"update_every": 0}, "update_every"),
        ({"policy_window": -5}, "policy_window"),
        ({"eval_every": -1}, "eval_every"),
        ({"eval_episodes": 0}, "eval_episodes"),
        ({"eval_episodes": 2.5}, "eval_episodes"),
        ({"disc_log_pi": "sometimes"}, "disc_log_pi"),
        ({"annotations": ""}, "annotations"),
        ({"online_every": -1}, "online_every"),
        ({"online_rollouts": 0}, "online_rollouts"),
        ({"hold_success": True, "terminate_on_success": True}, "hold_success"),
        ({"shape_warmup": -1}, "shape_warmup"),
        ({"disc_log_pi_floor": float("nan")}, "disc_log_pi_floor"),
        ({"policy_reward_rate": 0.0}, "policy_reward_rate"),
        ({"policy_reward_rate": 1.5}, "policy_reward_rate"),
        ({"online_demos": [["r.hdf5"]]}, "online_demos"),
        ({"online_demos": [["r.hdf5", ""]]}, "online_demos"),
        ({"online_demos": [["r.hdf5", "r.json"], ["r.hdf5", "r.json"]]}, "listed twice"),
        ({"method": "airl", "online_demos": [["r.hdf5", "r.json"]]}, "online_demos"),
    ],
)
def test_invalid_run_configs_are_refused_by_name(fields, word):
    with pytest.raises(ConfigError, match=word):
        config(**fields).validate()


def test_online_demos_resolve_to_json_plain_pairs():
    run = config(online_demos=[("r.hdf5", "r.json")]).resolved()
    assert run.online.demos == [["r.hdf5", "r.json"]] and config().resolved().online.demos == []
    assert RunConfig.from_dict(json.loads(run.to_json())) == run
    with pytest.raises(ConfigError, match="online_demos"):
        RunConfig.from_dict({"env": "pointlift", "dataset": "d.hdf5", "online_demos": ["r.hdf5", "r.json"]})


def test_a_run_stored_before_a_trainer_field_existed_resumes_only_with_the_value_it_had(tmp_path):
    from phirl_gym.train import train

    stored = json.loads(config().resolved().to_json())
    for name in ("potential_scale", "potential_decay"):  # a config.json written before these existed
        del stored["trainer"][name]
    assert RunConfig.from_stored(stored).resolved().trainer["potential_scale"] == 1.0
    (tmp_path / "config.json").write_text(json.dumps(stored))
    with pytest.raises(ConfigError, match=r"refusing to resume.*potential_scale"):
        train(config(), tmp_path, resume=True, progress=False)


def test_unknown_fields_are_named():
    with pytest.raises(ConfigError, match="select_evry"):
        RunConfig.from_dict({"env": "pointlift", "dataset": "d.hdf5", "select_evry": 5})


def test_phirl_train_reports_a_bad_config_file_in_one_line(tmp_path):
    bad = tmp_path / "run.json"
    bad.write_text(json.dumps({"eval_episodes": 0}))
    out = tmp_path / "r"
    args = ["--env", "pointlift", "--dataset", "d.hdf5", "--annotations", "a.json", "--out", str(out)]
    done = subprocess.run(
        [sys.executable, "-m", "phirl_gym.cli", "train", *args, "--config", str(bad)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2
    assert "eval_episodes" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_the_online_step_annotates_policy_rollouts_into_the_trainer():
    run = config(online_every=100, online_rollouts=3, horizon=30)
    env = gym.make("phirl_gym/PointLift-v0", horizon=30)
    trainer = Trainer(env.observation_space.shape[0], TrainerConfig(hidden=(16, 16)))
    online = OnlineAnnotationCallback(run, trainer)
    model = SAC("MlpPolicy", env, seed=0)
    model.set_logger(configure(None, []))
    online.init_callback(model)
    online._run()
    assert trainer.n_annotated == 3 and len(online.demos) == 3
    for states, boundaries, progress in online.demos:
        assert states.shape == (31, env.observation_space.shape[0])
        np.testing.assert_array_equal(boundaries, np.round(np.linspace(0, 30, DEFAULT_SEGMENTS + 1)))
        assert progress.shape == (DEFAULT_SEGMENTS + 1,) and np.all((progress >= 0) & (progress <= 100))
        assert progress[0] < 10  # the block rests on the table at reset: (nearly) no progress
    # the episodes differ (reset seeds from the callback's own generator) and resume restores them
    assert not np.array_equal(online.demos[0][0][0], online.demos[1][0][0])
    again = OnlineAnnotationCallback(
        run, Trainer(env.observation_space.shape[0], TrainerConfig(hidden=(16, 16)))
    )
    again.load_state(online.state())
    assert again.trainer.n_annotated == 3
    assert again.rng.integers(2**31) == online.rng.integers(2**31)


def tiny_run(tiny_data, **fields):
    data, ann = tiny_data
    base = {"dataset": str(data), "annotations": str(ann), "timesteps": 1000, "eval_every": 400}
    return RunConfig.from_dict({"env": "pointlift", "checkpoint_every": 0, **base, **fields})


def test_without_a_terminal_a_run_prints_status_lines_and_writes_its_curve_as_it_goes(
    tiny_data, tmp_path, capsys
):
    from phirl_gym.train import train

    seen = []
    train(tiny_run(tiny_data), tmp_path / "r", progress="lines", report=lambda s, _: seen.append(s))
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("train ")]
    assert len(lines) >= 20 and "steps/s" in lines[-1] and "1000/1000 (100%)" in lines[-1]
    assert "eval 0." in lines[-1] or "eval 1." in lines[-1]
    curve = (tmp_path / "r" / "eval_curve.csv").read_text().splitlines()
    assert curve[0] == "timesteps,success_rate,success_at_end_rate,env_reward_mean,seconds"
    # the policy training starts from, every 400 steps and the end
    assert [row.split(",")[0] for row in curve[1:]] == ["0", "400", "800", "1000"]
    metrics = (tmp_path / "r" / "metrics.csv").read_text().splitlines()
    assert {"log_pi_demo_median", "g_policy_mean", "disc_acc_expert"} <= set(metrics[0].split(","))
    assert (tmp_path / "r" / "policy_best.zip").exists() and seen[-1] == 1000


def test_ending_episodes_at_success_marks_the_demos_successful_ends_terminal(tiny_data):
    from phirl_gym.expert import load_demonstrations

    data, _ = tiny_data
    plain = load_demonstrations("phirl_gym/PointLift-v0", data)
    ended = load_demonstrations("phirl_gym/PointLift-v0", data, terminal_at_success=True)
    held = load_demonstrations("phirl_gym/PointLift-v0", data, hold_until=50)
    successful = [d for d in plain.dataset.demos if d.attrs["success"]]
    assert 0 < len(successful) < len(plain.dataset.demos)  # mh: failures too
    assert plain.expert.terminated.sum() == 0 and ended.expert.terminated.sum() == len(successful)
    extra = sum(50 - len(d.actions) for d in successful)
    assert len(held.expert) == len(plain.expert) + extra
    np.testing.assert_array_equal(
        held.expert.obs[len(plain.expert) :], held.expert.next_obs[len(plain.expert) :]
    )


def test_alignment_scores_a_run_on_held_out_demos(tiny_data, tmp_path):
    from phirl_gym.cli import main
    from phirl_gym.train import train

    data, ann = tiny_data
    run = train(tiny_run(tiny_data, timesteps=300, eval_every=0), tmp_path / "r", progress=False)
    assert main(["alignment", str(run), "--dataset", str(data), "--annotations", str(ann)]) == 0
    result = json.loads((run / "alignment.json").read_text())
    assert (
        result["demos"] == 3
        and -1.0 <= result["segment_rho"] <= 1.0
        and -1.0 <= result["potential_rho"] <= 1.0
    )
    assert main(["alignment", str(tmp_path), "--dataset", str(data), "--annotations", str(ann)]) == 2
    assert -1.0 <= result["segment_rho_oracle"] <= 1.0 and -1.0 <= result["potential_rho_oracle"] <= 1.0
    import shutil

    import h5py

    from phirl_gym.alignment import run_alignment

    stateless = tmp_path / "no_states.hdf5"
    shutil.copy(data, stateless)
    with h5py.File(stateless, "r+") as f:
        for demo in f["data"].values():
            del demo["states"]
    blind = run_alignment(run, stateless, ann)
    assert blind["segment_rho"] == result["segment_rho"] and blind["segment_rho_oracle"] is None
    assert "states: missing" in blind["oracle_unavailable"]


def test_alignment_scores_against_the_oracle_it_reads_by_replaying_the_states(tiny_data):
    from phirl_gym import RewardNet
    from phirl_gym.alignment import alignment
    from phirl_gym.data import load_annotations, read_robomimic
    from phirl_gym.data.annotate import oracle_at_boundaries

    data_path, ann_path = tiny_data
    data, ann = read_robomimic(data_path), load_annotations(ann_path)
    oracle = oracle_at_boundaries(data_path, data, {d.demo: d.boundaries() for d in ann})
    labels = np.concatenate([d.progress() for d in ann])
    truth = np.concatenate([oracle[d.demo] for d in ann])
    assert 1.0 < np.abs(truth - labels).mean() < 15.0  # the simulated annotators' noise and biases
    won = [d.demo for d in ann if data.demo(d.demo).attrs["success"]]
    assert won and all(oracle[name][-1] == 100.0 for name in won)  # successful demos end lifted
    net = RewardNet(data.demo_states(data.names[0]).shape[1], hidden=(8,), obs_keys=data.obs_keys)
    own = alignment(net, data, ann, oracle={d.demo: d.progress() for d in ann})
    assert (
        own["segment_rho_oracle"] == own["segment_rho"]
        and own["potential_rho_oracle"] == own["potential_rho"]
    )
    scored = alignment(net, data, ann, oracle=oracle)
    assert scored["segment_rho_oracle"] != scored["segment_rho"]
    assert alignment(net, data, ann)["segment_rho_oracle"] is None
    # f's segment returns split into Σ g and the potential part; g's have no potential part
    only_g = alignment(net, data, ann, kind="g", oracle=oracle)
    assert scored["parts"]["g"]["rho_oracle"] == pytest.approx(only_g["segment_rho_oracle"])
    assert scored["parts"]["g"]["rho"] == pytest.approx(only_g["segment_rho"])
    assert scored["parts"]["potential"]["spread"] > 0 and only_g["parts"]["potential"]["spread"] == 0.0
    assert (
        only_g["parts"]["potential"]["rho"] is None
        and own["parts"]["potential"]["rho_oracle"] == (own["parts"]["potential"]["rho"])
    )


def test_the_paper_reading_stays_available_beside_the_measured_defaults():
    default, paper = TrainerConfig(), TrainerConfig.paper(hidden=(8,))
    assert (default.w_r, default.w_rr, default.w_phi, default.w_rank) == (0.0, 0.0, 1.0, 1.0)
    assert (paper.w_r, paper.w_rr, paper.w_phi, paper.w_rank) == (1.0, 1.0, 1.0, 1.0)
    assert (paper.phi_pairs, paper.shape_target, paper.hidden) == ("demo", "g", (8,))


def test_both_envs_run_whole_episodes_by_default_and_held_states_follow_the_termination():
    regimes = {
        env: (
            run.episodes.terminate_on_success,
            run.data.hold_success,
            run.reward.kind,
            run.reward.level_weight,
        )
        for env, run in ((env, RunConfig.of(env=env).resolved()) for env in ("pointlift", "lift"))
    }
    assert regimes == {env: (False, True, "f_neg_top", 0.25) for env in ("pointlift", "lift")}
    for env in ("pointlift", "lift"):
        ends = RunConfig.of(env=env, terminate_on_success=True).resolved()
        assert (
            ends.episodes.terminate_on_success
            and not ends.data.hold_success
            and ends.reward.kind == "f_neg_top"
        )
    assert not RunConfig.of(env="pointlift", hold_success=False).resolved().data.hold_success
    dense = RunConfig.of(env="lift", dataset="d.hdf5", method="dense", reward="f", terminate_on_success=True)
    dense = dense.resolved()
    assert (dense.reward.kind, dense.episodes.terminate_on_success, dense.data.hold_success) == (
        "env",
        False,
        True,
    )
    dense.validate()  # a grid's reward and termination for the other methods resolve away


def test_the_warm_up_shapes_the_fresh_trainer_before_any_round(tiny_data, tmp_path):
    from phirl_gym.train import _build, resolve

    for steps in (0, 25):
        run = _build(resolve(tiny_run(tiny_data, shape_warmup=steps)), tmp_path, checkpoint=None)
        assert run.trainer.adam_steps == (0, steps) and run.trainer.n_rounds == 0


def test_airl_runs_no_online_step_whatever_the_grid_says():
    fields = {"online_every": 100, "online_rollouts": 2}
    assert config(method="airl", **fields).resolved().online.every == 0
    assert config(method="phirl", **fields).resolved().online.every == 100
    config(method="airl", **fields).validate()


def test_airl_trains_its_potential_with_the_discriminator_whatever_the_grid_says():
    shared = {"disc_trains_potential": False, "disc_sees_potential": False, "label_smoothing": 0.2}
    airl = config(method="airl", trainer=shared).trainer_config()
    phirl = config(method="phirl", trainer=shared).trainer_config()
    assert airl.disc_trains_potential and airl.disc_sees_potential
    assert not phirl.disc_trains_potential and not phirl.disc_sees_potential
    assert airl.label_smoothing == phirl.label_smoothing == 0.2


def test_a_run_s_reward_keeps_the_range_of_its_demonstrations(tiny_data, tmp_path):
    """The range ``f_neg_level`` clips ``h`` to is the expert transitions' (held states included), and
    the run's saved reward keeps it."""
    from phirl_gym import RewardNet
    from phirl_gym.train import _build, resolve, train

    fields = {"terminate_on_success": False, "hold_success": True, "reward": "f_neg_level"}
    config = resolve(tiny_run(tiny_data, timesteps=100, eval_every=0, **fields))
    expert = _build(config, tmp_path / "b", checkpoint=None).rounds.expert
    states = np.concatenate([expert.obs, expert.next_obs])
    run = train(config, tmp_path / "r", progress=False)
    low, high = RewardNet.load(run / "reward.safetensors").demo_range
    np.testing.assert_array_equal(low, states.min(axis=0))
    np.testing.assert_array_equal(high, states.max(axis=0))


TOP_LEVEL = {"terminate_on_success": False, "hold_success": True, "reward": "f_neg_top"}


def test_a_top_level_run_anchors_its_threshold_at_the_demos_start_and_success_states(tiny_data, tmp_path):
    """``f_neg_top``'s threshold sits ``level_from`` of the way from the demos' first states' potential
    to their successful last states', and the saved reward keeps its value."""
    from phirl_gym import RewardNet
    from phirl_gym.data import read_robomimic
    from phirl_gym.train import resolve, train

    config = resolve(tiny_run(tiny_data, timesteps=100, eval_every=0, **TOP_LEVEL))
    net = RewardNet.load(train(config, tmp_path / "r", progress=False) / "reward.safetensors")
    dataset = read_robomimic(tiny_data[0])
    keys = net.obs_keys
    start = np.stack([dataset.flat_obs(d, keys)[0] for d in dataset.demos])
    successful = [d for d in dataset.demos if d.attrs["success"]]
    assert 0 < len(successful) < len(dataset.demos)  # the anchors must tell the two kinds apart
    end = np.stack([dataset.flat_next_obs(d, keys)[-1] for d in successful])
    h0, h1 = (float(net.clipped_potential(x).astype(np.float64).mean()) for x in (start, end))
    assert net.level_threshold == pytest.approx(h0 + config.trainer_config().level_from * (h1 - h0), rel=1e-5)


def test_a_top_level_run_on_demos_without_a_success_is_refused_naming_the_file(tiny_data, tmp_path):
    import shutil

    import h5py

    from phirl_gym.errors import DatasetError
    from phirl_gym.train import train

    failed = tmp_path / "failed.hdf5"
    shutil.copy(tiny_data[0], failed)
    with h5py.File(failed, "r+") as f:
        for demo in f["data"].values():
            demo.attrs["success"] = False
    config = tiny_run((failed, tiny_data[1]), timesteps=100, eval_every=0, **TOP_LEVEL)
    with pytest.raises(DatasetError, match=r"failed\.hdf5.*no demo is successful"):
        train(config, tmp_path / "r", progress=False)


@pytest.mark.parametrize(
    ("fields", "word"),
    [
        ({"updates_per_step": 0}, "updates_per_step"),
        ({"updates_per_step": 0.3}, "updates_per_step"),
        ({"algo_kwargs": {"gradient_steps": 4}}, "algo_kwargs.gradient_steps"),
        ({"overlap_updates": True}, "overlap_updates"),
        ({"env": "lift", "algo": "ppo", "overlap_updates": True}, "overlap_updates"),
        ({"bc_steps": -1}, "bc_steps"),
        ({"bc_weight": -0.5}, "bc_weight"),
        ({"demo_batch_fraction": 1.5}, "demo_batch_fraction"),
        ({"algo": "ppo", "bc_weight": 1.0}, "bc_weight"),
        ({"bc_q_filter": True}, "bc_q_filter"),
        ({"bc_q_scale": True}, "bc_q_scale: scales"),
        ({"algo": "ppo", "bc_q_scale": True}, "bc_q_scale"),
        ({"bc_std": 0.0}, "bc_std must be a number in"),
        ({"algo_kwargs": {"policy_kwargs": {"clone_choice": True}}}, "clone_choice: the clone proposes"),
        ({"bc_std": 1.0}, "bc_std must be a number in"),
        ({"bc_std": True}, "bc_std: expected float"),
        ({"critic_warmup_steps": -1}, "critic_warmup_steps"),
        ({"algo": "ppo", "critic_warmup_steps": 10}, "critic_warmup_steps"),
        ({"bc_keep": 0.0}, "bc_keep"),
        ({"bc_keep": 1.5}, "bc_keep"),
        ({"bc_keep": 0.5, "shape_warmup": 10}, "bc_keep: chooses"),
        ({"bc_keep": 0.5, "bc_steps": 10}, "bc_keep: bc_demos 'all' keeps no share.*shape_warmup"),
        ({"bc_demos": "successful", "bc_keep": 0.5, "bc_steps": 10}, "bc_keep: bc_demos 'successful'"),
        ({"bc_demos": "shortest"}, "bc_demos: 'shortest' chooses"),
        ({"bc_demos": "ranked", "bc_steps": 10}, "bc_demos: ranked ranks.*shape_warmup"),
        ({"bc_demos": "best", "bc_steps": 10}, "bc_demos must be one of"),
        (
            {"method": "airl", "annotations": "", "bc_demos": "ranked", "bc_steps": 10, "shape_warmup": 5},
            "bc_demos: ranked.*set annotations",
        ),
        ({"method": "sparse", "algo": "ppo"}, "method sparse"),
        ({"disc_log_pi_floor": float("inf")}, "disc_log_pi_floor"),
        ({"bc_keep": True, "bc_steps": 10, "shape_warmup": 10}, "bc_keep"),
        ({"method": "bc", "annotations": "", "bc_keep": 0.5, "shape_warmup": 10}, "set annotations"),
        ({"expert_in_replay": False, "demo_batch_fraction": 0.5}, "demo_batch_fraction"),
        ({"reward": "env"}, "methods dense's and sparse's"),
        ({"method": "dense", "algo": "ppo"}, "method dense"),
        ({"method": "bc", "algo": "ppo"}, "method bc"),
    ],
)
def test_invalid_throughput_and_demo_settings_are_refused_by_name(fields, word):
    with pytest.raises(ConfigError, match=word):
        config(**fields).validate()


def test_a_q_filter_that_is_not_true_or_false_is_refused_by_name():
    with pytest.raises(ConfigError, match="bc_q_filter"):  # the type check every config file goes through
        RunConfig.from_dict({"dataset": "d.hdf5", "bc_q_filter": "yes", "bc_weight": 1.0})


@pytest.mark.parametrize(
    ("n_envs", "rate", "schedule"), [(1, 1.0, (1, 1)), (2, 0.5, (1, 1)), (2, 1.0, (1, 2)), (1, 0.25, (4, 1))]
)
def test_the_update_to_data_ratio_becomes_sac_s_schedule(n_envs, rate, schedule):
    assert config(n_envs=n_envs, updates_per_step=rate).resolved().sac_schedule() == schedule


def test_lift_s_sac_starts_from_the_clone_and_keeps_it_where_ppo_takes_no_demos():
    def demo_use(run):
        return run.demos.bc_steps, run.demos.bc_weight, run.demos.batch_fraction

    lift = config(env="lift").resolved()
    assert demo_use(lift) == (10_000, 100.0, 0.5) and lift.algo_kwargs["ent_coef"] == "auto_0.1"
    assert demo_use(config().resolved()) == (0, 0.0, 0.0)
    ppo = config(env="lift", algo="ppo")
    assert demo_use(ppo.resolved()) == (0, 0.0, 0.0)
    ppo.validate()  # Lift's demo defaults are SAC's: PPO on Lift's defaults is not refused
    config(env="lift", expert_in_replay=False).validate()
    assert config(env="lift", expert_in_replay=False).resolved().demos.batch_fraction == 0.0
    assert demo_use(config(env="lift", bc_weight=3.0).resolved()) == (10_000, 3.0, 0.5)


def test_lift_s_phirl_clones_the_demos_its_warmed_up_reward_ranks_best_and_bc_only_when_asked():
    def ranking(run):
        return run.demos.shape_warmup, run.demos.bc_keep

    assert ranking(config(env="lift").resolved()) == (200, 0.5)
    assert ranking(config().resolved()) == (0, 1.0)
    for other in ("airl", "dense"):  # no progress labels: a grid's setting resolves away
        run = config(env="lift", method=other, shape_warmup=50, bc_keep=0.3)
        run.validate()
        assert ranking(run.resolved()) == (0, 1.0)
    assert ranking(config(env="lift", method="bc").resolved()) == (0, 1.0)  # the plain BC baseline
    assert ranking(config(env="lift", method="bc", shape_warmup=50, bc_keep=0.3).resolved()) == (50, 0.3)
    assert ranking(config(env="lift", shape_warmup=0).resolved()) == (0, 1.0)  # nothing ranked them
    assert ranking(config(env="lift", bc_steps=0, bc_weight=0.0).resolved()) == (200, 1.0)  # none cloned
    assert ranking(config(env="lift", algo="ppo").resolved()) == (200, 1.0)
    stored = json.loads(config(env="lift").resolved().to_json())
    del stored["demos"]["bc_keep"]  # a run stored before the setting existed cloned every demo
    assert RunConfig.from_stored(stored).resolved().demos.bc_keep == 1.0
    flat = config(env="lift").resolved().flat()  # and so did one stored before the groups
    del flat["bc_keep"]
    assert RunConfig.from_stored(flat).resolved().demos.bc_keep == 1.0


def test_lift_steps_two_envs_in_their_own_processes_and_trains_while_they_step():
    run = config(env="lift").resolved()
    assert (run.loop.n_envs, run.loop.subproc_envs, run.loop.overlap_updates, run.loop.updates_per_step) == (
        2,
        True,
        True,
        0.5,
    )
    assert config(env="lift", algo="ppo").resolved().loop.overlap_updates is False
