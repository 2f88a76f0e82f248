"""Mixed-traffic highway scenarios: presets, driving styles, network and demand."""

from __future__ import annotations

from importlib import resources
from typing import Any, Mapping

import yaml

from uamp.config import ConfigError, EnvConfig, build_env_config

PRESETS: tuple[str, ...] = ("2lane", "3lane", "4lane", "2lane-freeflow", "3lane-freeflow", "4lane-freeflow")
"""Scenario presets: the paper's main table at its operating point (docs/design.md, "Operating
point"), then wave 1's presets of the same names, kept as ``*-freeflow`` so that results computed
on them stay reproducible."""
DEFAULT_PRESET = "3lane"
"""the preset a command uses when none is named"""


def load_preset(name: str) -> dict[str, Any]:
    """Flat overrides of preset ``name`` (scenario fields, env fields, ``reward.<term>``)."""
    if name not in PRESETS:
        raise ConfigError("scenario", name, f"one of {', '.join(PRESETS)}")
    text = resources.files("uamp.scenarios").joinpath("presets", f"{name}.yaml").read_text()
    data = yaml.safe_load(text) or {}
    flat: dict[str, Any] = dict(data.get("scenario", {}))
    flat.update(data.get("env", {}))
    flat.update({f"reward.{k}": v for k, v in data.get("reward", {}).items()})
    return flat


def env_config_for(preset: str, overrides: Mapping[str, Any] | None = None) -> EnvConfig:
    """The env config of scenario ``preset`` with flat ``overrides`` on top (scenario or env
    fields, ``reward.<term>``): the one place where a preset and overrides become a config."""
    return build_env_config(None, {**load_preset(preset), **dict(overrides or {})})


def preset_description(name: str) -> str:
    text = resources.files("uamp.scenarios").joinpath("presets", f"{name}.yaml").read_text()
    return str((yaml.safe_load(text) or {}).get("description", name))
