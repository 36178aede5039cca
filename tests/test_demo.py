import json

import pytest
from rich.console import Console

from phirl_gym.demo import DemoSettings, run_demo


@pytest.mark.slow
def test_demo_pipeline_writes_the_comparison_and_plots(tmp_path):
    settings = DemoSettings(out=str(tmp_path / "demo"), ph_demos=5, mh_demos=6, timesteps=1500, episodes=3)
    summary = run_demo(settings, console=Console(quiet=True))
    out = tmp_path / "demo"
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(summary))
    for preset in ("ph", "mh"):
        row = summary["datasets"][preset]
        assert row["phirl"]["episodes"] == 3 and row["airl"]["episodes"] == 3
        assert 0.0 <= row["welch_p"] <= 1.0 and 0.0 <= row["success_p"] <= 1.0
        for name in (f"learning_curves_{preset}.png", f"reward_along_demos_{preset}.png"):
            assert (out / name).read_bytes()[:4] == b"\x89PNG"
        for method in ("phirl", "airl"):
            assert (out / f"{preset}_{method}" / "eval.json").exists()
            selection = (out / f"{preset}_{method}" / "selection.csv").read_text().splitlines()
            assert selection[0] == "timesteps,env_reward_mean,success_rate"
            assert [row.split(",")[0] for row in selection[1:]] == ["1000", "1500"]  # every 1000, and the end
