"""Package namespaces whose names load their submodule on first use (PEP 562).

`import singer_core.control.params` runs `singer_core/control/__init__.py` first: an `__init__` that
imported every submodule eagerly would load CasADi and torch just to compose the config (`singer status`
paid ~2 s for that). With `lazy_exports`, `from singer_core.control import MPCExpert` still works and
imports `singer_core.control.mpc` only then. tests/test_architecture.py reads the tables as imports.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(
    package: str, table: Mapping[str, tuple[str, ...]]
) -> tuple[list[str], Callable[[str], Any], Callable[[], list[str]]]:
    """(__all__, __getattr__, __dir__) for `package`, whose names are `{submodule: (name, ...)}`."""
    where = {name: f"{package}.{module}" for module, names in table.items() for name in names}

    def __getattr__(name: str) -> Any:  # noqa: N807 - the module-level hook PEP 562 looks up
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)  # later lookups are plain attribute reads
        return value

    def __dir__() -> list[str]:  # noqa: N807
        return sorted({*vars(sys.modules[package]), *where})

    return list(where), __getattr__, __dir__
