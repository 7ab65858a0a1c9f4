"""The whole configuration of wearaid, loaded from YAML into frozen, typed dataclasses.

A file may start with ``extends: other.yaml`` (relative to itself): the other file is loaded
first and this one's keys override it, section by section, key by key. ``config/default.yaml``
is the wearable's configuration; ``config/sim.yaml`` extends it with simulated hardware.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wearaid.audio.config import AudioConfig
from wearaid.belt.config import BeltConfig
from wearaid.capture.config import CameraConfig, ImuConfig
from wearaid.cues.config import CuesConfig
from wearaid.daemon.config import DaemonConfig
from wearaid.depth.config import DepthConfig
from wearaid.errors import ConfigError
from wearaid.hazards.config import HazardsConfig
from wearaid.planes.config import PlanesConfig
from wearaid.schema import build, param, read_yaml
from wearaid.sim.config import SimConfig

#: The folder of the shipped configuration files.
CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"


@dataclass(frozen=True)
class Config:
    """Every setting of wearaid; each section is owned by the stage it configures."""

    camera: CameraConfig = param(factory=CameraConfig, help="the stereo eyepiece")
    imu: ImuConfig = param(factory=ImuConfig, help="the gravity reference")
    sim: SimConfig = param(factory=SimConfig, help="the simulated eyepiece")
    depth: DepthConfig = param(factory=DepthConfig, help="stereo depth")
    planes: PlanesConfig = param(factory=PlanesConfig, help="the planar step detector")
    hazards: HazardsConfig = param(factory=HazardsConfig, help="hazard interpretation")
    cues: CuesConfig = param(factory=CuesConfig, help="the cue policy and earcons")
    audio: AudioConfig = param(factory=AudioConfig, help="the audio sink")
    belt: BeltConfig = param(factory=BeltConfig, help="the haptic belt")
    daemon: DaemonConfig = param(factory=DaemonConfig, help="supervision, retries and logs")


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def read_config_mapping(path: Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The merged mapping of ``path`` and the files it extends, before validation."""
    path = path.resolve()
    if path in _seen:
        raise ConfigError(f"{path}: extends: circular chain {' -> '.join(map(str, _seen))}")
    data = read_yaml(path)
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {data!r}")
    data = dict(data)
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ConfigError(f"{path}: extends: expected a file name, got {parent!r}")
    base = read_config_mapping(path.parent / parent, (*_seen, path))
    return _merge(base, data)


def load_config(path: Path | str | None = None) -> Config:
    """Load and validate a configuration file (default: ``config/default.yaml``).

    Raises
    ------
    ConfigError
        With every problem found, each naming its full key path and bad value.
    """
    path = Path(path) if path is not None else CONFIG_DIR / "default.yaml"
    data = read_config_mapping(path)
    try:
        return build(Config, data)
    except ConfigError as exc:
        raise ConfigError([f"{path}: {p}" for p in exc.problems]) from None


def config_from_mapping(data: Mapping[str, Any]) -> Config:
    """Validate an in-memory mapping (tests, overrides)."""
    return build(Config, data)
