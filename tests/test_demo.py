from rich.console import Console

from phirl_gym.demo import run_core_demo


def test_core_demo_learns_a_potential_that_tracks_progress():
    result = run_core_demo(rounds=150, seed=1, console=Console(quiet=True))
    assert result["spearman_potential_vs_progress"] > 0.3
