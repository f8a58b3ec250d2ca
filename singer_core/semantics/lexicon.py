"""WordNet as a lexicon: which other words name the same thing as a label or a query ("dustbin" = "trash can").

A sentence encoder knows everyday words only as well as its training text did: MiniLM scores "dustbin" 0.31
against "trash can" and "settee" below "door". WordNet (Princeton WordNet 3.0, the Debian package
``wordnet-base`` installs it in /usr/share/wordnet) records that dustbin and trash can are lemmas of one
synset and that an easy chair is a kind of armchair. `Lexicon.phrasings` turns a phrase into the other
phrasings WordNet gives for its head noun (same-synset lemmas, and the synset's more general names), with
the phrase's modifiers kept ("grey sofa" -> "grey couch"); the decision rule embeds them beside the phrase
itself (`semantics.field.resolve`). Nothing is tuned to a word list: any label or query gets the same rule.

The reader parses the database's own text format (wndb(5): index.noun, data.noun, noun.exc), so no Python
package beyond the standard library is needed and nothing is downloaded. Only noun senses that denote a
physical object are used (a hypernym path to ``object.n.01``): "bush" the shrub, not the president.
"""

from __future__ import annotations

import dataclasses
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from singer_core.errors import ConfigError
from singer_core.once import once_per_key
from singer_core.semantics.params import SemanticsParams

DEFAULT_DIRS = ("/usr/share/wordnet", "/usr/local/share/wordnet", "/usr/share/wordnet/dict")
PHYSICAL_OBJECT = 2684  # object.n.01 ("a tangible and visible entity") in data.noun (WordNet 3.0)
_FILES = ("index.noun", "data.noun", "noun.exc")
# wndb(5) / morphy(7): detachment rules for plural nouns, tried after the exception list.
_NOUN_SUFFIXES = (("ses", "s"), ("xes", "x"), ("zes", "z"), ("ches", "ch"), ("shes", "sh"), ("men", "man"),
                  ("ies", "y"), ("s", ""))


@dataclass(frozen=True)
class Synset:
    """One noun synset: offset into data.noun, its lemmas (spaces, not underscores), hypernym and hyponym offsets
    (instance links included), and its gloss."""

    offset: int
    lemmas: tuple[str, ...]
    hypernyms: tuple[int, ...]
    hyponyms: tuple[int, ...]
    gloss: str

    @property
    def definition(self) -> str:
        """The gloss without its quoted examples ("a low woody perennial plant; \"the bush grew\"" -> its first part)."""
        return self.gloss.split('; "')[0].split(' "')[0].strip()

    def describe(self) -> str:
        """Lemmas and definition as one text ("bush, shrub: a low woody perennial plant ..."), for choosing a sense."""
        return f"{', '.join(self.lemmas)}: {self.definition}"


def find_wordnet(folder: str | os.PathLike[str] | None) -> Path:
    """The WordNet dict folder: ``folder`` if given, else the first of DEFAULT_DIRS that holds the noun files."""
    candidates = [Path(folder)] if folder else [Path(d) for d in DEFAULT_DIRS]
    for d in candidates:
        if all((d / f).is_file() for f in _FILES):
            return d
    where = str(folder) if folder else " or ".join(DEFAULT_DIRS)
    raise ConfigError(f"semantics.lexicon=wordnet needs the WordNet 3.0 database (index.noun, data.noun, noun.exc) in "
                      f"{where}; install it with `apt-get install wordnet-base`, set semantics.lexicon_dir to a WordNet "
                      "dict folder, or set semantics.lexicon=none")


class Lexicon:
    """Noun lemmas of a WordNet database folder, read once (about 0.3 s; `load_lexicon` keeps one per folder).

    folder: a WordNet dict folder (see `find_wordnet`).
    """

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        self._index: dict[str, tuple[int, ...]] = {}
        with open(self.folder / "index.noun", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith(" "):
                    continue  # licence header
                parts = line.split()
                n_ptr = int(parts[3])
                n_senses = int(parts[2])
                offsets = parts[4 + n_ptr + 2: 4 + n_ptr + 2 + n_senses]
                self._index[parts[0]] = tuple(int(o) for o in offsets)
        self._exc: dict[str, str] = {}
        with open(self.folder / "noun.exc", encoding="utf-8", errors="replace") as f:
            for line in f:
                parts = line.split()
                if len(parts) >= 2:
                    self._exc.setdefault(parts[0], parts[1])
        self._data = open(self.folder / "data.noun", "rb")  # noqa: SIM115 (kept open: synsets are read by offset)
        self._read_lock = threading.Lock()  # one shared instance (`load_lexicon`); stages locate from many threads
        self._synsets: dict[int, Synset] = {}
        self._physical: dict[int, bool] = {}

    def __del__(self) -> None:
        data = getattr(self, "_data", None)
        if data is not None:
            data.close()

    # --- the database -------------------------------------------------------------------------------
    def synset(self, offset: int) -> Synset:
        """The noun synset at byte ``offset`` of data.noun."""
        s = self._synsets.get(offset)
        if s is not None:
            return s
        with self._read_lock:  # seek + readline on the shared handle: two threads interleaved read garbage
            self._data.seek(offset)
            line = self._data.readline().decode("utf-8", errors="replace")
        head, _, gloss = line.partition(" | ")
        p = head.split()
        n_words = int(p[3], 16)
        lemmas = tuple(p[4 + 2 * k].replace("_", " ").lower() for k in range(n_words))
        k = 4 + 2 * n_words
        n_ptr = int(p[k])
        hyper, hypo = [], []
        for j in range(n_ptr):
            sym, off, pos = p[k + 1 + 4 * j], int(p[k + 2 + 4 * j]), p[k + 3 + 4 * j]
            if pos != "n":
                continue
            if sym in ("@", "@i"):
                hyper.append(off)
            elif sym in ("~", "~i"):
                hypo.append(off)
        s = Synset(offset, tuple(dict.fromkeys(lemmas)), tuple(hyper), tuple(hypo), gloss.strip())
        self._synsets[offset] = s
        return s

    def is_physical(self, offset: int, _visiting: set[int] | None = None) -> bool:
        """Whether the synset is a physical object (some hypernym path reaches object.n.01): a place, a
        process or a person's name is never a flight target."""
        ok = self._physical.get(offset)
        if ok is not None:
            return ok
        visiting = set() if _visiting is None else _visiting
        if offset in visiting:
            return False  # cycle guard, per call: a shared placeholder would answer other threads wrongly
        visiting.add(offset)
        ok = offset == PHYSICAL_OBJECT or any(self.is_physical(h, visiting) for h in self.synset(offset).hypernyms)
        visiting.discard(offset)
        self._physical[offset] = ok
        return ok

    def base_forms(self, word: str) -> list[str]:
        """Noun lemmas ``word`` may be a form of ("boxes" -> ["box"], "mice" -> ["mouse"]; itself first)."""
        w = word.lower().replace(" ", "_")
        out = [w] if w in self._index else []
        if w in self._exc:
            out.append(self._exc[w])
        for suffix, repl in _NOUN_SUFFIXES:
            if w.endswith(suffix) and len(w) > len(suffix) + 1:
                cand = w[: len(w) - len(suffix)] + repl
                if cand in self._index:
                    out.append(cand)
        return list(dict.fromkeys(out))

    def senses(self, lemma: str, max_senses: int) -> list[Synset]:
        """The first ``max_senses`` physical-object noun senses of ``lemma`` (WordNet's frequency order)."""
        out = []
        for offset in self._index.get(lemma, ()):
            if self.is_physical(offset):
                out.append(self.synset(offset))
                if len(out) == max_senses:
                    break
        return out

    def names(self, synset: Synset) -> list[str]:
        """The synset's lemmas that name it in their own most frequent physical sense: "stool" and "pot" are
        lemmas of the toilet's synset, but a stool is first a seat and a pot a vessel, so they do not name it."""
        out = []
        for lemma in synset.lemmas:
            first = self.senses(lemma.replace(" ", "_"), 1)
            if first and first[0].offset == synset.offset:
                out.append(lemma)
        return out

    # --- phrasings ----------------------------------------------------------------------------------
    def head(self, tokens: list[str]) -> tuple[list[str], str] | None:
        """Split content words into (modifiers, head lemma): the longest trailing run that is a noun lemma of
        WordNet ("tall houseplant" -> (["tall"], "houseplant"); "trash can" -> ([], "trash_can")), or None."""
        for start in range(len(tokens)):
            phrase = "_".join(tokens[start:])
            forms = self.base_forms(phrase)
            if forms:
                return tokens[:start], forms[0]
        return None

    def phrasings(self, tokens: list[str], max_senses: int, candidates: int | None = None,
                  rank: Callable[[str, list[Synset]], list[Synset]] | None = None) -> tuple[list[str], list[str]]:
        """(synonyms, hypernyms): other phrasings of the phrase made of ``tokens`` (content words), the head noun
        replaced by each lemma of its physical senses, and by each lemma of those senses' direct hypernyms (a more
        general name: "easy chair" -> "armchair"); modifiers kept, the phrase itself left out. ([], []) when
        WordNet does not know the head.

        candidates: how many of the head's physical senses compete (default max_senses); rank(phrase, senses)
        orders them best first (the field ranks by how close each sense's description is to the whole phrase,
        so "potted plant" is the flora, not the factory); the first max_senses are used."""
        found = self.head(tokens)
        if found is None:
            return [], []
        mods, lemma = found
        senses = self.senses(lemma, max(candidates or max_senses, max_senses))
        if rank is not None and len(senses) > 1:
            senses = rank(" ".join(tokens), senses)
        syn: list[str] = []
        hyp: list[str] = []
        for s in senses[:max_senses]:
            syn.extend(self.names(s))
            for h in s.hypernyms:
                hyp.extend(self.names(self.synset(h)))
        prefix = " ".join(mods)
        own = " ".join(tokens)
        syn_p = [p for p in dict.fromkeys(f"{prefix} {n}".strip() for n in syn) if p != own]
        hyp_p = [p for p in dict.fromkeys(f"{prefix} {n}".strip() for n in hyp) if p != own and p not in syn_p]
        return syn_p, hyp_p


def resolve_lexicon(params: SemanticsParams) -> SemanticsParams:
    """`lexicon: auto` made explicit: "wordnet" with the folder found, or "none" where no WordNet is installed.
    The config passes through this once when it is composed, so every stage key names the lexicon that ran."""
    if params.lexicon != "auto":
        return params
    try:
        found = find_wordnet(params.lexicon_dir)
    except ConfigError:
        return dataclasses.replace(params, lexicon="none")
    return dataclasses.replace(params, lexicon="wordnet", lexicon_dir=str(found))


@once_per_key(maxsize=4)
def load_lexicon(folder: str | None) -> Lexicon:
    """One `Lexicon` per resolved folder (None: the first of DEFAULT_DIRS that has WordNet)."""
    return Lexicon(find_wordnet(folder))
