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

from singer_core.lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "params": ("EvalParams", "EvalSplit", "EvalTarget"),
    "dagger_params": ("DaggerParams",),
    "closed_loop": (
        "FAILURE_OUTCOMES", "OBS_KEYS", "OUTCOMES", "PRIVILEGED_KEYS", "SUCCESS_OUTCOMES", "Controller", "EvalTask",
        "EvaluationError", "FlightSetup", "PolicyController", "PrivilegedController", "TrialResult", "classify",
        "evaluate", "fly_trials", "is_privileged", "observation", "prepare_task", "sample_starts", "split_seed",
    ),
    "dagger": ("MixedController", "MixedFlights", "dagger_batch", "window_starts"),
    "expert": ("ExpertController", "ExpertFlights"),
    "metrics": ("FLAGS", "MetricsError", "Rate", "summarize", "summarize_group", "wilson_interval"),
    "report": (
        "ReportError", "markdown_table", "plot_outcomes", "plot_trajectories", "write_markdown", "write_metrics_json",
        "write_report", "write_video",
    ),
    "state_policy": ("StatePolicyController",),
    "trials_io": ("load_trials", "save_trials"),
})
