"""The benchmark: analytic ν against learned residuals on randomized obstacle fields.

``python -m fvsa_env evaluate`` runs it. The package is the analysis side of the project,
apart from the runtime (scenario, envs):

| module | what it owns |
|---|---|
| :mod:`.controllers` | controller names, their resolution into env overrides and a policy, the checks |
| :mod:`.runner` | seed ranges, the episode runner, :func:`evaluate` |
| :mod:`.summary` | aggregates with intervals and the paired tests (scipy.stats) |
| :mod:`.report` | the terminal table, JSON and CSV |
| :mod:`.plots` | the figures |
"""

from ..gains import TUNED_GAINS, tuned_gains
from .controllers import (
    DEFAULT_CONTROLLERS,
    SHIPPED_GENERALIST,
    SHIPPED_POLICY,
    Controller,
    act,
    algorithm_of,
    check_controller,
    load_policy,
    resolve,
    split_controllers,
)
from .plots import make_plots, trajectory
from .report import format_report, write_csv, write_json
from .runner import (
    EVALUATION_SEED,
    VALIDATION_SEEDS,
    evaluate,
    preset_rates,
    record,
    run_episodes,
)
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
    "SHIPPED_GENERALIST",
    "SHIPPED_POLICY",
    "TUNED_GAINS",
    "VALIDATION_SEEDS",
    "Controller",
    "act",
    "algorithm_of",
    "bootstrap_mean_ci",
    "check_controller",
    "evaluate",
    "format_report",
    "load_policy",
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
