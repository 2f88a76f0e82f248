"""What studies cost: the compute of their cells, measured where they ran and estimated where they
have not (``uamp grid plan``, and the report's compute line).

A finished cell's compute is its wall time as its ``result.json`` records it: training (the
iterations over every session the run took, ``train.wall_s``, or this session's training with its
in-training checks, ``train_wall_s``, whichever is longer) plus the final evaluation
(``eval_wall_s``). A resumed run therefore counts the checks of its last session only.

A cell not yet run is estimated from finished cells of the same method, and of the same number of
AVs where there are some (an agent step of 5 AVs carries twice the simulation of one of 10): the
median seconds of training per agent step times the cell's budget, plus the median seconds of
evaluation per held-out episode times its episodes. A learned cell whose result does not record
every session's iterations (``train.wall_s``, absent from results written before it was) gives no
rate: a resumed run would seem cheaper than it was. Rates do not know the road: give stores of the
profile being planned (a smoke cell's 300 m road is no guide to a paper cell's).
Cells run one after another, each on the grid's rollout workers, so the sum is the wall time of
a grid on this kind of machine; rates measured on a busier or quieter machine carry over as they are,
and so do those of cells that ran two at a time (two grids on one store), each its own longer wall time.

Cells shared by several studies (main's 3-Lane cells are density's and styles' Medium ones) are
counted once, by the first study of a plan that holds them.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from uamp.experiments.grid import Cell, is_done, load_results, read_result, cell_dir
from uamp.scenarios import env_config_for


def cell_compute_s(result: Mapping[str, Any]) -> float:
    """Wall time of a finished cell [s]: its training (every session's iterations, or this
    session's training with its checks, whichever is longer) plus its final evaluation."""
    train = result.get("train") or {}
    return max(float(result.get("train_wall_s") or 0.0), float(train.get("wall_s") or 0.0)) \
        + float(result.get("eval_wall_s") or 0.0)


def _num_avs(scenario: str, overrides: Mapping[str, Any]) -> int:
    return env_config_for(scenario, overrides).scenario.num_avs


@dataclass(frozen=True)
class Rate:
    """What one method's finished cells cost."""

    train_s_per_step: float
    """median training wall time per agent step [s] (0 for a rule-based method)"""
    eval_s_per_episode: float
    """median final-evaluation wall time per held-out episode [s]"""
    cells: int
    """finished cells behind the medians"""


@dataclass(frozen=True)
class Rates:
    """Measured rates by (method, number of AVs), and by method alone as the fallback."""

    by_avs: dict[tuple[str, int], Rate] = field(default_factory=dict)
    by_method: dict[str, Rate] = field(default_factory=dict)

    @classmethod
    def measured(cls, results: Iterable[Mapping[str, Any]]) -> "Rates":
        groups: dict[Any, list[tuple[float, float]]] = {}
        for r in results:
            cell = r["cell"]
            train = r.get("train") or {}
            steps = float(train.get("agent_steps") or 0)
            learned = bool(train)
            if learned and (steps <= 0 or "wall_s" not in train):
                continue
            eval_s = float(r.get("eval_wall_s") or 0.0)
            per_step = (cell_compute_s(r) - eval_s) / steps if learned else 0.0
            eval_s /= max(int(cell.get("eval_episodes") or 1), 1)
            avs = _num_avs(cell["scenario"], cell["overrides"])
            for key in ((cell["method"], avs), cell["method"]):
                groups.setdefault(key, []).append((per_step, eval_s))

        def rate(rows: list[tuple[float, float]]) -> Rate:
            return Rate(statistics.median(p for p, _ in rows), statistics.median(e for _, e in rows), len(rows))

        return cls({k: rate(v) for k, v in groups.items() if isinstance(k, tuple)},
                   {k: rate(v) for k, v in groups.items() if isinstance(k, str)})

    def estimate_s(self, cell: Cell) -> tuple[float, bool] | None:
        """(estimated wall time of ``cell`` [s], from cells with its number of AVs); None without a rate."""
        exact = self.by_avs.get((cell.method, cell.env_config().scenario.num_avs))
        rate = exact or self.by_method.get(cell.method)
        if rate is None:
            return None
        steps = cell.steps if cell.learned else 0
        return steps * rate.train_s_per_step + cell.eval_episodes * rate.eval_s_per_episode, exact is not None


@dataclass(frozen=True)
class StudyCompute:
    """One study of a plan."""

    study: str
    cells: int
    learned: int
    new: int
    """cells no earlier study of the plan holds: the ones this study adds"""
    new_learned: int
    done: int
    """of the new cells, those finished in the store"""
    done_s: float
    """measured compute of the new cells that are done [s]"""
    todo_s: float
    """estimated compute of the new cells not yet done [s], over those with a rate"""
    unrated: tuple[str, ...]
    """methods of new cells not yet done that no finished cell gives a rate for (left out of todo_s)"""
    rough: int
    """new cells not yet done estimated from another number of AVs"""


def plan(studies: Sequence[tuple[str, Sequence[Cell]]], store: Path, rates: Rates) -> list[StudyCompute]:
    """The compute of each study's cells in ``store``: done (measured) and to do (estimated),
    a cell shared with an earlier study counted there."""
    seen: set[str] = set()
    out: list[StudyCompute] = []
    for name, cells in studies:
        unique = {c.key(): c for c in cells}
        new = [c for k, c in unique.items() if k not in seen]
        seen.update(unique)
        done_s = todo_s = 0.0
        done = rough = 0
        unrated: set[str] = set()
        for c in new:
            if is_done(store, c):
                done += 1
                done_s += cell_compute_s(read_result(cell_dir(store, c) / "result.json"))
                continue
            est = rates.estimate_s(c)
            if est is None:
                unrated.add(c.method)
                continue
            todo_s += est[0]
            rough += not est[1]
        out.append(StudyCompute(name, len(unique), sum(c.learned for c in unique.values()), len(new),
                                sum(c.learned for c in new), done, done_s, todo_s, tuple(sorted(unrated)), rough))
    return out


def rates_from(stores: Iterable[Path]) -> Rates:
    """The rates of every finished cell of ``stores``."""
    return Rates.measured(r for s in stores for r in load_results(Path(s)))
