"""The return in the results store: what a cell's result records of it, and how the store's
readers (the CSV tables, the report, ``uamp grid compare``) get it back.

The return per AV trip (docs/design.md, "Metrics"; :data:`uamp.metrics.RETURN_KEYS`) came after
store format 1, so a result records it beside format 1's fields, under :data:`RETURNS`, as the
collision causes and the behaviour are:

* never in the result's ``metrics`` or ``episodes``, which ``uamp grid compare`` compares exactly:
  a cell run again after the return was added must still be identical to the one stored before it;
* never in anything that feeds the cell's key (:meth:`uamp.experiments.grid.Cell.key` hashes
  settings only), so that every cell stored before is still found done.

A result written before has no :data:`RETURNS`: its figures read as None (nan to the report, a dash
in its tables, an empty cell in the CSV), never an error.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

from uamp.experiments.evaluate import EpisodeResult
from uamp.metrics import RETURN_KEYS

RETURNS = "returns"
"""the field of ``result.json`` that holds the return, added after store format 1"""


def returns_record(pooled: Mapping[str, Any], episodes: Sequence[EpisodeResult]) -> dict[str, Any]:
    """What a cell's ``result.json`` records of the return: its figures pooled over every trip of
    the evaluation (``metrics``), and each episode's, named by eval seed and episode as the
    result's episode rows are (``episodes``)."""
    return {"metrics": {k: pooled[k] for k in RETURN_KEYS},
            "episodes": [{"episode": ep.episode, "eval_seed": ep.seed, **{k: ep.summary[k] for k in RETURN_KEYS}}
                         for ep in episodes]}


def has_returns(result: Mapping[str, Any]) -> bool:
    """The result records the return (written after it was added)."""
    return isinstance(result.get(RETURNS), Mapping)


def cell_returns(result: Mapping[str, Any]) -> dict[str, float | None]:
    """The cell's return figures pooled over its evaluation, by :data:`RETURN_KEYS`; None each
    where the result has none (stored before the return was, or no trip)."""
    stored = result.get(RETURNS) if has_returns(result) else {}
    figures = stored.get("metrics") if isinstance(stored.get("metrics"), Mapping) else {}
    return {k: figures.get(k) for k in RETURN_KEYS}


def episode_returns(result: Mapping[str, Any]) -> list[dict[str, float | None]]:
    """For each of the result's episode rows, in their order, that episode's return figures; None
    each where the result has none."""
    stored = result.get(RETURNS) if has_returns(result) else {}
    rows = stored.get("episodes") if isinstance(stored.get("episodes"), list) else []
    by_id = {_episode_id(e): e for e in rows if isinstance(e, Mapping)}
    return [{k: by_id.get(_episode_id(ep), {}).get(k) for k in RETURN_KEYS} for ep in result["episodes"]]


def cell_return(result: Mapping[str, Any]) -> float:
    """The cell's Return (mean return per AV trip of its evaluation); nan where it has none."""
    value = cell_returns(result)["Return"]
    return math.nan if value is None else float(value)


def _episode_id(row: Mapping[str, Any]) -> tuple[Any, Any]:
    """(eval seed, episode): an episode's name in a result."""
    return row.get("eval_seed"), row.get("episode")
