"""The ``phirl`` command line.

Subcommands:

* ``phirl collect --env lift|pointlift --preset ph|mh|lq --out FILE [--n-demos N] [--seed S] [--workers W]``:
  scripted operators record a robomimic-format dataset (:func:`phirl_gym.data.collect.collect`).
* ``phirl annotate --dataset FILE --out FILE.json [--fraction 0.1] [--segments 10] [--annotators 3]
  [--seed S]``: simulated annotators label a fraction of the demos with progress
  (:func:`phirl_gym.data.annotate.annotate`).
* ``phirl inspect FILE``: summarise a dataset, an annotation file or an annotation folder
  (:func:`phirl_gym.data.inspect.describe`).
* ``phirl train ...``, ``phirl evaluate RUN``, ``phirl compare RUN_A RUN_B``: learn a PHIRL/AIRL reward and
  policy, evaluate it with the paper's protocol, compare two runs (:mod:`phirl_gym.train`,
  :mod:`phirl_gym.evaluate`). ``phirl train``'s options are the run's settings
  (:mod:`phirl_gym.run_flags`: a ``--kebab-case`` flag per scalar setting, and ``--config``).
* ``phirl rollouts RUN --episodes N --out FILE [--seed S] [--deterministic]``: a run's latest policy plays
  episodes, saved as a dataset with simulator states to label (:mod:`phirl_gym.rollouts`); the labelled
  file joins the run with ``phirl train --resume --online-demos FILE LABELS`` (repeatable; also the
  ``online_demos`` field of ``--config``, whose pairs the flags add to).
* ``phirl label --dataset FILE --out FILE.json [--fraction F | --demos D,...] [--segments K] [--annotator
  NAME] [--port P] [--run RUN]``: a local web page where people label progress (:mod:`phirl_gym.label`).
* ``phirl sweep [GRID]``: a grid of runs on Ray, aggregated into a report (:mod:`phirl_gym.sweep`); without a
  grid, the built-in one (``make demo``).
* ``phirl alignment RUN --dataset D --annotations A``: a learned reward's agreement with progress
  (:mod:`phirl_gym.alignment`).

Bad input (a missing or corrupt file, a field out of range, a bad option) ends with one line on stderr
that names the file and the field, and exit code 2; never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from phirl_gym.errors import ConfigError, PhirlError
from phirl_gym.run_files import CLONE_EVAL_FILE, CLONE_FILE
from phirl_gym.run_flags import add_run_config_flags, run_config


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are a single line (exit code 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _train(args: argparse.Namespace) -> int:
    import phirl_gym.train

    config = run_config(args)
    if args.print_config:  # every value the run would use, its preset applied; nothing is trained
        config.validate()
        print(phirl_gym.train.resolve(config).to_json())
        return 0
    _check(args.out is not None, "--out", "required (the run directory), unless --print-config")
    run = phirl_gym.train.train(config, args.out, resume=args.resume, progress=not args.no_progress)
    written = sorted(path.name for path in run.iterdir() if path.is_file())
    print(f"wrote {run}: {', '.join(written)}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from phirl_gym.evaluate import evaluate_run

    _check(args.episodes >= 1, "--episodes", f"must be >= 1, got {args.episodes}")
    result = evaluate_run(
        args.run, episodes=args.episodes, horizon=args.horizon, seed=args.seed, clone=args.clone
    )
    print(
        f"{args.run}{' (its clone)' if args.clone else ''}: {result['success_count']}/{result['episodes']} "
        f"successes ({result['success_rate']:.0%}), "
        f"env reward {result['env_reward_mean']:.2f} +- {result['env_reward_std']:.2f}; "
        f"wrote {CLONE_EVAL_FILE if args.clone else 'eval.json'}"
    )
    return 0


def _rollouts(args: argparse.Namespace) -> int:
    from phirl_gym.rollouts import save_rollouts

    _check(args.episodes >= 1, "--episodes", f"must be >= 1, got {args.episodes}")
    summary = save_rollouts(
        args.run,
        args.out,
        episodes=args.episodes,
        seed=args.seed,
        deterministic=args.deterministic,
        progress=not args.no_progress,
    )
    print(
        f"wrote {summary.path}: {summary.n_demos} episodes ({summary.successes} successful, "
        f"{summary.total_steps} steps) of {summary.policy} at {summary.timesteps} steps "
        f"in {summary.seconds:.1f} s"
    )
    run, path = summary.run, summary.path
    print(
        f"  next: label them (phirl label --dataset {path} --out LABELS.json --fraction 1), then phirl train "
        f"--resume --out {run} --config {run / 'config.json'} --online-demos {path} LABELS.json"
    )
    return 0


def _label(args: argparse.Namespace) -> int:
    from phirl_gym.label import serve

    demos = [d.strip() for d in args.demos.split(",") if d.strip()] if args.demos else None
    serve(
        args.dataset,
        args.out,
        fraction=args.fraction,
        demos=demos,
        segments=args.segments,
        annotator=args.annotator,
        port=args.port,
        run=args.run,
        seed=args.seed,
        cameras=[c.strip() for c in args.cameras.split(",") if c.strip()],
        cache_dir=args.cache_dir,
        open_browser=not args.no_browser,
    )
    return 0


def _add_label_parser(sub: Any) -> None:
    from phirl_gym.data.annotate import DEFAULT_SEGMENTS
    from phirl_gym.label.frames import DEFAULT_CAMERAS

    label = sub.add_parser("label", help="a local web page where people label the progress of demos")
    label.add_argument("--dataset", required=True, metavar="FILE", help="robomimic .hdf5 with states")
    label.add_argument(
        "--out", required=True, metavar="FILE.json", help="annotation file (resumed if it exists)"
    )
    label.add_argument("--fraction", type=float, default=None, help="share of demos to label (default 0.1)")
    label.add_argument("--demos", metavar="D,...", help="the demos to label instead, e.g. demo_3,demo_7")
    label.add_argument("--segments", type=int, default=DEFAULT_SEGMENTS, help="equal segments per new demo")
    label.add_argument("--annotator", default="annotator", metavar="NAME", help="your name in the file")
    label.add_argument("--port", type=int, default=0, help="port on 127.0.0.1 (default: a free one)")
    label.add_argument("--run", metavar="RUN", help="draw this run's learned reward along each demo")
    label.add_argument("--seed", type=int, default=0, help="seed of the --fraction pick")
    label.add_argument(
        "--cameras", default=",".join(DEFAULT_CAMERAS), metavar="C,...", help="Lift cameras, side by side"
    )
    label.add_argument("--cache-dir", metavar="DIR", help="frame cache (default ~/.cache/phirl_gym/frames)")
    label.add_argument("--no-browser", action="store_true", help="only print the page's address")
    label.set_defaults(handler=_label)


def _compare(args: argparse.Namespace) -> int:
    from phirl_gym.evaluate import comparison_table, load_eval

    print(comparison_table(args.run_a, load_eval(args.run_a), args.run_b, load_eval(args.run_b)))
    return 0


def _check(condition: bool, option: str, message: str) -> None:
    if not condition:
        raise ConfigError(f"{option}: {message}")


def _collect(args: argparse.Namespace) -> int:
    from phirl_gym.data.collect import collect

    _check(args.n_demos is None or args.n_demos >= 1, "--n-demos", f"must be >= 1, got {args.n_demos}")
    _check(args.workers >= 1, "--workers", f"must be >= 1, got {args.workers}")

    summary = collect(
        args.env,
        args.preset,
        args.out,
        n_demos=args.n_demos,
        seed=args.seed,
        workers=args.workers,
        progress=not args.no_progress,
    )
    rates = ", ".join(f"{op} {wins}/{count}" for op, (wins, count) in summary.by_operator.items())
    failures = ", ".join(f"{k} {v}" for k, v in sorted(summary.failures.items())) or "none"
    print(
        f"wrote {summary.path}: {summary.n_demos} demos, {summary.total_steps} steps in "
        f"{summary.seconds:.1f} s with {summary.workers} worker(s)"
    )
    print(f"  successful: {rates}; failures: {failures}; discarded failed episodes: {summary.discarded}")
    print("  masks: " + ", ".join(f"{k} ({v})" for k, v in summary.masks.items()))
    return 0


def _annotate(args: argparse.Namespace) -> int:
    from phirl_gym.data.annotate import annotate

    _check(0.0 < args.fraction <= 1.0, "--fraction", f"{args.fraction} is outside (0, 1]")
    _check(args.segments >= 1, "--segments", f"must be >= 1, got {args.segments}")
    _check(args.annotators >= 1, "--annotators", f"must be >= 1, got {args.annotators}")

    annotations = annotate(
        args.dataset,
        args.out,
        fraction=args.fraction,
        segments=args.segments,
        annotators=args.annotators,
        seed=args.seed,
        progress=not args.no_progress,
    )
    finals = [ann.final_progress for ann in annotations]
    print(
        f"wrote {args.out}: {len(annotations)} demos of {args.dataset} annotated by "
        f"{', '.join(annotations.annotator_ids)}; mean final progress {sum(finals) / len(finals):.1f}"
    )
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from phirl_gym.sweep import run_sweep, write_report
    from phirl_gym.sweep.options import grid_from_options
    from phirl_gym.sweep.tables import check_compactable, compact

    grid = grid_from_options(
        args.grid,
        args.datasets,
        args.methods,
        args.seeds,
        args.timesteps,
        args.episodes,
        args.config,
        args.heldout,
    )
    if args.compact:
        check_compactable(grid, args.out, finished=False)
    if not args.report_only:
        _check(args.workers is None or args.workers >= 1, "--workers", f"must be >= 1, got {args.workers}")
        run_sweep(grid, args.out, address=args.address, workers=args.workers, grid_file=args.grid)
    elif not Path(args.out).is_dir():
        raise ConfigError(f"--out: {args.out} is not a sweep folder (nothing to report)")
    if args.compact:
        check_compactable(grid, args.out)
    report = write_report(grid, args.out, plots=not args.compact)
    print((Path(args.out) / "report.md").read_text())
    tables = "".join(f", {name}" for name in report["tables"])
    print(f"wrote {args.out}/report.md, report.json{tables} and {len(report['plots'])} plot(s)")
    if args.compact:
        removed = compact(grid, args.out)
        print(f"compacted {args.out}: removed {len(removed)} folders and plots (the cells' files, the data)")
    return 0


def _alignment(args: argparse.Namespace) -> int:
    from phirl_gym.alignment import run_alignment

    out = args.out or str(Path(args.run) / "alignment.json")
    result = run_alignment(args.run, args.dataset, args.annotations, out)
    names = ("demos", "segment_rho", "potential_rho", "segment_rho_oracle", "potential_rho_oracle")
    shown = {k: result[k] for k in (*names, "success_over_failure")}
    print(" ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in shown.items()))
    print(f"wrote {out}")
    return 0


def _inspect(args: argparse.Namespace) -> int:
    from phirl_gym.data.inspect import describe

    print(describe(args.file))
    return 0


def _add_experiment_parsers(sub: Any) -> None:
    """``phirl sweep`` and ``phirl alignment``."""
    sweep = sub.add_parser("sweep", help="a grid of runs on Ray (datasets x methods x seeds), one report")
    sweep.add_argument(
        "grid", nargs="?", metavar="GRID", help="grid file (.toml or .json); default: built in"
    )
    sweep.add_argument("--out", default="runs/sweep", help="sweep folder (finished cells there are reused)")
    sweep.add_argument("--datasets", metavar="P:N,...", help="presets and demos, e.g. ph:25,mh:60")
    sweep.add_argument(
        "--heldout", type=int, default=30, metavar="N", help="held-out demos (with --datasets)"
    )
    sweep.add_argument("--methods", metavar="M,...", help="e.g. phirl,airl")
    sweep.add_argument("--seeds", metavar="S", help="e.g. 0,1,2 or 0-4")
    sweep.add_argument("--timesteps", type=int, metavar="N", help="env steps per run")
    sweep.add_argument("--episodes", type=int, metavar="N", help="final-policy evaluation episodes")
    sweep.add_argument("--config", metavar="JSON", help="RunConfig fields for every cell")
    sweep.add_argument("--address", help="an existing Ray cluster (default: a local one)")
    sweep.add_argument("--workers", type=int, metavar="N", help="parallel runs (default: the cores)")
    sweep.add_argument("--report-only", action="store_true", help="only aggregate the finished cells")
    sweep.add_argument(
        "--compact",
        action="store_true",
        help="then keep only the grid, the report and cells.csv / curves.csv (a probe's record; not a test)",
    )
    sweep.set_defaults(handler=_sweep)

    alignment = sub.add_parser("alignment", help="agreement of a run's learned reward with progress labels")
    alignment.add_argument("run", metavar="RUN", help="run directory of `phirl train`")
    alignment.add_argument(
        "--dataset", required=True, metavar="FILE", help="robomimic .hdf5 (held-out demos)"
    )
    alignment.add_argument("--annotations", required=True, metavar="FILE", help="their progress annotations")
    alignment.add_argument("--out", metavar="FILE.json", help="default: RUN/alignment.json")
    alignment.set_defaults(handler=_alignment)


def _add_run_parsers(sub: Any) -> None:
    """``phirl train``, ``phirl evaluate``, ``phirl rollouts`` and ``phirl compare``."""
    train = sub.add_parser("train", help="learn a PHIRL (or AIRL) reward and a policy")
    train.add_argument("--out", metavar="runs/NAME", help="run directory (required to train)")
    train.add_argument(
        "--config",
        metavar="FILE.json|JSON",
        help='run config fields as a JSON object, in a file or inline (\'{"trainer": {"n_disc": 2}}\')',
    )
    train.add_argument("--resume", action="store_true", help="continue from the run's last checkpoint")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument(
        "--print-config",
        action="store_true",
        help="print the resolved config (the task's preset applied, every value) as JSON and exit",
    )
    add_run_config_flags(train)
    train.set_defaults(handler=_train)

    evaluate = sub.add_parser("evaluate", help="the paper's protocol: success and env reward over episodes")
    evaluate.add_argument("run", metavar="RUN", help="run directory of `phirl train`")
    evaluate.add_argument("--episodes", type=int, default=50)
    evaluate.add_argument("--horizon", type=int, default=None, help="steps per episode (default: the run's)")
    evaluate.add_argument("--seed", type=int, default=0)
    evaluate.add_argument(
        "--clone", action="store_true", help=f"the actor the run started from after cloning ({CLONE_FILE})"
    )
    evaluate.set_defaults(handler=_evaluate)

    rollouts = sub.add_parser(
        "rollouts", help="play a run's latest policy and save the episodes as a dataset to label"
    )
    rollouts.add_argument("run", metavar="RUN", help="run directory of `phirl train`")
    rollouts.add_argument("--episodes", type=int, required=True, metavar="N", help="episodes to play")
    rollouts.add_argument(
        "--out", required=True, metavar="FILE", help="destination .hdf5 with states (written atomically)"
    )
    rollouts.add_argument("--seed", type=int, default=0, help="seed of the episodes and the sampling")
    rollouts.add_argument(
        "--deterministic",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="take the policy's mean action (default: sample, as in training and the online step)",
    )
    rollouts.add_argument("--no-progress", action="store_true", help="no progress bar")
    rollouts.set_defaults(handler=_rollouts)

    compare = sub.add_parser("compare", help="two evaluated runs side by side with significance tests")
    compare.add_argument("run_a", metavar="RUN_A")
    compare.add_argument("run_b", metavar="RUN_B")
    compare.set_defaults(handler=_compare)


def _add_data_parsers(sub: Any) -> None:
    """``phirl collect`` and ``phirl annotate``."""
    from phirl_gym.data.collect import PRESETS

    collect = sub.add_parser("collect", help="record demonstrations with scripted operators (robomimic HDF5)")
    collect.add_argument("--env", required=True, choices=["lift", "pointlift"])
    collect.add_argument(
        "--preset",
        required=True,
        choices=list(PRESETS),
        help="ph: 200 proficient demos; mh: 300 from 6 operators; lq: 200 from the 4 weaker ones",
    )
    collect.add_argument(
        "--out", required=True, metavar="FILE", help="destination .hdf5 (written atomically)"
    )
    collect.add_argument("--n-demos", type=int, default=None, metavar="N", help="scale the preset to N demos")
    collect.add_argument("--seed", type=int, default=0)
    collect.add_argument("--workers", type=int, default=1, metavar="W", help="worker processes")
    collect.add_argument("--no-progress", action="store_true", help="no progress bar")
    collect.set_defaults(handler=_collect)

    annotate = sub.add_parser(
        "annotate", help="label a fraction of a dataset's demos with simulated annotators"
    )
    annotate.add_argument("--dataset", required=True, metavar="FILE", help="robomimic .hdf5 with states")
    annotate.add_argument("--out", required=True, metavar="FILE.json", help="destination annotation file")
    annotate.add_argument("--fraction", type=float, default=0.1, help="share of demos to annotate, in (0, 1]")
    annotate.add_argument("--segments", type=int, default=10, help="equal segments per demo")
    annotate.add_argument("--annotators", type=int, default=3, help="simulated annotators")
    annotate.add_argument("--seed", type=int, default=0)
    annotate.add_argument("--no-progress", action="store_true", help="no progress bar")
    annotate.set_defaults(handler=_annotate)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every ``phirl`` subcommand."""
    parser = _Parser(prog="phirl", description="PHIRL: progress-shaped adversarial IRL.")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run_parsers(sub)
    _add_data_parsers(sub)
    _add_experiment_parsers(sub)
    _add_label_parser(sub)

    inspect = sub.add_parser("inspect", help="summarise a dataset or an annotation file/folder")
    inspect.add_argument("file", metavar="FILE", help=".hdf5 dataset, annotation .json or annotation folder")
    inspect.set_defaults(handler=_inspect)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``phirl`` console script; errors become one line on stderr and exit code 2."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args))
    except BrokenPipeError:  # e.g. `phirl inspect FILE | head`: the reader left, which is no error
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except (PhirlError, OSError) as err:
        message = " ".join(str(err).split())  # one line, whatever the exception's text holds
        print(f"phirl {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"phirl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
