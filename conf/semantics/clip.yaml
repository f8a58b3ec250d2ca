# Semantic field embedded with CLIP's text tower from the local CLIPSeg checkpoint (`semantics=clip`), so the
# field and the CLIPSeg backend read a phrase the same way (singer_core/semantics/clip.py).
# NOT MEASURED: no CLIP weights are available offline where this was written, so the numbers below are
# estimates from CLIP text embeddings being far more crowded than MiniLM's (unrelated prompts ~0.7-0.8).
# Before relying on them, run `python -m benchmarks.bench_semantics --encoder clip --sweep` with the weights
# and set them from the tune-half ranges it prints.
defaults:
  - minilm                 # words, negatives, clustering as for MiniLM; the cosine numbers are overridden here
  - _self_
encoder: clip
model_dir: ${oc.select:perception.clipseg.weights,models/clipseg-rd64-refined}  # the CLIPSeg checkpoint folder
threshold: 0.80
margin: 0.03
negative_margin: 0.02
score_floor: 0.75
synonym_match: 0.9       # estimates too (CLIP's unrelated prompts sit at 0.7-0.8): a WordNet phrasing must nearly name it
hypernym_match: 0.95
