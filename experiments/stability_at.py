"""Strict stability of a sweep's groups, counting only the evaluations at multiples of a step interval.

A sweep evaluated every 500 steps has twice the chances to dip below 0.8 in the last third as one
evaluated every 1000 (the default); this counts both alike. A seed is stable when every counted
evaluation from two thirds of its run on reached 0.8.

    python experiments/stability_at.py results/pointlift_defaults --every 1000
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

THRESHOLD = 0.8


def last_third_minimum(curve: Path, every: int) -> float:
    """The lowest success of the counted evaluations in the last third of one run."""
    with curve.open() as f:
        rows = [(int(r["timesteps"]), float(r["success_rate"])) for r in csv.DictReader(f)]
    end = max(t for t, _ in rows)
    counted = [s for t, s in rows if t % every == 0 and t >= 2 * end / 3]
    return min(counted)


def main() -> None:
    """Print each group's stable seeds and last-third minima."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", type=Path, help="a phirl sweep folder")
    parser.add_argument("--every", type=int, default=1000, help="count evaluations at multiples of this")
    args = parser.parse_args()
    minima: dict[str, list[float]] = defaultdict(list)
    for cell in sorted(args.sweep.glob("**/seed*/cell.json")):  # dataset/[variant/]method/seedN
        group = cell.parent.parent.relative_to(args.sweep).as_posix()
        minima[group].append(last_third_minimum(cell.parent / "eval_curve.csv", args.every))
    for group, values in minima.items():
        stable = sum(v >= THRESHOLD for v in values)
        print(f"{group}: stable {stable}/{len(values)}, last-third minima {values}")


if __name__ == "__main__":
    main()
