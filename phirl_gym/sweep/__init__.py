"""``phirl sweep``: a grid of training runs run in parallel on Ray, aggregated into a report.

A grid is datasets x variants x methods x seeds; each run is evaluated on its final policy, and the
results go to ``report.md``, ``report.json`` and plots.

:mod:`~phirl_gym.sweep.grid` reads and checks the grid, :mod:`~phirl_gym.sweep.runner` runs its cells,
:mod:`~phirl_gym.sweep.seed_stats` computes each cell's figures and their statistics over seeds,
:mod:`~phirl_gym.sweep.report` writes them out, and :mod:`~phirl_gym.sweep.tables` writes the cells'
numbers as two tables (and compacts a finished probe's folder to them).
"""

from phirl_gym.sweep.grid import Cell, DatasetSpec, Grid, load_grid
from phirl_gym.sweep.report import write_report
from phirl_gym.sweep.runner import run_sweep

__all__ = ["Cell", "DatasetSpec", "Grid", "load_grid", "run_sweep", "write_report"]
