"""The `policy_state` rung in the DAG: its learning chain is planned only when eval.controllers lists it (and adds
nodes without changing any other key), and the smoke pipeline flies it, one report row per split like the others."""

from __future__ import annotations

import json

SMOKE = ["experiment=smoke"]
WITHOUT = ["eval.controllers=[expert,policy,baseline]"]


def test_the_plan_adds_the_state_chain_only_when_the_rung_is_listed(tmp_path):
    from flows.config import load_config
    from flows.plan import make_plan

    art = [f"paths.artifacts={tmp_path}"]
    old, new = make_plan(load_config(SMOKE + art + WITHOUT)), make_plan(load_config(SMOKE + art))
    assert "policy_state" in new.cfg.eval.controllers and old.state_learning == []
    assert all("onnx_state" not in n.upstream for n in old.evaluation)
    command, export = new.state_learning
    assert (command.name, export.name) == ("train_command_state", "onnx_state")
    history = new.learning[0]
    assert command.upstream["dataset"] == new.dataset.key and command.upstream["history"] == history.key
    assert [command.upstream[f"centroid:{i}"] for i in range(len(new.targets))] == [t.centroid.key for t in new.targets]
    assert command.inputs["targets"] == [[t.scene_name, t.query] for t in new.targets]
    assert export.upstream == {"command": command.key}
    assert all(n.upstream["onnx_state"] == export.key for n in new.evaluation[:-1])
    # additive: everything but the evaluation (whose eval.controllers changed) keeps its key
    keys = lambda plan: {(n.name, n.key) for n in plan.nodes() if n.name not in ("evaluate_split", "evaluate")}  # noqa: E731
    assert keys(new) == keys(old) | {(command.name, command.key), (export.name, export.key)}
    # the state chain follows the training config, not the evaluation's
    lr = make_plan(load_config(SMOKE + art + ["train.lr=3e-4"]))
    assert lr.state_learning[0].key != command.key
    assert make_plan(load_config(SMOKE + art + ["eval.duration_s=3.0"])).state_learning[0].key == command.key



def test_with_dagger_rounds_the_state_chain_trains_on_the_last_rounds_aggregate(tmp_path):
    """The two rungs see the same data: the state head reads the dataset the evaluated vision policy last trained on,
    and the train flow runs it after the rounds (nodes run upstream first)."""
    from flows.config import load_config
    from flows.plan import make_plan

    art = [f"paths.artifacts={tmp_path}"]
    bc, two = (make_plan(load_config(SMOKE + art + [f"dagger.rounds={k}"])) for k in (0, 2))
    command, _ = two.state_learning
    assert command.upstream["dataset"] == two.dagger[-1].dataset.key != two.dataset.key
    assert command.upstream["history"] == two.dagger[-1].learning[0].key != bc.learning[0].key
    assert bc.state_learning[0].upstream["dataset"] == bc.dataset.key
    order = [n.key for n in two.training_nodes()]
    assert order.index(command.key) > max(order.index(n.key) for n in two.dagger_nodes())
    upstream_first = {k: i for i, k in enumerate(order)}
    assert all(upstream_first[u] < upstream_first[n.key] for n in two.training_nodes()
               for u in n.upstream.values() if u in upstream_first)

def test_the_smoke_pipeline_flies_the_state_rung(smoke_pipeline):
    from flows.config import load_config
    from flows.plan import make_plan
    from singer_core.evaluation import load_trials
    from tasks.store import StageStore

    art, first = smoke_pipeline  # the session's first smoke pipeline (tests/conftest.py), default controllers
    plan = make_plan(load_config(SMOKE + [f"paths.artifacts={art}"]))
    store = StageStore(art)
    command, export = plan.state_learning
    assert store.done(command.name, command.key) and store.done(export.name, export.key)
    assert store.record(export.name, export.key)["summary"]["max_abs_diff"] <= 1e-4
    ckpt = store.path(command.name, command.key) / "command.pt"
    from singer_core.policy import read_checkpoint

    assert read_checkpoint(ckpt)["config"]["command_input"] == "state"
    trials = load_trials(store.path("evaluate_split", plan.evaluation[0].key))
    by = {c: [t for t in trials if t.controller == c] for c in ("expert", "policy_state", "policy", "baseline")}
    assert [t.controller for t in trials] == [c for c in by for _ in by[c]]  # eval.controllers order
    assert all(len(v) == 2 for v in by.values())
    for a, b in zip(by["policy_state"], by["policy"], strict=True):  # the same starts as the vision policy
        assert a.positions[0].tolist() == b.positions[0].tolist() and a.theta == b.theta
    assert first["evaluate"]["trials"] == 8 and "| easy | policy_state |" in first["evaluate"]["table"]
    metrics = json.loads((store.path("evaluate", plan.evaluation[-1].key) / "metrics.json").read_text())
    assert "policy_state" in json.dumps(metrics)
