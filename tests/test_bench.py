"""`singer bench`: the cheapest suite end to end through the CLI, and an unknown suite name.

The policy suite (export a default SV-Net, time onnxruntime vs PyTorch at batch 1) takes seconds on CPU; the
test checks the result's shape and that every figure is a real measurement (positive and finite), not the
speed itself, which depends on the machine and its load.
"""

from __future__ import annotations

import json
import math

from typer.testing import CliRunner

from flows.cli import app


def _positive_finite(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def test_bench_policy_json() -> None:
    res = CliRunner().invoke(app, ["bench", "--json", "policy"])
    assert res.exit_code == 0, res.output
    (r,) = json.loads(res.stdout)
    assert r["suite"] == "policy"
    for side in ("ours", "reference"):
        assert r[side]["name"] and r[side]["unit"].startswith("ms")
        assert _positive_finite(r[side]["figure"]), r[side]
    assert _positive_finite(r["ratio"])
    assert math.isclose(r["ratio"], r["reference"]["figure"] / r["ours"]["figure"])
    assert r["machine"]["cores"] >= 1 and r["machine"]["torch"]
    assert r["command"].startswith("singer bench")


def test_bench_unknown_suite() -> None:
    res = CliRunner().invoke(app, ["bench", "policy", "nope"])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "unknown benchmark suite 'nope'" in lines[0] and "policy" in lines[0]
