"""How soon `phirl label` shows a Lift demo: renderer start-up, first frame, whole demo, cached frames.

Records one 300-step Lift episode (random actions) with the project's recorder, then measures a fresh
:class:`phirl_gym.label.frames.FrameRenderer` on it as the server uses it: the env built (before the
address is printed), the whole demo queued for prefetch as a page opens it, then the first frame asked
for (it goes ahead of the prefetch), the last frame, the wait until every frame is rendered, and a
cached frame from memory and from the disk cache of a second renderer.

Usage: python benches/bench_label.py [--json] [--steps 300] [--cameras agentview,frontview]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from phirl_gym.label.frames import DEFAULT_CAMERAS, FrameRenderer, use_osmesa_unless_set


def record_lift_episode(path: Path, steps: int) -> None:
    import gymnasium as gym
    import numpy as np

    from phirl_gym.data.collect import EpisodeRecorder, write_demos

    env = gym.make("phirl_gym/Lift-v0", horizon=steps)
    recorder = EpisodeRecorder(env)
    env.reset(seed=0)
    recorder(None, None, None)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        action = rng.uniform(-1, 1, env.action_space.shape)
        _, reward, _, _, info = env.step(action)
        recorder(action, float(reward), info)
    write_demos(path, [recorder.record("demo_0", env.unwrapped.model_xml(), {})], env.unwrapped.env_args())
    env.close()


def measure(path: Path, cache: Path, cameras: tuple[str, ...]) -> dict[str, float]:
    from phirl_gym.data import read_robomimic

    data = read_robomimic(path)
    start = time.perf_counter()
    frames = FrameRenderer(path, data, cameras, cache_dir=cache)
    frames.wait_ready()
    ready = time.perf_counter()
    n = frames.n_frames("demo_0")
    frames.prefetch("demo_0")
    frames.frame("demo_0", 0)
    first = time.perf_counter()
    frames.frame("demo_0", n - 1)
    last = time.perf_counter()
    for t in range(n):
        frames.frame("demo_0", t)
    every = time.perf_counter()
    frames.frame("demo_0", n // 2)
    memory = time.perf_counter()
    frames.close()
    again = FrameRenderer(path, data, cameras, cache_dir=cache)
    disk_start = time.perf_counter()
    again.frame("demo_0", n // 2)
    disk = time.perf_counter()
    again.close()
    return {
        "frames": n,
        "renderer_ready_s": ready - start,
        "first_frame_s": first - ready,
        "last_frame_s": last - first,
        "whole_demo_s": every - ready,
        "frames_per_s": n / (every - ready),
        "memory_cached_frame_ms": 1e3 * (memory - every),
        "disk_cached_frame_ms": 1e3 * (disk - disk_start),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--cameras", default=",".join(DEFAULT_CAMERAS))
    args = parser.parse_args()
    use_osmesa_unless_set()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "lift.hdf5"
        record_lift_episode(path, args.steps)
        result = measure(path, Path(tmp) / "cache", tuple(args.cameras.split(",")))
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for key, value in result.items():
            print(f"{key:24s} {value:10.3f}")


if __name__ == "__main__":
    main()
