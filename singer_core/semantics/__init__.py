"""Text encoder, WordNet lexicon, the decision rule that resolves a query to one label, per-Gaussian similarity
and localisation.

`SemanticsParams` lives in `params` (imported by both the encoders and the field, which do not import each
other); CLIP's text tower is in `semantics.clip`, imported only when ``semantics.encoder`` is "clip".
"""

from singer_core.semantics.decide import (
    Decision,
    candidate_labels,
    content_tokens,
    content_words,
    decide,
    query_core,
    words,
)
from singer_core.semantics.encoder import MiniLMEncoder, TextEncoder, make_encoder, packaged_minilm_dir
from singer_core.semantics.field import (
    Localisation,
    cluster_points,
    colour_names,
    gaussian_similarity,
    label_cosines,
    label_embeddings,
    locate,
    query_embedding,
    query_scores,
    resolve,
    sense_ranker,
)
from singer_core.semantics.lexicon import Lexicon, find_wordnet, load_lexicon, resolve_lexicon
from singer_core.semantics.params import ENCODERS, HEATMAPS, LEXICONS, SemanticsParams

__all__ = [
    "ENCODERS",
    "HEATMAPS",
    "LEXICONS",
    "Decision",
    "Lexicon",
    "Localisation",
    "MiniLMEncoder",
    "SemanticsParams",
    "TextEncoder",
    "candidate_labels",
    "cluster_points",
    "colour_names",
    "content_tokens",
    "content_words",
    "decide",
    "find_wordnet",
    "gaussian_similarity",
    "label_cosines",
    "label_embeddings",
    "load_lexicon",
    "resolve_lexicon",
    "locate",
    "make_encoder",
    "packaged_minilm_dir",
    "query_core",
    "query_embedding",
    "query_scores",
    "resolve",
    "sense_ranker",
    "words",
]
