"""The decision rule: which one of a scene's labels a query names, or one clear line saying why none.

A single absolute cosine threshold rejects most paraphrases: the right label is usually the closest one
but its cosine is modest ("houseplant" vs "potted plant" 0.44-0.53 with MiniLM), while unrelated labels of
an unrelated query can score just as high. What separates them is the *ranking*: a paraphrase's label stands
clearly above the rest. So the rule ranks the scene's labels and accepts the best one when

1. its cosine reaches a lower absolute floor (``threshold``): a query naming nothing here fails with the
   nearest labels;
2. it beats every negative prompt (wall, floor, ...) by ``negative_margin``: structure is never a target;
3. the query's own words do not fit several labels equally ("the chair" where a red and a green chair
   stand): the words that name an object must not all be shared by two or more labels unless one label
   consists of exactly those words,
   and a query that says exactly one label's own words is that label ("kitchen table" where a lexicon also
   calls the kitchen counter a kind of table);
4. it beats the runner-up label by ``margin``: a near-tie fails listing the tied labels and how to pick one.

Everything here is per label (distinct label text), not per Gaussian: `field.locate` turns the chosen
label into Gaussians and a centroid.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from singer_core.errors import QueryError
from singer_core.semantics.params import SemanticsParams

_WORD = re.compile(r"[a-z0-9]+")


def words(text: str) -> list[str]:
    """Lower-cased runs of letters and digits: "Dry-erase board!" -> ["dry", "erase", "board"]."""
    return _WORD.findall(text.lower())


def query_core(query: str, params: SemanticsParams) -> str:
    """The query with ``command_words`` stripped from both ends ("please fly to the monitor" -> "the monitor").

    Only whole leading and trailing words go, so an object named by such a word inside the phrase keeps it;
    a query made of command words only is returned unchanged (it then names nothing and fails as such).
    """
    cmd = {w.lower() for w in params.command_words}
    toks = query.split()
    a, b = 0, len(toks)
    while a < b and all(w in cmd for w in words(toks[a])):
        a += 1
    while b > a and all(w in cmd for w in words(toks[b - 1])):
        b -= 1
    return " ".join(toks[a:b]) if a < b else query.strip()


def content_words(query: str, params: SemanticsParams) -> set[str]:
    """The query's words that may name an object: all but command_words and stop_words."""
    ignore = {w.lower() for w in (*params.command_words, *params.stop_words)}
    return {w for w in words(query) if w not in ignore}


def content_tokens(text: str, params: SemanticsParams) -> list[str]:
    """`content_words` in the order they are said, repeats kept ("the tall houseplant" -> ["tall", "houseplant"])."""
    ignore = {w.lower() for w in (*params.command_words, *params.stop_words)}
    return [w for w in words(text) if w not in ignore]


def candidate_labels(labels: list[str], params: SemanticsParams) -> list[str]:
    """Distinct labels in first-seen order, without those equal to a negative prompt (never targets)."""
    neg = {n.strip().lower() for n in params.negatives}
    return [lab for lab in dict.fromkeys(labels) if lab.strip().lower() not in neg]


@dataclass(frozen=True)
class Decision:
    """The label a query resolved to, and by how much it won.

    label: the chosen label; cosine: its cosine to the query
    runner_up: the next candidate label ("" when it is the only one); runner_up_cosine: its cosine (-inf if none)
    negative: the closest negative prompt ("" if none); negative_cosine: its cosine (-inf if none)
    """

    label: str
    cosine: float
    runner_up: str
    runner_up_cosine: float
    negative: str
    negative_cosine: float

    @property
    def margin(self) -> float:
        return self.cosine - self.runner_up_cosine


def _listing(ranked: list[tuple[str, float]]) -> str:
    return ", ".join(f"{lab} {s:.2f}" for lab, s in ranked)


def _ambiguous(query: str, scene: str, tied: list[tuple[str, float]], why: str) -> QueryError:
    names = " or ".join(f"query='{lab}'" for lab, _ in tied[:2])
    return QueryError(f"query '{query}' is ambiguous in scene '{scene}': {_listing(tied)} {why}; name the one you mean "
                      f"(e.g. {names})")


def decide(query: str, scene: str, labels: list[str], cosines: np.ndarray, negative_cosines: np.ndarray,
           params: SemanticsParams) -> Decision:
    """Resolve ``query`` to one of ``labels`` or raise QueryError (one line: what was wrong and what to do).

    labels: the distinct candidate labels (`candidate_labels`); cosines: [len(labels)] cosine of each to the
    query; negative_cosines: [len(params.negatives)] cosine of each negative prompt to the query.
    """
    cos = np.asarray(cosines, dtype=np.float64).reshape(-1)
    if len(labels) == 0:
        raise QueryError(f"scene '{scene}' has no object labels to match query '{query}' (only semantics.negatives "
                         f"{list(params.negatives)}); add objects to the scene or edit semantics.negatives")
    order = sorted(range(len(labels)), key=lambda i: (-round(float(cos[i]), 6), i))
    ranked = [(labels[i], float(cos[i])) for i in order]
    top = ranked[: params.top_k_suggestions]
    best, s_best = ranked[0]
    runner, s_runner = ranked[1] if len(ranked) > 1 else ("", float("-inf"))
    neg = np.asarray(negative_cosines, dtype=np.float64).reshape(-1)
    k = int(np.argmax(neg)) if len(neg) else -1
    negative, s_neg = (params.negatives[k], float(neg[k])) if k >= 0 else ("", float("-inf"))

    # 1-2. names nothing here, or names structure.
    if s_neg >= params.threshold and s_neg > s_best - params.negative_margin:
        raise QueryError(f"query '{query}' in scene '{scene}' is closest to '{negative}' ({s_neg:.2f}), which is "
                         f"suppressed by semantics.negatives {list(params.negatives)} (never a target); closest labels: "
                         f"{_listing(top)}; query an object or edit semantics.negatives")
    if s_best < params.threshold or s_best - s_neg < params.negative_margin:
        why = (f"best label {best} {s_best:.2f} < semantics.threshold {params.threshold:.2f}" if s_best < params.threshold
               else f"best label {best} {s_best:.2f} is within semantics.negative_margin {params.negative_margin:.2f} "
                    f"of the negative prompt '{negative}' {s_neg:.2f}")
        raise QueryError(f"query '{query}' matches nothing in scene '{scene}' ({why}); closest labels: {_listing(top)}; "
                         "use one of the scene's labels, rephrase, or lower semantics.threshold")

    # 3. the words name only what several labels share.
    said = content_words(query, params)
    if said:
        fits = [(lab, s) for lab, s in ranked if said <= set(words(lab))]
        if len(fits) >= 2 and not any(set(words(lab)) == said for lab, _ in fits):
            raise _ambiguous(query, scene, fits, f"all fit its words '{' '.join(sorted(said))}'")
        exact = [(lab, s) for lab, s in ranked if set(words(lab)) == said]
        if len(exact) == 1:  # 3b. it says one label's own words: that label, whatever a lexicon lifts beside it
            lab, s = exact[0]
            runner, s_runner = next(((o, v) for o, v in ranked if o != lab), ("", float("-inf")))
            return Decision(lab, s, runner, s_runner, negative, s_neg)

    # 4. near-tie by cosine.
    tied = [(lab, s) for lab, s in ranked if s >= s_best - params.margin]
    if len(tied) >= 2:
        raise _ambiguous(query, scene, tied, f"are within semantics.margin {params.margin:.2f} of each other")
    return Decision(best, s_best, runner, s_runner, negative, s_neg)
