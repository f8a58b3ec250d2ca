"""The paraphrase benchmark (tests/data/paraphrases.yaml) as a guard: the rates `singer bench semantics` reports
for MiniLM must not fall. Scenes are built from conf/scene/ (about a second each); no rendering here."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.bench_semantics import CASES, load_cases, outcome, rates
from singer_core.errors import QueryError
from singer_core.scene.builders import build_scene
from singer_core.semantics import (
    MiniLMEncoder,
    SemanticsParams,
    candidate_labels,
    label_embeddings,
    locate,
    resolve_lexicon,
)
from tests.configs import load_group, scene_spec

SCENES = Path(__file__).resolve().parents[2] / "conf" / "scene"
CONF = Path(__file__).resolve().parents[2] / "conf" / "semantics" / "minilm.yaml"


@pytest.fixture(scope="module")
def scenes():
    specs = {f.stem: scene_spec(f.stem) for f in sorted(SCENES.glob("*.yaml"))}
    return {name: build_scene(spec) for name, spec in specs.items()}


@pytest.fixture(scope="module")
def params() -> SemanticsParams:
    """The shipped default (lexicon auto) as it resolves here; the floors are WordNet's (.ci/run installs it)."""
    p = resolve_lexicon(load_group(SemanticsParams, CONF))
    if p.lexicon == "none":
        pytest.skip("the floors are measured with WordNet: apt-get install wordnet-base")
    return p


@pytest.fixture(scope="module")
def enc() -> MiniLMEncoder:
    return MiniLMEncoder()


@pytest.fixture(scope="module")
def measured(scenes, params, enc):
    emb = {name: label_embeddings(sc, enc) for name, sc in scenes.items()}
    cases, outs, errors = load_cases(), [], {}
    for c in cases:
        sc = scenes[c.scene]
        try:
            got, err = locate(sc, c.query, enc, params, label_emb=emb[c.scene]).label, ""
        except QueryError as e:
            got, err = None, str(e)
            errors[(c.scene, c.query)] = err
        outs.append(outcome(c, got, err, sorted(set(sc.labels))))
    return cases, outs, rates(cases, outs), errors


def test_the_benchmark_covers_every_shipped_scene_with_real_labels(scenes):
    cases = load_cases(CASES)
    located = [c for c in cases if c.label is not None]
    must_fail = [c for c in cases if c.label is None]
    assert len(located) >= 60 and len(must_fail) >= 15
    assert {c.scene for c in located} == set(scenes) == {c.scene for c in must_fail}
    for c in located:
        assert c.label in scenes[c.scene].labels, (c.scene, c.label)
        assert c.query != c.label, "a paraphrase must not be the label itself"
    assert {c.kind for c in located} >= {"synonym", "spelling", "colour", "use", "polite"}
    assert {c.kind for c in must_fail} == {"absent", "ambiguous", "negative"}
    assert {c.half for c in cases} == {"tune", "held_out"}


def test_paraphrase_rates_do_not_fall(measured):
    """Measured with conf/semantics/minilm.yaml (WordNet lexicon on): tune 98.0% right, held-out 87.2%, all 93.3%;
    none wrong; every must-fail query fails. Floors: one case below each (tune 2.0, held-out 2.6, all 1.1 points)."""
    _, _, r, _ = measured
    assert r["tune"]["right"] >= 0.96 and r["held_out"]["right"] >= 0.84 and r["all"]["right"] >= 0.92
    assert r["all"]["wrong"] <= 0.012
    assert r["all"]["must_fail_failing"] == 1.0


def test_every_must_fail_query_fails_with_one_clear_line(measured):
    cases, outs, _, errors = measured
    for c, o in zip(cases, outs):
        if c.label is None:
            assert o == "failed_clearly", (c, o)
            msg = errors[(c.scene, c.query)]
            assert "\n" not in msg and msg.startswith(f"query '{c.query}'")
            if c.kind == "ambiguous":  # the line names the candidates and how to pick one
                assert ("is ambiguous" in msg and "query='" in msg) or "closest labels:" in msg, msg


def test_every_label_of_every_shipped_scene_locates_by_its_own_name(scenes, params, enc):
    for name, sc in scenes.items():
        emb = label_embeddings(sc, enc)
        for label in candidate_labels(sc.labels, params):
            loc = locate(sc, label, enc, params, label_emb=emb)
            assert loc.label == label and loc.margin > 0, (name, label)
            assert all(sc.objects[i].label == label for i in loc.object_ids)
