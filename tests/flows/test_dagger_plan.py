"""DAgger rounds in the plan: rounds 0 is today's plan, more rounds only add nodes, an upstream change reaches every
round, and round k flies round k-1's export while the evaluation flies the last one."""

from __future__ import annotations

import pytest

from flows.config import load_config
from flows.plan import make_plan

QUICK = ["experiment=quick", "paths.artifacts=/nonexistent-dagger-plan"]  # plans only: nothing is read or written


def keys(plan) -> set[tuple[str, str]]:
    return {(n.name, n.key) for n in plan.nodes()}


@pytest.fixture(scope="module")
def plans():
    return {r: make_plan(load_config([*QUICK, f"dagger.rounds={r}"])) for r in (0, 1, 2)}


def test_rounds_zero_is_plain_behaviour_cloning_and_reads_no_dagger_setting(plans):
    p0 = plans[0]
    assert p0.dagger == [] and p0.onnx is p0.learning[-1]
    assert not any(n.name == "dagger_fly" for n in p0.nodes())
    other = make_plan(load_config([*QUICK, "dagger.rounds=0", "dagger.starts=3", "dagger.beta=[0.5,0.2]",
                                     "dagger.epochs_command=1"]))
    assert keys(other) == keys(p0)  # no rounds-0 node reads the dagger group: today's keys stay


def test_one_round_per_target_flight_shard_then_dataset_training_export(plans):
    p0, p1 = plans[0], plans[1]
    (r1,) = p1.dagger
    assert [n.name for n in r1.fly] == ["dagger_fly"] * len(p1.targets) == ["dagger_fly", "dagger_fly"]
    assert all(s.inputs["source"] == 1 and s.upstream["rollouts"] == f.key for s, f in zip(r1.shards, r1.fly))
    assert all(f.upstream["onnx"] == p0.onnx.key for f in r1.fly)  # round 1 flies the behaviour-cloned policy
    assert all(f.upstream["tree"] == t.tree.key for f, t in zip(r1.fly, p1.targets))
    expert_shards = [s.key for t in p1.targets for s in t.shards]
    assert [r1.dataset.upstream[k] for k in sorted(r1.dataset.upstream)] == [*expert_shards, *(s.key for s in r1.shards)]
    history, command, onnx = r1.learning
    assert history.upstream["init"] == p0.learning[1].key and history.upstream["dataset"] == r1.dataset.key
    assert command.upstream["history"] == history.key and onnx.upstream["command"] == command.key
    assert p1.onnx is onnx and all(s.upstream["onnx"] == onnx.key for s in p1.evaluation[:-1])
    # only the evaluation moves on, and the state rung, which trains on the data the evaluated policy last trained on
    assert keys(p0) - keys(p1) == {(n.name, n.key) for n in [*p0.evaluation, *p0.state_learning]}


def test_a_second_round_only_adds_its_nodes_and_chains_on_the_first(plans):
    p1, p2 = plans[1], plans[2]
    r1, r2 = p2.dagger
    assert [n.key for n in r1.nodes()] == [n.key for n in p1.dagger[0].nodes()]
    added = keys(p2) - keys(p1)
    assert {(n.name, n.key) for n in r2.nodes()} <= added
    assert added - {(n.name, n.key) for n in r2.nodes()} == {(n.name, n.key) for n in [*p2.evaluation, *p2.state_learning]}
    assert all(f.upstream["onnx"] == r1.learning[-1].key for f in r2.fly)
    assert r2.learning[0].upstream["init"] == r1.learning[1].key
    assert set(r1.dataset.upstream.values()) < set(r2.dataset.upstream.values())  # aggregated: round 1's shards stay
    assert {f.key for f in r2.fly}.isdisjoint(f.key for f in r1.fly)  # each round draws its own starts


def test_an_upstream_change_changes_every_rounds_keys(plans):
    p2 = plans[2]
    other = make_plan(load_config([*QUICK, "dagger.rounds=2", "planner.iterations=1400"]))
    for a, b in zip(p2.dagger, other.dagger):
        assert {n.key for n in a.nodes()}.isdisjoint(n.key for n in b.nodes())
    retrained = make_plan(load_config([*QUICK, "dagger.rounds=2", "train.lr=3e-4"]))  # round 1 flies the retrained policy
    for a, b in zip(p2.dagger, retrained.dagger):
        assert {n.key for n in a.nodes()}.isdisjoint(n.key for n in b.nodes())
    beta = make_plan(load_config([*QUICK, "dagger.rounds=2", "dagger.beta=[0.0,0.5]"]))  # round 2's β only
    assert [n.key for n in beta.dagger[0].nodes()] == [n.key for n in p2.dagger[0].nodes()]
    assert {n.key for n in beta.dagger[1].fly}.isdisjoint(n.key for n in p2.dagger[1].fly)


def test_how_the_expert_is_compiled_is_in_no_key(plans):
    """expert.codegen, its compiler, flags and cache only say how the MPC is evaluated (the solves are bit-identical:
    tests/control/test_mpc.py, tests/control/test_tree_expert.py), so no stage key reads them: rollouts, DAgger and
    the evaluation's expert rung keep their keys whether or not the machine compiles."""
    assert load_config(QUICK).expert.codegen
    how = make_plan(load_config([*QUICK, "dagger.rounds=1", "expert.codegen=false", "expert.compiler=clang",
                                 "expert.codegen_flags=[-O2]", "expert.cache_dir=/nonexistent-dagger-plan/cc"]))
    assert keys(how) == keys(plans[1])
    assert {n.name for n in plans[1].nodes()} >= {"rollouts", "dagger_fly", "evaluate_split"}


def test_perceiving_data_at_the_onboard_rate_changes_the_shards_and_only_then_the_rate_does(plans):
    """perception.data_at_rate off (the default) leaves every key as it was, rate_hz included: the shards perceive
    every step. On, the expert's and the rounds' shards change, and so does everything trained on them; the rate
    then names which steps carry a new frame, so it is in their keys."""
    def shards(plan, expert_only: bool = False) -> set[str]:
        return {n.key for n in plan.nodes() if n.name == "shard" and not (expert_only and n.inputs["source"])}

    p1 = plans[1]
    assert keys(make_plan(load_config([*QUICK, "dagger.rounds=1", "perception.data_at_rate=false"]))) == keys(p1)
    rate = make_plan(load_config([*QUICK, "dagger.rounds=1", "perception.rate_hz=10", "runtime.perception_hz=10"]))
    assert shards(rate, expert_only=True) == shards(p1, expert_only=True)  # a round's flights read the rate anyway
    held = make_plan(load_config([*QUICK, "dagger.rounds=1", "perception.data_at_rate=true"]))
    assert shards(held).isdisjoint(shards(p1)) and len(shards(held)) == len(shards(p1))
    assert {n.key for n in held.learning}.isdisjoint(n.key for n in p1.learning)
    held_rate = make_plan(load_config([*QUICK, "dagger.rounds=1", "perception.data_at_rate=true", "perception.rate_hz=10",
                                        "runtime.perception_hz=10"]))
    assert shards(held_rate).isdisjoint(shards(held))
