"""The package's optional dependencies (its extras) and the error for a missing one.

The core install runs the controller and the simulator's command line; figures, reports and the GIF need
the `plots` extra, `benchmarks/tick.py` the `bench` extra (PlaCo), `envelope --executor dask` the
`distributed` extra, `wbc-push tune` the `tune` extra (optuna). A module that needs one imports it through
`require` (or turns the import's `ModuleNotFoundError` into `missing_extra(...)`), so a missing extra is one
line naming what to install.
"""

from __future__ import annotations

import importlib
from types import ModuleType

EXTRA_OF_MODULE = {"matplotlib": "plots", "imageio": "plots", "placo": "bench", "distributed": "distributed",
                   "cyclonedds": "dds", "optuna": "tune"}
"""Top-level module -> the extra of `pyproject.toml` that installs it."""


class MissingExtraError(ImportError):
    """An optional dependency is not installed; the message names the extra that installs it."""


def missing_extra(exc: ModuleNotFoundError, purpose: str) -> ImportError:
    """The error to raise for `exc`: a MissingExtraError naming the extra when the missing module is one an
    extra installs, else `exc` itself (a module missing inside an installed package is another problem)."""
    top = (exc.name or "").split(".")[0]
    extra = EXTRA_OF_MODULE.get(top)
    if extra is None:
        return exc
    return MissingExtraError(f"{purpose} needs {top}, which is not installed: pip install 'wbc_push[{extra}]'",
                             name=top)


def require(module: str, purpose: str) -> ModuleType:
    """Import `module` (from one of the extras) for `purpose` (what needs it, for the message)."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        raise missing_extra(exc, purpose) from exc
