r"""Write a benchmark test grid from its draft and the tuning report: the tuned rows, field for field.

A draft (``results/benchmark/*/test/grid.draft.toml``, committed with the plan before the tune finished)
is a test grid whose tuned rows are one line each, ``#@ NAME KEY CLONE``: the row ``NAME`` runs the
tuning report's winner of ``KEY`` (``mh/airl``) from the clone ``CLONE`` (``all``, ``shortest`` or
``ranked``; the last two keep half the demos, ``ranked`` after a 200-step warm-up); lines right after
it add settings to the row (a labelled row's ``online_every``, say). The grid written
names the winner (``winner = KEY``) and writes every one of its fields out, which ``phirl sweep`` checks
against the report (``check_winners``) before the grid runs. Commit the grid on its own, then run it::

    python experiments/write_test_grid.py results/benchmark/lift_mh/test/grid.draft.toml \
        results/benchmark/lift_mh/tune/report.json results/benchmark/lift_mh/test/grid.toml
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

#: What each clone adds to a tuned row.
CLONES: dict[str, list[str]] = {
    "all": ['bc_demos = "all"'],
    "shortest": ['bc_demos = "shortest"', "bc_keep = 0.5"],
    "ranked": ['bc_demos = "ranked"', "bc_keep = 0.5", "shape_warmup = 200"],
}


def toml_value(value: Any) -> str:
    """``value`` as a TOML value (inline tables for dicts, ``-inf`` for an unbounded floor)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and math.isinf(value):
        return "-inf" if value < 0 else "inf"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return json.dumps(value)


def tuned_row(name: str, key: str, clone: str, tuning: dict[str, Any]) -> list[str]:
    """The ``[variants.NAME]`` table of the winner of ``key`` from ``clone``."""
    won = tuning.get(key) or {}
    if won.get("winner_fields") is None or clone not in CLONES:
        raise SystemExit(f"#@ {name} {key} {clone}: the report names no winner for {key}, or no such clone")
    method = key.split("/")[1]
    what = "every demo" if clone == "all" else f"the {clone} half"
    return [
        f"# {method.upper()} tuned (the tune's winner {won['winner']!r} of {key}), cloning {what}",
        f"[variants.{name}]",
        f'methods = ["{method}"]',
        f'winner = "{key}"',
        *(f"{k} = {toml_value(v)}" for k, v in won["winner_fields"].items()),
        *CLONES[clone],
    ]


def fill(draft: str, tuning: dict[str, Any]) -> str:
    """The text of the test grid: ``draft`` with each ``#@`` line replaced by its tuned row."""
    lines: list[str] = []
    for line in draft.splitlines():
        if line.startswith("#@ "):
            _, name, key, clone = line.split()
            lines += tuned_row(name, key, clone, tuning)
        else:
            lines.append(line)
    return "\n".join(lines).rstrip("\n") + "\n"


def main() -> None:
    """``write_test_grid.py DRAFT REPORT OUT``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("draft", type=Path)
    parser.add_argument("report", type=Path, help="the tuning grid's report.json")
    parser.add_argument("out", type=Path)
    args = parser.parse_args()
    tuning = json.loads(args.report.read_text())["tuning"]
    args.out.write_text(fill(args.draft.read_text(), tuning))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
