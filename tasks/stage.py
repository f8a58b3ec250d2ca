"""Stage declarations: the DAG held as data.

A `Stage` is declared once, in the module of its family (`tasks.scene`, `tasks.planning`, ...): its name (the
store folder), what it reads of the config, its upstream stages, its code version and its body — a plain
function over singer_core that writes the output into a temporary folder. A `Node` is one instance of a stage
in a plan: its typed inputs and the keys of the upstream instances it reads. The key is derived from the
node by one function (`Node.key`), and everything else uses that one key: the plan, `singer status`, the
Prefect task's cache key (`tasks.prefect_tasks`), the inline runner and `run_stage`, which publishes the
body's output under it. Adding a stage is one declaration and one body.

    key = hash(stage name, stage version, stage.select(inputs), {role: upstream key})
"""

from __future__ import annotations

import functools
import heapq
import itertools
import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tasks.store import StageStore, stage_key

Body = Callable[["StageContext", "Node", Path], dict]


def _same(inputs: Any) -> Any:
    return inputs


@dataclass(frozen=True)
class Stage:
    """One box of the DAG.

    name: the store folder (`cache/<name>/<key>/`) and the name hashed into keys; title: what progress bars and
    the Prefect UI call it; version: bump it when the body's output changes for the same inputs; family: the
    `tasks` module it lives in; reads: the config slice, in words (the docs' declaration table);
    upstream: role -> upstream stage name (a role ending in `*` is a family of numbered or named roles, e.g.
    `shard*` for shard00000, shard00001, ...); body(ctx, node, tmp) -> summary writes the output into `tmp`;
    select(inputs) -> the config slice hashed into the key and recorded in stage.json (default: all inputs).
    """

    name: str
    title: str
    version: str
    family: str
    reads: str
    upstream: Mapping[str, str]
    body: Body
    select: Callable[[Any], Any] = _same

    def upstream_stage(self, role: str) -> str:
        """The stage name behind an upstream role (`shard00003` -> `shard`)."""
        if role in self.upstream:
            return self.upstream[role]
        for pattern, stage in self.upstream.items():
            if pattern.endswith("*") and role.startswith(pattern[:-1]):
                return stage
        raise KeyError(f"stage {self.name} declares no upstream role {role!r} (declared: {list(self.upstream)})")


@dataclass(frozen=True)
class Node:
    """One stage instance of a plan. inputs: what the body reads (typed config slices, names, lists);
    upstream: role -> key of the upstream instance; label: what `singer status` prints beside it."""

    stage: Stage
    inputs: Any
    upstream: dict[str, str] = field(default_factory=dict)
    label: str = ""

    @functools.cached_property
    def config(self) -> Any:
        """The config slice this instance's key covers (and its stage.json records)."""
        return self.stage.select(self.inputs)

    @functools.cached_property
    def key(self) -> str:
        return stage_key(self.stage.name, self.stage.version, self.config, self.upstream)

    @property
    def name(self) -> str:
        return self.stage.name

    def __reduce__(self):  # cached properties are recomputed where a node lands (a Dask worker)
        return (Node, (self.stage, self.inputs, self.upstream, self.label))


def node(stage: Stage, inputs: Any, label: str = "", **upstream: Node | str) -> Node:
    """A node whose upstream roles are given as nodes (or keys): `node(TREE, inputs, scene=s, centroid=c)`."""
    for role in upstream:
        stage.upstream_stage(role)  # a role the declaration does not have is a bug in the plan
    return Node(stage, inputs, {r: u if isinstance(u, str) else u.key for r, u in upstream.items()}, label)


@dataclass(frozen=True)
class StageContext:
    """What a body gets besides its node: where the store is and how to run (none of it enters a key).

    device: torch device of the run; threads: torch CPU threads for the render stages (runner.threads_per_worker);
    resolved: the run's resolved config, recorded in the dataset's attributes and in MLflow runs; mpc_processes:
    worker processes for the MPC: rollouts and DAgger's relabelling (runner.mpc_processes; 0: in the stage's thread,
    `tasks.mpc_pool`)."""

    artifacts: str
    device: str = "cpu"
    threads: int = 1
    resolved: dict = field(default_factory=dict)
    mpc_processes: int = 0

    @property
    def store(self) -> StageStore:
        return StageStore(self.artifacts)

    def input(self, node: Node, role: str) -> Path:
        """The output folder of the upstream instance `role` of `node`."""
        return self.store.path(node.stage.upstream_stage(role), node.upstream[role])


class PriorityGate:
    """At most `slots` holders at once; a freed slot goes to the waiter with the lowest priority value.

    Why: Prefect's thread pool starts every stage whose inputs are ready at once. With 60+ targets, all their
    centroid, tree and trajectory stages then share two cores and the GIL, each finishing only after all of
    them (a minute and more), while the rollout chain, the critical path (CasADi's process lock serialises
    it), waits for its first batch. Gated and taken in plan order (the plan lists each target's chain before
    the next target's), the first rollouts can start seconds in and each next batch is ready in time.
    """

    def __init__(self, slots: int) -> None:
        self.slots = slots
        self._free = slots
        self._waiting: list[tuple[int, int]] = []
        self._cv = threading.Condition()
        self._tie = itertools.count()

    @contextmanager
    def hold(self, priority: int) -> Iterator[None]:
        if self.slots <= 0:  # no limit
            yield
            return
        with self._cv:
            me = (priority, next(self._tie))
            heapq.heappush(self._waiting, me)
            try:
                while self._free == 0 or self._waiting[0] != me:
                    self._cv.wait()
            except BaseException:  # interrupted while queued: leave the line, or it blocks everyone behind
                self._waiting.remove(me)
                heapq.heapify(self._waiting)
                self._cv.notify_all()
                raise
            heapq.heappop(self._waiting)
            self._free -= 1
            self._cv.notify_all()  # the next in line may take a slot that is still free
        try:
            yield
        finally:
            with self._cv:
                self._free += 1
                self._cv.notify_all()


# Gated stage families: the short planning stages in front of the rollout chain, DAgger's flights (52 of them
# at once shared two cores and the GIL, so each round's last flight ended ~10 min in; a few at a time, one flies
# while another relabels under CasADi's lock), and the shards: every finished rollout batch made one more shard
# ready, and all of them rendering at once crowded the MPC worker processes, which fly the rollouts, off the cores.
GATES = {"centroid": "planning", "tree": "planning", "trajectories": "planning", "dagger_fly": "dagger",
         "shard": "render"}
_gates: dict[str, PriorityGate] = {}
_NO_GATE = PriorityGate(0)  # stages of no gated family
_priority: dict[str, int] = {}


def set_schedule(slots: Mapping[str, int], order: list[Node]) -> None:
    """Gate each family of `GATES` to `slots[family]` stages at once in this process (0 or absent: no gate),
    first come in `order` (the plan's submission order). Only scheduling: no key, output or record changes."""
    global _gates, _priority
    _gates = {family: PriorityGate(n) for family, n in slots.items()}
    _priority = {n.key: i for i, n in enumerate(order)}


def run_stage(node: Node, ctx: StageContext) -> dict:
    """The stage record of `node`: read from the store, or computed by its body and published under its key.

    Gated stages wait for a slot of their family's `PriorityGate` first. The body runs on `ctx.threads` torch
    threads unless it sets its own (training does, on its own thread): a pool thread that ran torch at the
    process default would keep an OpenMP team, and extra teams slow every other one (tasks/training.py)."""
    store = ctx.store
    if store.done(node.name, node.key):
        return store.record(node.name, node.key)
    from singer_core.threads import torch_threads

    gate = _gates.get(GATES.get(node.name, ""), _NO_GATE)
    with gate.hold(_priority.get(node.key, len(_priority))):
        if store.done(node.name, node.key):  # another process published it while this one waited
            return store.record(node.name, node.key)
        with torch_threads(ctx.threads):
            return store.publish(node.name, node.key, lambda tmp: node.stage.body(ctx, node, tmp), node.config,
                                 node.upstream)



def drop(obj: Any, *names: str) -> dict:
    """A dataclass as a dict without the named fields (what a stage reads of a config group, minus how it runs)."""
    import dataclasses

    d = dataclasses.asdict(obj)
    for n in names:
        d.pop(n, None)
    return d
