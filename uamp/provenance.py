"""Provenance of a result: the versions of the package, SUMO, torch and friends, and the git revision.

Every run folder, results store cell, dataset and predictor records this, so a
figure can always be traced to the code that made it (docs/design.md, "Runs and
results").
"""

from __future__ import annotations

import platform
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

PACKAGES: tuple[str, ...] = ("uamp", "eclipse-sumo", "libsumo", "torch", "pettingzoo", "numpy")
"""distributions whose versions are recorded"""


def versions() -> dict[str, str]:
    """Python and :data:`PACKAGES` versions, and the git revision of this checkout ('unknown' if none)."""
    out = {"python": platform.python_version()}
    for pkg in PACKAGES:
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "unknown"
    out["git"] = git_revision()
    return out


def git_revision() -> str:
    """``git rev-parse HEAD`` of the checkout this package is imported from, or 'unknown'."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    return rev.stdout.strip() if rev.returncode == 0 else "unknown"
