"""The DAG of one composed config as a plan of stage instances, with their keys.

Keys depend only on config slices and upstream keys, so the whole plan — including every fan-out
batch — is known before anything runs: `singer status` compares it with the store, and the flows
and the plain loop execute it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from flows.config import SingerConfig, load_scene_spec
from singer_core.errors import ConfigError
from tasks import stages as S


@dataclass
class TargetPlan:
    scene_name: str
    query: str
    scene: str
    centroid: str
    tree: str
    trajectories: str
    batches: list[list[int]]
    rollouts: list[str] = field(default_factory=list)
    perceive: list[str] = field(default_factory=list)
    shards: list[str] = field(default_factory=list)


@dataclass
class GeneratePlan:
    specs: dict  # scene name -> SceneSpec
    targets: list[TargetPlan]
    dataset: str
    inputs: dict  # the typed stage inputs shared by every target

    def stage_keys(self) -> list[tuple[str, str, str]]:
        """(stage, key, label) for every stage instance, upstream first, without duplicates."""
        out: list[tuple[str, str, str]] = []
        seen = set()

        def add(stage: str, key: str, label: str) -> None:
            if (stage, key) not in seen:
                seen.add((stage, key))
                out.append((stage, key, label))

        for t in self.targets:
            add("scene", t.scene, t.scene_name)
            add("centroid", t.centroid, f"{t.scene_name} / {t.query}")
            add("tree", t.tree, f"{t.scene_name} / {t.query}")
            add("trajectories", t.trajectories, f"{t.scene_name} / {t.query}")
            for i, (r, p, s) in enumerate(zip(t.rollouts, t.perceive, t.shards)):
                lab = f"{t.scene_name} / {t.query} / batch {i}"
                add("rollouts", r, lab)
                add("perceive", p, lab)
                add("shard", s, lab)
        add("dataset", self.dataset, "dataset")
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


def plan_generate(cfg: SingerConfig) -> GeneratePlan:
    check_consistency(cfg)
    specs = {}
    for t in cfg.queries.targets:
        if t.scene not in specs:
            specs[t.scene] = load_scene_spec(t.scene)
        if not t.query.strip():
            raise ConfigError(f"queries.targets has an empty query for scene '{t.scene}'")
    tree_in = lambda fan: S.TreeInputs(cfg.planner, cfg.sim.collision_min_opacity, cfg.seed, fan)  # noqa: E731
    traj_in = S.TrajectoryInputs(cfg.planner, cfg.trajectory, cfg.drone, cfg.sim.collision_min_opacity)
    perc_in = S.perceive_inputs(cfg.camera, cfg.render, cfg.perception, cfg.paths.artifacts)  # checks CLIPSeg weights
    n_branch = cfg.planner.branches.num_branches
    bsz = cfg.runner.branches_per_batch
    batches = [list(range(a, min(n_branch, a + bsz))) for a in range(0, n_branch, bsz)]
    targets = []
    for t in cfg.queries.targets:
        fan = f"{t.scene}|{t.query}"
        sk = S.scene_key(specs[t.scene])
        ck = S.centroid_key(sk, t.query, cfg.semantics)
        tk = S.tree_key(sk, ck, tree_in(fan))
        jk = S.trajectories_key(sk, ck, tk, traj_in)
        tp = TargetPlan(t.scene, t.query, sk, ck, tk, jk, batches)
        ro_in = rollout_inputs(cfg, fan)
        for b in batches:
            rk = S.rollouts_key(sk, jk, ro_in, b)
            pk = S.perceive_key(sk, ck, rk, perc_in)
            tp.rollouts.append(rk)
            tp.perceive.append(pk)
            tp.shards.append(S.shard_key(rk, pk, cfg.dataset, {"scene": t.scene, "query": t.query}))
        targets.append(tp)
    shards = [s for tp in targets for s in tp.shards]
    return GeneratePlan(specs, targets, S.dataset_key(shards, cfg.dataset),
                        {"tree": tree_in, "trajectory": traj_in, "perceive": perc_in})


def rollout_inputs(cfg: SingerConfig, fanout: str) -> S.RolloutInputs:
    return S.RolloutInputs(cfg.randomization, cfg.expert, cfg.drone, cfg.sim, cfg.dataset.steps, cfg.seed, fanout)
