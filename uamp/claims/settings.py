"""What ``uamp claims`` measures in (:class:`ClaimsSettings`), importable without the store's readers.

The command line derives its options from these fields when it starts, so this
module imports nothing heavy; :mod:`uamp.claims.file` re-exports them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from uamp.config import ConfigError

TRAFFIC: dict[str, str] = {"calibrated": "", "freeflow": "-freeflow"}
"""traffic -> suffix of the studies measured: the paper's operating point, or wave 1's free-flow twins"""


@dataclass(frozen=True)
class ClaimsSettings:
    """Which store the paper's claims are measured in, at which profile, on which traffic."""

    store: Path = Path("results")
    """results store (cells/, cells.csv, episodes.csv)"""
    profile: str = ""
    """budget profile of the cells measured (default: the claims file's, paper)"""
    traffic: str = "calibrated"
    """calibrated: the studies the claims name (the paper's operating point); freeflow: their -freeflow twins
    (wave 1's traffic, the cells of the committed store)"""

    def __post_init__(self) -> None:
        if self.traffic not in TRAFFIC:
            raise ConfigError("traffic", self.traffic, " or ".join(TRAFFIC))
