"""Lazy package exports (PEP 562) for the ``__init__``s of ``models``, ``learning``, ``validate`` and
``sim.dataset``.

A package names its public API by module; a name, or a submodule, is imported on first use. So
importing one light module of a package (as the command line does for the config dataclasses its
flags come from) does not import torch, trimesh or MuJoCo through the package's ``__init__``.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from typing import Any


def lazy_exports(package: str, modules: dict[str, tuple[str, ...]]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """(``__getattr__``, ``__dir__``) for the package ``package`` whose public names are
    ``{module: names}``; a name not among them may be a submodule (``import models; models.tools``)."""
    exports = {name: module for module, names in modules.items() for name in names}

    def __getattr__(name: str) -> Any:
        if name in exports:
            return getattr(importlib.import_module(exports[name]), name)
        try:
            return importlib.import_module(f"{package}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{package}.{name}":  # the submodule exists but an import inside it failed
                raise
        raise AttributeError(f"module {package!r} has no attribute {name!r}") from None

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *exports})

    return __getattr__, __dir__
