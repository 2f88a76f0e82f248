"""The paper's studies as grids of cells: scenario x method x training seed, resumable.

A :class:`Cell` is one training run (skipped for rule-based methods) followed by
a deterministic evaluation of its final policy on held-out traffic: the same
``eval_episodes`` episodes of traffic seed :data:`GRID_EVAL_SEED` for every
method and seed of a scenario, so that methods are compared on identical
traffic. A cell is identified by the hash of everything that determines its
result (:meth:`Cell.key`); studies that share a cell (the 3-lane UAMP run of
the main table is also the medium-density one of the density study) run it
once.

The results store (``--store``, default ``results/``)::

    cells/<key>/run/          the training run (config.json, metrics.jsonl, tb/, checkpoints/)
    cells/<key>/result.json   written last, atomically: the cell is done
    cells.csv                 one row per finished cell: config, hash, versions, metrics
    episodes.csv              one row per evaluated episode of every finished cell

A finished cell (its ``result.json`` exists) is skipped, a stopped training run
resumes from its last checkpoint, so ``uamp grid run`` after a kill carries on
where it stopped. The CSV tables are rebuilt from the ``result.json`` files
after every cell; the report reads only them.

Backends: ``local`` runs the cells one after another in this process, each with
its own pool of rollout workers; ``ray`` runs the same :func:`run_cell` as Ray
tasks (:mod:`uamp.experiments.ray_backend`).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping

from uamp.atomic import write_atomic, write_json
from uamp.config import ConfigError

GRID_EVAL_SEED = 2**31 + 2_000_000
"""traffic seed of every cell's held-out evaluation (training seeds are below 2**31)"""
RESULT_VERSION = 1

METRICS = ("V_avg", "T_travel", "J_acc", "R_success")
EPISODE_COLUMNS = ("V_avg", "T_travel", "J_acc", "R_success", "av_trips", "collisions", "teleports", "timeouts",
                   "not_departed")


@dataclass(frozen=True)
class Cell:
    """One scenario x method x training seed, with its budget and its evaluation."""

    scenario: str
    """preset (2lane, 3lane, 4lane)"""
    method: str
    seed: int
    """training seed (ignored by rule-based methods, which have one cell per scenario)"""
    overrides: dict[str, Any] = field(default_factory=dict)
    """scenario / env overrides on top of the preset"""
    steps: int = 150_000
    """training budget in agent decisions"""
    episodes_per_iteration: int = 8
    eval_episodes: int = 20
    eval_seed: int = GRID_EVAL_SEED
    ppo: dict[str, Any] = field(default_factory=dict)
    """PPOConfig overrides"""

    @property
    def learned(self) -> bool:
        from uamp.algos.registry import RULE_BASED_METHODS

        return self.method not in RULE_BASED_METHODS

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        if not self.learned:  # a rule-based cell has no training: its key must not depend on it
            d.update(seed=0, steps=0, episodes_per_iteration=0, ppo={})
        return d

    def env_config(self):
        from uamp.config import build_env_config
        from uamp.scenarios import load_preset

        return build_env_config(None, {**load_preset(self.scenario), **self.overrides})

    def ppo_config(self):
        from uamp.algos.ppo import PPOConfig

        ppo = dict(self.ppo)
        if "hidden" in ppo:
            ppo["hidden"] = tuple(ppo["hidden"])
        return PPOConfig(**ppo)

    def key(self) -> str:
        """Hash of what determines the result: the resolved env config (so that an override
        equal to the preset's value names the same cell), the method, seeds, budgets and the
        whole resolved PPOConfig. New or changed PPO defaults therefore re-key every learned
        cell (it runs again rather than pass off a result of other settings); the code
        version is not part of the key, but every result records it."""
        from uamp.config import to_dict

        d = self.to_dict()
        d.pop("scenario")
        d["overrides"] = to_dict(self.env_config())
        if self.learned:
            d["ppo"] = dataclasses.asdict(self.ppo_config())
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def label(self) -> str:
        extra = ",".join(f"{k}={v}" for k, v in sorted(self.overrides.items()) if k in CONDITION_KEYS)
        return f"{self.scenario}{'[' + extra + ']' if extra else ''}/{self.method}/s{self.seed}"


CONDITION_KEYS = ("density_vph", "num_avs", "style_mix")
"""overrides that define a study's conditions (the rest is the profile's road setting)"""


@dataclass(frozen=True)
class Profile:
    """Budgets of one grid size."""

    name: str
    steps: int
    seeds: tuple[int, ...]
    eval_episodes: int
    episodes_per_iteration: int
    overrides: dict[str, Any] = field(default_factory=dict)
    """road settings applied to every cell (smoke: a short road, few AVs)"""
    ppo: dict[str, Any] = field(default_factory=dict)
    """PPOConfig overrides of every learned cell"""


PROFILES: dict[str, Profile] = {
    # Minutes on 2 cores: a 300 m road, 3 AVs, tiny budgets. Checks the machinery, not the methods.
    "smoke": Profile("smoke", steps=1_500, seeds=(0,), eval_episodes=2, episodes_per_iteration=2,
                     overrides={"length_m": 300.0, "num_avs": 3, "warmup_s": 20.0, "max_episode_s": 100.0,
                                "av_window_s": 60.0}),
    # The README's first command: the full road, one seed, about a minute of training per method
    # (at 40k steps both rMAPPO and UAMP were still "keep the lane at the limit", identical).
    "demo": Profile("demo", steps=100_000, seeds=(0,), eval_episodes=10, episodes_per_iteration=8),
    # The paper's setting: full road, 10 AVs, 3 training seeds, 20 held-out episodes. The budget
    # keeps the main table (45 training runs) near 2 hours on 2 cores.
    "paper": Profile("paper", steps=150_000, seeds=(0, 1, 2), eval_episodes=20, episodes_per_iteration=8),
}


@dataclass(frozen=True)
class Study:
    """A named grid: conditions (scenario + overrides) x methods x the profile's seeds."""

    name: str
    title: str
    conditions: tuple[tuple[str, str, dict[str, Any]], ...]
    """(label, preset, overrides) of each column group of the study's table"""
    methods: tuple[str, ...]
    """the rows: method names, or labels of ``variants``"""
    steps: dict[str, int] = field(default_factory=dict)
    """profile name -> budget, where the study departs from the profile's"""
    variants: dict[str, tuple[str, dict[str, Any], str]] = field(default_factory=dict)
    """row label -> (method, PPOConfig overrides, display name) for rows that are a method with other settings"""

    def spec(self, label: str) -> tuple[str, dict[str, Any]]:
        """(method, PPOConfig overrides) of a row."""
        method, ppo, _ = self.variants.get(label, (label, {}, ""))
        return method, ppo

    def cells(self, profile: Profile) -> list[Cell]:
        out: list[Cell] = []
        steps = self.steps.get(profile.name, profile.steps)
        for _label, preset, overrides in self.conditions:
            for row in self.methods:
                method, ppo = self.spec(row)
                cell_overrides = {**profile.overrides, **overrides}
                seeds = profile.seeds if _is_learned(method) else (0,)
                for seed in seeds:
                    out.append(Cell(preset, method, seed, cell_overrides, steps=steps,
                                    episodes_per_iteration=profile.episodes_per_iteration,
                                    eval_episodes=profile.eval_episodes, ppo={**profile.ppo, **ppo}))
        return out

    def row_of(self, cell: Cell, profile: Profile) -> str:
        """The row label of one of this study's cells."""
        for row in self.methods:
            method, ppo = self.spec(row)
            if cell.method == method and cell.ppo == {**profile.ppo, **ppo}:
                return row
        raise KeyError(cell.label())

    def display_name(self, row: str) -> str:
        from uamp.algos.registry import PAPER_NAMES

        return self.variants[row][2] if row in self.variants else PAPER_NAMES.get(row, row)

    def condition_of(self, cell: Cell) -> str:
        for label, preset, overrides in self.conditions:
            if cell.scenario == preset and all(cell.overrides.get(k) == v for k, v in overrides.items()):
                return label
        raise KeyError(cell.label())


def _is_learned(method: str) -> bool:
    from uamp.algos.registry import RULE_BASED_METHODS

    return method not in RULE_BASED_METHODS


LANES = (("2-Lane", "2lane", {}), ("3-Lane", "3lane", {}), ("4-Lane", "4lane", {}))
STUDIES: dict[str, Study] = {s.name: s for s in (
    Study("main", "Performance comparison of different methods under varying traffic scenarios", LANES,
          ("mvcm", "rmappo", "ippo", "pdrl", "mappo-pis", "uamp")),
    Study("ablation", "Ablation: UAMP and its two variants", LANES, ("uamp", "uamp-no-intent", "uamp-no-ucvl")),
    Study("density", "Traffic density in the 3-Lane scenario",
          (("Low", "3lane", {"density_vph": 800.0}), ("Medium", "3lane", {"density_vph": 1200.0}),
           ("High", "3lane", {"density_vph": 1600.0})), ("mvcm", "rmappo", "uamp")),
    Study("penetration", "AV penetration in the 3-Lane scenario",
          (("5 AVs", "3lane", {"num_avs": 5}), ("10 AVs", "3lane", {"num_avs": 10}),
           ("20 AVs", "3lane", {"num_avs": 20})), ("mvcm", "rmappo", "uamp")),
    Study("styles", "Human driving styles in the 3-Lane scenario",
          (("Cautious", "3lane", {"style_mix": "cautious"}), ("Medium", "3lane", {"style_mix": "balanced"}),
           ("Aggressive", "3lane", {"style_mix": "aggressive"})), ("mvcm", "rmappo", "uamp")),
    # The README's first command: UAMP and rMAPPO trained briefly, beside MVCM.
    Study("demo", "Demonstration: MVCM, rMAPPO and UAMP on 3-Lane", (("3-Lane", "3lane", {}),),
          ("mvcm", "rmappo", "uamp")),
    # Issue-4 benchmark: does UCVL help? UAMP against its no-UCVL ablation and rMAPPO, 3 seeds, 300k steps.
    Study("ucvl", "UAMP vs UAMP w/o UCVL vs rMAPPO on 3-Lane", (("3-Lane", "3lane", {}),),
          ("uamp", "uamp-no-ucvl", "rmappo"), steps={"paper": 300_000}),
    # DESIGN.md section 4: which calibrated target is better, anchored (UAMP's default) or literal?
    Study("ucvl-target", "UCVL targets: anchored vs the paper's literal form, 3-Lane", (("3-Lane", "3lane", {}),),
          ("uamp", "uamp-literal"), steps={"paper": 300_000},
          variants={"uamp-literal": ("uamp", {"ucvl_target": "literal"}, "UAMP (literal target)")}),
)}


def study(name: str) -> Study:
    if name not in STUDIES:
        raise ConfigError("study", name, f"one of {', '.join(STUDIES)}")
    return STUDIES[name]


def profile(name: str) -> Profile:
    if name not in PROFILES:
        raise ConfigError("profile", name, f"one of {', '.join(PROFILES)}")
    return PROFILES[name]


# -- one cell -----------------------------------------------------------------------------
def cell_dir(store: Path, cell: Cell) -> Path:
    return Path(store) / "cells" / cell.key()


def is_done(store: Path, cell: Cell) -> bool:
    return (cell_dir(store, cell) / "result.json").is_file()


def run_cell(cell_dict: Mapping[str, Any], store: str, workers: int,
             progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Train (or resume) and evaluate one cell; returns its result (also in ``result.json``).
    A plain function of plain arguments, so that the Ray backend runs it unchanged. Holds the
    cell's lock while it runs (:class:`CellBusy` if another live process holds it)."""

    cell = Cell(**dict(cell_dict))
    with cell_lock(Path(store), cell):
        return _run_cell(cell, Path(store), workers, progress)


def _run_cell(cell: Cell, store: Path, workers: int, progress: Callable[[dict[str, Any]], None] | None
              ) -> dict[str, Any]:
    from uamp.algos.checkpoint import LearnedPolicy
    from uamp.algos.registry import make_policy
    from uamp.experiments.evaluate import run_episodes
    from uamp.experiments.train import TrainConfig, Trainer, read_metrics, versions

    folder = cell_dir(store, cell)
    result_path = folder / "result.json"
    if result_path.is_file():
        return json.loads(result_path.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    train: dict[str, Any] = {}
    t0 = time.perf_counter()
    if cell.learned:
        run = folder / "run"
        if (run / "checkpoints" / "latest.pt").is_file():  # stopped while training, or while evaluating
            trainer = Trainer.resume_run(run, workers=workers)
        else:
            cfg = TrainConfig(method=cell.method, scenario=cell.scenario, overrides=dict(cell.overrides),
                              total_steps=cell.steps, workers=workers, seed=cell.seed,
                              episodes_per_iteration=cell.episodes_per_iteration, eval_every=10, eval_episodes=4,
                              ppo=cell.ppo_config())
            trainer = Trainer(cfg, run)
        trainer.run(progress=progress)
        env_config = trainer.env_config
        policy = LearnedPolicy(trainer.learner, cell.method, env_config)
        rows = read_metrics(run)
        curve = [{"agent_steps": r["agent_steps"], "eval_success": r["eval/R_success"]}
                 for r in rows if "eval/R_success" in r]
        train = {"agent_steps": trainer.agent_steps, "iterations": trainer.iteration, "curve": curve,
                 "train_curve": [{"agent_steps": r["agent_steps"], "success": r["rollout/success"],
                                  "return_per_av": r["rollout/return_per_av"]} for r in rows],
                 "flattened": flattened(curve)}
    else:
        env_config = cell.env_config()
        policy = make_policy(cell.method, env_config)
    train_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    episodes = run_episodes(policy, env_config, episodes=cell.eval_episodes, seed=cell.eval_seed)
    from uamp import metrics

    pooled = metrics.summarize([t for ep in episodes for t in ep.trips])
    result = {
        "format": "uamp-grid-cell", "version": RESULT_VERSION, "key": cell.key(), "cell": cell.to_dict(),
        "label": cell.label(), "versions": versions(), "train": train, "train_wall_s": train_s,
        "eval_wall_s": time.perf_counter() - t1,
        "metrics": {k: pooled[k] for k in (*METRICS, "collisions", "teleports", "timeouts", "av_trips")},
        "episodes": [{"episode": ep.episode, "eval_seed": ep.seed,
                      **{k: ep.summary.get(k) for k in EPISODE_COLUMNS}} for ep in episodes],
    }
    write_json(result_path, result)
    return result


def flattened(curve: list[dict[str, Any]], window: int = 3, tolerance: float = 0.05) -> bool | None:
    """Had the held-out success curve flattened? The mean of its last ``k`` points is within
    ``tolerance`` of the mean of the ``k`` before them, ``k = window`` or, for a short curve,
    as many as fit (at least 2; None: fewer than 4 points)."""
    ys = [p["eval_success"] for p in curve if p.get("eval_success") is not None]
    window = min(window, len(ys) // 2)
    if window < 2:
        return None
    last, before = sum(ys[-window:]) / window, sum(ys[-2 * window:-window]) / window
    return abs(last - before) <= tolerance


class CellBusy(RuntimeError):
    """Another live process is running this cell."""


@contextlib.contextmanager
def cell_lock(store: Path, cell: Cell) -> Iterator[None]:
    """Hold ``cells/<key>/lock`` (created exclusively, holding our pid) while a cell runs, so
    that two grids sharing a store never run one cell at once. A lock whose process is gone
    (a killed grid) is taken over."""
    import psutil

    folder = cell_dir(store, cell)
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / "lock"
    for _attempt in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or 0)
            except (OSError, ValueError):
                pid = 0
            if pid and pid != os.getpid() and psutil.pid_exists(pid):
                raise CellBusy(f"cell {cell.label()} is being run by process {pid}") from None
            lock.unlink(missing_ok=True)  # stale: its grid was killed
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        try:
            yield
        finally:
            lock.unlink(missing_ok=True)
        return
    raise CellBusy(f"cell {cell.label()}: could not take {lock}")


# -- the grid ------------------------------------------------------------------------------
@dataclass
class GridReport:
    done: list[Cell]
    skipped: list[Cell]
    failed: list[tuple[Cell, str]]


def run_grid(cells: Iterable[Cell], store: Path, *, workers: int = 2, backend: str = "local",
             address: str | None = None, on_cell: Callable[[Cell, str], None] | None = None,
             on_start: Callable[[Cell], None] | None = None,
             on_iteration: Callable[[Cell, dict[str, Any]], None] | None = None) -> GridReport:
    """Run every cell not yet done; ``on_cell(cell, status)`` after each ('done', 'skipped',
    'failed: ...'); locally also ``on_start(cell)`` and ``on_iteration(cell, metrics row)``."""
    store = Path(store)
    store.mkdir(parents=True, exist_ok=True)
    unique: dict[str, Cell] = {}
    for c in cells:
        unique.setdefault(c.key(), c)
    todo = [c for c in unique.values() if not is_done(store, c)]
    skipped = [c for c in unique.values() if is_done(store, c)]
    for c in skipped:
        if on_cell:
            on_cell(c, "skipped")
    report = GridReport([], skipped, [])
    if backend == "local":
        for c in todo:
            if on_start:
                on_start(c)
            try:
                run_cell(c.to_dict(), str(store), workers,
                         progress=(lambda row, c=c: on_iteration(c, row)) if on_iteration else None)
            except CellBusy as exc:
                report.failed.append((c, str(exc)))
                status = f"skipped: {exc}"
            except Exception as exc:  # one failing cell is reported; the others go on
                report.failed.append((c, f"{type(exc).__name__}: {exc}"))
                status = f"failed: {type(exc).__name__}: {exc}"
            else:
                report.done.append(c)
                status = "done"
            write_tables(store)
            if on_cell:
                on_cell(c, status)
    elif backend == "ray":
        from uamp.experiments.ray_backend import run_cells_on_ray

        def finished(c: Cell, error: str | None) -> None:
            if error is None:
                report.done.append(c)
            else:
                report.failed.append((c, error))
            write_tables(store)
            if on_cell:
                on_cell(c, "done" if error is None else f"failed: {error}")

        run_cells_on_ray(todo, store, workers=workers, address=address, on_cell=finished)
    else:
        raise ConfigError("backend", backend, "local or ray")
    write_tables(store)
    return report


# -- the tidy tables ------------------------------------------------------------------------
def load_results(store: Path) -> list[dict[str, Any]]:
    """Every finished cell's result, in key order."""
    out = []
    for path in sorted((Path(store) / "cells").glob("*/result.json")):
        data = json.loads(path.read_text())
        if data.get("format") == "uamp-grid-cell":
            out.append(data)
    return out


def _cell_columns(r: Mapping[str, Any]) -> dict[str, Any]:
    c = r["cell"]
    ov = c["overrides"]
    return {"key": r["key"], "scenario": c["scenario"], "method": c["method"], "seed": c["seed"],
            "density_vph": ov.get("density_vph", ""), "num_avs": ov.get("num_avs", ""),
            "style_mix": ov.get("style_mix", ""), "overrides": json.dumps(ov, sort_keys=True),
            "steps": c["steps"], "eval_seed": c["eval_seed"], "eval_episodes": c["eval_episodes"]}


def write_tables(store: Path) -> tuple[Path, Path]:
    """Rebuild ``cells.csv`` and ``episodes.csv`` from the finished cells (atomically)."""
    results = load_results(store)
    cells_rows, episode_rows = [], []
    for r in results:
        base = _cell_columns(r)
        v = r["versions"]
        cells_rows.append({**base, **{k: r["metrics"][k] for k in r["metrics"]},
                           "agent_steps": r["train"].get("agent_steps", 0),
                           "flattened": r["train"].get("flattened", ""), "train_wall_s": round(r["train_wall_s"], 1),
                           "uamp": v.get("uamp"), "sumo": v.get("eclipse-sumo"), "torch": v.get("torch"),
                           "git": v.get("git")})
        for ep in r["episodes"]:
            episode_rows.append({**base, **ep})
    store = Path(store)
    return _write_csv(store / "cells.csv", cells_rows), _write_csv(store / "episodes.csv", episode_rows)


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]

    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=columns)
            w.writeheader()
            w.writerows(rows)
    return write_atomic(path, write)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))
