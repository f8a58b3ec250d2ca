"""The decision rule on given cosines: accept a clear best, fail one line for nothing, structure or a near-tie."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from singer_core.errors import QueryError
from singer_core.semantics import SemanticsParams, candidate_labels, content_words, decide, query_core, words

P = SemanticsParams()
NEG_LOW = np.full(len(P.negatives), 0.2)


def run(query, labels, cos, neg=NEG_LOW, params=P):
    return decide(query, "room", labels, np.asarray(cos), np.asarray(neg), params)


def fails(query, labels, cos, neg=NEG_LOW, params=P) -> str:
    with pytest.raises(QueryError) as err:
        run(query, labels, cos, neg, params)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"query '{query}'")
    return msg


def test_a_clear_best_is_accepted_below_the_old_absolute_threshold():
    d = run("houseplant", ["potted plant", "desk", "lamp"], [0.50, 0.31, 0.30])
    assert (d.label, d.runner_up) == ("potted plant", "desk")
    assert d.cosine == pytest.approx(0.50) and d.margin == pytest.approx(0.19) and d.negative == P.negatives[0]


def test_a_query_naming_nothing_lists_the_nearest_labels():
    msg = fails("giraffe", ["desk", "lamp", "potted plant"], [0.30, 0.41, 0.20])
    assert "matches nothing in scene 'room' (best label lamp 0.41 < semantics.threshold 0.46)" in msg
    assert "closest labels: lamp 0.41, desk 0.30, potted plant 0.20" in msg and "lower semantics.threshold" in msg


def test_structure_is_never_a_target():
    neg = NEG_LOW.copy()
    neg[P.negatives.index("ceiling")] = 0.94
    msg = fails("the ceiling", ["door", "lamp"], [0.45, 0.30], neg)
    assert "closest to 'ceiling' (0.94), which is suppressed by semantics.negatives" in msg
    # A negative below the floor that still crowds the best label: "matches nothing", naming the negative.
    neg[P.negatives.index("ceiling")] = 0.45
    msg = fails("up there", ["lamp", "door"], [0.48, 0.20], neg)
    assert "within semantics.negative_margin 0.05 of the negative prompt 'ceiling' 0.45" in msg
    assert run("lamp", ["lamp", "door"], [0.60, 0.20], neg).label == "lamp"


def test_a_near_tie_fails_listing_the_tied_labels_and_how_to_pick():
    msg = fails("the seat", ["red chair", "green chair", "sofa"], [0.80, 0.77, 0.50])
    assert "is ambiguous in scene 'room': red chair 0.80, green chair 0.77 are within semantics.margin 0.06" in msg
    assert "name the one you mean (e.g. query='red chair' or query='green chair')" in msg
    assert run("the seat", ["red chair", "green chair"], [0.80, 0.73]).label == "red chair"  # 0.07 > margin


def test_words_shared_by_several_labels_are_ambiguous_whatever_the_cosines():
    labels = ["office chair", "red chair", "green chair", "sofa"]
    msg = fails("please fly to the chair", labels, [0.90, 0.70, 0.65, 0.30])
    assert "office chair 0.90, red chair 0.70, green chair 0.65 all fit its words 'chair'" in msg
    # A label made of exactly the query's words is named exactly; an extra word may pick one by meaning.
    assert run("office chair", ["office chair", "black office chair"], [1.0, 0.85]).label == "office chair"
    assert run("chair", ["chair", "red chair"], [1.0, 0.80]).label == "chair"
    assert run("the dark office chair", ["office chair", "black office chair"], [0.80, 0.90]).label == "black office chair"


def test_a_query_saying_one_labels_own_words_is_that_label_despite_a_close_second():
    """A lexicon can lift a neighbour close to the named label (a kitchen counter is a kind of table in WordNet)."""
    d = run("fly to the kitchen table", ["kitchen table", "kitchen counter", "fridge"], [1.0, 0.95, 0.3])
    assert (d.label, d.runner_up) == ("kitchen table", "kitchen counter") and d.margin == pytest.approx(0.05)
    # Without the label's exact words the same cosines are a near-tie.
    assert "is ambiguous" in fails("the table in the kitchen", ["kitchen table", "kitchen counter"], [1.0, 0.95])


def test_query_core_strips_command_words_from_the_ends_only():
    assert query_core("please fly to the monitor", P) == "the monitor"
    assert query_core("Could you fly to the printer, please", P) == "the printer,"
    assert query_core("trash can", P) == "trash can"  # nouns are not command words
    assert query_core("a bench to sit on", P) == "a bench to sit on"  # inside the phrase stays
    assert query_core("go over there", P) == "go over there"  # nothing left: unchanged, then it names nothing
    assert words("Dry-erase board!") == ["dry", "erase", "board"]
    assert content_words("please take me to the red one", P) == {"red"}


def test_candidates_are_distinct_and_never_negatives():
    labels = ["chair", "Wall", "chair", "floor lamp", "floor"]
    assert candidate_labels(labels, P) == ["chair", "floor lamp"]
    with pytest.raises(QueryError, match="has no object labels"):
        run("chair", [], [])


def test_numbers_move_the_decision_the_documented_way():
    labels, cos = ["potted plant", "desk"], [0.44, 0.30]
    fails("houseplant", labels, cos)
    assert run("houseplant", labels, cos, params=dataclasses.replace(P, threshold=0.40)).label == "potted plant"
    tie = ["red chair", "green chair"], [0.80, 0.77]
    assert run("the seat", *tie, params=dataclasses.replace(P, margin=0.02)).label == "red chair"


def test_no_import_circle_inside_the_package():
    """encoder, clip, params and decide never import field; params and decide import no encoder."""
    root = Path(__file__).resolve().parents[2] / "singer_core" / "semantics"
    graph = {}
    for f in root.glob("*.py"):
        mods = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("singer_core.semantics."):
                mods.add(node.module.rsplit(".", 1)[1])
        graph[f.stem] = mods
    seen, stack = set(), []

    def visit(m):
        assert m not in stack, f"import circle: {' -> '.join([*stack, m])}"
        if m in seen:
            return
        stack.append(m)
        for n in graph.get(m, ()):
            visit(n)
        stack.pop()
        seen.add(m)

    for m in graph:
        visit(m)
    assert "field" not in graph["encoder"] and "encoder" not in graph["params"]
