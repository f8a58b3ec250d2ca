"""Hydra composition: the structured root config and its conversion to typed dataclasses.

The dataclasses live next to the code that uses them in `singer_core`; this module only assembles
them into one schema, registers it in Hydra's ConfigStore and composes `conf/` with overrides, so
an unknown key or a wrong type fails at start-up with the key's name.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import sys
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.errors import HydraException
from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from singer_core.control.params import BaselineParams, MPCParams, TreeExpertParams
from singer_core.data.schema import DatasetParams
from singer_core.dynamics.params import DroneParams
from singer_core.errors import ConfigError
from singer_core.evaluation.dagger_params import DaggerParams
from singer_core.evaluation.params import EvalParams
from singer_core.perception.params import PerceptionParams
from singer_core.planning.params import RRTStarParams, TrajectoryParams
from singer_core.policy.params import RuntimeParams, TrainParams
from singer_core.render.camera import CameraParams
from singer_core.render.params import RenderParams
from singer_core.scene.spec import SceneParams
from singer_core.semantics.lexicon import resolve_lexicon
from singer_core.semantics.params import SemanticsParams
from singer_core.sim.params import RandomizationParams, SimParams

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"


@dataclass
class PathsParams:
    """Where outputs go. Relative paths resolve against the working directory."""

    artifacts: str = MISSING


@dataclass
class TargetParams:
    """One (scene, query) pair the factory builds a tree and demonstrations for.
    scene: a file name in conf/scene/ (without .yaml); query: the language query."""

    scene: str = MISSING
    query: str = MISSING


@dataclass
class QueriesParams:
    """The training targets (config group `queries`)."""

    targets: list[TargetParams] = MISSING


@dataclass
class TrackingParams:
    """MLflow (config group `tracking`): uri "" = sqlite:///<paths.artifacts>/mlflow.db; experiment name."""

    uri: str = MISSING
    experiment: str = MISSING


@dataclass
class RunnerParams:
    """How stages run (config group `runner`).

    kind: inline (this process, no Prefect) | local (Prefect's thread pool in this process) | dask (prefect-dask)
    workers: Dask LocalCluster workers (ignored when address is set); threads_per_worker: per worker
    address: tcp://host:port of an existing Dask scheduler ("" starts a LocalCluster)
    branches_per_batch: fan-out granularity of rollouts, rendering and shards
    planning_slots: (local only) centroid, tree and trajectory stages running at once, taken in plan order
        (`tasks.stage.PriorityGate`); 0 runs every ready one at once
    dagger_slots: (local only) DAgger flight stages running at once, in plan order; 0: every ready one
    render_slots: (local only) shard stages (render + perceive + write) running at once, in plan order; 0: every
        ready one. Renders share one process's GIL and cores; unbounded, the backlog of ready shards grows with
        every finished rollout batch and crowds the MPC workers off the cores that feed it
    mpc_processes: worker processes for the MPC (`tasks.mpc_pool`): the expert rollouts and DAgger's relabelling;
        0 solves in the stage's thread under the CasADi lock (one solve at a time per process)
    dask: Dask settings (nested, as in dask's YAML) set while a run lasts (kind dask): they reach the LocalCluster
        started here and its workers; an existing cluster keeps its own scheduler and worker settings
    """

    kind: str = MISSING
    workers: int = MISSING
    threads_per_worker: int = MISSING
    address: str = MISSING
    branches_per_batch: int = MISSING
    planning_slots: int = MISSING
    dagger_slots: int = MISSING
    render_slots: int = MISSING
    mpc_processes: int = MISSING
    dask: dict[str, Any] = MISSING

    def __post_init__(self) -> None:
        if self.kind not in ("inline", "local", "dask"):
            raise ConfigError(f"runner.kind must be inline, local or dask, got '{self.kind}'")
        if self.address and not self.address.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
            raise ConfigError(f"runner.address must be a Dask scheduler address like tcp://host:8786, got '{self.address}'")
        for key in ("planning_slots", "dagger_slots", "render_slots"):
            if getattr(self, key) < 0:
                raise ConfigError(f"runner.{key} must be >= 0 (0: no limit), got {getattr(self, key)}")
        if self.mpc_processes < 0:
            raise ConfigError(f"runner.mpc_processes must be >= 0 (0: the MPC in the stage's thread), "
                              f"got {self.mpc_processes}")
        if self.kind == "dask" and self.mpc_processes:
            raise ConfigError(f"runner.mpc_processes={self.mpc_processes} with runner=dask: Dask's workers are "
                              "daemon processes and may not start their own; leave it 0 and add Dask workers instead")
        if self.workers < 1 or self.threads_per_worker < 1 or self.branches_per_batch < 1:
            raise ConfigError(
                "runner.workers, runner.threads_per_worker and runner.branches_per_batch must be >= 1, got "
                f"{self.workers}, {self.threads_per_worker}, {self.branches_per_batch}"
            )


@dataclass
class SingerConfig:
    drone: DroneParams = MISSING
    scene: SceneParams = MISSING
    camera: CameraParams = MISSING
    render: RenderParams = MISSING
    semantics: SemanticsParams = MISSING
    sim: SimParams = MISSING
    perception: PerceptionParams = MISSING
    planner: RRTStarParams = MISSING
    trajectory: TrajectoryParams = MISSING
    expert: MPCParams = MISSING
    tree_expert: TreeExpertParams = MISSING
    randomization: RandomizationParams = MISSING
    dataset: DatasetParams = MISSING
    train: TrainParams = MISSING
    runtime: RuntimeParams = MISSING
    eval: EvalParams = MISSING
    dagger: DaggerParams = MISSING
    baseline: BaselineParams = MISSING
    queries: QueriesParams = MISSING
    runner: RunnerParams = MISSING
    tracking: TrackingParams = MISSING
    paths: PathsParams = MISSING
    query: str = MISSING
    # A body pose for `singer render`: [x, y, z, yaw_deg] (world metres, z down; degrees), or empty
    # for a pose chosen automatically to look at the query from free space.
    pose: list[float] = MISSING
    seed: int = MISSING
    device: str = MISSING

    def __post_init__(self) -> None:
        from flows.checks import check_root

        check_root(self)  # seed, device, pose; written paths confined to paths.artifacts


def _unfreeze(node: DictConfig | ListConfig) -> None:
    """Frozen dataclasses make read-only nodes, which Hydra cannot merge group files into; the
    schema keeps its types and keys, and immutability comes back in `to_typed`."""
    node._set_flag("readonly", None)
    keys = node.keys() if isinstance(node, DictConfig) else range(len(node))
    for k in keys:
        child = node._get_node(k)
        if isinstance(child, (DictConfig, ListConfig)):
            _unfreeze(child)
        elif child is not None:
            child._set_flag("readonly", None)


def register_schema() -> None:
    schema = OmegaConf.structured(SingerConfig)
    _unfreeze(schema)
    ConfigStore.instance().store(name="singer_schema", node=schema)


def _one_line(exc: BaseException) -> str:
    """Hydra/OmegaConf errors span several lines; keep the informative ones on one line."""
    parts: list[str] = []
    e: BaseException | None = exc
    while e is not None:
        for line in str(e).splitlines():
            line = line.strip()
            if line and not line.startswith(("full_key:", "object_type", "reference_type")) and line not in parts:
                parts.append(line)
        e = e.__cause__ or e.__context__
    return " ".join(parts)


def compose_config(overrides: list[str] | None = None, config_name: str = "config") -> DictConfig:
    """Compose conf/ with Hydra overrides; bad keys, types or groups raise ConfigError.

    The same overrides over unchanged conf/ files (path, mtime, size of every YAML) compose once per process and
    each call gets its own copy: `singer run` composes in the CLI and again in its flow, and a deep copy costs
    ~5% of a composition (0.23 s against 3.7-4.6 s for the quick preset on the loaded 2-core box)."""
    return copy.deepcopy(_composed(tuple(overrides or []), config_name, _conf_version()))


def _conf_version() -> tuple:
    return tuple((str(p), (st := p.stat()).st_mtime_ns, st.st_size) for p in sorted(CONF_DIR.rglob("*.yaml")))


@functools.lru_cache(maxsize=8)
def _composed(overrides: tuple[str, ...], config_name: str, _version: tuple) -> DictConfig:
    register_schema()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
            cfg = compose(config_name=config_name, overrides=list(overrides))
    except (HydraException, OmegaConfBaseException) as e:
        line = _one_line(e)
        hint = ("; items of a list from a config file cannot be overridden one by one: override the whole list "
                "(e.g. scene.objects=[...]) or copy the group's YAML under a new name in conf/") \
            if "read-only" in line else ""
        raise ConfigError(f"bad config or override: {line}{hint} (see `singer --help` and conf/)") from e
    except AssertionError as e:  # OmegaConf asserts when an override reaches into an optional section left unset
        raise ConfigError(f"bad override among {list(overrides)}: it sets a key inside a section the selected config "
                          "group does not have (perception.clipseg.* needs perception=clipseg)") from e
    return cfg


def to_typed(cfg: DictConfig) -> SingerConfig:
    """DictConfig -> dataclasses (runs every __post_init__ validation)."""
    try:
        typed = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as e:
        raise ConfigError(f"bad config: {_one_line(e)}") from e
    assert isinstance(typed, SingerConfig)
    semantics = resolve_lexicon(typed.semantics)
    if semantics.lexicon != typed.semantics.lexicon and semantics.lexicon == "none":
        _lexicon_notice()
    typed.semantics = semantics
    return typed


@functools.lru_cache(maxsize=1)
def _lexicon_notice() -> None:
    """Once per process: queries still work, paraphrases less often (see README, "Queries in your own words")."""
    print("note: no WordNet database found, so semantics.lexicon=auto runs without it (fewer paraphrases located); "
          "install it with `apt-get install wordnet-base`", file=sys.stderr)


def load_config(overrides: list[str] | None = None) -> SingerConfig:
    return to_typed(compose_config(overrides))


def scene_names() -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / "scene").glob("*.yaml"))


def load_scene_spec(name: str) -> SceneParams:
    """One scene's spec from conf/scene/NAME.yaml, validated against the schema.

    Cached per file version (path, mtime, size): stage keys read the specs of every scene they touch. A spec
    OmegaConf would accept as written is read by `_plain_spec` (C YAML + the dataclasses' own checks), ~30x faster
    than the structured merge, which stays the reference: anything `_plain_spec` is unsure of goes there, and
    tests/test_config_loader.py checks both give equal specs. SceneParams is frozen, so sharing one object is safe.
    """
    path = CONF_DIR / "scene" / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"unknown scene '{name}'; shipped scenes: {', '.join(scene_names())}")
    st = path.stat()
    return _scene_spec(str(path), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=64)
def _scene_spec(path: str, _mtime_ns: int, _size: int) -> SceneParams:
    spec = _plain_spec(path)
    return spec if spec is not None else structured_scene_spec(path)


def structured_scene_spec(path: str | Path) -> SceneParams:
    """The reference loader: Hydra's structured merge of the YAML into `SceneParams` (errors name the key)."""
    try:
        node = OmegaConf.merge(OmegaConf.structured(SceneParams), OmegaConf.load(path))
        return OmegaConf.to_object(node)  # type: ignore[return-value]
    except (OmegaConfBaseException, yaml.YAMLError) as e:  # a duplicate key is a YAML error
        raise ConfigError(f"{path}: {_one_line(e)}") from e


class _Unsure(Exception):
    """`_plain_spec` met something only OmegaConf decides (a conversion, an interpolation, a bad value)."""


def _plain_spec(path: str) -> SceneParams | None:
    """`SceneParams` from a scene YAML whose every value already has its field's type (ints allowed for floats, as
    OmegaConf converts them), or None: unknown keys, strings where numbers go, interpolations, duplicate keys or a
    failed check are left to `structured_scene_spec`, which says what is wrong."""
    try:
        loader = _loader()(Path(path).read_text())  # libyaml's SafeLoader: plain data only, never objects
        try:
            data = loader.get_single_data()
        finally:
            loader.dispose()
        return _typed(SceneParams, data)
    except Exception:  # noqa: BLE001 - any doubt: the reference loader decides, and reports
        return None


@functools.cache
def _loader() -> type:
    """OmegaConf's YAML rules (its float resolver, no timestamps, duplicate keys refused) over libyaml's parser."""
    from omegaconf._utils import get_yaml_loader

    ref = get_yaml_loader()

    class Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
        yaml_implicit_resolvers = ref.yaml_implicit_resolvers

        def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
            keys = [k.value for k, _ in node.value if k.tag == yaml.resolver.BaseResolver.DEFAULT_SCALAR_TAG]
            if len(keys) != len(set(keys)):
                raise _Unsure  # OmegaConf refuses duplicate keys
            return super().construct_mapping(node, deep=deep)

    return Loader


def _typed(tp: Any, value: Any) -> Any:
    """`value` as the annotated type `tp` (dataclasses, list[X], X | None, str, int, float, bool), or _Unsure."""
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise _Unsure
        hints = typing.get_type_hints(tp)
        names = {f.name for f in dataclasses.fields(tp) if f.init}
        if not set(value) <= names:
            raise _Unsure
        return tp(**{k: _typed(hints[k], v) for k, v in value.items()})
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (types.UnionType, typing.Union):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _typed(inner, value)
    if origin is list:
        if not isinstance(value, list):
            raise _Unsure
        return [_typed(args[0], v) for v in value]
    if tp is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if tp in (int, bool) and type(value) is tp:
        return value
    if tp is str and isinstance(value, str) and "${" not in value and value != "???":
        return value
    raise _Unsure
