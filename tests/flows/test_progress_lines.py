"""Progress without a terminal (issue 15): one line per finished stage with its elapsed time and a throughput in the
stage's own unit; training reports the rate it measured over its optimiser steps, not samples over wall time."""

from __future__ import annotations

import re

from flows.progress import StageProgress


def _line(capsys, stage: str, summary: dict, elapsed: float = 4.0, cached: bool = False) -> str:
    StageProgress(enabled=False, lines=True).line(stage, "label", {"elapsed_s": elapsed, "summary": summary}, cached)
    return capsys.readouterr().out.strip()


def test_each_stage_reports_its_own_unit(capsys):
    assert _line(capsys, "rollouts", {"kept": 20}).endswith("computed in 4.0 s, 5 rollouts/s")
    assert _line(capsys, "dagger_fly", {"labels": 1_000}).endswith("computed in 4.0 s, 250 labels/s")
    assert _line(capsys, "evaluate_split", {"trials": 2}).endswith("0.5 trials/s")
    assert _line(capsys, "shard", {"samples": 4_000}).endswith("1,000 samples/s")


def test_training_reports_the_rate_it_measured(capsys):
    # 7,600 samples over 15 epochs in 46 s is ~2,478 samples/s; train_samples / elapsed (165/s) would mislead.
    for stage in ("train_history", "train_command", "train_command_state"):
        out = _line(capsys, stage, {"train_samples": 7_600, "samples_per_s": {"command": 2_478.4}}, elapsed=46.0)
        assert out.endswith("computed in 46.0 s, 2,478 samples/s"), out


def test_cached_and_countless_stages(capsys):
    assert _line(capsys, "tree", {}, cached=True).endswith(" cached")
    assert re.search(r"computed in 4\.0 s$", _line(capsys, "tree", {"nodes": 10}))
