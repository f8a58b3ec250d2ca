"""Fault injection at precise points of a run: the `SINGER_FAULT_AT` test hook.

Off unless the environment variable is set; the reliability tests (and operators rehearsing a
failure on their own cluster) use it to crash a real `singer` process at a known moment instead of
racing a timer. Value: comma-separated items `point[#n][:action]`.

point   where. A stage name (`rollouts`, `shard`, `dataset`, `train_history`, ...) fires in
        `StageStore.publish` after the stage wrote its whole output into its temporary folder and
        before the output is published: every byte is on disk and nothing is renamed yet, the moment a
        crash is most likely to leave something that looks finished. `<stage>.epoch` fires after each
        training epoch of that stage (its best checkpoint so far is on disk in the temporary folder).
n       fire on the n-th time this process reaches the point (default 1): `rollouts#2` lets the first
        rollout batch publish and crashes in the second.
action  kill (default): SIGKILL this process, as `kill -9` or the OOM killer would; enospc: raise
        OSError(ENOSPC) as a full disk would; error: raise RuntimeError, as a bug would.

Counts are per process (each Dask worker counts its own).
"""

from __future__ import annotations

import errno
import os
import signal
import threading

ENV = "SINGER_FAULT_AT"
ACTIONS = ("kill", "enospc", "error")
_counts: dict[str, int] = {}
_lock = threading.Lock()


def _parse(spec: str) -> list[tuple[str, int, str]]:
    """`rollouts#2:kill,dataset:enospc` -> [(point, n, action)]; malformed items raise ValueError."""
    out = []
    for item in filter(None, (s.strip() for s in spec.split(","))):
        where, _, action = item.partition(":")
        point, _, n = where.partition("#")
        action = action or "kill"
        if action not in ACTIONS or not point or (n and not n.isdigit()):
            raise ValueError(f"{ENV}={spec!r}: item {item!r} must be point[#n][:{'|'.join(ACTIONS)}]")
        out.append((point, int(n or 1), action))
    return out


def fault_point(point: str) -> None:
    """Crash here if `SINGER_FAULT_AT` names this point (and this is its n-th visit)."""
    spec = os.environ.get(ENV)
    if not spec:
        return
    with _lock:
        _counts[point] = visit = _counts.get(point, 0) + 1
    for name, n, action in _parse(spec):
        if name != point or n != visit:
            continue
        if action == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        if action == "enospc":
            raise OSError(errno.ENOSPC, f"No space left on device (injected by {ENV} at {point})")
        raise RuntimeError(f"fault injected by {ENV} at {point}")
