"""Security properties: services on loopback unless asked otherwise, no unpickling of outside input anywhere
in the code, written paths confined to the artifacts root."""

from __future__ import annotations

import ast
import os
from pathlib import Path

import pytest
from prefect.logging.configuration import ensure_logging_setup
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("singer_core", "tasks", "flows", "benchmarks")


@pytest.fixture
def clean_env():
    """configure() and the CLI set process-wide environment defaults; put the environment back afterwards."""
    saved = dict(os.environ)
    yield
    os.environ.clear()
    os.environ.update(saved)


def test_ui_binds_loopback_unless_a_flag_says_otherwise(monkeypatch, tmp_path, clean_env):
    import flows.servers

    seen = []
    monkeypatch.setattr(flows.servers, "start_servers", lambda art, host, pp, mp: seen.append(host) or
                        {"prefect_ui": f"http://{host}:{pp}", "mlflow_ui": f"http://{host}:{mp}",
                         "pids": {"prefect": 0, "mlflow": 0}})
    monkeypatch.setattr(flows.servers, "serve_forever", lambda art, info: None)
    from flows.cli import app

    ensure_logging_setup()  # Prefect's console handler binds sys.stderr once: the real one, not a CliRunner stream
    runner = CliRunner()
    assert runner.invoke(app, ["ui", f"paths.artifacts={tmp_path}"]).exit_code == 0
    assert runner.invoke(app, ["ui", "--host", "0.0.0.0", f"paths.artifacts={tmp_path}"]).exit_code == 0
    assert seen == ["127.0.0.1", "0.0.0.0"]


def test_both_servers_are_started_on_the_given_host(monkeypatch, tmp_path):
    import flows.servers

    launched = []

    class FakeProc:
        pid, returncode = 12345, None

        def poll(self):
            return None

    def popen(argv, env=None, **kw):
        launched.append((argv, env))
        return FakeProc()

    monkeypatch.setattr(flows.servers.subprocess, "Popen", popen)
    monkeypatch.setattr(flows.servers, "_wait", lambda *a, **k: None)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    info = flows.servers.start_servers(tmp_path, "127.0.0.1", 4999, 5999)
    assert len(launched) == 2 and all(u.startswith("http://127.0.0.1:") for k, u in info.items() if k != "pids")
    for argv, _env in launched:
        i = argv.index("--host")
        assert argv[i + 1] == "127.0.0.1", argv
    assert launched[0][1]["PREFECT_SERVER_API_HOST"] == "127.0.0.1"


def test_embedded_prefect_services_default_to_loopback(tmp_path, clean_env):
    from flows.env import configure

    for k in ("PREFECT_SERVER_API_HOST", "PREFECT_RUNNER_SERVER_HOST"):
        os.environ.pop(k, None)
    configure(tmp_path)
    assert os.environ["PREFECT_SERVER_API_HOST"] == "127.0.0.1"  # the temporary server of a plain `singer run`
    assert os.environ["PREFECT_RUNNER_SERVER_HOST"] == "127.0.0.1"  # `singer serve`


def _calls(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            name = f"{f.value.id}.{f.attr}" if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) else \
                f"?.{f.attr}" if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            yield name, node


def test_nothing_unpickles_input_in_the_code():
    """torch.load always with weights_only=True; no pickle/dill/joblib/marshal loads, no np.load with
    allow_pickle=True, no yaml.load, no eval/exec of strings."""
    bad = []
    files = [p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")]
    assert len(files) > 50
    for path in files:
        tree = ast.parse(path.read_text(), filename=str(path))
        for name, node in _calls(tree):
            kw = {k.arg: k.value for k in node.keywords}
            where = f"{path.relative_to(ROOT)}:{node.lineno}"
            if name == "torch.load":
                wo = kw.get("weights_only")
                if not (isinstance(wo, ast.Constant) and wo.value is True):
                    bad.append(f"{where} torch.load without weights_only=True")
            elif name in ("pickle.load", "pickle.loads", "cloudpickle.load", "cloudpickle.loads", "dill.load",
                          "dill.loads", "joblib.load", "marshal.load", "marshal.loads", "yaml.load", "yaml.unsafe_load"):
                bad.append(f"{where} {name}")
            elif name in ("np.load", "numpy.load"):
                ap = kw.get("allow_pickle")
                if ap is not None and not (isinstance(ap, ast.Constant) and ap.value is False):
                    bad.append(f"{where} np.load with allow_pickle")
            elif name in ("eval", "exec"):
                bad.append(f"{where} {name}")
    assert not bad, bad


def test_written_paths_stay_under_the_artifacts_root(tmp_path):
    import dataclasses

    from flows.config import load_config
    from singer_core.errors import ConfigError

    cfg = load_config(["experiment=smoke", f"paths.artifacts={tmp_path}"])
    assert Path(cfg.expert.cache_dir) == tmp_path.resolve() / "codegen"  # compiled MPC code, not the shared /tmp

    def variant(cache_dir: str = "", uri: str = ""):  # the same root checks, without composing again
        return dataclasses.replace(cfg, expert=dataclasses.replace(cfg.expert, cache_dir=cache_dir),
                                   tracking=dataclasses.replace(cfg.tracking, uri=uri))

    inside = variant(f"{tmp_path}/cc", f"sqlite:///{tmp_path}/db/mlflow.db")
    assert inside.expert.cache_dir == f"{tmp_path}/cc"
    assert variant(uri="http://mlflow.internal:5000").tracking.uri == "http://mlflow.internal:5000"  # a server
    for bad in ({"cache_dir": f"{tmp_path}/../escape"}, {"uri": "file:///var/mlruns"}, {"uri": "mlruns"},
                {"uri": "sqlite:////etc/mlflow.db"}):
        with pytest.raises(ConfigError, match="outside paths.artifacts"):
            variant(**bad)
