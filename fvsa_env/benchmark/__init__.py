"""The benchmark: every controller on the same randomized obstacle fields (or scenario files).

``python -m fvsa_env evaluate`` runs it. The package is the analysis side of the project,
above the runtime (scenario, envs), the adapters and the controllers
(:mod:`fvsa_env.controllers`, which owns the names and their resolution):

| module | what it owns |
|---|---|
| :mod:`.episodes` | the episode runner and its records, the validation rates |
| :mod:`.runner` | the evaluation seeds, :func:`evaluate` |
| :mod:`.ray_eval` | the same episodes sharded over Ray tasks |
| :mod:`.grid` | every formation × field preset, paired by field |
| :mod:`.summary` | aggregates with intervals and the paired tests (scipy.stats) |
| :mod:`.report` | the terminal table, JSON and CSV |
| :mod:`.plots` | the figures |
"""

from ..controllers import (
    DEFAULT_CONTROLLERS,
    SHIPPED_PPO_DNU_PENTAGON,
    SHIPPED_STUDENT_WAYPOINT,
    Controller,
    check_controller,
    resolve,
    split_controllers,
)
from ..gains import TUNED_GAINS, tuned_gains
from .episodes import VALIDATION_SEEDS, preset_rates, record, run_episodes
from .plots import PLOT_FILES, make_plots, trajectory
from .report import format_report, write_csv, write_json
from .runner import EVALUATION_SEED, evaluate
from .summary import (
    MEAN_KEYS,
    MEDIAN_KEYS,
    RATE_KEYS,
    bootstrap_mean_ci,
    mcnemar_test,
    paired_bootstrap_diff,
    paired_tests,
    summarize,
    summarize_rate,
    wilson_interval,
)

__all__ = [
    "DEFAULT_CONTROLLERS",
    "EVALUATION_SEED",
    "MEAN_KEYS",
    "MEDIAN_KEYS",
    "RATE_KEYS",
    "SHIPPED_PPO_DNU_PENTAGON",
    "SHIPPED_STUDENT_WAYPOINT",
    "TUNED_GAINS",
    "VALIDATION_SEEDS",
    "Controller",
    "bootstrap_mean_ci",
    "check_controller",
    "evaluate",
    "format_report",
    "PLOT_FILES",
    "make_plots",
    "mcnemar_test",
    "paired_bootstrap_diff",
    "paired_tests",
    "preset_rates",
    "record",
    "resolve",
    "run_episodes",
    "split_controllers",
    "summarize",
    "summarize_rate",
    "trajectory",
    "tuned_gains",
    "wilson_interval",
    "write_csv",
    "write_json",
]
