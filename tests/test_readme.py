"""The README's Python quickstart runs as written (on a tiny dataset and a short budget)."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def test_the_readme_python_quickstart_runs(tiny_data, tmp_path):
    from phirl_gym import Trainer, TrainerConfig
    from phirl_gym.expert import load_demonstrations

    data, ann = tiny_data
    reward = tmp_path / "reward.safetensors"
    demos = load_demonstrations("phirl_gym/PointLift-v0", data, ann)
    Trainer(demos.obs_dim, TrainerConfig(), obs_keys=demos.obs_keys).reward_net().save(reward)
    (block,) = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    code = (
        block.replace("phirl_gym/Lift-v0", "phirl_gym/PointLift-v0")
        .replace("runs/mh_phirl/reward.safetensors", str(reward))
        .replace('"data.hdf5"', repr(str(data)))
        .replace('"ann.json"', repr(str(ann)))
        .replace("model.learn(30_000,", "model.learn(600,")
    )
    assert code.count(str(data)) == 1 and "learn(600," in code  # every substitution found its text
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)
    assert namespace["model"].num_timesteps == 600 and namespace["env"].unwrapped is not None
