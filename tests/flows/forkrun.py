"""A pre-imported `singer` for the fault tests: one real CLI process per command, forked from a warm parent.

Importing torch, Prefect, MLflow, CasADi and Hydra costs 12-30 s per process on the 2-core test box;
the fault tests run six `singer` commands, most of which are killed after a few seconds of work. This
helper pays the imports once: it imports the product (no computation, no threads: fork is safe),
then for each JSON request on stdin forks a child that sets the request's environment, redirects its
output to files, and runs `flows.cli.main()` with the request's argv — the same code path as the
`singer` console script. The parent reports the child's exit status (negative: killed by that
signal) as one JSON line on stdout.

A request may also ask for a fault inside Zarr's file writes (`zarr_fault`), which the env hook
`SINGER_FAULT_AT` (tasks/faults.py) cannot reach: the child patches `LocalStore.set` to SIGKILL itself
or raise ENOSPC on the n-th write into a store whose path contains `path_contains` — a kill in the
middle of a shard's arrays, or a disk that fills up while the dataset is being assembled.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import sys
import threading
import traceback


def _patch_zarr(spec: dict) -> None:
    from zarr.storage import LocalStore

    real = LocalStore.set
    seen = [0]

    async def set_(self: LocalStore, key: str, value: object) -> None:
        if spec["path_contains"] in str(self.root):
            seen[0] += 1
            if seen[0] == spec["nth"]:
                if spec["action"] == "kill":
                    os.kill(os.getpid(), signal.SIGKILL)
                raise OSError(errno.ENOSPC, "No space left on device")
        return await real(self, key, value)

    LocalStore.set = set_


def _child(req: dict) -> int:
    os.environ.update(req.get("env", {}))
    for name in req.get("unset", []):
        os.environ.pop(name, None)
    for fd, path in ((1, req["stdout"]), (2, req["stderr"])):
        f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(f, fd)
        os.close(f)
    if req.get("zarr_fault"):
        _patch_zarr(req["zarr_fault"])
    import flows.cli

    sys.argv = ["singer", *req["argv"]]
    code = 0
    try:
        flows.cli.main()
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except BaseException:  # an uncaught error: print it as the console script would
        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    return code


def main() -> None:
    import mlflow  # noqa: F401
    import onnx  # noqa: F401
    import onnxruntime  # noqa: F401

    import flows.cli  # noqa: F401 - everything a command imports, before forking
    import flows.pipeline  # noqa: F401
    import flows.status  # noqa: F401
    import flows.verify  # noqa: F401
    import tasks.catalog  # noqa: F401
    import tasks.prefect_tasks  # noqa: F401
    from flows.config import load_config

    load_config(["experiment=smoke"])  # Hydra's plugin discovery and the schema, once
    if threading.active_count() != 1:
        raise RuntimeError(f"threads before fork: {[t.name for t in threading.enumerate()]}")
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        req = json.loads(line)
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                code = _child(req)
            finally:
                os._exit(code)
        _, status = os.waitpid(pid, 0)
        print(json.dumps({"returncode": os.waitstatus_to_exitcode(status)}), flush=True)


if __name__ == "__main__":
    main()
