"""The planning gate (tasks.stage.PriorityGate): at most `slots` holders, freed slots go lowest priority first,
and run_stage gates only the stage families of `tasks.stage.GATES` (planning, DAgger flights, shards)."""

from __future__ import annotations

import threading
import time

import pytest

from tasks.stage import PriorityGate


def _run_all(gate: PriorityGate, priorities: list[int], hold_s: float = 0.02) -> tuple[list[int], int]:
    """Start one thread per priority while a first holder blocks the gate; return the order they entered in and
    the most holders seen at once."""
    order, active, peak, lock = [], [0], [0], threading.Lock()
    release = threading.Event()

    def first() -> None:
        with gate.hold(-1):
            release.wait(5)

    def worker(p: int) -> None:
        with gate.hold(p):
            with lock:
                order.append(p)
                active[0] += 1
                peak[0] = max(peak[0], active[0])
            time.sleep(hold_s)
            with lock:
                active[0] -= 1

    blocker = threading.Thread(target=first)
    blocker.start()
    time.sleep(0.05)
    threads = [threading.Thread(target=worker, args=(p,)) for p in priorities]
    for t in threads:  # all queue behind the blocker, in an order unrelated to their priority
        t.start()
    time.sleep(0.1)
    release.set()
    for t in [blocker, *threads]:
        t.join(5)
    return order, peak[0]


def test_one_slot_serves_the_lowest_priority_first():
    order, peak = _run_all(PriorityGate(1), [5, 3, 9, 0, 7, 1])
    assert order == [0, 1, 3, 5, 7, 9] and peak == 1


def test_two_slots_never_admit_three():
    order, peak = _run_all(PriorityGate(2), list(range(10))[::-1], hold_s=0.05)
    assert sorted(order) == list(range(10)) and peak == 2


def test_zero_slots_is_no_gate():
    _, peak = _run_all(PriorityGate(0), [1, 2, 3, 4], hold_s=0.2)
    assert peak == 4


def test_an_interrupted_waiter_leaves_the_line(monkeypatch):
    gate = PriorityGate(1)

    def interrupted(*a, **k):
        raise KeyboardInterrupt  # as a signal arriving while the thread is queued

    with gate.hold(0):
        monkeypatch.setattr(gate._cv, "wait", interrupted)
        with pytest.raises(KeyboardInterrupt):
            with gate.hold(1):
                pass
        monkeypatch.undo()
        assert not gate._waiting
    with gate.hold(2):  # the slot is free again and nobody is queued in front
        assert gate._free == 0


def test_training_runs_on_one_thread_whoever_asks_and_errors_come_back():
    """Every training stage fits on the same thread (one OpenMP team for torch), not on the pool thread that ran
    the stage; a failure inside the fit reaches the stage's thread."""
    from tasks.training import _on_trainer

    seen, errors = [], []

    def ask() -> None:
        seen.append((threading.get_ident(), _on_trainer(threading.get_ident)))

    callers = [threading.Thread(target=ask) for _ in range(4)]
    for t in callers:
        t.start()
    for t in callers:
        t.join(10)
    trainers = {ran for _, ran in seen}
    assert len(seen) == 4 and len(trainers) == 1 and not trainers & {asked for asked, _ in seen}

    def fails() -> None:
        raise ValueError("bad epoch")

    try:
        _on_trainer(fails)
    except ValueError as e:
        errors.append(str(e))
    assert errors == ["bad epoch"] and _on_trainer(threading.get_ident) in trainers  # the thread lives on


@pytest.mark.parametrize(("name", "slots", "peak"), [("shard", 2, 2), ("shard", 0, 6), ("rollouts", 2, 6)])
def test_run_stage_gates_the_shards_by_runner_render_slots(tmp_path, name, slots, peak):
    """Shards (the renders) go through the `render` gate in plan order; other stages are not held by it."""
    from tasks.stage import Node, Stage, StageContext, run_stage, set_schedule

    active, seen, lock, all_in = [0], [0], threading.Lock(), threading.Event()

    def body(ctx, n, tmp):
        with lock:
            active[0] += 1
            seen[0] = max(seen[0], active[0])
            if active[0] == 6:
                all_in.set()
        all_in.wait(5.0 if peak == 6 else 0.15)  # ungated: hold until all six are in, however loaded the box
        with lock:
            active[0] -= 1
        return {"i": n.inputs["i"]}

    stage = Stage(name, name, "1", "test", "i", {}, body)
    nodes = [Node(stage, {"i": i}) for i in range(6)]
    set_schedule({"render": slots}, nodes)
    try:
        ctx = StageContext(str(tmp_path))
        threads = [threading.Thread(target=run_stage, args=(n, ctx)) for n in nodes]
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
    finally:
        set_schedule({}, [])
    assert seen[0] == peak
    assert all(ctx.store.done(name, n.key) for n in nodes)
