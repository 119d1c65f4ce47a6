"""What the tests of the commands expect of their outputs: the paper's figure files and the
keys every record of ``paper`` and ``compare`` carries (tests/test_cli.py,
tests/test_notebooks.py)."""

PAPER_FIGURES = ("fig1_paths.png", "fig2_bounds.png", "fig3_perturbation.png", "fig4_inputs.png")
PAPER_KEYS = {
    "method",
    "seed",
    "collided",
    "collisions",
    "min_clearance",
    "reached_goal",
    "time_to_goal",
    "steps",
    "solver_failures",
    "solve_ms_median",
    "solve_ms_p95",
}
COMPARE_KEYS = {
    "agent",
    "seed",
    "scenario",
    "collided",
    "min_clearance",
    "reached_goal",
    "return",
    "cost",
    "interventions",
    "solver_failures",
    "steps",
}
