"""Closed-loop evaluation: randomised trials per split, outcome metrics with Wilson intervals, reports.

`closed_loop` flies controllers (the SV-Net runtime through `PolicyController`, the classical
baseline) on on-board observations only, and privileged ones (`expert.ExpertController`, the tree
expert: the ceiling rung; `state_policy.StatePolicyController`, the command head on the true body-frame goal)
on the true state too; `dagger` flies the β-mixture of expert and policy and
labels what it visited with the expert; `metrics` turns trials into rates; `report` writes the
JSON, markdown table, figures and video (it imports matplotlib and imageio lazily); `trials_io` keeps
flown trials on disk between the per-split stages and the report.
"""

from __future__ import annotations

from singer_core.evaluation.closed_loop import (
    FAILURE_OUTCOMES,
    OBS_KEYS,
    OUTCOMES,
    PRIVILEGED_KEYS,
    SUCCESS_OUTCOMES,
    Controller,
    EvalParams,
    EvalSplit,
    EvalTarget,
    EvalTask,
    EvaluationError,
    FlightSetup,
    PolicyController,
    PrivilegedController,
    TrialResult,
    classify,
    evaluate,
    fly_trials,
    is_privileged,
    observation,
    prepare_task,
    sample_starts,
    split_seed,
)
from singer_core.evaluation.dagger import MixedController, MixedFlights, dagger_batch, window_starts
from singer_core.evaluation.expert import ExpertController, ExpertFlights
from singer_core.evaluation.metrics import FLAGS, MetricsError, Rate, summarize, summarize_group, wilson_interval
from singer_core.evaluation.report import (
    ReportError,
    markdown_table,
    plot_outcomes,
    plot_trajectories,
    write_markdown,
    write_metrics_json,
    write_report,
    write_video,
)
from singer_core.evaluation.state_policy import StatePolicyController
from singer_core.evaluation.trials_io import load_trials, save_trials

__all__ = [
    "FAILURE_OUTCOMES",
    "FLAGS",
    "OBS_KEYS",
    "OUTCOMES",
    "PRIVILEGED_KEYS",
    "SUCCESS_OUTCOMES",
    "Controller",
    "EvalParams",
    "EvalSplit",
    "EvalTarget",
    "EvalTask",
    "EvaluationError",
    "ExpertController",
    "ExpertFlights",
    "FlightSetup",
    "MetricsError",
    "MixedController",
    "MixedFlights",
    "PolicyController",
    "PrivilegedController",
    "Rate",
    "ReportError",
    "StatePolicyController",
    "TrialResult",
    "classify",
    "dagger_batch",
    "evaluate",
    "fly_trials",
    "is_privileged",
    "load_trials",
    "markdown_table",
    "observation",
    "plot_outcomes",
    "plot_trajectories",
    "prepare_task",
    "sample_starts",
    "save_trials",
    "split_seed",
    "summarize",
    "summarize_group",
    "wilson_interval",
    "window_starts",
    "write_markdown",
    "write_metrics_json",
    "write_report",
    "write_video",
]
