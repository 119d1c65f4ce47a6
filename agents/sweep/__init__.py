"""``auv-safe sweep``: where each safety layer breaks, over a grid of conditions.

A sweep is a grid of conditions (the product of each factor's values, optionally crossed
with a list of cells), given by flags or a YAML file and validated whole before anything
runs (:mod:`agents.sweep.grid` lists the factors and settings with their ranges). Each cell
is one episode, run on the backend of :mod:`agents.backend` (Ray when installed, else a
process pool; :mod:`agents.sweep.runner`). Every finished cell is one row of
``results.jsonl`` in the output folder, appended and fsync'ed as it comes in
(:mod:`agents.sweep.store`); ``--resume`` skips the cells already there and
:func:`load_results` gives a pandas DataFrame. After the run, :mod:`agents.sweep.report`
writes ``summary.md``, the heatmaps and the curves; :mod:`agents.sweep.cli` is the command.

    from agents.sweep import BackendSpec, build_grid, load_results, run_sweep

    grid = build_grid({"method": ["cbf", "rcbf"], "amplitude_scale": [0.5, 1.5], "duration": 10})
    run_sweep(grid, "results/mine", engine=BackendSpec("process", 2))
    frame = load_results("results/mine")
"""

from agents.backend import BackendSpec
from agents.sweep.grid import (
    DEFAULT_SWEEP,
    FACTORS,
    PAPER_OMEGA,
    PAPER_YAW_NOISE,
    SETTINGS,
    Cell,
    Factor,
    Grid,
    Settings,
    SweepError,
    build_grid,
    load_spec,
    split_method,
)
from agents.sweep.report import PLOT_FACTORS, plot_curves, plot_heatmap, summary_table, write_report
from agents.sweep.runner import (
    TIMING_KEYS,
    SweepReport,
    grid_results,
    package_version,
    run_cell,
    run_sweep,
)
from agents.sweep.store import (
    ROW_FORMAT,
    STORE_NAME,
    ResultStore,
    StoreError,
    flatten,
    load_results,
)

__all__ = [
    "DEFAULT_SWEEP",
    "FACTORS",
    "PAPER_OMEGA",
    "PAPER_YAW_NOISE",
    "PLOT_FACTORS",
    "ROW_FORMAT",
    "SETTINGS",
    "STORE_NAME",
    "TIMING_KEYS",
    "BackendSpec",
    "Cell",
    "Factor",
    "Grid",
    "ResultStore",
    "Settings",
    "StoreError",
    "SweepError",
    "SweepReport",
    "build_grid",
    "flatten",
    "grid_results",
    "load_results",
    "load_spec",
    "package_version",
    "plot_curves",
    "plot_heatmap",
    "run_cell",
    "run_sweep",
    "split_method",
    "summary_table",
    "write_report",
]
