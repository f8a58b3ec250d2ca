"""The WordNet lexicon: the database reader on a small WordNet the test writes (offsets, pointers, plurals,
the physical-object filter), what the installed WordNet says of everyday names, and what it changes in
`resolve`."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from singer_core.errors import ConfigError, QueryError
from singer_core.semantics import (
    Lexicon,
    MiniLMEncoder,
    SemanticsParams,
    find_wordnet,
    label_cosines,
    label_embeddings,
    query_embedding,
    query_scores,
    resolve,
    sense_ranker,
)
from singer_core.semantics.lexicon import PHYSICAL_OBJECT
from tests.configs import load_group
from tests.semantics.test_field import box, make_scene

CONF = Path(__file__).resolve().parents[2] / "conf" / "semantics" / "minilm.yaml"

# (key, lemmas, [(pointer, key)], gloss); "object" is object.n.01, whose offset marks a physical object.
SYNSETS = [
    ("entity", ["entity"], [("~", "object"), ("~", "idea")], "that which exists"),
    ("object", ["object", "physical_object"], [("@", "entity"), ("~", "seat")], "a tangible and visible entity"),
    ("seat", ["seat"], [("@", "object"), ("~", "sofa"), ("~", "armchair")], "furniture that is designed for sitting on"),
    ("sofa", ["sofa", "couch", "lounge"], [("@", "seat")], "an upholstered seat for more than one person"),
    ("armchair", ["armchair"], [("@", "seat"), ("~", "easy_chair")], "chair with a support on each side for arms"),
    ("easy_chair", ["easy_chair", "lounge_chair"], [("@", "armchair")], "a chair that is comfortable to sit in"),
    ("idea", ["idea", "couch"], [("@", "entity")], "a sense of couch that is no physical object"),
]


def write_wordnet(folder: Path) -> dict[str, int]:
    """A WordNet dict folder in the wndb(5) format with SYNSETS; returns key -> byte offset in data.noun."""
    header = "  1 This is a licence header line, as the real files have.\n"
    # Offsets are fixed-width (8 digits), so a line's length does not depend on them: two passes suffice.
    offsets: dict[str, int] = {k: 0 for k, *_ in SYNSETS}
    for _ in range(2):
        pos, lines = len(header.encode()), []
        for key, lemmas, ptrs, gloss in SYNSETS:
            offsets[key] = pos
            words = " ".join(f"{w} 0" for w in lemmas)
            p = " ".join(f"{sym} {offsets[k]:08d} n 0000" for sym, k in ptrs)
            line = f"{pos:08d} 03 n {len(lemmas):02x} {words} {len(ptrs):03d} {p} | {gloss}  \n"
            lines.append(line)
            pos += len(line.encode())
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "data.noun").write_text(header + "".join(lines))
    index: dict[str, list[str]] = {}
    for key, lemmas, _, _ in SYNSETS:
        for w in lemmas:
            index.setdefault(w.lower(), []).append(key)
    rows = [f"{w} n {len(keys)} 0 {len(keys)} 0 " + " ".join(f"{offsets[k]:08d}" for k in keys) + "  \n"
            for w, keys in sorted(index.items())]
    (folder / "index.noun").write_text(header + "".join(rows))
    (folder / "noun.exc").write_text("couches couch\n")
    return offsets


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Lexicon, dict[str, int], Path]:
    folder = tmp_path_factory.mktemp("wordnet")
    offsets = write_wordnet(folder)
    return Lexicon(folder), offsets, folder


def test_the_reader_follows_offsets_pointers_and_glosses(tiny, monkeypatch):
    lex, off, _ = tiny
    monkeypatch.setattr("singer_core.semantics.lexicon.PHYSICAL_OBJECT", off["object"])
    s = lex.synset(off["sofa"])
    assert s.lemmas == ("sofa", "couch", "lounge") and s.hypernyms == (off["seat"],)
    assert s.gloss == "an upholstered seat for more than one person"
    assert set(lex.synset(off["seat"]).hyponyms) == {off["sofa"], off["armchair"]}
    assert lex.synset(off["easy_chair"]).lemmas == ("easy chair", "lounge chair")


def test_only_physical_object_senses_are_used(tiny, monkeypatch):
    lex, off, _ = tiny
    monkeypatch.setattr("singer_core.semantics.lexicon.PHYSICAL_OBJECT", off["object"])
    assert lex.is_physical(off["sofa"]) and not lex.is_physical(off["idea"])
    assert [s.offset for s in lex.senses("couch", 3)] == [off["sofa"]]  # the idea sense is dropped


def test_plurals_and_multiword_heads(tiny, monkeypatch):
    lex, off, _ = tiny
    monkeypatch.setattr("singer_core.semantics.lexicon.PHYSICAL_OBJECT", off["object"])
    assert lex.base_forms("sofas") == ["sofa"]  # the detachment rule
    assert lex.base_forms("couches") == ["couch"]  # the exception list (and the "ches" rule agree)
    assert lex.head(["big", "easy", "chair"]) == (["big"], "easy_chair")
    assert lex.head(["grey", "giraffe"]) is None


def test_phrasings_keep_modifiers_and_split_synonyms_from_hypernyms(tiny, monkeypatch):
    lex, off, _ = tiny
    monkeypatch.setattr("singer_core.semantics.lexicon.PHYSICAL_OBJECT", off["object"])
    syn, hyp = lex.phrasings(["grey", "sofa"], 1)
    assert syn == ["grey couch", "grey lounge"] and hyp == ["grey seat"]
    syn, hyp = lex.phrasings(["red", "easy", "chair"], 1)
    assert syn == ["red lounge chair"] and hyp == ["red armchair"]
    assert lex.phrasings(["giraffe"], 1) == ([], [])


def test_a_missing_wordnet_fails_with_how_to_install_it(tmp_path):
    with pytest.raises(ConfigError, match="apt-get install wordnet-base.*semantics.lexicon=none"):
        find_wordnet(tmp_path / "nowhere")


# --- the installed WordNet (Debian's wordnet-base) -----------------------------------------------------
@pytest.fixture(scope="module")
def wordnet() -> Lexicon:
    try:
        return Lexicon(find_wordnet(None))
    except ConfigError:
        pytest.skip("WordNet is not installed here: apt-get install wordnet-base (.ci/run installs it)")


def test_the_installed_wordnet_is_3_0_and_knows_everyday_names(wordnet):
    assert wordnet.synset(PHYSICAL_OBJECT).lemmas[:2] == ("object", "physical object")
    syn, _ = wordnet.phrasings(["dustbin"], 1)
    assert "trash can" in syn and "garbage can" in syn
    syn, _ = wordnet.phrasings(["shrub"], 1)
    assert "bush" in syn
    _, hyp = wordnet.phrasings(["easy", "chair"], 1)
    assert "armchair" in hyp
    assert wordnet.senses("bush", 1)[0].lemmas[:2] == ("shrub", "bush")  # the plant, not a president


@pytest.fixture(scope="module")
def enc() -> MiniLMEncoder:
    return MiniLMEncoder()


def test_the_lexicon_finds_a_synonym_the_encoder_alone_misses(enc):
    params = load_group(SemanticsParams, CONF)
    scene = make_scene([("trash can", box([0.0, 0.0, -0.4], [0.4] * 3)), ("door", box([3.0, 0.0, -1.0], [0.1, 0.8, 2.0])),
                        ("fridge", box([0.0, 2.0, -0.8], [0.6, 0.6, 1.6]))])
    bare = dataclasses.replace(params, lexicon="none")
    labels, cos_bare, _ = label_cosines(scene, "the dustbin", enc, bare)
    _, cos_lex, _ = label_cosines(scene, "the dustbin", enc, params)
    i = labels.index("trash can")
    assert cos_bare[i] < params.threshold <= cos_lex[i]
    assert resolve(scene, "the dustbin", enc, params).label == "trash can"
    assert np.all(cos_lex >= cos_bare - 1e-6)  # phrasings only add evidence
    # The heatmap paints what was resolved: the trash can's own field, not the label nearest the raw text.
    emb = label_embeddings(scene, enc)
    q = query_embedding(enc, "the dustbin", params)
    painted = query_scores(scene, emb, q, params, label="trash can")
    assert np.array_equal(painted, query_scores(scene, emb, query_embedding(enc, "trash can", params), params))
    with pytest.raises(QueryError, match="no object labelled 'sofa'"):
        query_scores(scene, emb, q, params, label="sofa")


def test_a_lemma_names_a_synset_only_in_its_own_main_sense(wordnet):
    """"stool" and "pot" are lemmas of WordNet's toilet synset; they name a seat and a vessel first."""
    syn, _ = wordnet.phrasings(["toilet"], 3)
    assert "stool" not in syn and "pot" not in syn and "lavatory" in syn


def test_the_phrase_picks_the_sense_and_weak_synonyms_lift_nothing(enc, wordnet):
    """"potted plant" is the flora, not the factory; "factory" -> "manufacturing plant" must not find it."""
    params = load_group(SemanticsParams, CONF)
    scene = make_scene([("potted plant", box([0.0, 0.0, -0.4], [0.4] * 3)), ("trash can", box([2.0, 0.0, -0.4], [0.4] * 3)),
                        ("fridge", box([0.0, 2.0, -0.8], [0.6, 0.6, 1.6]))])
    for query in ("the factory", "the toilet"):
        with pytest.raises(QueryError, match="matches nothing"):
            resolve(scene, query, enc, dataclasses.replace(params, threshold=0.5))
    labels, cos, _ = label_cosines(scene, "the factory", enc, params)
    bare = label_cosines(scene, "the factory", enc, dataclasses.replace(params, lexicon="none"))[1]
    assert cos[labels.index("potted plant")] == pytest.approx(bare[labels.index("potted plant")], abs=1e-6)
    lex = wordnet
    syn, _ = lex.phrasings(["potted", "plant"], 1, 3, sense_ranker(enc))
    assert "potted flora" in syn and "potted industrial plant" not in syn
    assert "potted industrial plant" in lex.phrasings(["potted", "plant"], 1)[0]  # WordNet's first sense: the factory


def test_an_objects_own_colour_names_it_where_its_label_does_not(enc):
    """The office chair of the shipped office is mostly blue: "the blue office chair" is it, not the black one."""
    from singer_core.scene.builders import build_scene
    from singer_core.semantics import colour_names
    from tests.configs import scene_spec

    office = build_scene(scene_spec("office"))
    names = colour_names(office, 0.6)
    assert names["office chair"] == "blue" and names["coffee table"] == "brown"
    assert "black office chair" not in names and "red chair" not in names  # the label already says a colour
    params = load_group(SemanticsParams, CONF)
    assert resolve(office, "the blue office chair", enc, params).label == "office chair"
    with pytest.raises(QueryError, match="is ambiguous"):  # colours off: blue is in neither label
        resolve(office, "the blue office chair", enc, dataclasses.replace(params, colour_share=1.1))
    with pytest.raises(QueryError, match="is ambiguous.*potted plant.*tall plant|is ambiguous.*tall plant.*potted plant"):
        resolve(office, "the green plant", enc, params)  # both plants are green: no guess


def test_one_lexicon_answers_many_threads_as_it_answers_one(wordnet):
    """Stages locate queries from several threads on the one shared `load_lexicon` instance (the standard preset's
    DAgger rounds crashed on garbage read from data.noun when two threads' seek/readline interleaved)."""
    from concurrent.futures import ThreadPoolExecutor

    folder = wordnet.folder
    offsets = sorted({o for senses in list(Lexicon(folder)._index.values())[::20] for o in senses})
    assert len(offsets) > 3_000
    sequential = Lexicon(folder)
    want = [(sequential.synset(o), sequential.is_physical(o)) for o in offsets]
    shared = Lexicon(folder)
    rng = np.random.default_rng(0)
    orders = [rng.permutation(len(offsets)) for _ in range(8)]
    with ThreadPoolExecutor(8) as pool:
        got = list(pool.map(lambda order: {i: (shared.synset(offsets[i]), shared.is_physical(offsets[i]))
                                           for i in order}, orders))
    for answers in got:
        assert [answers[i] for i in range(len(offsets))] == want
