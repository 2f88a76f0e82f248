"""Where the SUMO of the ``eclipse-sumo`` wheel lives; nobody sets SUMO_HOME by hand."""

from __future__ import annotations

import functools
import os
import shutil
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path


class SumoNotFound(RuntimeError):
    """The SUMO binaries cannot be located."""


@functools.cache
def sumo_home() -> Path:
    """SUMO_HOME of the installed ``eclipse-sumo`` wheel (or of $SUMO_HOME if that has a sumo)."""
    try:
        import sumo  # the eclipse-sumo wheel, optional: $SUMO_HOME may name another SUMO

        home = Path(sumo.SUMO_HOME)
    except ImportError:
        env_home = os.environ.get("SUMO_HOME")
        if not env_home:
            raise SumoNotFound("SUMO is not installed: pip install eclipse-sumo==1.28.0") from None
        home = Path(env_home)
    if not (home / "bin").is_dir():
        raise SumoNotFound(f"no SUMO binaries under {home / 'bin'}")
    return home


def sumo_binary(name: str) -> str:
    """Path of a SUMO binary (``sumo``, ``sumo-gui``, ``netconvert``, ...)."""
    path = sumo_home() / "bin" / name
    if path.exists():
        return str(path)
    found = shutil.which(name)
    if found is None:
        raise SumoNotFound(f"SUMO binary {name!r} not found in {sumo_home() / 'bin'}")
    return found


def sumo_environ() -> dict[str, str]:
    """Process environment for SUMO tools: SUMO_HOME set, so no warnings about it."""
    env = dict(os.environ)
    env["SUMO_HOME"] = str(sumo_home())
    return env


def sumo_version() -> str:
    """Version of the installed SUMO wheel."""
    try:
        return version("eclipse-sumo")
    except PackageNotFoundError:
        return "unknown"
