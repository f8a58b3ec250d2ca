"""CLIP's text tower as the field's encoder, on the tiny random CLIPSeg checkpoint the perception tests build.

No real CLIP weights exist offline here, so these tests check the loading and embedding code (the same loader as
the CLIPSeg backend, per-string encoding, unit norm, the conditional embedding CLIPSeg itself uses) and the
config wiring, not how well CLIP ranks paraphrases (`benchmarks/bench_semantics.py --encoder clip` measures that).
"""

from __future__ import annotations

import dataclasses
import socket

import numpy as np
import pytest

from singer_core.errors import ConfigError
from singer_core.semantics import SemanticsParams, TextEncoder, locate, make_encoder, resolve_lexicon
from singer_core.semantics.clip import CLIPTextEncoder
from tests.perception.test_clipseg import write_checkpoint
from tests.semantics.test_field import box, make_scene


def _no_network(*args, **kwargs):
    raise AssertionError("the CLIP text encoder tried to open a network connection")


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    return write_checkpoint(tmp_path_factory.mktemp("clipseg") / "clipseg-tiny")


@pytest.fixture(scope="module")
def clip(weights) -> CLIPTextEncoder:
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(socket.socket, "connect", _no_network)
        mp.setattr(socket, "create_connection", _no_network)
        enc = make_encoder(SemanticsParams(encoder="clip", model_dir=str(weights)), "cpu")
        enc.encode(["warm"])
    return enc


def test_protocol_shape_and_unit_norm(clip):
    assert isinstance(clip, TextEncoder) and clip.name == "clip" and clip.dim == 16
    emb = clip.encode(["red chair", "a very long description of a chair " * 4])  # longer than the 16-token context
    assert emb.shape == (2, 16) and emb.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(emb, axis=1), 1.0, atol=1e-5)
    assert clip.encode([]).shape == (0, 16)


def test_each_string_alone_and_equal_to_clipsegs_own_query_embedding(clip):
    clip.clear_cache()
    alone = clip.encode(["chair"])[0].copy()
    clip.clear_cache()
    assert np.array_equal(clip.encode(["a much longer sentence here", "chair"])[1], alone)
    cond = clip._clipseg.encode_query("chair")[0].numpy()  # what CLIPSeg conditions its decoder on
    np.testing.assert_allclose(alone, cond / np.linalg.norm(cond), atol=1e-6)


def test_locates_exact_labels_through_the_same_rule(clip):
    scene = make_scene([("red chair", box([0, 0, -0.5], [0.4] * 3)), ("desk", box([3, 0, -0.5], [0.6, 0.4, 0.2])),
                        ("floor", box([1.5, 0, 0], [5, 3, 0], 0.2))])
    params = dataclasses.replace(SemanticsParams(encoder="clip", model_dir="unused"), threshold=0.0, margin=0.0,
                                 negative_margin=-2.0)  # random weights: only exactness is meaningful
    for label in ("red chair", "desk"):
        assert locate(scene, label, clip, params).label == label


def test_missing_weights_fail_with_both_keys_and_how_to_get_them(tmp_path):
    with pytest.raises(ConfigError, match=r"text encoder 'clip' \(semantics.model_dir=.*nope\): perception.clipseg.weights: "
                                          r".*is not a folder.*huggingface-cli download"):
        make_encoder(SemanticsParams(encoder="clip", model_dir=str(tmp_path / "nope")))
    with pytest.raises(ConfigError, match="semantics.encoder=clip needs semantics.model_dir"):
        CLIPTextEncoder(None)


def test_clip_config_follows_the_clipseg_weights():
    from flows.config import load_config

    assert load_config(["semantics=clip"]).semantics.model_dir == "models/clipseg-rd64-refined"
    cfg = load_config(["semantics=clip", "perception=clipseg", "perception.clipseg.weights=/data/clipseg"])
    assert cfg.semantics.encoder == "clip" and cfg.semantics.model_dir == "/data/clipseg"
    assert load_config([]).semantics == resolve_lexicon(SemanticsParams())  # lexicon auto, resolved as composed
