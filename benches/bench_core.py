"""The Rust backend against the torch backend (on the CPU) on identical work, in one run.

Measures, with runs interleaved and medians reported:
  (a) one full round (one discriminator step + one shaping step) at batch 64, 512 and 2048
      (obs_dim 19, hidden (256, 256)); the shaping step sees 4 demos of batch/4 steps, 10 segments each;
      and the Rust round at batch 512 with the discriminator's gradient penalty against without it;
  (b) reward inference latency for 1 and 16 observations;
  (c) the machine's single-precision GEMM rate (torch.mm, 1024^3, same threads), to state each round
      as a fraction of that peak.

Both go through the same ``phirl_gym.Trainer`` API (the torch backend's time includes moving the
inputs into torch). The Rust core is single-threaded; torch gets the same thread count (``--threads``,
default 1).

Usage: python benches/bench_core.py [--json] [--repeats N] [--threads T]
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

from phirl_gym import AnnotatedDemo, RewardNet, Trainer, TrainerConfig, Transitions

OBS_DIM = 19
HIDDEN = (256, 256)
N_DEMOS = 4
N_SEGMENTS = 10


def mlp_flops_per_row(n_in: int, hidden: tuple[int, ...], backward: bool) -> float:
    """FLOPs of one row through a ReLU MLP: forward, plus weight and input gradients when training."""
    sizes = [n_in, *hidden, 1]
    macs_fwd = sum(a * b for a, b in itertools.pairwise(sizes))
    if not backward:
        return 2.0 * macs_fwd
    macs_dx = sum(a * b for a, b in itertools.pairwise(sizes[1:]))  # no input gradient for layer 0
    return 2.0 * (2 * macs_fwd + macs_dx)


def round_flops(batch: int) -> float:
    """FLOPs of one round: g on 2B rows and h on 4B rows (disc), g on B rows and h on the boundaries."""
    per_row = mlp_flops_per_row(OBS_DIM, HIDDEN, backward=True)
    boundaries = N_DEMOS * (N_SEGMENTS + 1)
    return per_row * (2 * batch + 4 * batch + batch + boundaries)


def make_work(batch: int, rng: np.random.Generator) -> dict[str, object]:
    def transitions() -> tuple[np.ndarray, ...]:
        return (
            rng.standard_normal((batch, OBS_DIM), dtype=np.float32),
            rng.standard_normal((batch, OBS_DIM), dtype=np.float32),
            np.zeros(batch, np.float32),
            rng.standard_normal(batch, dtype=np.float32),
        )

    steps = batch // N_DEMOS
    demos = [
        (
            rng.standard_normal((steps + 1, OBS_DIM), dtype=np.float32),
            np.linspace(0, steps, N_SEGMENTS + 1).astype(np.int64),
            np.sort(rng.uniform(0, 100, N_SEGMENTS + 1)).astype(np.float32),
        )
        for _ in range(N_DEMOS)
    ]
    return {"expert": transitions(), "policy": transitions(), "demos": demos}


def backend_round(backend: str, batch: int, work: dict, grad_penalty: float = 0.0) -> Callable[[], object]:
    config = TrainerConfig(
        hidden=HIDDEN,
        disc_batch_size=batch,
        demos_per_step=N_DEMOS,
        backend=backend,
        grad_penalty=grad_penalty,
    )
    trainer = Trainer(OBS_DIM, config)
    trainer.add_annotated_demos([AnnotatedDemo(*d) for d in work["demos"]])
    expert, policy = Transitions(*work["expert"]), Transitions(*work["policy"])
    indices = list(range(N_DEMOS))

    def run() -> None:
        trainer.discriminator_step(expert, policy)
        trainer.shaping_step(indices)

    return run


def interleaved_medians(
    fns: dict[str, Callable[[], object]], repeats: int, calls: int = 1
) -> dict[str, float]:
    """Median seconds per call of each function, alternating between them every repeat."""
    for fn in fns.values():  # warm-up
        for _ in range(max(3, calls // 10)):
            fn()
    samples: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            for _ in range(calls):
                fn()
            samples[name].append((time.perf_counter() - start) / calls)
    return {k: statistics.median(v) for k, v in samples.items()}


def gemm_gflops(repeats: int = 10, n: int = 1024) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    out = torch.empty(n, n)
    seconds = interleaved_medians({"mm": lambda: torch.mm(a, b, out=out)}, repeats)["mm"]
    return 2.0 * n**3 / seconds / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument("--repeats", type=int, default=15, help="timed repeats per measurement")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the Rust core uses one)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    peak = gemm_gflops()
    result: dict[str, float] = {"threads": args.threads, "gemm_gflops": peak}

    for batch in (64, 512, 2048):
        work = make_work(batch, rng)
        repeats = args.repeats if batch < 2048 else max(5, args.repeats // 2)
        rounds = {backend: backend_round(backend, batch, work) for backend in ("rust", "torch")}
        t = interleaved_medians(rounds, repeats)
        result[f"rust_ms_b{batch}"] = 1e3 * t["rust"]
        result[f"torch_ms_b{batch}"] = 1e3 * t["torch"]
        result[f"speedup_round_b{batch}"] = t["torch"] / t["rust"]
        result[f"peak_fraction_b{batch}"] = round_flops(batch) / t["rust"] / 1e9 / peak

    work = make_work(512, rng)
    penalised = {name: backend_round("rust", 512, work, gp) for name, gp in (("plain", 0.0), ("gp", 1.0))}
    t = interleaved_medians(penalised, args.repeats)
    result["rust_gp_ms_b512"] = 1e3 * t["gp"]
    result["gp_cost_ratio_b512"] = t["gp"] / t["plain"]

    net = RewardNet(OBS_DIM, HIDDEN)
    torch_trainer = Trainer(OBS_DIM, TrainerConfig(hidden=HIDDEN, backend="torch"))
    for n in (1, 16):
        obs = rng.standard_normal((n, OBS_DIM), dtype=np.float32)
        t = interleaved_medians(
            {"rust": lambda obs=obs: net.reward(obs), "torch": lambda obs=obs: torch_trainer.reward(obs)},
            9,
            calls=2000,
        )
        result[f"infer_us_{n}"] = 1e6 * t["rust"]
        result[f"torch_infer_us_{n}"] = 1e6 * t["torch"]

    if args.json:
        print(json.dumps(result))
        return
    print(f"threads: {args.threads}   torch.mm 1024^3 rate: {peak:.1f} GFLOP/s (the peak used below)")
    print(f"{'round':>12} {'rust ms':>9} {'torch ms':>9} {'speedup':>8} {'of peak':>8}")
    for batch in (64, 512, 2048):
        rust, torch_ms = result[f"rust_ms_b{batch}"], result[f"torch_ms_b{batch}"]
        speedup, peak_fraction = result[f"speedup_round_b{batch}"], result[f"peak_fraction_b{batch}"]
        print(f"{'batch ' + str(batch):>12} {rust:9.2f} {torch_ms:9.2f} {speedup:7.2f}x {peak_fraction:8.0%}")
    gp_ms, ratio = result["rust_gp_ms_b512"], result["gp_cost_ratio_b512"]
    print(f"rust round at batch 512 with the gradient penalty: {gp_ms:.2f} ms ({ratio:.2f}x without)")
    for n in (1, 16):
        rust_us, torch_us = result[f"infer_us_{n}"], result[f"torch_infer_us_{n}"]
        print(f"inference of {n:>2} obs: rust {rust_us:.1f} us, torch {torch_us:.1f} us")


if __name__ == "__main__":
    main()
