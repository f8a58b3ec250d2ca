"""The `singer` command line. Every subcommand takes Hydra overrides (`key=value`, `group=option`).

Errors from bad input print one line and exit with status 2; `--debug` shows the traceback.
"""

from __future__ import annotations

import functools
import json
import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from singer_core.errors import SingerError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="SINGER data factory: semantic Gaussian-splat drone simulator and language-guided navigation.",
    context_settings={"help_option_names": ["-h", "--help"]},
)

Overrides = Annotated[list[str] | None, typer.Argument(help="Hydra overrides, e.g. scene=office query='office chair'")]
_DEBUG = {"on": False}


def _env_defaults() -> None:
    """Offline by construction: no model hub, no telemetry."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
    os.environ.setdefault("HF_HUB_DISABLE_PROGRESS_BARS", "1")
    os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")
    os.environ.setdefault("TRANSFORMERS_NO_ADVISORY_WARNINGS", "1")


def cli_errors(fn):
    """Turn SingerError into one line on stderr and exit status 2 (traceback only with --debug)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except SingerError as e:
            if _DEBUG["on"]:
                raise
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2) from None

    return wrapper


@app.callback()
def _main(debug: Annotated[bool, typer.Option("--debug", help="Show full tracebacks.")] = False) -> None:
    _DEBUG["on"] = debug
    if debug:
        os.environ["SINGER_DEBUG"] = "1"  # workers and Prefect's console filter (flows/env.py) see it too
    _env_defaults()


@app.command()
@cli_errors
def scenes(
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
    overrides: Overrides = None,
) -> None:
    """List the shipped scenes with their object labels and Gaussian counts."""
    from flows.config import load_config, load_scene_spec, scene_names
    from flows.scenes import get_scene

    cfg = load_config(overrides)
    rows = []
    for name in scene_names():
        spec = load_scene_spec(name)
        scene = get_scene(spec, Path(cfg.paths.artifacts))
        labels = sorted({o.label for o in scene.objects})
        rows.append(
            {
                "name": name,
                "kind": spec.kind,
                "gaussians": scene.num_gaussians,
                "objects": len(scene.objects),
                "labels": labels,
                "bounds_min": [round(float(v), 3) for v in scene.bounds_min],
                "bounds_max": [round(float(v), 3) for v in scene.bounds_max],
            }
        )
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    for r in rows:
        typer.echo(f"{r['name']:<16} {r['kind']:<8} {r['gaussians']:>7,d} Gaussians  {len(r['labels'])} labels: "
                   + ", ".join(r["labels"]))


@app.command()
@cli_errors
def render(
    overrides: Overrides = None,
    out: Annotated[Path | None, typer.Option("--out", help="Output folder (default artifacts/render/SCENE).")] = None,
) -> None:
    """Render what the drone sees: rgb.png, depth.png and the query's semantic heatmap semantic.png.

    The pose is `pose=[x,y,z,yaw_deg]` (world metres, z down; degrees), or, when empty, a free
    viewpoint that looks at the query.
    """
    from flows.config import load_config

    cfg = load_config(overrides)  # a bad override fails here, before the renderer's imports (torch, numba)
    from flows.render import render_views

    out = out or Path(cfg.paths.artifacts) / "render" / cfg.scene.name
    summary = render_views(cfg, Path(out))
    for key, value in summary.items():
        typer.echo(f"{key}: {value}")


def _prepare(overrides: list[str] | None):
    """Compose and validate the config, check the artifacts root, configure Prefect/MLflow."""
    from flows.config import load_config
    from flows.env import configure, ensure_writable
    from flows.plan import check_consistency

    cfg = load_config(overrides)
    check_consistency(cfg)
    ensure_writable(cfg.paths.artifacts)
    if cfg.tracking.uri:
        os.environ["MLFLOW_TRACKING_URI"] = cfg.tracking.uri
    os.environ["SINGER_MLFLOW_EXPERIMENT"] = cfg.tracking.experiment
    configure(cfg.paths.artifacts)
    return cfg


def _launch(name: str, overrides: list[str] | None, show) -> None:
    """Run the flow `name` (flows.pipeline.FLOWS) for the overrides and print its summary with `show`.

    With runner=inline the flow's body runs in this process without Prefect. So does a run whose stages are all in
    the store already: nothing is stale, so no Prefect server is started just to report cached stages.
    """
    cfg = _prepare(overrides)
    from flows.pipeline import FLOWS, nodes_of

    flow = FLOWS[name]
    kwargs = {"overrides": list(overrides or []), "show_progress": sys.stderr.isatty(), "log_lines": not sys.stderr.isatty()}
    if cfg.runner.kind == "inline" or all_done(cfg, nodes_of(name)):
        flow, kwargs["inline"] = flow.fn, True
    else:
        from flows.env import temporary_prefect_server

        temporary_prefect_server(cfg.paths.artifacts)  # none left behind if this process is killed (flows/env.py)
    show(flow(**kwargs))
    from flows.progress import peak_rss_line

    typer.echo(peak_rss_line())


def all_done(cfg, select) -> bool:
    """Whether every stage instance `select(plan)` names is in the store (False if planning fails: the flow says why)."""
    from flows.plan import make_plan
    from tasks.store import StageStore

    try:
        nodes = select(make_plan(cfg))
    except SingerError:
        return False
    store = StageStore(cfg.paths.artifacts)
    return all(store.done(n.name, n.key) for n in nodes)


def _print_pipeline(summary: dict) -> None:
    _print_generate(summary)
    _print_learn(summary["learn"])
    _print_evaluation(summary.get("evaluate") or {})


def _print_generate(summary: dict) -> None:
    typer.echo("stage            computed  cached")
    for st, d in summary["stages"].items():
        typer.echo(f"{st:<16} {d['computed']:>8}  {d['cached']:>6}")
    ds = summary["dataset"]
    ro = summary["rollouts"]
    typer.echo(f"dataset: {ds['samples']} samples in {ds['windows']} windows of 2 s -> {summary['dataset_path']}")
    typer.echo(f"rollouts: {ro['kept']} kept of {ro['attempted']} (collision {ro['discarded_collision']}, "
               f"out of bounds {ro['discarded_out_of_bounds']}, diverged {ro['discarded_diverged']}); "
               f"MPC failures {ro['mpc_failures']} of {ro['mpc_solves']} solves")


@app.command()
@cli_errors
def generate(overrides: Overrides = None) -> None:
    """Generate (or reuse) the expert dataset: trees, randomised MPC rollouts, heatmaps, Zarr shards."""
    _launch("generate", overrides, _print_generate)


@app.command()
@cli_errors
def status(
    overrides: Overrides = None,
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """For the composed config, every stage: fresh (in the cache) or stale, and why — without running anything."""
    from flows.config import load_config
    from flows.status import stage_status

    rows = stage_status(load_config(overrides))
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    for r in rows:
        typer.echo(f"{r['state']:<6} {r['stage']:<19} {r['label']:<40} {r['key']}  {r['why']}")
    stale = sum(r["state"] == "stale" for r in rows)
    typer.echo(f"{stale} of {len(rows)} stages would run")


def _expand_sweeps(overrides: list[str] | None) -> list[list[str]]:
    """Hydra's basic sweeper semantics: `k=a,b` x `j=c,d` -> the cartesian product of plain overrides."""
    import itertools

    from hydra.core.override_parser.overrides_parser import OverridesParser

    from singer_core.errors import ConfigError

    parser = OverridesParser.create()
    try:
        parsed = parser.parse_overrides(list(overrides or []))
    except Exception as e:  # hydra's OverrideParseException
        raise ConfigError(f"bad override: {str(e).splitlines()[0]}") from e
    axes = []
    for o in parsed:
        if o.is_sweep_override():
            axes.append([f"{o.get_key_element()}={v}" for v in o.sweep_string_iterator()])
        else:
            axes.append([o.input_line])
    return [list(combo) for combo in itertools.product(*axes)]


def _print_learn(summary: dict) -> None:
    for st, d in summary.items():
        state = "cached" if d["cached"] else "computed"
        extra = f"best val loss {d['best_val_loss']:.4g}" if "best_val_loss" in d else \
            f"onnx parity {d.get('max_abs_diff', float('nan')):.1e}, {d.get('onnx_ms_median', float('nan')):.2f} ms/step"
        typer.echo(f"{st:<16} {state:<9} {extra}  mlflow run {d.get('mlflow_run_id', '-')}")


def _print_evaluation(ev: dict) -> None:
    """Computed or cached: each split's flights, then the report; then the table."""
    for name, d in (ev.get("splits") or {}).items():
        typer.echo(f"{'evaluate_split':<16} {'cached' if d['cached'] else 'computed':<9} split {name}")
    if ev.get("key"):
        typer.echo(f"{'evaluate':<16} {'cached' if ev.get('cached') else 'computed':<9} report, {ev.get('trials', 0)} "
                   f"trials  mlflow run {ev.get('mlflow_run_id', '-')}")
    if ev.get("table"):
        typer.echo(ev["table"])
    if ev.get("report"):
        typer.echo(f"report: {ev['report']}")


Multirun = Annotated[bool, typer.Option("-m", "--multirun", help="Sweep comma-separated override values.")]


@app.command()
@cli_errors
def train(overrides: Overrides = None, multirun: Multirun = False) -> None:
    """Train SV-Net (history encoder, then command policy) and export it to ONNX; tracked in MLflow."""
    from flows.env import sweep

    with sweep(overrides, multirun):  # one MLflow sweep run over the members' runs
        for ov in (_expand_sweeps(overrides) if multirun else [list(overrides or [])]):
            _launch("train", ov, lambda summary: _print_learn(summary["learn"]))


@app.command()
@cli_errors
def run(overrides: Overrides = None, multirun: Multirun = False) -> None:
    """The whole pipeline (default preset `quick`): generate, train, export, evaluate, report."""
    from flows.env import sweep

    with sweep(overrides, multirun):  # one MLflow sweep run over the members' runs
        for ov in (_expand_sweeps(overrides) if multirun else [list(overrides or [])]):
            if multirun:
                typer.echo(f"== run with {' '.join(ov) or '(defaults)'}")
            _launch("pipeline", ov, _print_pipeline)


@app.command()
@cli_errors
def verify(
    args: Annotated[list[str] | None, typer.Argument(help="[PATH] [OVERRIDES]: a dataset, or the one the config generates")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable report.")] = False,
) -> None:
    """Check a dataset against its manifest (file sha256s, counts, values); names every corrupt or missing shard."""
    from flows.verify import verify_command

    typer.echo(verify_command(args, as_json))


@app.command()
@cli_errors
def gc(
    overrides: Overrides = None,
    keep: Annotated[list[str] | None, typer.Option("--keep", help="Another config whose stages stay: its overrides as one "
                                                   "quoted string (repeatable).")] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Only list what would go.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """Remove stage outputs that neither this config, the --keep configs nor any MLflow run refers to."""
    import shlex

    cfg = _prepare(overrides)
    from flows.gc import as_json as gc_json
    from flows.gc import collect, format_report

    keep_configs = [[*shlex.split(k), f"paths.artifacts={cfg.paths.artifacts}"] for k in (keep or [])]
    report = collect(list(overrides or []), keep_configs, dry_run)
    typer.echo(gc_json(report) if as_json else format_report(report))


@app.command()
@cli_errors
def evaluate(overrides: Overrides = None) -> None:
    """Fly the trained policy and the baseline in closed loop on every split; write and print the report."""
    _launch("evaluate", overrides, _print_evaluation)


@app.command()
@cli_errors
def ui(
    overrides: Overrides = None,
    host: Annotated[str, typer.Option(help="Bind address (loopback unless you mean otherwise).")] = "127.0.0.1",
    prefect_port: Annotated[int, typer.Option(help="Prefect server port.")] = 4200,
    mlflow_port: Annotated[int, typer.Option(help="MLflow UI port.")] = 5000,
) -> None:
    """Start the Prefect server and the MLflow UI; `singer run` then reports to this Prefect server."""
    cfg = _prepare(overrides)
    from flows.servers import serve_forever, start_servers

    info = start_servers(cfg.paths.artifacts, host, prefect_port, mlflow_port)
    typer.echo(f"Prefect UI: {info['prefect_ui']}")
    typer.echo(f"MLflow UI:  {info['mlflow_ui']}")
    typer.echo(f"pids: prefect {info['pids']['prefect']}, mlflow {info['pids']['mlflow']} (Ctrl-C stops both)")
    serve_forever(cfg.paths.artifacts, info)


@app.command()
@cli_errors
def serve(overrides: Overrides = None) -> None:
    """Serve the pipeline as a Prefect deployment: trigger runs with any overrides from the Prefect UI."""
    users = {k for k in ("MLFLOW_TRACKING_URI", "SINGER_MLFLOW_ARTIFACTS") if k in os.environ}
    _prepare(overrides)
    for k in {"MLFLOW_TRACKING_URI", "SINGER_MLFLOW_ARTIFACTS"} - users:
        os.environ.pop(k, None)  # derived from this command's paths.artifacts: a triggered run's own config decides
    if "PREFECT_API_URL" not in os.environ:
        raise SingerError("singer serve needs a running Prefect server: start `singer ui` first (same paths.artifacts)")
    from flows.pipeline import pipeline_flow

    typer.echo(f"serving deployment 'pipeline/singer' on {os.environ['PREFECT_API_URL']} (Ctrl-C stops)")
    pipeline_flow.serve(name="singer", parameters={"overrides": list(overrides or [])})


@app.command()
@cli_errors
def bench(
    suites: Annotated[list[str] | None, typer.Argument(
        help="render mpc planner perception policy factory semantics (default: all)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the results as one JSON list.")] = False,
    full: Annotated[bool, typer.Option("--full", help="The larger sizes (tens of minutes on 2 cores).")] = False,
) -> None:
    """Side-by-side benchmarks: our figure, the reference's on the same work in the same run, the ratio (benchmarks/)."""
    suite = _plugin("bench")
    suite.check_suites(suites)  # an unknown name fails before any work
    results = suite.run_suites(suites, full, None if as_json else lambda r: typer.echo(suite.format_result(r)))
    if as_json:
        typer.echo(json.dumps(results, indent=2, default=float))


def _plugin(name: str):
    """The module registered under `name` in the `singer.plugins` entry points (pyproject.toml): the benchmarks sit
    above the flows, so the CLI finds them by registration instead of importing them."""
    from importlib.metadata import entry_points

    found = [ep for ep in entry_points(group="singer.plugins") if ep.name == name]
    if not found:
        raise SingerError(f"no `{name}` plugin is installed (entry point group singer.plugins); reinstall the project "
                          "with `pip install -e .`")
    return found[0].load()


perception_app = typer.Typer(no_args_is_help=True, help="Perception backends: CLIPSeg ONNX export (flows/perception.py).")
app.add_typer(perception_app, name="perception")


@perception_app.command("export")
@cli_errors
def perception_export(overrides: Overrides = None) -> None:
    """Export CLIPSeg (perception.clipseg.weights) to ONNX with dynamic batch; write the model and a parity report."""
    from flows.perception import export_clipseg

    for key, value in export_clipseg(list(overrides or [])).items():
        typer.echo(f"{key}: {value}")


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except SingerError as e:  # raised outside a command (e.g. in the callback), or re-raised by --debug
        if _DEBUG["on"]:
            raise
        typer.echo(f"error: {e}", err=True)
        sys.exit(2)
    finally:  # the MPC workers, if a command started them: stopped here, not left to the interpreter's exit
        if "tasks.mpc_pool" in sys.modules:
            sys.modules["tasks.mpc_pool"].shutdown()


if __name__ == "__main__":
    main()
