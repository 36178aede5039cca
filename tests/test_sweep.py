"""`phirl sweep`: grids checked by field, cells run on Ray and resumed, failures kept apart, a report."""

import json
import os

import pytest

from phirl_gym.cli import main
from phirl_gym.errors import ConfigError
from phirl_gym.sweep import load_grid, run_sweep, write_report
from phirl_gym.sweep.grid import grid_from_dict
from phirl_gym.sweep.options import grid_from_options, parse_seeds
from phirl_gym.sweep.runner import run_cell

TINY = {
    "env": "pointlift",
    "timesteps": 600,
    "episodes": 3,
    "seeds": [0],
    "methods": ["phirl", "airl"],
    "datasets": {"ph": {"preset": "ph", "n_demos": 6, "heldout_demos": 6}},
    "config": {"eval_every": 300, "checkpoint_every": 300, "algo_kwargs": {"learning_starts": 200}},
}


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"seeds": []}, "seeds"),
        ({"timestep": 5}, "timestep"),
        ({"timesteps": "many"}, "timesteps"),
        ({"datasets": {}}, "datasets"),
        ({"datasets": {"x": {"preset": "zz"}}}, "datasets.x.preset"),
        ({"datasets": {"x": {"n_demos": 5}}}, "datasets.x"),
        ({"datasets": {"x": {"preset": "ph", "fraction": 2.0}}}, "datasets.x.fraction"),
        ({"datasets": {"x": {"preset": "ph", "demos": 5}}}, "datasets.x.demos"),
        ({"datasets": {"x": {"preset": "ph", "heldout_preset": "zz", "heldout_demos": 3}}}, "heldout_preset"),
        ({"datasets": {"x": {"preset": "ph", "heldout_preset": "mh"}}}, "datasets.x.heldout_preset"),
        ({"config": {"seed": 3}}, "config.seed"),
        ({"config": {"eval_every": "often"}}, "config.eval_every"),
        ({"variants": {"v": {"disc_log_pi": "sometimes"}}}, "disc_log_pi"),
        ({"methods": ["nope"]}, "method"),
        ({"config": {"trainer": {"disc_lr": -1.0}}}, "trainer: disc_lr must be a positive number"),
        (
            {"variants": {"v": {"trainer": {"disc_sees_potential": False, "disc_trains_potential": True}}}},
            "disc_trains_potential needs disc_sees_potential",
        ),
    ],
)
def test_bad_grids_are_refused_by_field(change, needle):
    with pytest.raises(ConfigError, match=needle) as err:
        grid_from_dict({**TINY, **change}, source="g.toml")
    assert str(err.value).startswith("g.toml: ") and "\n" not in str(err.value)


def test_datasets_naming_one_held_out_preset_share_its_files(tmp_path):
    import h5py

    from phirl_gym.sweep.runner import prepare_datasets

    held = {"heldout_demos": 6, "heldout_preset": "mh"}
    datasets = {"ph": {"preset": "ph", "n_demos": 3, **held}, "mh": {"preset": "mh", "n_demos": 6, **held}}
    files = prepare_datasets(grid_from_dict({**TINY, "datasets": datasets}), tmp_path, say=lambda _: None)
    assert files["ph"].heldout_dataset == files["mh"].heldout_dataset
    with h5py.File(files["ph"].heldout_dataset) as f:
        assert "worse" in f["mask"]  # MH's operators, though the dataset is PH
    with h5py.File(files["ph"].dataset) as f:
        assert "worse" not in f["mask"]


def test_a_bad_grid_file_is_one_line_naming_the_file(tmp_path, capsys):
    bad = tmp_path / "g.toml"
    bad.write_text('timesteps = "x"\n[datasets.ph]\npreset = "ph"\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err and "timesteps" in err
    broken = tmp_path / "broken.toml"
    broken.write_text("timesteps = = 3")
    assert main(["sweep", str(broken)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_a_report_of_a_folder_that_is_not_there_is_one_line(tmp_path, capsys):
    missing = tmp_path / "nowhere"
    assert main(["sweep", "--datasets", "ph:6", "--out", str(missing), "--report-only"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"phirl sweep: error: --out: {missing} is not a sweep folder (nothing to report)"
    assert not missing.exists()


def test_flags_build_or_override_a_grid(tmp_path):
    grid = grid_from_options(None, datasets="ph:25,lq:40", methods="phirl", seeds="0-4", timesteps=100)
    assert set(grid.datasets) == {"ph", "lq"} and grid.datasets["lq"].n_demos == 40
    assert grid.seeds == [0, 1, 2, 3, 4] and grid.methods == ["phirl"] and grid.timesteps == 100
    file = tmp_path / "g.json"
    file.write_text(json.dumps(TINY))
    assert load_grid(file, {"seeds": [3]}).seeds == [3]
    assert parse_seeds("1,4") == [1, 4]
    with pytest.raises(ConfigError, match="--seeds"):
        parse_seeds("a-b")


@pytest.mark.slow
def test_a_sweep_runs_resumes_reports_and_survives_a_dead_worker(tmp_path):
    def die_on_airl(config, run_dir, episodes, files):  # nested: Ray ships it by value to its workers
        if config["method"] == "airl":
            os._exit(1)  # the worker process dies, as on a segfault or an OOM kill
        return run_cell(config, run_dir, episodes, files)

    grid = grid_from_dict(TINY)
    out = tmp_path / "sweep"
    status = run_sweep(grid, out, workers=2, cell_fn=die_on_airl, say=lambda _: None)
    assert {cell.method: s for cell, s in status.items()} == {"phirl": "done", "airl": "failed"}
    assert (out / "ph/airl/seed0/failed.json").exists()
    cell = json.loads((out / "ph/phirl/seed0/cell.json").read_text())
    assert cell["final"]["episodes"] == 3 and cell["curve"]["timesteps"] == [0, 300, 600]
    assert cell["alignment"]["demos"] == 6  # the held-out set, every demo annotated
    assert -1 <= cell["alignment"]["segment_rho_oracle"] <= 1  # its states replayed for the oracle
    assert not list((out / "ph/phirl/seed0").glob("checkpoint*"))  # a finished cell keeps no checkpoint
    report = write_report(grid, out)
    assert report["groups"]["ph/phirl"]["seeds"] == 1 and report["groups"]["ph/airl"]["failed"] == 1
    oracle = report["groups"]["ph/phirl"]["segment_rho_oracle"]
    assert oracle == cell["alignment"]["segment_rho_oracle"]
    text = (out / "report.md").read_text()
    assert "ph/phirl" in text and "(+1 failed)" in text and "best-of-run" in text
    assert "segment ρ (labels / oracle)" in text and f"/ {oracle:.2f} |" in text
    assert (out / "curves_ph.png").read_bytes()[:4] == b"\x89PNG"

    again = run_sweep(grid, out, workers=2, say=lambda _: None)  # the finished cell kept, the failed rerun
    assert {cell.method: s for cell, s in again.items()} == {"phirl": "skipped", "airl": "done"}
    pairs = write_report(grid, out)["pairs"]
    assert set(pairs) == {"ph"} and 0.0 <= pairs["ph"]["success_p"] <= 1.0
    text = (out / "report.md").read_text()
    assert "success at end" in text and "Welch p (episodes)" in text


def test_welch_over_episodes_pools_every_seed_s_episodes():
    from phirl_gym.sweep.report import _welch_over_episodes

    a, b = {"successes": 45, "episodes": 50}, {"successes": 30, "episodes": 50}
    assert _welch_over_episodes(a, b) < 0.001
    assert _welch_over_episodes(a, {"successes": 44, "episodes": 50}) > 0.5
    assert _welch_over_episodes({"successes": 50, "episodes": 50}, {"successes": 0, "episodes": 50}) == 0.0


@pytest.mark.slow
def test_ctrl_c_keeps_every_finished_cell_and_a_rerun_continues(tmp_path):
    release = tmp_path / "release"

    def quick_or_stuck(config, run_dir, episodes, files):  # nested: Ray ships it by value
        import json as json_
        import time
        from pathlib import Path

        if config["method"] == "airl" and not release.exists():
            time.sleep(600)  # still running when the user presses Ctrl-C
        result = {"final": {"success_count": 1, "episodes": 1}, "seconds": 0.0}
        Path(run_dir).mkdir(parents=True, exist_ok=True)
        (Path(run_dir) / "cell.json").write_text(json_.dumps(result))
        return result

    def press_ctrl_c_after_a_cell(line):
        lines.append(line)
        if "final policy" in line:
            raise KeyboardInterrupt

    grid = grid_from_dict({**TINY, "datasets": {"ph": {"preset": "ph", "n_demos": 3}}})
    out, lines = tmp_path / "s", []
    with pytest.raises(KeyboardInterrupt):
        run_sweep(grid, out, workers=2, cell_fn=quick_or_stuck, say=press_ctrl_c_after_a_cell)
    assert "interrupted" in lines[-1] and (out / "ph/phirl/seed0/cell.json").exists()
    assert not (out / "ph/airl/seed0/cell.json").exists()
    release.touch()
    again = run_sweep(grid, out, workers=2, cell_fn=quick_or_stuck, say=lambda _: None)
    assert {cell.method: s for cell, s in again.items()} == {"phirl": "skipped", "airl": "done"}


@pytest.mark.parametrize(
    ("at_end", "final", "gain", "holds"),
    [
        ([0.4, 0.6, 0.5], 0.38, -0.02, True),  # 1 of 50 below the clone; the last third 0.5 >= 0.8 * 0.6
        ([0.4, 0.9, 0.6], 0.30, -0.10, False),  # below the clone; the last third 0.6 < 0.8 * 0.9
        ([0.0, 0.0, 0.0], 0.00, 0.0, True),  # nothing to lose
    ],
)
def test_a_run_is_scored_against_the_clone_it_started_from(at_end, final, gain, holds):
    from phirl_gym.sweep.seed_stats import from_clone

    curve = {"timesteps": [0, 5000, 10000], "success_rate": [0.9] * 3, "success_at_end_rate": at_end}
    result = from_clone({"final": {"success_at_end_rate": final}, "curve": curve})
    assert result["clone_at_end"] == at_end[0] and result["holds_best"] is holds
    assert result["from_clone"] == pytest.approx(gain)
    alone = {"final": {"success_at_end_rate": 0.5}, "curve": {"timesteps": [0], "success_at_end_rate": [0.5]}}
    assert set(from_clone(alone).values()) == {None}
    kept = from_clone(
        {"final": {"success_at_end_rate": final}, "curve": curve, "clone": {"success_at_end_rate": 0.3}}
    )
    assert kept["clone_at_end"] == 0.3 and kept["clone_as_final"] and not result["clone_as_final"]
    assert kept["from_clone"] == pytest.approx(final - 0.3)


def test_the_report_says_which_part_of_the_segment_returns_follows_progress():
    from phirl_gym.sweep.report import _parts_table
    from phirl_gym.sweep.seed_stats import group_stats, seed_stats

    final = {"success_rate": 1.0, "success_count": 3, "episodes": 3, "env_reward_mean": 1.0}
    parts = {"g": {"spread": 6.0, "rho_oracle": 0.3}, "potential": {"spread": 1.5, "rho_oracle": 0.8}}
    cell = {"final": final, "curve": {"timesteps": [0], "success_rate": [1.0]}}
    seeds = [seed_stats({**cell, "alignment": {"segment_rho_oracle": 0.5, "parts": parts}})] * 2
    group = group_stats(seeds, failed=0)
    assert group["g_over_potential_spread"] == 4.0 and group["potential_part_rho_oracle"] == 0.8
    assert "| mh/phirl | 0.50 | 0.80 | 0.30 | 4.0 |" in _parts_table({"mh/phirl": group})
    assert _parts_table({"mh/bc": group_stats([seed_stats(cell)], failed=0)}) == []


def test_a_cell_that_starts_from_a_clone_evaluates_it_on_the_final_policy_s_episodes(tiny_data, tmp_path):
    from phirl_gym.settings import RunConfig
    from phirl_gym.sweep.runner import Files, run_cell

    data, ann = tiny_data
    fields = {"env": "pointlift", "dataset": str(data), "timesteps": 300, "eval_every": 0, "bc_steps": 50}
    config = RunConfig.of(**fields, method="airl", annotations=str(ann))
    result = run_cell(
        config.resolved().flat(), str(tmp_path / "cell"), 3, Files(str(data), str(ann)), 4, "tune"
    )
    assert result["clone"]["episodes"] == 3 and set(result["clone"]) == set(result["final"])
    assert not (tmp_path / "cell" / "clone.safetensors").exists()  # a tuning cell keeps only its reward
    bare = RunConfig.of(**{**fields, "bc_steps": 0}, method="airl", annotations=str(ann))
    assert "clone" not in run_cell(
        bare.resolved().flat(), str(tmp_path / "bare"), 3, Files(str(data), str(ann))
    )


def test_the_report_says_how_many_seeds_kept_their_clone():
    from phirl_gym.sweep.report import _clone_table
    from phirl_gym.sweep.seed_stats import group_stats, seed_stats

    def cell(clone: float, final: float) -> dict:
        final_fields = {"success_rate": 1.0, "success_count": 50, "episodes": 50, "env_reward_mean": 1.0}
        curve = {"timesteps": [0, 10], "success_rate": [1.0, 1.0], "success_at_end_rate": [clone, final]}
        return seed_stats({"final": {**final_fields, "success_at_end_rate": final}, "curve": curve})

    group = group_stats([cell(0.5, 0.46), cell(0.5, 0.3), cell(0.2, 0.8)], failed=0)
    assert group["seeds_not_below_clone"] == 2 and group["clone_seeds"] == 3
    assert group["from_clone"] == pytest.approx((-0.04 - 0.2 + 0.6) / 3)
    assert group["seeds_holding_best"] == 2  # the second ends at 0.3, below 0.8 of its best 0.5
    row = next(line for line in _clone_table({"mh/phirl": group}) if line.startswith("| mh/phirl"))
    assert "| 2/3 | 2/3 |" in row
    assert _clone_table({"mh/bc": group_stats([], failed=1)}) == []


def test_seed_statistics_of_a_curve_that_rises_drops_and_recovers():
    from phirl_gym.sweep.seed_stats import seed_stats

    final = {"success_rate": 1.0, "success_count": 3, "episodes": 3, "env_reward_mean": 1.0}
    curve = {"timesteps": [1, 2, 3, 4, 5, 6], "success_rate": [0.0, 0.9, 0.2, 1.0, 0.8, 1.0]}
    stats = seed_stats({"final": final, "curve": curve})
    assert stats["steps_to_solved"] == 2 and stats["held_after_solved"] == pytest.approx(0.78)
    assert stats["stable"] and stats["best_of_run"] == 1.0
    never = seed_stats({"final": final, "curve": {"timesteps": [1, 2], "success_rate": [0.1, 0.5]}})
    assert never["steps_to_solved"] is None and never["held_after_solved"] is None and not never["stable"]


def _finished_cell(run, success):
    """A finished cell's files as run_cell leaves them (a clone evaluated, the alignment split in parts)."""
    run.mkdir(parents=True)
    final = {"episodes": 3, "success_count": 3, "success_rate": success, "env_reward_mean": 1.0}
    parts = {"g": {"spread": 6.0, "rho_oracle": 0.3}, "potential": {"spread": 1.5, "rho_oracle": 0.8}}
    cell = {
        "final": final,
        "curve": {"timesteps": [0, 300], "success_rate": [0.0, success]},
        "clone": {**final, "success_rate": 0.0},
        "alignment": {"segment_rho": 0.5, "parts": parts},
        "seconds": 12.5,
    }
    (run / "cell.json").write_text(json.dumps(cell))
    (run / "eval.json").write_text(json.dumps({**final, "seed": 0, "episode_successes": [True] * 3}))
    (run / "eval_curve.csv").write_text(f"timesteps,success_rate\n0,0.0\n300,{success}\n")
    (run / "reward.safetensors").write_bytes(b"weights")


def test_a_finished_probe_compacts_to_its_report_and_two_tables(tmp_path, capsys):
    import csv

    grid_file, out = tmp_path / "grid.json", tmp_path / "probe"
    grid_file.write_text(json.dumps(TINY))
    _finished_cell(out / "ph/phirl/seed0", 1.0)
    (out / "data").mkdir()
    (out / "data" / "ph_data0.hdf5").write_bytes(b"demos")
    args = ["sweep", str(grid_file), "--out", str(out), "--report-only", "--compact"]
    assert main(args) == 2  # the AIRL cell has not finished: nothing is removed
    assert "--compact: 1 cells have not finished (first: ph/airl/seed0)" in capsys.readouterr().err
    assert (out / "ph/phirl/seed0/cell.json").exists() and (out / "data").exists()
    _finished_cell(out / "ph/airl/seed0", 0.5)
    (out / "curves_ph.png").write_bytes(b"\x89PNG")
    assert main(args) == 0
    assert sorted(p.name for p in out.iterdir()) == ["cells.csv", "curves.csv", "report.json", "report.md"]
    assert "![" not in (out / "report.md").read_text()
    with open(out / "cells.csv", newline="") as f:
        cells = {row["cell"]: row for row in csv.DictReader(f)}
    assert set(cells) == {"ph/phirl/seed0", "ph/airl/seed0"}
    row = cells["ph/airl/seed0"]
    assert (row["success_rate"], row["seconds"], row["clone_success_rate"]) == ("0.5", "12.5", "0.0")
    assert row["alignment_parts_g_spread"] == "6.0" and "episode_successes" not in row
    with open(out / "curves.csv", newline="") as f:
        curves = list(csv.DictReader(f))
    assert [(r["cell"], r["timesteps"]) for r in curves][:2] == [
        ("ph/phirl/seed0", "0"),
        ("ph/phirl/seed0", "300"),
    ]


def test_a_test_grid_is_never_compacted(tmp_path):
    from types import SimpleNamespace

    from phirl_gym.sweep.tables import check_compactable

    with pytest.raises(ConfigError, match="a test grid keeps every cell's files"):
        check_compactable(SimpleNamespace(phase="test"), tmp_path, finished=False)
