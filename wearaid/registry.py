"""Backends by name, imported lazily; an unknown name gets an error listing the valid ones."""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from wearaid.errors import ConfigError


def load_backend(key: str, name: str, table: Mapping[str, str]) -> Any:
    """Import and return the object that ``table[name]`` names as ``"module:attribute"``.

    Parameters
    ----------
    key : the config key that chose it (for the error message), e.g. ``"camera.backend"``
    name : the chosen backend
    table : backend name to ``"package.module:attribute"``
    """
    target = table.get(name)
    if target is None:
        raise ConfigError(
            f"{key}: expected one of {', '.join(repr(n) for n in sorted(table))}, got {name!r}"
        )
    module_name, _, attr = target.partition(":")
    module = importlib.import_module(module_name)
    return getattr(module, attr)
