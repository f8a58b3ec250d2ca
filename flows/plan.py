"""The DAG of one composed config as a plan of stage nodes, with their keys.

Keys depend only on config slices and upstream keys, so the whole plan — every fan-out batch, training,
export, every evaluation split and the report — is known before anything runs: `singer status` compares it
with the store, and the flows submit its nodes (to Prefect, or in this process with runner=inline).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

from flows.config import SingerConfig, load_scene_spec
from singer_core.errors import ConfigError, SingerError
from singer_core.scene.spec import SceneParams
from tasks import dagger as DG
from tasks import dataset as D
from tasks import evaluation as E
from tasks import perception as P
from tasks import planning as PL
from tasks import rollouts as R
from tasks import scene as S
from tasks import training as TR
from tasks.stage import Node


@dataclass
class TargetPlan:
    """One (scene, query) target's generation nodes."""

    scene_name: str
    query: str
    scene: Node
    centroid: Node
    tree: Node
    trajectories: Node
    batches: list[list[int]]
    rollouts: list[Node] = field(default_factory=list)
    shards: list[Node] = field(default_factory=list)


@dataclass
class DaggerRound:
    """DAgger round k's nodes: per training target its flights and their shard (source k), the dataset of the expert
    shards and every round's up to k, and [history, command, ONNX export] warm-started from round k-1."""

    k: int
    fly: list[Node]
    shards: list[Node]
    dataset: Node
    learning: list[Node]

    def nodes(self) -> list[Node]:
        return [*self.fly, *self.shards, self.dataset, *self.learning]


@dataclass
class Plan:
    cfg: SingerConfig
    specs: dict[str, SceneParams]  # training scenes by name
    targets: list[TargetPlan]
    dataset: Node

    def generation(self) -> list[Node]:
        """Every generation node, upstream first, without duplicates (a scene shared by targets appears once)."""
        out = [n for t in self.targets for n in (t.scene, t.centroid, t.tree, t.trajectories,
                                                 *[m for pair in zip(t.rollouts, t.shards) for m in pair])]
        return _unique([*out, self.dataset])

    @functools.cached_property
    def learning(self) -> list[Node]:
        """[history encoder, command policy, ONNX export]."""
        history = TR.train_history_node(self.dataset, self.cfg.train)
        command = TR.train_command_node(self.dataset, history, self.cfg.train, self.centroids)
        return [history, command, TR.onnx_node(command)]

    @functools.cached_property
    def dagger(self) -> list[DaggerRound]:
        """dagger.rounds rounds after behaviour cloning (none for 0). Round k flies round k-1's export (round 1 the
        behaviour-cloned one) and its keys chain on it, so more rounds add nodes and an upstream change reaches all."""
        cfg, d = self.cfg, self.cfg.dagger
        if d.rounds == 0:
            return []
        perceive_in = P.perceive_inputs(cfg.camera, cfg.render, cfg.perception, cfg.paths.artifacts)
        low, high = cfg.drone.u_min.tolist(), cfg.drone.u_max.tolist()
        shards = [s for tp in self.targets for s in tp.shards]
        command, onnx = self.learning[1], self.learning[2]
        rounds = []
        for k in range(1, d.rounds + 1):
            fly, new = [], []
            for tp in self.targets:
                fan = f"{tp.scene_name}|{tp.query}"
                label = f"{tp.scene_name} / {tp.query} / DAgger round {k}"
                f = DG.dagger_fly_node(k, onnx, tp.scene, tp.centroid, tp.tree, d, cfg.eval, cfg.semantics, cfg.drone,
                                       cfg.camera, cfg.render, cfg.sim, cfg.perception, cfg.randomization, cfg.runtime,
                                       cfg.expert, cfg.tree_expert, cfg.trajectory, cfg.dataset.steps, cfg.seed, fan,
                                       label)
                fly.append(f)
                new.append(P.shard_node(tp.scene, tp.centroid, f, perceive_in, cfg.dataset, tp.scene_name, tp.query,
                                        low, high, source=k, label=label))
            shards = [*shards, *new]
            ds = D.dataset_node(shards, cfg.dataset)
            dataset = Node(ds.stage, ds.inputs, ds.upstream, f"dataset (DAgger round {k})")  # the label is not in the key
            learning = TR.dagger_learning_nodes(k, dataset, command, cfg.train, d.epochs_history, d.epochs_command,
                                                self.centroids)
            rounds.append(DaggerRound(k, fly, new, dataset, learning))
            command, onnx = learning[1], learning[2]
        return rounds

    def dagger_nodes(self) -> list[Node]:
        """Every DAgger round's nodes, round by round."""
        return [n for r in self.dagger for n in r.nodes()]

    def training_nodes(self) -> list[Node]:
        """What the train flow runs: behaviour cloning, the DAgger rounds, then the state-input rung's chain (when
        evaluated; it reads the last round's dataset), so `singer train` leaves nothing for the evaluation splits to
        train on demand."""
        return [*self.learning, *self.dagger_nodes(), *self.state_learning]

    @property
    def onnx(self) -> Node:
        """The policy the evaluation flies: the last DAgger round's export, else the behaviour-cloned one."""
        return self.dagger[-1].learning[-1] if self.dagger else self.learning[-1]

    @functools.cached_property
    def state_learning(self) -> list[Node]:
        """[state command policy, its ONNX export] when eval.controllers lists policy_state, else []: the command head
        on the true body-frame goal, trained on the data the evaluated vision policy last trained on (the last DAgger
        round's aggregate, else the behaviour-cloning dataset) from that chain's history encoder (a history
        checkpoint holds its dataset's split), so the two rungs differ only in their goal input and in DAgger's warm
        start of the command head."""
        if "policy_state" not in self.cfg.eval.controllers:
            return []
        last = self.dagger[-1] if self.dagger else None
        dataset, history = (last.dataset, last.learning[0]) if last else (self.dataset, self.learning[0])
        return TR.state_chain_nodes(dataset, history, self.centroids, self.cfg.train)

    @property
    def centroids(self) -> list[tuple[str, str, Node]]:
        """(scene name, query, centroid node) of every training target, in plan order."""
        return [(t.scene_name, t.query, t.centroid) for t in self.targets]

    @functools.cached_property
    def evaluation(self) -> list[Node]:
        """[one node per split, in eval.splits order, then the report]."""
        cfg = self.cfg
        if not cfg.eval.splits:
            raise SingerError("eval.splits is empty; define at least one split in conf/eval/")
        scenes = {t.scene: load_scene_spec(t.scene) for s in cfg.eval.splits for t in s.targets}
        splits = [E.split_node(self.onnx, s, {t.scene: scenes[t.scene] for t in s.targets},
                               [self.tree_chain(scenes[t.scene], t.scene, t.query) for t in s.targets], cfg.eval,
                               cfg.baseline,
                               cfg.semantics, cfg.drone, cfg.camera, cfg.render, cfg.sim, cfg.perception,
                               cfg.randomization, cfg.runtime, cfg.expert, cfg.tree_expert, cfg.trajectory,
                               state_chain=self.state_learning)
                  for s in cfg.eval.splits]
        return [*splits, E.report_node(splits, self.onnx, scenes, cfg.sim.goal_radius, cfg.drone.control_hz)]

    def tree_chain(self, spec: SceneParams, scene: str, query: str) -> list[Node]:
        """[scene, centroid, tree] of (scene, query) exactly as generation plans them (a training target's are the
        same nodes), for evaluation targets too: the expert rung flies the tree."""
        cfg = self.cfg
        sc = S.scene_node(spec)
        centroid = S.centroid_node(sc, query, cfg.semantics, S.encoder_digest(cfg.semantics))
        return [sc, centroid, PL.tree_node(sc, centroid, cfg.planner, cfg.sim.collision_min_opacity, cfg.seed,
                                           f"{scene}|{query}")]

    @functools.cached_property
    def evaluation_upstream(self) -> list[Node]:
        """What the evaluation splits read besides the policy: the expert rung's trees (with their scenes and
        centroids) of the evaluation targets; none without the expert rung."""
        ups = {k for n in self.evaluation[:-1] for role, k in n.upstream.items() if role.startswith("tree:")}
        chains = [m for s in self.cfg.eval.splits for t in s.targets
                  for m in self.tree_chain(load_scene_spec(t.scene), t.scene, t.query)]
        trees = {n.key for n in chains if n.name == "tree" and n.key in ups}
        wanted = {k for n in chains if n.key in trees for k in (n.key, *n.upstream.values())}
        return _unique([n for n in chains if n.key in wanted])

    def evaluation_nodes(self) -> list[Node]:
        """What the evaluate flow runs: the evaluation targets' trees (the expert rung's), every split, the report."""
        return [*self.evaluation_upstream, *self.evaluation]

    def nodes(self) -> list[Node]:
        """The whole DAG, upstream first, without duplicates."""
        return _unique([*self.generation(), *self.training_nodes(), *self.evaluation_nodes()])


def _unique(nodes: list[Node]) -> list[Node]:
    seen: set[tuple[str, str]] = set()
    out = []
    for n in nodes:
        if (n.name, n.key) not in seen:
            seen.add((n.name, n.key))
            out.append(n)
    return out


def check_consistency(cfg: SingerConfig) -> None:
    """Cross-group checks that no single dataclass can make."""
    if (cfg.camera.width, cfg.camera.height) != (cfg.dataset.image_width, cfg.dataset.image_height):
        raise ConfigError(
            f"camera is {cfg.camera.width}x{cfg.camera.height} but dataset.image_width/height is "
            f"{cfg.dataset.image_width}x{cfg.dataset.image_height}; make them equal"
        )
    if abs(cfg.dataset.control_hz - cfg.drone.control_hz) > 1e-9:
        raise ConfigError(f"dataset.control_hz={cfg.dataset.control_hz} differs from drone.control_hz={cfg.drone.control_hz}")
    if abs(cfg.runtime.control_hz - cfg.drone.control_hz) > 1e-9:
        raise ConfigError(f"runtime.control_hz={cfg.runtime.control_hz} differs from drone.control_hz="
                          f"{cfg.drone.control_hz}: the policy must run at the rate it was trained at; make them equal")
    if abs(cfg.runtime.perception_hz - cfg.perception.rate_hz) > 1e-9:
        raise ConfigError(f"runtime.perception_hz={cfg.runtime.perception_hz} differs from perception.rate_hz="
                          f"{cfg.perception.rate_hz}: the evaluation renders at perception.rate_hz and the on-board loop "
                          "reads frames at runtime.perception_hz; make them equal")
    if not cfg.queries.targets:
        raise ConfigError("queries.targets is empty; list at least one {scene, query} pair (see conf/queries/)")
    if cfg.runtime.normalizer_mode != cfg.perception.normalizer:
        raise ConfigError(f"runtime.normalizer_mode={cfg.runtime.normalizer_mode} differs from perception.normalizer="
                          f"{cfg.perception.normalizer}: the on-board loop must scale the semantic score as the training "
                          "images were scaled; make them equal")


def make_plan(cfg: SingerConfig) -> Plan:
    """The plan of `cfg`: generation nodes now, training and evaluation nodes when first asked for."""
    check_consistency(cfg)
    specs = {}
    for t in cfg.queries.targets:
        if t.scene not in specs:
            specs[t.scene] = load_scene_spec(t.scene)
        if not t.query.strip():
            raise ConfigError(f"queries.targets has an empty query for scene '{t.scene}'")
    perceive_in = P.perceive_inputs(cfg.camera, cfg.render, cfg.perception, cfg.paths.artifacts)  # checks CLIPSeg weights
    encoder = S.encoder_digest(cfg.semantics)  # checks a CLIP text encoder's folder
    n_branch, size = cfg.planner.branches.num_branches, cfg.runner.branches_per_batch
    batches = [list(range(a, min(n_branch, a + size))) for a in range(0, n_branch, size)]
    low, high = cfg.drone.u_min.tolist(), cfg.drone.u_max.tolist()
    scenes: dict[str, Node] = {}
    targets = []
    for t in cfg.queries.targets:
        fan = f"{t.scene}|{t.query}"
        scene = scenes.setdefault(t.scene, S.scene_node(specs[t.scene]))
        centroid = S.centroid_node(scene, t.query, cfg.semantics, encoder)
        tree = PL.tree_node(scene, centroid, cfg.planner, cfg.sim.collision_min_opacity, cfg.seed, fan)
        traj = PL.trajectories_node(scene, centroid, tree, cfg.planner, cfg.trajectory, cfg.drone,
                                    cfg.sim.collision_min_opacity)
        tp = TargetPlan(t.scene, t.query, scene, centroid, tree, traj, batches)
        for i, b in enumerate(batches):
            ro = R.rollouts_node(scene, traj, b, cfg.randomization, cfg.expert, cfg.drone, cfg.sim, cfg.dataset.steps,
                                 cfg.seed, fan, label=f"{t.scene} / {t.query} / batch {i}")
            tp.rollouts.append(ro)
            tp.shards.append(P.shard_node(scene, centroid, ro, perceive_in, cfg.dataset, t.scene, t.query, low, high))
        targets.append(tp)
    dataset = D.dataset_node([s for tp in targets for s in tp.shards], cfg.dataset)
    return Plan(cfg, specs, targets, dataset)
