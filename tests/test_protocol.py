"""The benchmark's protocol: tune and test apart, a pre-registered test, label-free controls, statistics."""

import itertools
import json
import subprocess

import numpy as np
import pytest

from phirl_gym.errors import ConfigError
from phirl_gym.settings import RunConfig
from phirl_gym.sweep.grid import check_apart, grid_from_dict, load_grid

SEARCH = {"standard": {"reward": "f"}, "top": {"reward": "f_neg_top"}}
TUNE = {
    "phase": "tune",
    "env": "pointlift",
    "timesteps": 300,
    "episodes": 2,
    "seeds": [100, 101],
    "eval_seed": 7100,
    "datasets": {
        "mh": {"preset": "mh", "n_demos": 6, "per_seed": True, "heldout_demos": 4, "heldout_seed": 5100}
    },
    "search": {"phirl": SEARCH, "airl": SEARCH},
}
TEST = {
    **{k: v for k, v in TUNE.items() if k != "search"},
    "phase": "test",
    "tune": "tune.toml",
    "seeds": [200, 201],
    "eval_seed": 7200,
    "datasets": {
        "mh": {"preset": "mh", "n_demos": 6, "per_seed": True, "heldout_demos": 4, "heldout_seed": 5200}
    },
    "methods": ["phirl", "airl", "bc"],
}


def _toml(data):
    """A grid as TOML text (the few shapes these grids use)."""
    lines, tables = [], []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((key, value))
        else:
            lines.append(f"{key} = {json.dumps(value)}")
    for key, value in tables:
        for name, inner in value.items():
            if isinstance(next(iter(inner.values()), None), dict):
                for sub, fields in inner.items():
                    lines += [f"[{key}.{name}.{sub}]", *(f"{k} = {json.dumps(v)}" for k, v in fields.items())]
            else:
                lines += [f"[{key}.{name}]", *(f"{k} = {json.dumps(v)}" for k, v in inner.items())]
    return "\n".join(lines) + "\n"


# --- label-free controls: which demos a clone uses -------------------------------------------------------


@pytest.mark.parametrize(
    ("fields", "expected"),
    [
        ({"method": "phirl"}, ("ranked", 0.5, 200)),  # Lift's PHIRL default
        ({"method": "airl"}, ("all", 1.0, 0)),
        ({"method": "airl", "bc_demos": "ranked"}, ("ranked", 0.5, 200)),  # a PHIRL reward ranks them
        ({"method": "airl", "bc_demos": "shortest"}, ("shortest", 0.5, 0)),
        ({"method": "phirl", "bc_demos": "shortest"}, ("shortest", 0.5, 200)),  # PHIRL keeps its warm-up
        ({"method": "phirl", "bc_demos": "all"}, ("all", 1.0, 200)),
        ({"method": "bc", "bc_demos": "successful"}, ("successful", 1.0, 0)),
        ({"method": "bc"}, ("all", 1.0, 0)),
        ({"method": "sparse"}, ("all", 1.0, 0)),
    ],
)
def test_each_method_resolves_its_clone_s_demos(fields, expected):
    config = RunConfig.of(env="lift", dataset="d.hdf5", annotations="a.json", **fields).resolved()
    assert (config.demos.bc_demos, config.demos.bc_keep, config.demos.shape_warmup) == expected
    assert config.resolved() == config


def _kept(run_dir):
    return json.loads((run_dir / "bc_demos.json").read_text())["kept"]


def test_the_label_free_clones_keep_the_successful_demos_shortest_first(tiny_data, tmp_path):
    from phirl_gym.data import read_robomimic
    from phirl_gym.train import train

    data, _ = tiny_data
    demos = read_robomimic(data).demos
    successful = [d for d in demos if d.attrs.get("success", True)]
    assert 0 < len(successful) < len(demos)  # the mh preset has failed demos
    base = {"dataset": str(data), "method": "bc", "bc_steps": 20, "eval_episodes": 1}
    train(RunConfig.from_dict({**base, "bc_demos": "successful"}), tmp_path / "s", progress=False)
    assert _kept(tmp_path / "s") == [d.name for d in successful]
    train(
        RunConfig.from_dict({**base, "bc_demos": "shortest", "bc_keep": 0.25}), tmp_path / "h", progress=False
    )
    shortest = sorted(successful, key=lambda d: d.num_samples)[:3]  # a quarter of the 12 demos
    assert _kept(tmp_path / "h") == [d.name for d in shortest]


def test_airl_can_start_from_the_clone_phirl_s_labels_choose(tiny_data, tmp_path):
    from phirl_gym.train import _build, resolve

    data, ann = tiny_data
    ranked = {"dataset": str(data), "annotations": str(ann), "shape_warmup": 20, "bc_keep": 0.25, "seed": 3}
    for method in ("phirl", "airl"):
        fields = {**ranked, "method": method, "bc_steps": 50, "bc_demos": "ranked"}
        (tmp_path / method).mkdir()
        run = _build(resolve(RunConfig.from_dict(fields)), tmp_path / method, None)
        run.env.close()
        assert run.config.trainer["w_phi"] == (0.0 if method == "airl" else 1.0)  # AIRL's reward stays AIRL's
    assert len(_kept(tmp_path / "airl")) == 3 and _kept(tmp_path / "airl") == _kept(tmp_path / "phirl")


def test_sparse_sac_trains_on_the_success_signal_and_reports_the_dense_reward(tiny_data, tmp_path):
    from phirl_gym.expert import load_demonstrations
    from phirl_gym.train import _build, resolve

    data, _ = tiny_data
    config = resolve(RunConfig.of(env="pointlift", dataset=str(data), method="sparse", timesteps=300))
    assert config.reward.kind == "env" and not config.episodes.terminate_on_success
    assert (
        config.training_env_kwargs()["reward_shaping"] is False
        and "reward_shaping" not in config.env_kwargs()
    )
    run = _build(config, tmp_path, None)
    assert run.env.venv.get_attr("reward_shaping") == [False]
    dense = load_demonstrations(
        "phirl_gym/PointLift-v0", data, hold_until=config.episodes.horizon
    ).expert.rewards
    buffer = run.model.replay_buffer
    stored = buffer.rewards[: buffer.expert_rows].reshape(-1)
    np.testing.assert_array_equal(stored, (dense[: len(stored)] >= 1.0 - 1e-4).astype(np.float32))
    assert 0 < stored.sum() < len(stored) and set(np.unique(stored)) == {0.0, 1.0}
    run.env.close()


def test_an_unbounded_log_pi_floor_can_be_written_in_toml():
    config = RunConfig.of(dataset="d.hdf5", annotations="a.json", disc_log_pi_floor=float("-inf"))
    config.validate()
    assert config.resolved().reward.disc_log_pi_floor is None


# --- tune and test apart ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"seeds": [101, 200]}, "seeds: 101 is also a seed of the tuning grid"),
        (
            {"datasets": {"mh": {"preset": "mh", "n_demos": 6, "data_seed": -99, "per_seed": True}}},
            "data seed 101",
        ),
        (
            {"datasets": {"mh": {"preset": "mh", "n_demos": 6, "per_seed": True, "heldout_demos": 4}}},
            None,  # the default held-out seed, data seed + 1000, is the tuning grid's own draw at 1000
        ),
        (
            {
                "datasets": {
                    "mh": {"preset": "mh", "per_seed": True, "heldout_demos": 4, "heldout_seed": 5100}
                }
            },
            "held-out seed 5100",
        ),
        ({"eval_seed": 7100}, "eval_seed: 7100"),
    ],
)
def test_a_test_grid_that_shares_a_draw_with_its_tuning_grid_is_refused(tmp_path, change, needle):
    tune_data = {**TUNE, "datasets": {"mh": {**TUNE["datasets"]["mh"]}}}
    if needle is None:  # both grids on the default held-out seed
        tune_data["datasets"]["mh"].pop("heldout_seed")
        needle = "held-out seed 1000"
    (tmp_path / "tune.toml").write_text(_toml(tune_data))
    (tmp_path / "test.toml").write_text(_toml({**TEST, **change}))
    with pytest.raises(ConfigError, match=needle) as err:
        load_grid(tmp_path / "test.toml")
    assert str(err.value).startswith(str(tmp_path / "test.toml")) and "\n" not in str(err.value)


def test_tune_and_test_grids_that_draw_apart_load_and_each_seed_has_its_own_data():
    tune, test = grid_from_dict(TUNE), grid_from_dict({**TEST, "tune": "t.toml"})
    check_apart(test, tune)
    spec = tune.datasets["mh"]
    assert [spec.data_seed_of(s) for s in tune.seeds] == [100, 101] and spec.heldout_data_seed == 5100
    assert [c.path for c in tune.cells()[:4]] == [
        "mh/standard/phirl/seed100",
        "mh/standard/phirl/seed101",
        "mh/standard/airl/seed100",
        "mh/standard/airl/seed101",
    ]
    assert tune.run_config(tune.cells()[0], "d", "a").reward.kind == "f"


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (
            {"search": {"phirl": SEARCH, "airl": {"top": {"reward": "f_neg_top"}}}},
            "same number.*phirl 2, airl 1",
        ),
        ({"phase": "probe"}, "phase: must be one of"),
        ({"phase": ""}, "search: a tuning grid"),
        ({"select": ["luck"]}, "select"),
        ({"search": {"phirl": SEARCH, "nope": SEARCH}}, "search.nope: not a method"),
        ({"search": {"phirl": {"x": {"reward": "nice"}}}}, "search.phirl.x: reward must be one of"),
        ({"search": {"phirl": {"x": {"seed": 4}}}}, "search.phirl.x.seed: set by the grid"),
        ({"variants": {"v": {"reward": "f"}}}, "variants: a tuning grid's columns are its search space"),
    ],
)
def test_a_tuning_grid_gives_every_method_the_same_budget_and_a_rule(change, needle):
    with pytest.raises(ConfigError, match=needle):
        grid_from_dict({**TUNE, **change}, source="g.toml")


def test_a_test_grid_names_its_tuning_grid_and_runs_as_committed(tmp_path):
    from phirl_gym.sweep.options import grid_from_options

    with pytest.raises(ConfigError, match="tune: a test grid"):
        grid_from_dict({k: v for k, v in TEST.items() if k != "tune"})
    (tmp_path / "tune.toml").write_text(_toml(TUNE))
    (tmp_path / "test.toml").write_text(_toml(TEST))
    with pytest.raises(ConfigError, match="--seeds: a test grid runs as it was committed"):
        grid_from_options(str(tmp_path / "test.toml"), seeds="300")


# --- the pre-registered test -----------------------------------------------------------------------------


def _git(repo, *args):
    subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True)


def _repo(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    _git(repo, "config", "user.email", "t@t")
    _git(repo, "config", "user.name", "t")
    (repo / "tune.toml").write_text(_toml(TUNE))
    (repo / "test.toml").write_text(_toml(TEST))
    return repo


def test_a_test_grid_runs_only_committed_in_a_clean_checkout_at_one_commit(tmp_path):
    from phirl_gym.sweep.prereg import preregistration

    repo, out = _repo(tmp_path), tmp_path / "out"
    with pytest.raises(ConfigError, match="ls-files"):  # not committed
        preregistration(repo / "test.toml", out)
    _git(repo, "add", ".")
    _git(repo, "commit", "-qm", "grids")
    (repo / "tune.toml").write_text(_toml({**TUNE, "timesteps": 5}))  # a tracked file changed
    with pytest.raises(ConfigError, match="uncommitted changes"):
        preregistration(repo / "test.toml", out)
    _git(repo, "checkout", "-q", "tune.toml")
    head = preregistration(repo / "test.toml", out)
    record = json.loads((out / "preregistration.json").read_text())
    assert record["code_commit"] == head == record["grid_commit"]
    (repo / "code.py").write_text("x = 1\n")
    _git(repo, "add", ".")
    _git(repo, "commit", "-qm", "code")
    with pytest.raises(ConfigError, match="ran at commit"):  # a resume from another commit
        preregistration(repo / "test.toml", out)
    with pytest.raises(ConfigError, match="committed grid file"):
        preregistration(None, out)


def _fake_cell(grid, root, cell, files, success, commit, **change):
    """A finished cell as run_cell leaves it, with the grid's resolved config (plus ``change``)."""
    from phirl_gym.train import resolve

    run = root / cell.path
    run.mkdir(parents=True)
    config = resolve(grid.run_config(cell, files["dataset"], files["annotations"]))
    (run / "config.json").write_text(RunConfig.of(**{**config.flat(), **change}).to_json())
    final = {"episodes": 10, "success_count": int(10 * success), "success_rate": success}
    final.update(success_at_end_rate=success / 2, env_reward_mean=100 * success)
    curve = {"timesteps": [0, 300], "success_rate": [0.0, success], "success_at_end_rate": [0.0, success / 2]}
    (run / "cell.json").write_text(
        json.dumps({"final": final, "curve": curve, "commit": commit, "seconds": 1})
    )


def _files(grid, root):

    (root / "data").mkdir(parents=True)
    files = {
        grid.files_key(c): {
            "dataset": f"/x/{c.dataset}_data{c.seed}.hdf5",
            "annotations": f"/x/{c.seed}.json",
        }
        for c in grid.cells()
    }
    (root / "data" / "files.json").write_text(json.dumps(files))
    return files


def test_the_test_report_refuses_a_cell_not_run_as_registered(tmp_path):
    from phirl_gym.sweep import write_report

    grid, root = grid_from_dict({**TEST, "methods": ["phirl", "airl"]}), tmp_path / "test"
    files = _files(grid, root)
    (root / "preregistration.json").write_text(json.dumps({"grid_commit": "abc", "code_commit": "abc"}))
    changed = {("airl", 201): {"reward": "f"}, ("phirl", 201): {"dataset": "/x/mh_data999.hdf5"}}
    for cell in grid.cells():
        commit = "old" if (cell.method, cell.seed) == ("airl", 200) else "abc"
        key = (cell.method, cell.seed)
        _fake_cell(grid, root, cell, files[grid.files_key(cell)], 0.8, commit, **changed.get(key, {}))
    report = write_report(grid, root)
    assert set(report["refused"]) == {"mh/airl/seed200", "mh/airl/seed201", "mh/phirl/seed201"}
    assert "commit old" in report["refused"]["mh/airl/seed200"]
    assert "reward is 'f'" in report["refused"]["mh/airl/seed201"]
    assert "dataset is 'mh_data999.hdf5'" in report["refused"]["mh/phirl/seed201"]
    assert report["groups"]["mh/phirl"]["seeds"] == 1 and "mh/airl" not in report["groups"]
    text = (root / "report.md").read_text()
    assert "committed at abc" in text and "## Refused cells" in text


def test_a_test_report_adds_the_contrasts_its_grid_states_beside_the_phirl_comparisons(tmp_path):
    from phirl_gym.sweep import write_report

    variants = {
        "ranked": {"methods": ["bc"], "bc_demos": "ranked", "bc_keep": 0.5, "shape_warmup": 5},
        "shortest": {"methods": ["bc"], "bc_demos": "shortest", "bc_keep": 0.5},
        "plain": {"methods": ["phirl"]},
    }
    contrasts = [["ranked", "shortest"]]
    grid, root = grid_from_dict({**TEST, "variants": variants, "contrasts": contrasts}), tmp_path / "test"
    files = _files(grid, root)
    (root / "preregistration.json").write_text(json.dumps({"grid_commit": "abc", "code_commit": "abc"}))
    success = {"ranked": 0.8, "shortest": 0.6, "plain": 0.4}
    for cell in grid.cells():
        _fake_cell(grid, root, cell, files[grid.files_key(cell)], success[cell.variant], "abc")
    report = write_report(grid, root)
    assert set(report["comparisons"]) == {
        "mh/plain/phirl vs mh/ranked/bc",
        "mh/plain/phirl vs mh/shortest/bc",
        "mh/ranked/bc vs mh/shortest/bc",  # the stated contrast; bc against bc is no PHIRL pair
    }
    pair = report["comparisons"]["mh/ranked/bc vs mh/shortest/bc"]["final_success"]
    assert pair["difference"] == pytest.approx(0.2)


@pytest.mark.parametrize(
    ("contrasts", "needle"),
    [
        ([["ranked"]], r"contrasts\[0\]: a pair of two different variants"),
        ([["ranked", "ranked"]], r"contrasts\[0\]: a pair of two different variants"),
        ([["ranked", "nope"]], r"contrasts\[0\]: 'nope' is not a variant"),
        ([["ranked", "both"]], r"contrasts\[0\]: variant 'both' runs more than one method"),
    ],
)
def test_a_bad_contrast_is_refused_by_its_place(contrasts, needle):
    variants = {"ranked": {"methods": ["airl"]}, "both": {"methods": ["phirl", "airl"]}}
    with pytest.raises(ConfigError, match=needle):
        grid_from_dict({**TEST, "variants": variants, "contrasts": contrasts})


def test_the_tuning_report_ranks_each_method_s_configurations_by_the_grid_s_rule(tmp_path):
    from phirl_gym.sweep import write_report

    grid, root = grid_from_dict(TUNE), tmp_path / "tune"
    files = _files(grid, root)
    success = {
        ("phirl", "standard"): 0.4,
        ("phirl", "top"): 0.8,
        ("airl", "standard"): 0.6,
        ("airl", "top"): 0.2,
    }
    for cell in grid.cells():
        _fake_cell(grid, root, cell, files[grid.files_key(cell)], success[cell.method, cell.variant], None)
    report = write_report(grid, root)
    assert (
        report["tuning"]["mh/phirl"]["winner"] == "top"
        and report["tuning"]["mh/airl"]["winner"] == "standard"
    )
    assert report["tuning"]["mh/phirl"]["winner_fields"] == {"reward": "f_neg_top"}
    assert [r["config"] for r in report["tuning"]["mh/airl"]["ranking"]] == ["standard", "top"]
    top = report["groups"]["mh/top/phirl"]
    assert top["success_at_end"] == pytest.approx(0.4) and top["ci95"]["success_at_end"] == [0.4, 0.4]
    pair = report["comparisons"]["mh/top/phirl vs mh/standard/airl"]["final_success"]
    assert pair["difference"] == pytest.approx(0.2) and pair["welch_p"] == 0.0
    assert "winner: **top**" in (root / "report.md").read_text()


# --- statistics over seeds -------------------------------------------------------------------------------


def test_the_bootstrap_interval_is_the_percentiles_of_the_resampled_seed_means():
    from phirl_gym.sweep.seed_stats import bootstrap_ci, difference_ci, welch_p

    values = [0.1, 0.4, 0.5, 0.9]
    # every resample of the four seeds is equally likely: the exact distribution of the resampled mean
    means = np.sort([np.mean(s) for s in itertools.product(values, repeat=len(values))])
    exact = np.percentile(means, [2.5, 97.5])
    assert bootstrap_ci(values) == pytest.approx(exact, abs=0.026)  # one step of the lattice of means
    assert bootstrap_ci([0.5]) is None and bootstrap_ci([0.3, 0.3]) == [0.3, 0.3]
    low, high = difference_ci(values, [0.0, 0.1, 0.2])
    assert low < np.mean(values) - 0.1 < high and high - low < 0.8
    assert welch_p(values, [0.0, 0.1, 0.2]) == pytest.approx(
        __import__("scipy").stats.ttest_ind(values, [0.0, 0.1, 0.2], equal_var=False).pvalue
    )


# --- GAIL off-policy (DAC): a discriminator of states and actions -----------------------------------------


def test_gail_resolves_to_a_state_action_discriminator_and_refuses_ending_at_success():
    config = RunConfig.of(env="lift", dataset="d.hdf5", method="gail").resolved()
    assert (
        config.reward.kind,
        config.reward.disc_log_pi,
        config.demos.bc_demos,
        config.demos.shape_warmup,
    ) == (
        "gail",
        "none",
        "all",
        0,
    )
    trainer = config.trainer_config()
    assert (
        not trainer.shaping_enabled and not trainer.disc_sees_potential and not trainer.disc_trains_potential
    )
    with pytest.raises(ConfigError, match="terminate_on_success: method gail"):
        RunConfig.of(dataset="d.hdf5", method="gail", terminate_on_success=True).validate()
    with pytest.raises(ConfigError, match="reward: 'gail' is method gail's"):
        RunConfig.of(dataset="d.hdf5", annotations="a.json", reward="gail").validate()


def test_gail_learns_a_reward_of_states_and_actions_that_pays_the_demos_actions(tiny_data, tmp_path):
    import gymnasium as gym

    from phirl_gym import RewardNet
    from phirl_gym.expert import load_demonstrations
    from phirl_gym.train import train
    from phirl_gym.wrappers import ACTION_KEY, PHIRLReward, learned_reward

    data, _ = tiny_data
    fields = {
        "dataset": str(data),
        "method": "gail",
        "timesteps": 800,
        "eval_every": 0,
        "checkpoint_every": 0,
    }
    run = train(RunConfig.from_dict(fields), tmp_path / "gail", progress=False)
    net = RewardNet.load(run / "reward.safetensors")
    demos = load_demonstrations("phirl_gym/PointLift-v0", data).expert
    assert net.obs_dim == demos.obs.shape[1] + demos.actions.shape[1] and net.obs_keys[-1] == ACTION_KEY
    random = np.random.default_rng(0).uniform(-1, 1, demos.actions.shape).astype(np.float32)
    paid = [
        learned_reward(net, "gail", demos.obs, demos.next_obs, demos.terminated, actions).mean()
        for actions in (demos.actions, random)
    ]
    assert min(paid) >= 0 and paid[0] > paid[1]  # −log(1 − D): the demos' own actions pay more
    env = PHIRLReward(gym.make("phirl_gym/PointLift-v0"), run)  # the wrapper hands it the actions too
    env.reset(seed=0)
    _, reward, *_ = env.step(env.action_space.sample())
    assert env.reward_kind == "gail" and reward >= 0
    with pytest.raises(Exception, match="no actions were given"):
        learned_reward(net, "gail", demos.obs, demos.next_obs, demos.terminated)


def _winner_grids(tmp_path, variant, tuning):
    (tmp_path / "tune.toml").write_text(_toml(TUNE))
    if tuning is not None:
        (tmp_path / "report.json").write_text(json.dumps({"tuning": tuning}))
    (tmp_path / "test.toml").write_text(_toml({**TEST, "variants": {"airl_tuned": variant}}))
    return tmp_path / "test.toml"


WON = {"mh/airl": {"winner": "top", "winner_fields": {"reward": "f_neg_top"}}}


@pytest.mark.parametrize(
    ("variant", "tuning", "needle"),
    [
        ({"methods": ["airl"], "winner": "mh/airl", "reward": "f_neg_top", "bc_demos": "all"}, WON, None),
        ({"methods": ["airl"], "winner": "mh/airl"}, WON, "airl_tuned.reward: the winner 'top' of mh/airl"),
        ({"methods": ["airl"], "winner": "mh/airl", "reward": "f"}, WON, "sets 'f_neg_top', the variant 'f'"),
        ({"methods": ["phirl"], "winner": "mh/airl", "reward": "f_neg_top"}, WON, "must be \\['airl'\\]"),
        ({"methods": ["airl"], "winner": "mh/airl", "reward": "f_neg_top"}, None, "report.json is unread"),
        (
            {"methods": ["airl"], "winner": "mh/airl", "reward": "f_neg_top"},
            {"mh/airl": {"winner": None, "winner_fields": None}},
            "names no winner for 'mh/airl'",
        ),
    ],
)
def test_a_test_variant_repeats_its_tuning_winner_field_for_field(tmp_path, variant, tuning, needle):
    path = _winner_grids(tmp_path, variant, tuning)
    if needle is None:
        grid = load_grid(path)
        cell = next(c for c in grid.cells() if c.variant == "airl_tuned")
        assert grid.overrides(cell) == {"reward": "f_neg_top", "bc_demos": "all"}  # "winner" is no field
        return
    with pytest.raises(ConfigError, match=needle) as err:
        load_grid(path)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)
