"""Grids of cells: scenario x method x training seed, resumable.

A :class:`Cell` is one training run (skipped for rule-based methods) followed by
a deterministic evaluation of its final policy on held-out traffic: the same
``eval_episodes`` episodes of traffic seed :data:`GRID_EVAL_SEED` for every
method and seed of a scenario, so that methods are compared on identical
traffic. A cell is identified by the hash of everything that determines its
result (:meth:`Cell.key`); studies that share a cell (the 3-lane UAMP run of
the main table is also the medium-density one of the density study) run it
once. The studies, and the cells they make, are in :mod:`uamp.experiments.studies`.

The results store (``--store``, default ``results/``)::

    cells/<key>/run/          the training run (config.json, metrics.jsonl, tb/, checkpoints/)
    cells/<key>/result.json   written last, atomically: the cell is done
    cells/<key>/result.json.unreadable   one that did not read, set aside when the cell ran again
    cells.csv                 one row per finished cell: hash, settings, config, versions, metrics
    episodes.csv              one row per evaluated episode of every finished cell

A finished cell (its ``result.json`` reads as a result: :func:`read_result`) is
skipped, a stopped training run resumes from its last checkpoint, so ``uamp grid
run`` after a kill carries on where it stopped. A ``result.json`` that does not
read (truncated, empty, garbled, another cell's, a directory) means the cell is
not done: it is set aside as ``result.json.unreadable`` and the cell runs again
(its training resumes from the run's checkpoint, so only the evaluation is
repeated). The CSV tables are rebuilt from the readable ``result.json`` files
after every cell (:func:`write_tables`; ``uamp grid tables`` rewrites them, nothing
run), their ``settings`` column made from the data the key hashes (:func:`result_settings`);
the report reads only the results, through :func:`load_results`.

Backends: ``local`` runs the cells one after another in this process, each with
its own pool of rollout workers, or ``cells_at_once`` of them at a time, each in
a process of its own; ``ray`` runs the same :func:`run_cell` as Ray
tasks (:mod:`uamp.experiments.ray_backend`; Ray is an optional extra).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import json
import multiprocessing as mp
import os
import queue
import shutil
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping

import psutil

from uamp import metrics
from uamp.algos.checkpoint import LearnedPolicy
from uamp.algos.counterfactual import LANE_CHANGE_MODEL, transition_kwargs
from uamp.algos.ppo import PPOConfig
from uamp.algos.registry import RULE_BASED_METHODS, make_policy
from uamp.algos.variants import VARIANTS
from uamp.algos.ucvl import training_gap_summary
from uamp.atomic import write_atomic, write_json
from uamp.config import ConfigError, EnvConfig, from_dict, to_dict
from uamp.experiments.evaluate import run_episodes, summarize_behaviour
from uamp.experiments.ray_backend import check_reachable, require_ray, run_cells_on_ray
from uamp.experiments.settings import BackendSettings  # noqa: F401  (re-exported: where a grid's cells run)
from uamp.experiments.returns import RETURNS, cell_returns, episode_returns, has_returns, returns_record
from uamp.experiments.convergence import curve_values
from uamp.experiments.convergence import flattened as curve_flat
from uamp.experiments.convergence import flattening_means as curve_means
from uamp.experiments.train import TrainConfig, Trainer, read_metrics
from uamp.experiments.workers import (BOOTSTRAP_EXIT, MAIN_GUARD_HINT, MainNotGuarded, die_with_parent,
                                      refuse_while_bootstrapping, start_ignoring_sigint)
from uamp.provenance import versions

GRID_EVAL_SEED = 2**31 + 2_000_000
"""traffic seed of every cell's held-out evaluation (training seeds are below 2**31)"""
RESULT_VERSION = 1
EVAL_EPISODES = 20
"""held-out episodes of a cell's final evaluation, unless its profile says otherwise"""

METRICS = ("V_avg", "T_travel", "J_acc", "R_success")
EPISODE_COLUMNS = ("V_avg", "T_travel", "J_acc", "R_success", "av_trips", "collisions", "teleports", "timeouts",
                   "not_departed")


@dataclass(frozen=True)
class Cell:
    """One scenario x method x training seed: its training run and its evaluation.

    A rule-based method has one cell per scenario: its ``train`` holds only the
    method and the scenario (nothing of it is trained)."""

    train: TrainConfig
    """the training run: method, scenario and overrides, seed, budget, PPO settings"""
    eval_episodes: int = EVAL_EPISODES
    """held-out episodes of the final evaluation"""
    eval_seed: int = GRID_EVAL_SEED
    """traffic seed of the final evaluation (the same for every cell of a scenario)"""

    @classmethod
    def of(cls, scenario: str, method: str, seed: int, overrides: Mapping[str, Any] | None = None, *,
           steps: int = TrainConfig.total_steps, episodes_per_iteration: int = TrainConfig.episodes_per_iteration,
           eval_episodes: int = EVAL_EPISODES, eval_seed: int = GRID_EVAL_SEED, ppo: Mapping[str, Any] | None = None,
           curve: tuple[int, int] = (TrainConfig.eval_every, TrainConfig.eval_episodes),
           until_flat: bool = False) -> "Cell":
        """A cell from a study's terms: PPO settings as overrides of :class:`PPOConfig`'s defaults;
        ``curve`` = (every, episodes) of the held-out checks during training; ``until_flat``: train
        until the curve has flattened, ``steps`` being the cap."""
        train = TrainConfig(method=method, scenario=scenario, overrides=dict(overrides or {}), seed=seed,
                            total_steps=steps, episodes_per_iteration=episodes_per_iteration,
                            eval_every=curve[0], eval_episodes=curve[1], until_flat=until_flat,
                            ppo=from_dict(PPOConfig, dict(ppo or {}), prefix="ppo."))
        return cls(train, eval_episodes=eval_episodes, eval_seed=eval_seed)

    # what a study, the report and the tables read of a cell
    @property
    def scenario(self) -> str:
        return self.train.scenario

    @property
    def method(self) -> str:
        return self.train.method

    @property
    def seed(self) -> int:
        return self.train.seed

    @property
    def overrides(self) -> dict[str, Any]:
        return self.train.overrides

    @property
    def steps(self) -> int:
        return self.train.total_steps

    @property
    def episodes_per_iteration(self) -> int:
        return self.train.episodes_per_iteration

    @property
    def ppo(self) -> dict[str, Any]:
        """The PPO settings that differ from PPOConfig's defaults."""
        default = to_dict(PPOConfig())
        return {k: v for k, v in to_dict(self.train.ppo).items() if v != default[k]}

    @property
    def learned(self) -> bool:
        return self.method not in RULE_BASED_METHODS

    def env_config(self) -> EnvConfig:
        return self.train.env_config()

    def record(self) -> dict[str, Any]:
        """The cell as ``result.json`` and the tables describe it (store format 1): scenario, method,
        seed, overrides, steps, episodes_per_iteration, eval_episodes, eval_seed and the PPO
        settings that differ from the defaults; a rule-based cell has no training (zeros)."""
        d = {"scenario": self.scenario, "method": self.method, "seed": self.seed, "overrides": dict(self.overrides),
             "steps": self.steps, "episodes_per_iteration": self.episodes_per_iteration,
             "eval_episodes": self.eval_episodes, "eval_seed": self.eval_seed, "ppo": self.ppo}
        if not self.learned:  # a rule-based cell has no training: its key must not depend on it
            d.update(seed=0, steps=0, episodes_per_iteration=0, ppo={})
        return d

    def key_data(self) -> dict[str, Any]:
        """What the key hashes, as JSON values: the resolved env config (so that an override
        equal to the preset's value names the same cell), the method, seeds, budgets and the
        whole resolved PPOConfig. New or changed PPO defaults therefore re-key every learned
        cell they apply to (it runs again rather than pass off a result of other settings); the
        code version is not part of it, but every result records it, and a counterfactual
        target's model of lane changes that take time is (``LANE_CHANGE_MODEL``).

        The layout is that of store format 1, so stores written before cells wrapped a
        TrainConfig keep their keys; training settings that format did not vary enter it
        only when they differ from the values it used (:data:`FORMAT1_TRAINING`,
        :data:`FORMAT1_PPO`), and so do PPO settings added later with the value that gives the
        behaviour from before them (:data:`LATER_PPO`)."""
        d = self.record()
        d.pop("scenario")
        env = self.env_config()
        d["overrides"] = _without_format1_values(to_dict(env), FORMAT1_ENV)
        if self.learned:
            ppo = to_dict(self.train.ppo)
            counterfactual = VARIANTS[self.method].target.counterfactual
            for name, value in FORMAT1_PPO.items():
                if not counterfactual or ppo[name] == value:
                    del ppo[name]
            for name, value in LATER_PPO.items():
                if ppo[name] == value:
                    del ppo[name]
            d["ppo"] = ppo
            if counterfactual and transition_kwargs(env)["lane_change_speed_mps"] is not None:
                d["counterfactual.lane_change_model"] = LANE_CHANGE_MODEL  # f's code, which the settings miss
            d.update({f"train.{k}": getattr(self.train, k) for k, v in FORMAT1_TRAINING.items()
                      if getattr(self.train, k) != v})
        return json.loads(json.dumps(d, sort_keys=True, default=str))

    def key(self) -> str:
        """The cell's name in a store: the hash of :meth:`key_data` (:func:`key_digest`)."""
        return key_digest(self.key_data())

    def baseline(self) -> "Cell":
        """The cell of the same scenario, method, seed, budget and held-out evaluation (the tables'
        columns) with every other setting at its default: what :meth:`settings` are told from."""
        return Cell.of(self.scenario, self.method, self.seed, steps=self.steps, eval_episodes=self.eval_episodes,
                       eval_seed=self.eval_seed)

    def settings(self) -> dict[str, Any]:
        """The settings of the key that differ from the :meth:`baseline`'s, by dotted name
        (:func:`settings_against`): empty for a cell that runs the defaults."""
        return settings_against(self.key_data(), self.baseline().key_data())

    def label(self) -> str:
        """``scenario[condition]/method[ppo settings]/s<seed>``: the condition's overrides, and the PPO
        settings that differ from the defaults (but for store format 1's own, which every cell of
        the free-flow studies sets), so that a study's variant of a method is told from the method."""
        extra = ",".join(f"{k}={v}" for k, v in sorted(self.overrides.items()) if k in CONDITION_KEYS)
        ppo = ",".join(f"{k}={v}" for k, v in sorted(self.ppo.items()) if k not in FORMAT1_PPO or FORMAT1_PPO[k] != v)
        return (f"{self.scenario}{'[' + extra + ']' if extra else ''}/{self.method}{'[' + ppo + ']' if ppo else ''}"
                f"/s{self.seed}")


FORMAT1_ENV: dict[str, Any] = {"neighbor_order": "nearest", "reward.efficiency_exponent": 1.0,
                               "scenario.hdv_speed_factor": 1.0, "scenario.hdv_speed_dev": 0.1,
                               "scenario.lane_change_duration_s": 0.0, "lateral_obs": False,
                               "role_gap_features": False}
"""env settings added after store format 1, by dotted path, with the value that gives format 1's
behaviour: a cell whose setting has that value keeps its format-1 key (its result is the same)"""
FORMAT1_PPO: dict[str, Any] = {"ucvl_support": "samples", "ucvl_horizon_s": None, "ucvl_crashes": False}
"""PPO settings added after store format 1, with the value that gives its behaviour. They shape only
the UCVL target, so they are never part of the key of a method without one (its result is the same)"""
LATER_PPO: dict[str, Any] = {"obs_norm": False}
"""PPO settings added after store format 1 that shape every learned method, with the value that gives
the behaviour from before they existed (their default): a cell with that value keeps its key, one
with another value is another cell"""
FORMAT1_TRAINING: dict[str, Any] = {"eval_every": 10, "eval_episodes": 4, "predictor": None, "until_flat": False}
"""training settings every cell of store format 1 ran with; a cell that changes one is another cell"""
RUN_ONLY = ("workers", "hang_timeout_s")
"""training settings that do not change a cell's result (the grid sets them when it runs)"""
IN_RECORD = ("method", "scenario", "overrides", "seed", "total_steps", "episodes_per_iteration", "ppo")
"""training settings the cell record (and so the key) holds under format 1's names"""


def _check_key_coverage() -> None:
    """Every TrainConfig field is in the key one way or another, or changes no result: a new
    field in none of these would let two different cells share a key."""
    covered = set(IN_RECORD) | set(FORMAT1_TRAINING) | set(RUN_ONLY)
    missing = [f.name for f in dataclasses.fields(TrainConfig) if f.name not in covered]
    if missing:
        raise AssertionError(f"TrainConfig fields {missing} are not part of a grid cell's key: add them to "
                             "IN_RECORD, FORMAT1_TRAINING or RUN_ONLY in uamp/experiments/grid.py")


_check_key_coverage()


def _without_format1_values(settings: dict[str, Any], format1: Mapping[str, Any]) -> dict[str, Any]:
    """``settings`` (a nested dict) without the paths of ``format1`` whose value is format 1's."""
    out = json.loads(json.dumps(settings, default=str))
    for path, value in format1.items():
        *parents, leaf = path.split(".")
        node = out
        for name in parents:
            node = node.get(name, {})
        if leaf in node and node[leaf] == json.loads(json.dumps(value, default=str)):
            del node[leaf]
    return out
"""training settings that do not change a cell's result (the grid sets them when it runs)"""


def key_digest(data: Mapping[str, Any]) -> str:
    """A cell's key from its key data (:meth:`Cell.key_data`): the first 16 hex digits of the
    SHA-256 of its JSON text, names sorted."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


KEY_COLUMNS = ("method", "seed", "steps", "eval_episodes", "eval_seed")
"""the parts of a cell's key data the tables show as columns of their own (the scenario's name is
one too), so not in its settings"""
SETTING_NAMES = {"overrides": "env", "episodes_per_iteration": "train.episodes_per_iteration"}
"""the dotted name of a part of the key data in the settings, where it is not the part's own name
(``ppo``, ``train.eval_every``, ``counterfactual.lane_change_model``)"""
KEY_IMPLIED: dict[str, Any] = json.loads(json.dumps({
    **{f"env.{path}": v for path, v in FORMAT1_ENV.items()},
    **{f"ppo.{name}": v for name, v in {**FORMAT1_PPO, **LATER_PPO}.items()},
    **{f"train.{name}": v for name, v in FORMAT1_TRAINING.items()}}))
"""the settings the key data leaves out when they have the value that keeps a key of before them,
with that value"""


def key_settings(data: Mapping[str, Any]) -> dict[str, Any]:
    """Every setting a cell's key data holds but the columns, by dotted name (``env.scenario.num_avs``,
    ``ppo.lr``, ``train.eval_every``), those it leaves out at the value that leaves them out
    (:data:`KEY_IMPLIED`)."""
    flat: dict[str, Any] = {}

    def put(name: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                put(f"{name}.{k}", v)
        else:
            flat[name] = value
    for part, value in data.items():
        if part not in KEY_COLUMNS:
            put(SETTING_NAMES.get(part, part), value)
    return {**KEY_IMPLIED, **flat}


def settings_against(data: Mapping[str, Any], baseline: Mapping[str, Any]) -> dict[str, Any]:
    """The settings of key data ``data`` whose value is not that of key data ``baseline``, by
    dotted name, values compared as JSON (so 1 is not True); one only ``baseline`` holds is None."""
    mine, theirs = key_settings(data), key_settings(baseline)

    def text(value: Any) -> str:
        return json.dumps(value, sort_keys=True, default=str)
    return {name: mine.get(name) for name in sorted(mine.keys() | theirs.keys())
            if name not in mine or name not in theirs or text(mine[name]) != text(theirs[name])}


def settings_text(settings: Mapping[str, Any]) -> str:
    """Settings as the tables print them: ``name=value`` sorted by name, joined by ``; `` (a text
    as it is, any other value as JSON: ``ppo.ucvl_target=centred; train.eval_every=20``); empty
    for none."""
    return "; ".join(f"{name}={v if isinstance(v, str) else json.dumps(v, default=str)}"
                     for name, v in sorted(settings.items()))


CONDITION_KEYS = ("density_vph", "num_avs", "style_mix", "role_gap_features")
"""overrides that define a study's conditions (the rest is the profile's road setting); a cell's
label names them"""


# -- one cell -----------------------------------------------------------------------------
def cell_dir(store: Path, cell: Cell) -> Path:
    return Path(store) / "cells" / cell.key()


class UnreadableResult(ValueError):
    """A ``result.json`` that cannot be read as a cell's result: its cell is not done."""


RESULT_FIELDS: dict[str, type | tuple[type, ...]] = {
    "key": str, "cell": dict, "versions": dict, "train": dict, "train_wall_s": (int, float), "metrics": dict,
    "episodes": list}
"""what a result must hold for the tables, the report and the comparisons to read it (the writer,
:func:`run_cell`, also writes ``version``, ``label`` and more)"""
KEY_DATA = "key_data"
"""the part of a result (added after store format 1) that holds its cell's key data (:meth:`Cell.key_data`)"""
RESULT_CELL_FIELDS = ("scenario", "method", "seed", "overrides", "steps", "eval_seed", "eval_episodes")
RESULT_METRICS = (*METRICS, "collisions", "teleports", "timeouts", "av_trips")


def read_result(path: Path) -> dict[str, Any]:
    """A cell's ``result.json``, checked: JSON, a ``uamp-grid-cell`` result of this format version,
    the result of the cell whose folder holds it, with every field the tables and the report read.
    :class:`UnreadableResult` says what is wrong (FileNotFoundError if there is nothing there)."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise
    except IsADirectoryError:
        raise UnreadableResult(f"{path} is a directory") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UnreadableResult(f"{path} cannot be read ({type(exc).__name__}: {exc})") from None
    if not text.strip():
        raise UnreadableResult(f"{path} is empty")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UnreadableResult(f"{path} is not JSON, it is truncated or garbled ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != "uamp-grid-cell":
        what = "an object without the 'uamp-grid-cell' header" if isinstance(data, dict) else \
            f"a JSON {type(data).__name__}"
        raise UnreadableResult(f"{path} is not a cell result ({what})")
    if data.get("version", RESULT_VERSION) != RESULT_VERSION:
        raise UnreadableResult(f"{path} has result format version {data.get('version')!r}, this uamp reads "
                               f"version {RESULT_VERSION}")
    wrong = [k for k, kind in RESULT_FIELDS.items() if not isinstance(data.get(k), kind)]
    wrong += [f"cell.{k}" for k in RESULT_CELL_FIELDS if isinstance(data.get("cell"), dict) and k not in data["cell"]]
    wrong += [f"metrics.{k}" for k in RESULT_METRICS if isinstance(data.get("metrics"), dict)
              and k not in data["metrics"]]
    if isinstance(data.get("episodes"), list) and not all(isinstance(e, dict) for e in data["episodes"]):
        wrong.append("episodes[]")
    if wrong:
        raise UnreadableResult(f"{path} lacks or garbles {', '.join(wrong)}")
    if data["key"] != path.parent.name:
        raise UnreadableResult(f"{path} holds the result of cell {data['key']}, not of the cell of its folder "
                               f"({path.parent.name})")
    return data


def _result_state(store: Path, cell: Cell) -> tuple[bool, str | None]:
    """(the cell is done, why its ``result.json`` does not read or None)."""
    try:
        read_result(cell_dir(store, cell) / "result.json")
    except FileNotFoundError:
        return False, None
    except UnreadableResult as exc:
        return False, str(exc)
    return True, None


def result_problem(store: Path, cell: Cell) -> str | None:
    """Why the cell's ``result.json`` cannot be read (None: it reads, or there is none yet)."""
    return _result_state(store, cell)[1]


def is_done(store: Path, cell: Cell) -> bool:
    """The cell's ``result.json`` reads as its result (:func:`read_result`)."""
    return _result_state(store, cell)[0]


def _set_aside(path: Path) -> Path:
    """Move an unreadable ``result.json`` (file or directory) to ``result.json.unreadable``, replacing
    an older one there, so that the cell's new result can take its place."""
    aside = path.with_name(path.name + ".unreadable")
    if aside.is_dir() and not aside.is_symlink():
        shutil.rmtree(aside)
    else:
        aside.unlink(missing_ok=True)
    os.replace(path, aside)
    return aside


def run_cell(cell_dict: Mapping[str, Any], store: str, workers: int,
             progress: Callable[[dict[str, Any]], None] | None = None,
             on_episode: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Train (or resume) and evaluate one cell; returns its result (also in ``result.json``).
    A plain function of plain arguments, so that the Ray backend runs it unchanged. Holds the
    cell's lock while it runs (:class:`CellBusy` if another live process holds it).
    ``progress(row)`` after each iteration, ``on_episode(agent steps)`` as each training episode
    arrives."""

    cell = from_dict(Cell, cell_dict)
    with cell_lock(Path(store), cell):
        return _run_cell(cell, Path(store), workers, progress, on_episode)


def _run_cell(cell: Cell, store: Path, workers: int, progress: Callable[[dict[str, Any]], None] | None,
              on_episode: Callable[[int], None] | None) -> dict[str, Any]:
    folder = cell_dir(store, cell)
    result_path = folder / "result.json"
    try:
        return read_result(result_path)
    except FileNotFoundError:
        pass
    except UnreadableResult:
        _set_aside(result_path)  # the cell is not done: it runs again (a trained run resumes from its checkpoint)
    folder.mkdir(parents=True, exist_ok=True)
    train: dict[str, Any] = {}
    t0 = time.perf_counter()
    if cell.learned:
        run = folder / "run"
        if (run / "checkpoints" / "latest.pt").is_file():  # stopped while training, or while evaluating
            trainer = Trainer.resume_run(run, workers=workers)
        else:
            trainer = Trainer(dataclasses.replace(cell.train, workers=workers), run)
        if on_episode is not None:
            trainer.on_episode = lambda _pool, episode: on_episode(episode.agent_steps)
        trainer.run(progress=progress)
        env_config = trainer.env_config
        policy = LearnedPolicy(trainer.learner, cell.method, env_config)
        rows = read_metrics(run)
        curve = [{"agent_steps": r["agent_steps"], "eval_success": r["eval/R_success"],
                  "av_trips": r["eval/av_trips"]}  # the trips behind the point (added after format 1)
                 for r in rows if "eval/R_success" in r]
        train = {"agent_steps": trainer.agent_steps, "iterations": trainer.iteration, "curve": curve,
                 "train_curve": [{"agent_steps": r["agent_steps"], "success": r["rollout/success"],
                                  "return_per_av": r["rollout/return_per_av"]} for r in rows],
                 "flattened": flattened(curve),
                 # added after store format 1: the run stopped at its flattening (TrainConfig.until_flat)
                 "stopped_flat": trainer.stopped_flat,
                 # added after store format 1: the wall time of every iteration of the run, over all the
                 # sessions it took (train_wall_s below is this session's only), held-out checks as
                 # iterations_wall_s counts them
                 "wall_s": iterations_wall_s(rows),
                 # added after store format 1: where the robustness gap sits over the last half of
                 # training (uamp.algos.ucvl.training_gap_summary), None without UCVL
                 "ucvl_gaps": training_gap_summary(rows)}
    else:
        env_config = cell.env_config()
        policy = make_policy(cell.method, env_config)
    train_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    episodes = run_episodes(policy, env_config, episodes=cell.eval_episodes, seed=cell.eval_seed)
    pooled = metrics.summarize([t for ep in episodes for t in ep.trips])
    result = {
        "format": "uamp-grid-cell", "version": RESULT_VERSION, "key": cell.key(), "cell": cell.record(),
        # added after store format 1: what the key hashes, from which the tables tell the cell's settings
        KEY_DATA: cell.key_data(),
        "label": cell.label(), "versions": versions(), "train": train, "train_wall_s": train_s,
        "eval_wall_s": time.perf_counter() - t1,
        "metrics": {k: pooled[k] for k in (*METRICS, "collisions", "teleports", "timeouts", "av_trips")},
        "episodes": [{"episode": ep.episode, "eval_seed": ep.seed,
                      **{k: ep.summary.get(k) for k in EPISODE_COLUMNS}} for ep in episodes],
        # added after store format 1, beside its keys (which stay as they were): cause -> collided
        # trips, and decisions, action_histogram, reference_match, degenerate (evaluate.py); the
        # return per AV trip and its terms, pooled and per episode (returns.py)
        "collision_causes": pooled["collision_causes"],
        "behaviour": summarize_behaviour(episodes),
        RETURNS: returns_record(pooled, episodes),
    }
    write_json(result_path, result)
    return result


def iterations_wall_s(rows: Iterable[Mapping[str, Any]]) -> float:
    """Wall time of a run's iterations [s] from its ``metrics.jsonl`` rows (each iteration's agent
    steps over its steps per second: collection, batch and update; a held-out check counts where it
    lengthened the collection it ran beside, the check after the last iteration not at all)."""
    return float(sum(r["rollout/agent_steps"] / r["time/steps_per_s"] for r in rows if r.get("time/steps_per_s")))


def flattened(curve: list[dict[str, Any]]) -> bool | None:
    """Had the held-out success curve flattened (:func:`uamp.experiments.convergence.flattened`)?
    None: too few points to tell."""
    return curve_flat(curve_values(curve))


def flattening_means(curve: list[dict[str, Any]]) -> tuple[float, float] | None:
    """The two means :func:`flattened` compares: of the third of the held-out points before the
    last third, and of the last (None: too few points)."""
    return curve_means(curve_values(curve))


class CellBusy(RuntimeError):
    """Another live process is running this cell."""


@contextlib.contextmanager
def cell_lock(store: Path, cell: Cell) -> Iterator[None]:
    """Hold ``cells/<key>/lock`` (created exclusively, holding our pid) while a cell runs, so
    that two grids sharing a store never run one cell at once. A lock whose process is gone
    (a killed grid) is taken over."""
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
def check_backend(backend: str, address: str | None = None) -> None:
    """Refuse a backend that cannot run here (an unknown name, a cluster address nothing answers
    at, or Ray not installed) before anything runs."""
    if backend not in ("local", "ray"):
        raise ConfigError("backend", backend, "local or ray")
    if backend == "ray":
        if address is not None:
            check_reachable(address)  # a plain socket: says what is wrong with the address, Ray or not
        require_ray()


@dataclass
class GridReport:
    done: list[Cell]
    skipped: list[Cell]
    failed: list[tuple[Cell, str]]
    unreadable: list[tuple[Cell, str]] = dataclasses.field(default_factory=list)
    """cells whose ``result.json`` did not read, with why: they were not done, so they ran again"""
    busy: list[tuple[Cell, str]] = dataclasses.field(default_factory=list)
    """cells another live grid on the store was running (:class:`CellBusy`): left to it, not failed"""


def run_grid(cells: Iterable[Cell], store: Path, *, workers: int = BackendSettings.workers,
             cells_at_once: int = BackendSettings.cells_at_once,
             backend: str = BackendSettings.backend, address: str | None = None, on_cell: Callable[[Cell, str], None] | None = None,
             on_start: Callable[[Cell], None] | None = None,
             on_iteration: Callable[[Cell, dict[str, Any]], None] | None = None,
             on_episode: Callable[[Cell, int], None] | None = None, seed_major: bool = True,
             known: Mapping[str, Cell] | None = None) -> GridReport:
    """Run every cell not yet done, seed-major (else in the order given); ``on_cell(cell, status)`` after each ('done', 'skipped',
    'failed: ...'); locally also ``on_start(cell)``, ``on_iteration(cell, metrics row)`` and
    ``on_episode(cell, agent steps)`` as each training episode arrives. A cell whose
    ``result.json`` does not read is not done: it runs again, and its status says why
    ('done (run again: ...)'). ``cells_at_once`` > 1 (local only): that many lanes, each a
    process taking the next cell in order (:func:`_run_lanes`); the hooks still run here. The
    tables are rebuilt after every cell, the settings of a result stored before results held their
    key data told from the cell of ``cells`` or ``known`` (cells by key) of its key
    (:func:`write_tables`)."""
    refuse_while_bootstrapping("a grid")
    check_backend(backend, address)
    BackendSettings(workers=workers, cells_at_once=cells_at_once, backend=backend, address=address)
    store = Path(store)
    store.mkdir(parents=True, exist_ok=True)
    unique: dict[str, Cell] = {}
    for c in cells:
        unique.setdefault(c.key(), c)
    by_key = {**(known or {}), **unique}
    todo: list[Cell] = []
    skipped: list[Cell] = []
    unreadable: dict[str, str] = {}  # key -> why its result.json does not read
    for c in unique.values():
        done, problem = _result_state(store, c)
        if problem is not None:
            unreadable[c.key()] = problem
        (skipped if done else todo).append(c)
    # Seed-major: every cell of seed 0 first, then of seed 1, and so on (stable within a seed), so
    # that a grid stopped part-way holds every method at the seeds it reached, ready to be paired.
    if seed_major:
        todo.sort(key=lambda c: c.train.seed)
    for c in skipped:
        if on_cell:
            on_cell(c, "skipped")
    report = GridReport([], skipped, [], [(c, unreadable[c.key()]) for c in todo if c.key() in unreadable])

    def why(c: Cell) -> str:
        return f" (run again: {unreadable[c.key()]})" if c.key() in unreadable else ""

    def ended(c: Cell, outcome: str, message: str) -> None:
        """Record one cell's end (``outcome`` of :data:`OUTCOMES`), rebuild the tables, tell ``on_cell``."""
        if outcome == "busy":  # two grids on one store run two cells at once (docs/design.md, "Compute")
            report.busy.append((c, message))
            status = f"skipped: {message}"
        elif outcome == "failed":  # one failing cell is reported; the others go on
            report.failed.append((c, message))
            status = f"failed: {message}"
        else:
            report.done.append(c)
            status = "done"
        write_tables(store, by_key)
        if on_cell:
            on_cell(c, status + why(c))
    if backend == "local" and cells_at_once > 1 and len(todo) > 1:
        _run_lanes(todo, store, workers, cells_at_once, ended, on_start=on_start, on_iteration=on_iteration,
                   on_episode=on_episode)
    elif backend == "local":
        for c in todo:
            if on_start:
                on_start(c)
            ended(c, *_try_cell(to_dict(c), str(store), workers,
                                progress=(lambda row, c=c: on_iteration(c, row)) if on_iteration else None,
                                on_episode=(lambda n, c=c: on_episode(c, n)) if on_episode else None))
    elif backend == "ray":
        def finished(c: Cell, error: BaseException | None) -> None:
            if error is None:
                ended(c, "done", "")
            elif isinstance(error, CellBusy):  # another grid on the store runs it, as with local lanes
                ended(c, "busy", str(error))
            else:
                text = str(error)
                ended(c, "failed", f"{type(error).__name__}: {text.splitlines()[0] if text else ''}")

        run_cells_on_ray(todo, store, run_cell, cell_dir, workers=workers, address=address, on_cell=finished)
    write_tables(store, by_key)
    return report


def copy_done_cells(cells: Iterable[Cell], store: Path, sources: Iterable[Path]) -> list[tuple[Cell, Path]]:
    """Copy into ``store`` every one of ``cells`` it has not done that one of ``sources`` has (the same
    key is the same result: :meth:`Cell.key`), the first source holding it winning; the cells copied,
    each with its source. The run folder comes too, when ``store`` has none for the cell (its
    checkpoints, for ``uamp render``); ``result.json`` is written last, so a copy cut short leaves the
    cell not done. The copy keeps the result's own record of the code that made it."""
    store = Path(store)
    copied: list[tuple[Cell, Path]] = []
    unique = {c.key(): c for c in cells}
    for c in unique.values():
        if is_done(store, c):
            continue
        for source in sources:
            if Path(source).resolve() == store.resolve() or not is_done(source, c):
                continue
            src, dst = cell_dir(source, c), cell_dir(store, c)
            dst.mkdir(parents=True, exist_ok=True)
            if (src / "run").is_dir() and not (dst / "run").exists():
                shutil.copytree(src / "run", dst / "run", ignore=shutil.ignore_patterns("lock", "*.tmp"))
            text = (src / "result.json").read_text()
            write_atomic(dst / "result.json", lambda tmp, text=text: tmp.write_text(text))
            copied.append((c, Path(source)))
            break
    if copied:
        write_tables(store, unique)
    return copied


OUTCOMES = ("done", "busy", "failed")
"""how a cell's run in a grid ends: done, left to another grid running it, or failed"""


def _try_cell(cell_dict: Mapping[str, Any], store: str, workers: int, **hooks: Any) -> tuple[str, str]:
    """:func:`run_cell`, its end as (outcome, message): a failing cell is reported, not raised."""
    try:
        run_cell(cell_dict, store, workers, **hooks)
    except CellBusy as exc:
        return "busy", str(exc)
    except MainNotGuarded:
        raise  # every cell would end so: the grid stops
    except Exception as exc:  # noqa: BLE001 - one failing cell is reported; the others go on
        return "failed", f"{type(exc).__name__}: {exc}"
    return "done", ""


LANE_POLL_S = 0.5
"""how often a grid running cells in lanes looks for a lane that died [s]"""


def _lane(lane: int, cells: list[dict[str, Any]], store: str, workers: int, next_cell: Any, events: Any,
          grid_pid: int | None) -> None:
    """One lane of :func:`_run_lanes`, in its own process: takes the next cell not taken yet, runs
    it, and sends ("start" | "iteration" | "episode" | an outcome, lane, cell index, payload) to the
    grid, until no cell is left. It ends with the grid's process, however that ends; Ctrl-C is the
    grid's to handle (it stops the lanes), so a lane prints no traceback of its own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(grid_pid)
    while True:
        with next_cell.get_lock():
            i = next_cell.value
            next_cell.value += 1
        if i >= len(cells):
            return
        events.put(("start", lane, i, None))
        outcome, message = _try_cell(cells[i], store, workers,
                                     progress=lambda row, i=i: events.put(("iteration", lane, i, row)),
                                     on_episode=lambda n, i=i: events.put(("episode", lane, i, n)))
        events.put((outcome, lane, i, message))


def _run_lanes(todo: list[Cell], store: Path, workers: int, lanes: int, ended: Callable[[Cell, str, str], None], *,
               on_start: Callable[[Cell], None] | None, on_iteration: Callable[[Cell, dict[str, Any]], None] | None,
               on_episode: Callable[[Cell, int], None] | None) -> None:
    """Run ``todo`` in ``lanes`` processes at once, each taking the next cell in order (so the
    order stays seed-major), every hook and table write here. A lane that dies (killed, out of
    memory) fails the cell it was running; the other lanes take the rest. Stopped (Ctrl-C), the
    lanes are stopped with it and every cell resumes from its checkpoint on the next run."""
    ctx = mp.get_context("spawn")  # fork would copy this process's threads and any libsumo state
    events: Any = ctx.Queue()
    next_cell: Any = ctx.Value("i", 0)
    dicts = [to_dict(c) for c in todo]
    grid_pid = os.getpid() if threading.current_thread() is threading.main_thread() else None
    procs = [ctx.Process(target=_lane, args=(k, dicts, str(store), workers, next_cell, events, grid_pid),
                         name=f"uamp-grid-lane-{k}") for k in range(min(lanes, len(todo)))]
    running: dict[int, int] = {}  # lane -> index of the cell it runs

    def handle(kind: str, lane: int, i: int, payload: Any) -> None:
        c = todo[i]
        if kind == "start":
            running[lane] = i
            if on_start:
                on_start(c)
        elif kind == "iteration":
            if on_iteration:
                on_iteration(c, payload)
        elif kind == "episode":
            if on_episode:
                on_episode(c, payload)
        else:
            running.pop(lane, None)
            ended(c, kind, payload)
    try:
        for p in procs:
            start_ignoring_sigint(p)
        while True:
            try:
                handle(*events.get(timeout=LANE_POLL_S))
                continue
            except queue.Empty:
                pass
            gone = [lane for lane, p in enumerate(procs) if p.exitcode is not None]
            if any(procs[lane].exitcode == BOOTSTRAP_EXIT for lane in gone):
                raise MainNotGuarded(f"a grid lane ended while it imported the main script: {MAIN_GUARD_HINT}")
            if len(gone) == len(procs) or any(lane in running for lane in gone):
                with contextlib.suppress(queue.Empty):
                    while True:  # what a lane sent just before it ended
                        handle(*events.get(timeout=0.1))
                for lane in gone:
                    if lane in running:  # it ended without telling how its cell ended
                        ended(todo[running.pop(lane)], "failed",
                              f"LaneDied: the process running it ended with exit code {procs[lane].exitcode}")
            if len(gone) == len(procs):
                return
    finally:  # only stopped (Ctrl-C, a failing hook) with lanes still alive: each cell resumes next time
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join()


# -- the tidy tables ------------------------------------------------------------------------
def load_results(store: Path) -> list[dict[str, Any]]:
    """Every finished cell's result, in key order: the one loader of the store (tables, report,
    comparisons). A ``result.json`` that does not read (:func:`read_result`) is left out: its cell
    is not done (:func:`result_problem` says why; ``uamp grid run`` runs it again)."""
    out = []
    for path in sorted((Path(store) / "cells").glob("*/result.json")):
        try:
            out.append(read_result(path))
        except (FileNotFoundError, UnreadableResult):
            continue
    return out


@dataclass(frozen=True)
class StoreComparison:
    """Two stores' results, cell by cell: which cells both hold and whether their numbers agree."""

    same: list[str]
    """labels of the cells whose metrics and every evaluated episode are identical"""
    different: list[tuple[str, list[str]]]
    """(label, what differs) of the cells both stores hold with other numbers"""
    only_a: list[str]
    only_b: list[str]

    @property
    def identical(self) -> bool:
        return not self.different and not self.only_a and not self.only_b


def compare_stores(a: Path, b: Path) -> StoreComparison:
    """Compare every finished cell of store ``a`` with the cell of the same key in ``b``: its
    settings, metrics, episode rows, training budget and learning curve, exactly. Timings,
    versions and the preset's name are not compared (the first two are the machine's, and the
    key already holds the settings the name stands for)."""
    results_a = {r["key"]: r for r in load_results(a)}
    results_b = {r["key"]: r for r in load_results(b)}
    same: list[str] = []
    different: list[tuple[str, list[str]]] = []
    for key in sorted(results_a.keys() & results_b.keys()):
        ra, rb = results_a[key], results_b[key]
        # The preset's name is not compared: the key already says that the settings are the same
        # (a wave-1 cell of `3lane` is the cell of `3lane-freeflow`).
        diffs = ["cell"] if _settings(ra["cell"]) != _settings(rb["cell"]) else []
        diffs += [part for part in ("metrics", "episodes") if ra[part] != rb[part]]
        # what later stores also record (a store of format 1 has none of it): compared where both have it
        diffs += [part for part in ("collision_causes", "behaviour", RETURNS) if part in ra and part in rb
                  and json.dumps(ra[part], sort_keys=True) != json.dumps(rb[part], sort_keys=True)]  # NaN == NaN here
        for part in ("agent_steps", "iterations", "curve", "train_curve"):
            if ra["train"].get(part) != rb["train"].get(part):
                diffs.append(f"train.{part}")
        (different.append((_label(ra), diffs)) if diffs else same.append(_label(ra)))
    return StoreComparison(same, different, sorted(_label(results_a[k]) for k in results_a.keys() - results_b.keys()),
                           sorted(_label(results_b[k]) for k in results_b.keys() - results_a.keys()))


def _label(result: Mapping[str, Any]) -> str:
    return result.get("label") or result["key"]


def _settings(record: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in record.items() if k != "scenario"}


UNVERIFIED = "unverified"
"""the first entry of a result's settings when no cell's key data gives its key (a result stored
before results held their key data, of a cell the tables were not given): the rest is told from
the cell its record describes, which may lack settings the key holds"""


def _record_cell(record: Mapping[str, Any], *, settings: bool = True) -> Cell | None:
    """The cell a result's record describes (None: one this code cannot make); ``settings=False``:
    its :meth:`Cell.baseline`, from the record's columns alone. A record of before results held
    their key data lacks the held-out checks during training, the predictor and until_flat, and
    its PPO settings are those that differed from the defaults of its time."""
    learned = record["method"] not in RULE_BASED_METHODS  # a rule-based record has no training (zeros)
    extra = {"overrides": record["overrides"], "ppo": record.get("ppo") or {},
             "episodes_per_iteration": record.get("episodes_per_iteration") or TrainConfig.episodes_per_iteration}
    try:
        cell = Cell.of(record["scenario"], record["method"], record["seed"], **(extra if settings else {}),
                       steps=record["steps"] if learned else TrainConfig.total_steps,
                       eval_episodes=record["eval_episodes"], eval_seed=record["eval_seed"])
        cell.env_config()
    except ValueError:  # a method, preset or setting this code no longer has (ConfigError, MethodError)
        return None
    return cell


def result_settings(result: Mapping[str, Any], known: Mapping[str, Cell]) -> str:
    """A result's ``settings`` column (:func:`settings_text`): the settings of its key data that
    differ from its cell's :meth:`Cell.baseline`. The key data is the result's own when it gives
    its key, else that of the cell of ``known`` with its key, else that of the cell its record
    describes if that gives its key; otherwise the text starts with :data:`UNVERIFIED`."""
    key, stored = result["key"], result.get(KEY_DATA)
    if isinstance(stored, dict) and key_digest(stored) == key:
        baseline = _record_cell(result["cell"], settings=False)
        return UNVERIFIED if baseline is None else settings_text(settings_against(stored, baseline.key_data()))
    cell = known.get(key) or _record_cell(result["cell"])
    if cell is None:
        return UNVERIFIED
    text = settings_text(cell.settings())
    return text if cell.key() == key else "; ".join(t for t in (UNVERIFIED, text) if t)


def _cell_columns(r: Mapping[str, Any], settings: str) -> dict[str, Any]:
    c = r["cell"]
    ov = c["overrides"]
    return {"key": r["key"], "settings": settings, "scenario": c["scenario"], "method": c["method"], "seed": c["seed"],
            "density_vph": ov.get("density_vph", ""), "num_avs": ov.get("num_avs", ""),
            "style_mix": ov.get("style_mix", ""), "overrides": json.dumps(ov, sort_keys=True),
            "steps": c["steps"], "eval_seed": c["eval_seed"], "eval_episodes": c["eval_episodes"]}


def write_tables(store: Path, known: Mapping[str, Cell] | None = None) -> tuple[Path, Path]:
    """Rebuild ``cells.csv`` and ``episodes.csv`` from the finished cells (atomically). Beside the
    key, ``settings`` names every setting of the key that differs from the defaults
    (:func:`result_settings`; ``known``: cells by key, for results stored before results held
    their key data). The return's columns come after the metrics once a cell records it, empty
    for the cells stored before; a store of those only keeps the tables it had."""
    results = load_results(store)
    returns = any(has_returns(r) for r in results)
    cells_rows, episode_rows = [], []
    for r in results:
        base = _cell_columns(r, result_settings(r, known or {}))
        v = r["versions"]
        cells_rows.append({**base, **{k: r["metrics"][k] for k in r["metrics"]},
                           **(cell_returns(r) if returns else {}),
                           "agent_steps": r["train"].get("agent_steps", 0),
                           "flattened": r["train"].get("flattened", ""), "train_wall_s": round(r["train_wall_s"], 1),
                           "degenerate": (r.get("behaviour") or {}).get("degenerate") or "",
                           **{f"collisions_{cause.replace('-', '_')}": n
                              for cause, n in (r.get("collision_causes") or {}).items()},
                           "uamp": v.get("uamp"), "sumo": v.get("eclipse-sumo"), "torch": v.get("torch"),
                           "git": v.get("git")})
        for ep, ep_returns in zip(r["episodes"], episode_returns(r)):
            episode_rows.append({**base, **ep, **(ep_returns if returns else {})})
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
