"""Faults on the smoke preset: real `singer` processes killed with SIGKILL during rollouts (the second batch, its
output written but not yet published), in the middle of a shard's Zarr writes and during training; a disk that
fills up while the dataset is assembled. After each, the next run reuses every finished stage, nothing partial is visible, and
the final dataset and evaluation equal those of an uninterrupted run (the session's `smoke_pipeline`).

The chain shares one artifacts root F; its scene/centroid/tree/trajectory stages are copied from the
uninterrupted run (they are not under test and cost a text-encoder load), everything from the rollouts on
is computed by the interrupted processes themselves. Processes are forked from `forkrun.py` (imports paid
once); the kills come from the `SINGER_FAULT_AT` hook (tasks/faults.py) or from a patched Zarr write.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ["experiment=smoke"]
GENERATION = ("scene", "centroid", "tree", "trajectories", "rollouts", "shard", "dataset")
LEARNING = ("train_history", "train_command", "onnx", "evaluate")


class Singer:
    """`singer ARGS` in a process forked from forkrun.py; returns (returncode, stdout, stderr)."""

    def __init__(self, logs: Path) -> None:
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}  # as the test process (conftest)
        for k in ("MLFLOW_TRACKING_URI", "SINGER_MLFLOW_ARTIFACTS", "SINGER_MLFLOW_EXPERIMENT", "SINGER_FAULT_AT",
                  "SINGER_DEBUG"):
            env.pop(k, None)  # each run's own artifacts root decides
        self.logs, self.n = logs, 0
        self.proc = subprocess.Popen([sys.executable, "-m", "tests.flows.forkrun"], cwd=ROOT, env=env, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        assert json.loads(self.proc.stdout.readline()) == {"ready": True}

    def __call__(self, *argv: str, fault: str | None = None, zarr_fault: dict | None = None) -> tuple[int, str, str]:
        self.n += 1
        out, err = self.logs / f"{self.n}.out", self.logs / f"{self.n}.err"
        req = {"argv": list(argv), "env": {"SINGER_FAULT_AT": fault} if fault else {}, "unset": [] if fault else
               ["SINGER_FAULT_AT"], "stdout": str(out), "stderr": str(err), "zarr_fault": zarr_fault}
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        rc = json.loads(self.proc.stdout.readline())["returncode"]
        return rc, out.read_text(), err.read_text()

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(30)


def published(art: Path) -> dict[tuple[str, str], tuple[int, int]]:
    """Every published stage output: (stage, key) -> (inode, mtime_ns) of its marker."""
    out = {}
    for d in sorted((art / "cache").glob("*/*")):
        if d.is_dir() and not d.name.startswith("."):
            marker = d / "stage.json"
            assert marker.is_file(), f"{d} is visible without its marker: a partial output"
            st = marker.stat()
            out[(d.parent.name, d.name)] = (st.st_ino, st.st_mtime_ns)
    return out


def temporaries(art: Path) -> list[Path]:
    return sorted(p for p in (art / "cache").glob("*/.tmp-*") if p.is_dir())


def stale(cfg) -> set[tuple[str, str]]:
    """What `singer status` says the next run must compute (generation stages) plus the learning stages not done."""
    from flows.plan import make_plan
    from flows.status import stage_status
    from tasks.store import StageStore

    out = {(r["stage"], r["key"]) for r in stage_status(cfg) if r["state"] == "stale"}
    plan, store = make_plan(cfg), StageStore(cfg.paths.artifacts)
    later = [*plan.learning, plan.evaluation[-1]]
    return out | {(n.name, n.key) for n in later if not store.done(n.name, n.key)}


@pytest.fixture(scope="module")
def chain(smoke_pipeline, tmp_path_factory):
    """Run the interrupted chain once; returns what each step observed (the tests below assert on it)."""
    from flows.config import load_config
    from flows.plan import make_plan

    ref_art, _ = smoke_pipeline
    art = tmp_path_factory.mktemp("faults")
    ov = SMOKE + [f"paths.artifacts={art}"]
    cfg = load_config(ov)
    plan = make_plan(cfg)
    t = plan.targets[0]
    for n in (t.scene, t.centroid, t.tree, t.trajectories):
        shutil.copytree(ref_art / "cache" / n.name / n.key, art / "cache" / n.name / n.key)
    t0, cpu0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
    singer = Singer(tmp_path_factory.mktemp("fault-logs"))
    print(f"forkrun ready in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    steps: dict[str, dict] = {}

    todo = [stale(cfg)]

    def step(name: str, *argv: str, **fault) -> None:
        before = published(art)
        t0 = time.perf_counter()
        rc, out, err = singer(*argv, *ov, **fault)
        wall = time.perf_counter() - t0
        after = published(art)
        todo.append(stale(cfg))
        steps[name] = {"rc": rc, "out": out, "err": err, "before": before, "after": after, "todo": todo[-2],
                       "temporaries": temporaries(art), "stale_after": todo[-1], "wall_s": wall}
        print(f"fault step {name}: rc {rc}, {wall:.1f} s", file=sys.stderr)

    try:
        step("rollouts", "generate", fault="rollouts#2")  # kill -9 in the second rollout batch
        step("shard", "generate", zarr_fault={"path_contains": ".tmp-part-", "nth": 3, "action": "kill"})
        step("full_disk", "generate", zarr_fault={"path_contains": ".dataset.zarr.tmp-", "nth": 4, "action": "enospc"})
        step("training", "run", fault="train_command.epoch#1")  # kill -9 in stage 2, after its first epoch
        step("final", "run")
    finally:
        singer.close()
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime
    print(f"fault chain: {time.perf_counter() - t0:.0f} s wall, {cpu:.0f} s CPU in the singer processes", file=sys.stderr)
    return {"art": art, "ref": smoke_pipeline, "ov": ov, "steps": steps}


def _reused(s: dict) -> None:
    """Every output published before the step is still there, untouched (same inode and mtime)."""
    for k, v in s["before"].items():
        assert s["after"].get(k) == v, f"{k} was rewritten or removed"


def _only_stale_computed(s: dict) -> None:
    new = set(s["after"]) - set(s["before"])
    assert new <= s["todo"], f"computed stages that were fresh: {new - s['todo']}"


@pytest.mark.parametrize("name, stage", [("rollouts", "rollouts"), ("shard", "shard"), ("training", "train_command")])
def test_kill_leaves_nothing_partial_and_the_rerun_resumes(chain, name, stage):
    s = chain["steps"][name]
    assert s["rc"] == -9, (s["rc"], s["err"][-2000:])  # really SIGKILLed at the hook, not failed or finished
    _reused(s)
    _only_stale_computed(s)
    assert any(st == stage for st, _ in s["stale_after"]), f"the killed {stage} stage looks finished"
    assert any(p.parent.name == stage for p in s["temporaries"]), "the kill should leave the stage's temporary folder"
    if name == "rollouts":  # the first batch was published before the kill and is kept
        assert sum(st == "rollouts" for st, _ in s["after"]) == 1
    if name == "training":  # stage 1 finished before the kill: the final run must reuse it
        assert any(st == "train_history" for st, _ in s["after"]) and ("dataset", chain["ref"][1]["dataset_key"]) in s["after"]
    order = list(chain["steps"])
    following = chain["steps"][order[order.index(name) + 1]]
    assert not set(s["temporaries"]) & set(following["temporaries"]), "the next run did not sweep the dead writer's folder"


def test_full_disk_is_one_line_and_keeps_earlier_outputs(chain):
    from singer_core.data.verify import verify_part

    s = chain["steps"]["full_disk"]
    assert s["rc"] == 2, s["err"][-2000:]
    lines = [ln for ln in s["err"].splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in s["err"], s["err"][-2000:]
    assert lines[0].startswith("error: cannot write the dataset stage under ") and "No space left on device (ENOSPC)" in lines[0]
    assert "earlier outputs are intact" in lines[0]
    _reused(s)
    _only_stale_computed(s)  # the shard killed in the previous step is recomputed, then the disk fills up
    assert not any(st == "dataset" for st, _ in s["after"])
    assert not [p for p in s["temporaries"] if p.parent.name == "dataset"], "the failed stage's temporary folder is left"
    shards = [key for st, key in s["after"] if st == "shard"]
    assert shards
    for key in shards:  # a batch whose rollouts were all discarded has no part
        part = chain["art"] / "cache" / "shard" / key / "staging" / "part-000000"
        assert not part.exists() or not verify_part(part)


def test_final_run_reuses_everything_and_equals_the_uninterrupted_run(chain):
    """The determinism test, too: two runs of the same config and seed from empty artifact roots (one of them
    interrupted four times) give bit-identical datasets, identical training losses and identical evaluations."""
    from singer_core.data import verify_dataset

    s = chain["steps"]["final"]
    assert s["rc"] == 0, s["err"][-3000:]
    _reused(s)
    assert not s["stale_after"] and not s["temporaries"]
    table = {ln.split()[0]: ln.split()[1:] for ln in s["out"].splitlines() if ln.split()[:1] and ln.split()[0] in GENERATION}
    assert table and all(v[0] == "0" for v in table.values()), s["out"]  # generation: computed 0, all cached
    learn = {ln.split()[0]: ln.split()[1] for ln in s["out"].splitlines() if ln.split()[:1] and ln.split()[0] in LEARNING}
    assert learn["train_history"] == "cached" and learn["train_command"] == "computed", s["out"]
    ref_art, ref = chain["ref"]
    mine = verify_dataset(Path(s["out"].split("-> ")[1].split()[0]))
    theirs = verify_dataset(Path(ref["dataset_path"]))
    assert mine.ok and theirs.ok, (mine.problems, theirs.problems)
    assert mine.content_digest == theirs.content_digest and mine.samples == ref["dataset"]["samples"]
    from tasks.store import StageStore

    a, b = StageStore(chain["art"]), StageStore(ref_art)
    for st in ("train_history", "train_command"):
        key = ref["learn"][st]["key"]
        assert a.record(st, key)["summary"]["best_val_loss"] == b.record(st, key)["summary"]["best_val_loss"]
        losses = [[{k: v for k, v in e.items() if not k.startswith("samples_per_")} for e in json.loads(
                   (x.path(st, key) / "history.json").read_text())] for x in (a, b)]  # every epoch's losses; throughput is timing
        assert losses[0] == losses[1]
    ek = ref["evaluate"]["key"]
    assert json.loads((a.path("evaluate", ek) / "metrics.json").read_text()) == \
        json.loads((b.path("evaluate", ek) / "metrics.json").read_text())
