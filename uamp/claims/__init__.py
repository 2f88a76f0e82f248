"""The paper's claims against a results store: one row per quantitative claim of its results section.

The claims are data (``uamp/experiments/claims.yaml``, read by :mod:`uamp.claims.file`); each is
measured on the store with the training run as the unit and settled by a test with raw and
Holm-adjusted verdicts (:mod:`uamp.claims.measure`); the table is written as claims.md and
claims.json (:mod:`uamp.claims.document`). docs/design.md, "Claims table".
"""

from uamp.claims.document import claims_data, claims_document, write_claims
from uamp.claims.file import (TESTS, Claim, ClaimsFile, ClaimsSettings, Inconsistency, Margin, load_claims,
                              parse_claims)
from uamp.claims.measure import (DIRECTION, INCONCLUSIVE, NOT_MEASURED, NOT_TESTED, REFUTED, REPRODUCED, VERDICTS,
                                 Measure, MoreRuns, Row, judge, measure)

__all__ = ["DIRECTION", "INCONCLUSIVE", "NOT_MEASURED", "NOT_TESTED", "REFUTED", "REPRODUCED", "TESTS", "VERDICTS",
           "Claim", "ClaimsFile", "ClaimsSettings", "Inconsistency", "Margin", "Measure", "MoreRuns", "Row",
           "claims_data", "claims_document", "judge", "load_claims", "measure", "parse_claims", "write_claims"]
