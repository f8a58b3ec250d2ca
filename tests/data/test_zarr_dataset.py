"""Write-then-read tests of the SINGER Zarr dataset: schema, atomic parts, determinism, reader, torch view."""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import zarr

from singer_core.data import (
    ARRAY_NAMES,
    SCHEMA_VERSION,
    DatasetError,
    DatasetParams,
    ShardWriter,
    SingerDataset,
    finalize_dataset,
    list_parts,
    split_by_trajectory,
)
from singer_core.data import writer as writer_mod
from singer_core.errors import ConfigError
from tests.configs import load_group

ROOT = Path(__file__).resolve().parents[2]
PARAMS = DatasetParams(image_height=24, image_width=32, shard_windows=2, compression_level=3)
STEPS = PARAMS.steps
LOW, HIGH = [0.0, -8.0, -8.0, -3.0], [1.0, 8.0, 8.0, 3.0]
SCENES = {0: "office", 1: "warehouse"}
QUERIES = {0: "office chair", 1: "red ball", 2: "donut"}
SHARD_WINDOWS = (3, 2, 4)  # windows per written shard
CONFIG = {"seed": 0, "dataset": {"window_s": 2.0}, "queries": ["office chair", "red ball", "donut"]}


def make_batch(index: int, n_windows: int) -> dict[str, np.ndarray]:
    """Synthetic windows of shard `index`: rollouts of 2 windows each, ids unique per shard."""
    rng = np.random.default_rng(index)
    n = n_windows * STEPS
    win = np.repeat(np.arange(n_windows), STEPS)
    rollout = 100 * index + win // 2
    q = rng.normal(size=(n, 4))
    return {
        "image": rng.integers(0, 256, size=(n, 3, 24, 32), dtype=np.uint8),
        "semantic": rng.random((n, 24, 32)),
        "state": np.concatenate([rng.normal(size=(n, 6)), q / np.linalg.norm(q, axis=1, keepdims=True)], axis=1),
        "action": rng.uniform(LOW, HIGH, size=(n, 4)),
        "theta": np.stack([rng.uniform(0.5, 1.5, n), rng.uniform(0.5, 2.0, n)], axis=1),
        "t": (np.arange(n) % (2 * STEPS)) / PARAMS.control_hz,
        "scene_id": rollout % 2,
        "query_id": rollout % 3,
        "tree_id": np.full(n, index),
        "branch_id": rollout // 4,
        "rollout_id": rollout,
        "source": np.where(rollout % 2 == 1, index + 1, 0),  # odd rollouts: "DAgger round index+1"
    }


def write_shard(staging: str, index: int) -> str:
    """Top-level so spawned processes can run it."""
    w = ShardWriter(staging, PARAMS, LOW, HIGH)
    return str(w.write(index, make_batch(index, SHARD_WINDOWS[index]), SCENES, QUERIES))


def build(tmp: Path, order=(0, 1, 2)) -> Path:
    staging = tmp / "staging"
    for i in order:
        write_shard(str(staging), i)
    return finalize_dataset(staging, tmp / "ds.zarr", PARAMS, CONFIG, expected_parts=3)


def file_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def dataset_path(tmp_path_factory) -> Path:
    return build(tmp_path_factory.mktemp("seq"))


@pytest.fixture(scope="module")
def expected() -> dict[str, np.ndarray]:
    batches = [make_batch(i, n) for i, n in enumerate(SHARD_WINDOWS)]
    return {k: np.concatenate([b[k] for b in batches]) for k in ARRAY_NAMES}


# -- schema round trip -------------------------------------------------------------------------------
def test_round_trip_plain_zarr(dataset_path, expected):
    g = zarr.open_group(str(dataset_path), mode="r")
    n = sum(SHARD_WINDOWS) * STEPS
    for spec_name, dtype in [("image", "uint8"), ("semantic", "float16"), ("state", "float32"), ("t", "float32"),
                             ("rollout_id", "int32"), ("action", "float32"), ("theta", "float32"), ("source", "int32")]:
        a = g[spec_name]
        assert a.dtype == np.dtype(dtype)
        assert a.shape[0] == n
        assert a.chunks == (STEPS, *a.shape[1:])  # one window per chunk
        # image, semantic: one window per file (the parts' files, linked); the rest in shard_windows-long shards
        assert a.shards == (None if spec_name in ("image", "semantic") else (STEPS * PARAMS.shard_windows, *a.shape[1:]))
        np.testing.assert_array_equal(a[...], expected[spec_name].astype(dtype))
    assert g["image"].shape == (n, 3, 24, 32) and g["semantic"].shape == (n, 24, 32) and g["state"].shape == (n, 10)
    # Bytes unshuffled (bitshuffle scatters the images' bit planes: ~1.6x the bytes), multi-byte types byte-shuffled.
    assert [(c.cname.value, c.clevel, c.shuffle.value) for k in ("image", "semantic") for c in g[k].compressors] == [
        ("zstd", 3, "noshuffle"), ("zstd", 3, "shuffle")]
    np.testing.assert_array_equal(g["meta/chunk_ends"][...], np.arange(1, sum(SHARD_WINDOWS) + 1) * STEPS)
    attrs = g.attrs.asdict()
    assert attrs["schema_version"] == SCHEMA_VERSION and attrs["config"] == CONFIG
    assert attrs["queries"] == {str(k): v for k, v in QUERIES.items()}
    assert attrs["scenes"] == {str(k): v for k, v in SCENES.items()}
    assert set(attrs["versions"]) >= {"numpy", "zarr", "torch", "singer"} and "git_revision" in attrs
    assert [p["samples"] for p in attrs["parts"]] == [w * STEPS for w in SHARD_WINDOWS]
    assert all(len(p["sha256"]) == len(ARRAY_NAMES) for p in attrs["parts"])


def test_reader(dataset_path, expected):
    ds = SingerDataset.open(dataset_path)
    assert ds.num_samples == sum(SHARD_WINDOWS) * STEPS and ds.num_samples % 40 == 0
    assert ds.num_windows == sum(SHARD_WINDOWS) and ds.params == PARAMS
    assert ds.queries == QUERIES and ds.scenes == SCENES
    for i in (0, 4, ds.num_windows - 1):
        win = ds.window(i)
        for k in ARRAY_NAMES:
            np.testing.assert_array_equal(win[k], expected[k][i * STEPS:(i + 1) * STEPS].astype(win[k].dtype))
    for k in ("semantic", "state", "action", "theta", "t"):
        assert np.isfinite(ds[k][...].astype(np.float64)).all()
    ds.verify()
    with pytest.raises(IndexError):
        ds.window(ds.num_windows)


def test_blocks_read_whole_shards_in_order(dataset_path, expected):
    """`blocks` covers an array once, in order, one shard (shard_windows windows) per block."""
    ds = SingerDataset.open(dataset_path)
    starts, parts = zip(*ds.blocks("image"))
    shard = PARAMS.shard_windows * STEPS
    assert list(starts) == list(range(0, ds.num_samples, shard))
    assert all(len(p) == shard for p in parts[:-1]) and 0 < len(parts[-1]) <= shard
    np.testing.assert_array_equal(np.concatenate(parts), expected["image"])


def test_same_inputs_identical_bytes(tmp_path, dataset_path):
    again = build(tmp_path)
    assert file_bytes(again) == file_bytes(dataset_path)


def test_concurrent_threads_match_sequential(tmp_path, dataset_path):
    staging = tmp_path / "staging"
    with ThreadPoolExecutor(3) as pool:
        list(pool.map(lambda i: write_shard(str(staging), i), (2, 0, 1)))
    out = finalize_dataset(staging, tmp_path / "ds.zarr", PARAMS, CONFIG, expected_parts=3, remove_parts=True)
    assert file_bytes(out) == file_bytes(dataset_path)
    assert not staging.exists()


def test_concurrent_processes_match_sequential(tmp_path, dataset_path):
    staging = tmp_path / "staging"
    with mp.get_context("spawn").Pool(2) as pool:
        pool.starmap(write_shard, [(str(staging), i) for i in (1, 2, 0)])
    out = finalize_dataset(staging, tmp_path / "ds.zarr", PARAMS, CONFIG, expected_parts=3)
    assert file_bytes(out) == file_bytes(dataset_path)


# -- crashes leave nothing half-written -------------------------------------------------------------
def test_crash_mid_shard_leaves_no_part(tmp_path, monkeypatch):
    staging = tmp_path / "staging"
    write_shard(str(staging), 0)
    real, calls = zarr.Group.create_array, []

    def flaky(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 4:
            raise RuntimeError("simulated crash")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(zarr.Group, "create_array", flaky)
    with pytest.raises(RuntimeError, match="simulated crash"):
        write_shard(str(staging), 1)
    monkeypatch.setattr(zarr.Group, "create_array", real)
    assert sorted(p.name for p in staging.iterdir()) == ["part-000000"]
    assert list(list_parts(staging)) == [0]
    with pytest.raises(DatasetError, match=r"parts \[1, 2\] are missing"):
        finalize_dataset(staging, tmp_path / "ds.zarr", PARAMS, CONFIG, expected_parts=3)

    write_shard(str(staging), 1)
    calls.clear()
    monkeypatch.setattr(zarr.Group, "create_array", flaky)
    with pytest.raises(RuntimeError, match="simulated crash"):
        finalize_dataset(staging, tmp_path / "ds.zarr", PARAMS, CONFIG)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["staging"]


# -- torch view and splits --------------------------------------------------------------------------
def test_window_dataset_whole_windows(dataset_path, expected):
    import torch

    from singer_core.data import WindowDataset

    wd = WindowDataset(dataset_path)
    assert len(wd) == sum(SHARD_WINDOWS)
    item = wd[5]
    assert item["image"].shape == (STEPS, 3, 24, 32) and item["image"].dtype == torch.uint8
    np.testing.assert_array_equal(item["state"].numpy(), expected["state"][5 * STEPS:6 * STEPS].astype(np.float32))
    batch = next(iter(torch.utils.data.DataLoader(wd, batch_size=4, shuffle=True)))
    assert batch["action"].shape == (4, STEPS, 4)


def test_window_dataset_anchors_never_cross_chunk_ends(dataset_path, expected):
    from singer_core.data import WindowDataset, history_horizon_steps

    ds = SingerDataset.open(dataset_path)
    history, horizon = 3, 8
    wd = WindowDataset(ds, delta_steps=history_horizon_steps(history, horizon), in_memory=True)
    assert len(wd) == ds.num_windows * (STEPS - history - horizon + 1)
    ends = ds.chunk_ends
    for i in range(len(wd)):
        idx = wd.item_indices(i)
        w = int(np.searchsorted(ends, wd.anchors[i], side="right"))
        lo, hi = (ends[w - 1] if w else 0), ends[w]
        for k, ix in idx.items():
            assert lo <= ix.min() and ix.max() < hi, (i, k)
        assert int(wd.windows[wd.anchor_window[i]]) == w
    lazy = pickle.loads(pickle.dumps(WindowDataset(dataset_path, delta_steps=history_horizon_steps(history, horizon))))
    for i in (0, 77, len(wd) - 1):
        a, b = wd[i], lazy[i]
        assert b["image"].shape == (history + 1, 3, 24, 32) and b["action"].shape == (horizon, 4)
        for k in ("image", "semantic", "state", "action", "rollout_id"):
            np.testing.assert_array_equal(a[k].numpy(), b[k].numpy())
        t = int(a["anchor_index"])
        np.testing.assert_array_equal(b["action"].numpy(), expected["action"][t:t + horizon].astype(np.float32))
        assert int(b["rollout_id"]) == expected["rollout_id"][t]
    with pytest.raises(DatasetError, match="span 45 steps"):
        WindowDataset(ds, delta_steps=history_horizon_steps(20, 25))


def test_split_by_trajectory_disjoint(dataset_path):
    ds = SingerDataset.open(dataset_path)
    rollout = ds.window_ids()["rollout_id"]
    train, val = split_by_trajectory(ds, 0.3, seed=1)
    assert len(train) and len(val) and len(train) + len(val) == ds.num_windows
    assert not set(train) & set(val)
    assert not set(rollout[train]) & set(rollout[val])
    again = split_by_trajectory(ds, 0.3, seed=1)
    assert all(np.array_equal(a, b) for a, b in zip((train, val), again))
    ids = ds.window_ids()
    tr, va = split_by_trajectory(ds, 0.4, seed=0, level="branch")
    key = lambda w: (ids["scene_id"][w], ids["query_id"][w], ids["tree_id"][w], ids["branch_id"][w])  # noqa: E731
    assert not {key(w) for w in tr} & {key(w) for w in va}

    from singer_core.data import WindowDataset

    val_view = WindowDataset(ds, windows=val)
    assert len(val_view) == len(val)
    assert {int(val_view[i]["rollout_id"]) for i in range(len(val_view))} == set(rollout[val].tolist())


# -- clear errors -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda b: b["state"].__setitem__((5, 0), np.nan), "state has NaN"),
        (lambda b: b["action"].__setitem__((7, 0), 1.5), r"action\[7, 0\] = 1.5 \(thrust\) is outside \[0, 1\]"),
        (lambda b: b.update({k: v[:50] for k, v in b.items()}), "sample count 50 is not a positive multiple of"),
        (lambda b: b.update(t=b["t"][:-40]), "mismatched lengths"),
        (lambda b: b["rollout_id"].__setitem__(10, 99), "window 0 mixes rollout_id"),
        (lambda b: b["source"].__setitem__(10, 7), "window 0 mixes source"),
        (lambda b: b["source"].__setitem__(slice(0, 40), -1), r"source must be in 0\.\.2\^31-1"),
        (lambda b: b.update(image=b["image"].astype(np.float32)), "image must be uint8"),
        (lambda b: b.pop("theta"), r"missing \['theta'\]"),
    ],
)
def test_bad_batches_are_refused(tmp_path, mutate, match):
    batch = make_batch(0, 2)
    mutate(batch)
    with pytest.raises(DatasetError, match=match):
        ShardWriter(tmp_path, PARAMS, LOW, HIGH).write(0, batch, SCENES, QUERIES)
    assert not list_parts(tmp_path) and not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp")]


def test_source_round_trips_per_sample_and_per_window(dataset_path, expected, tmp_path):
    """source: 0 = expert, k = DAgger round k; stored per sample, constant per window, read back per window and per
    torch item; a writer that leaves it out writes expert samples (0)."""
    from singer_core.data import WindowDataset

    ds = SingerDataset.open(dataset_path)
    src = ds["source"][...]
    assert src.dtype == np.int32 and set(src.tolist()) == {0, 1, 3}  # shard 1 holds one even rollout
    np.testing.assert_array_equal(src, expected["source"])
    np.testing.assert_array_equal(ds.window_ids()["source"], expected["source"][::STEPS])
    items = WindowDataset(ds)
    assert [int(items[w]["source"]) for w in range(ds.num_windows)] == expected["source"][::STEPS].tolist()
    batch = make_batch(0, 2)
    del batch["source"]
    part = ShardWriter(tmp_path, PARAMS, LOW, HIGH).write(0, batch, SCENES, QUERIES)
    np.testing.assert_array_equal(zarr.open_group(str(part), mode="r")["source"][...], np.zeros(2 * STEPS, np.int32))


def test_missing_id_text_is_refused(tmp_path):
    with pytest.raises(DatasetError, match=r"query_id ids \[2\] have no entry"):
        ShardWriter(tmp_path, PARAMS).write(0, make_batch(0, 6), SCENES, {0: "chair", 1: "ball"})


def test_unwritable_output_dir(tmp_path, monkeypatch):
    locked = tmp_path / "locked"
    locked.mkdir()
    if os.geteuid() == 0:  # root ignores permission bits: make the probe file fail as the kernel would

        def denied(*_a, **_k):
            raise PermissionError(13, "Permission denied")

        monkeypatch.setattr(writer_mod.tempfile, "mkstemp", denied)
    else:
        locked.chmod(0o500)
    target = locked / "x"
    with pytest.raises(DatasetError) as err:
        ShardWriter(target, PARAMS)
    if os.geteuid() != 0:
        locked.chmod(0o700)
    hint = "set paths.artifacts to a writable folder"
    assert str(err.value) == f"cannot write dataset to {target}: permission denied; {hint}"


def test_open_refuses_non_datasets(tmp_path, dataset_path):
    with pytest.raises(DatasetError, match="folder does not exist"):
        SingerDataset.open(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="is not a SINGER dataset"):
        SingerDataset.open(tmp_path / "empty")
    zarr.open_group(str(tmp_path / "plain.zarr"), mode="w")
    with pytest.raises(DatasetError, match="is not a SINGER dataset"):
        SingerDataset.open(tmp_path / "plain.zarr")
    with pytest.raises(DatasetError, match="staging part"):
        SingerDataset.open(Path(write_shard(str(tmp_path / "staging"), 1)))


def test_schema_version_and_corruption_are_detected(tmp_path):
    path = build(tmp_path)
    g = zarr.open_group(str(path), mode="r+")
    g["action"][3] = np.array([0.5, 0.0, 0.0, 0.0], dtype=np.float32)
    with pytest.raises(DatasetError, match="does not match its sha256"):
        SingerDataset.open(path).verify()
    g.attrs["schema_version"] = 0
    with pytest.raises(DatasetError) as err:
        SingerDataset.open(path)
    assert str(err.value) == f"dataset {path} has schema version 0, this code reads {SCHEMA_VERSION}; regenerate it"


def test_params_validation_and_yaml():
    with pytest.raises(ConfigError, match="dataset.window_s \\* control_hz must be a whole number"):
        DatasetParams(window_s=2.01)
    with pytest.raises(ConfigError, match="dataset.window_steps=30 disagrees"):
        DatasetParams(window_steps=30)
    with pytest.raises(ConfigError, match="dataset.shard_windows must be >= 1"):
        DatasetParams(shard_windows=0)
    with pytest.raises(ConfigError, match="dataset.compression_level"):
        DatasetParams(compression_level=12)
    assert DatasetParams(window_s=1.0, control_hz=10.0, window_steps=10).steps == 10
    params = load_group(DatasetParams, "dataset/default")
    assert isinstance(params, DatasetParams) and params.steps == 40
