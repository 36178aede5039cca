"""``phirl demo``: the most complete pipeline that exists, on a built-in default.

For now this exercises the Rust reward core on a synthetic reach task: demonstrations move straight to a
goal, the "policy" wanders at random, and 10% of the demos carry progress annotations. PHIRL rounds
(discriminator + progress shaping) run and the learned potential is checked against progress.
"""

from __future__ import annotations

import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table
from scipy import stats

from phirl_gym import AnnotatedDemo, Trainer, TrainerConfig, Transitions

OBS_DIM = 4  # agent x, y and goal x, y


def _reach_demo(rng: np.random.Generator, steps: int = 50) -> np.ndarray:
    """States of one demo moving from a random start to a random goal at a varying speed."""
    start, goal = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
    frac = np.concatenate([[0.0], np.cumsum(rng.gamma(0.5, size=steps))])
    frac = (frac / frac[-1])[:, None]
    agent = start + frac * (goal - start) + rng.normal(0, 0.01, (steps + 1, 2))
    return np.hstack([agent, np.broadcast_to(goal, (steps + 1, 2))]).astype(np.float32)


def _progress(states: np.ndarray) -> np.ndarray:
    """Oracle progress: 100 at the goal, falling linearly with distance (0 at distance 2)."""
    distance = np.linalg.norm(states[:, :2] - states[:, 2:], axis=1)
    return np.clip(100.0 * (1.0 - distance / 2.0), 0.0, 100.0)


def _transitions(demos: list[np.ndarray], log_pi: float) -> Transitions:
    obs = np.concatenate([d[:-1] for d in demos])
    next_obs = np.concatenate([d[1:] for d in demos])
    n = len(obs)
    return Transitions(obs, next_obs, np.zeros(n, np.float32), np.full(n, log_pi, np.float32))


def run_core_demo(rounds: int = 300, seed: int = 0, console: Console | None = None) -> dict[str, float]:
    """Train the reward core on the synthetic task and report how well the reward tracks progress.

    Returns:
        ``spearman_potential_vs_progress`` (rank correlation of the learned potential with oracle
        progress over the states of held-out demos) and the final losses.
    """
    console = console or Console()
    rng = np.random.default_rng(seed)
    demos = [_reach_demo(rng) for _ in range(100)]
    annotated = demos[:10]  # 10% annotated, 10 equal segments each
    trainer = Trainer(OBS_DIM, TrainerConfig(hidden=(64, 64), seed=seed, disc_batch_size=256))
    boundaries = np.linspace(0, 50, 11).astype(np.int64)
    trainer.add_annotated_demos(
        [AnnotatedDemo(d, boundaries, np.round(_progress(d[boundaries]))) for d in annotated]
    )
    expert = _transitions(demos, log_pi=-1.0)
    metrics: dict[str, float] = {}
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("PHIRL rounds", total=rounds)
        for _ in range(rounds):
            wander = [
                np.hstack([rng.uniform(-1, 1, (51, 2)), np.tile(rng.uniform(-1, 1, 2), (51, 1))])
                for _ in range(20)
            ]
            metrics = trainer.train_round(
                expert, _transitions([w.astype(np.float32) for w in wander], log_pi=-1.0)
            )
            bar.advance(task)

    held_out = np.concatenate(demos[50:])
    rho = float(stats.spearmanr(trainer.potential(held_out), _progress(held_out)).statistic)
    table = Table(title="phirl demo: reward core on a synthetic reach task")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for key in ("disc_loss", "disc_acc_expert", "disc_acc_policy", "loss_r", "loss_rr", "loss_phi"):
        table.add_row(key, f"{metrics[key]:.3f}")
    table.add_row("Spearman(potential h, progress), held-out demo states", f"{rho:.3f}")
    console.print(table)
    return {"spearman_potential_vs_progress": rho, **metrics}
