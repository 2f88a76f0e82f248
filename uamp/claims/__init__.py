"""The paper's claims against a results store: one row per quantitative claim of its results section.

The claims are data (``uamp/experiments/claims.yaml``, read by :mod:`uamp.claims.file`); each is
measured on the store with the training run as the unit and settled by a test with raw and
Holm-adjusted verdicts (:mod:`uamp.claims.measure`); the table is written as claims.md and
claims.json (:mod:`uamp.claims.document`). docs/design.md, "Claims table".
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("claims_data", "claims_document", "write_claims"), "uamp.claims.document"),
    **dict.fromkeys(("TESTS", "Claim", "ClaimsFile", "Inconsistency", "Margin", "load_claims", "parse_claims"),
                    "uamp.claims.file"),
    "ClaimsSettings": "uamp.claims.settings",
    **dict.fromkeys(("DIRECTION", "INCONCLUSIVE", "NOT_MEASURED", "NOT_TESTED", "REFUTED", "REPRODUCED", "VERDICTS",
                     "Measure", "MoreRuns", "Row", "judge", "measure"), "uamp.claims.measure"),
}
"""each exported name -> the module that defines it, imported on first use"""


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        # Imported on first use, not at the top: `uamp.claims.settings` (the command line's options)
        # stays light, without the store's readers and the statistics.
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'uamp.claims' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


__all__ = sorted(_EXPORTS)
