"""``uamp tune``: a hyper-parameter search of the shared PPO recipe with Optuna (docs/design.md, "Tuning").

One search tunes one learning method on one scenario preset, at one budget per trial:

* **The space** is :data:`SEARCH_SPACE`, one table of setting -> distribution. A setting is named
  as it is configured: ``ppo.<field>`` a :class:`~uamp.algos.ppo.PPOConfig` field, a bare
  :class:`~uamp.experiments.train.TrainConfig` field (``episodes_per_iteration``), anything else
  an env override (``reward.collision``, or an env field such as ``role_gap_features``), so a
  dimension is added in one line.
* **The objective** is the held-out mean return per AV trip under the scenario's *standard*
  reward, whatever reward weights the trial trained with: the trainer plays its held-out checks
  under the preset's weights (:func:`uamp.experiments.train.standard_reward`), so ``eval/Return``
  of every trial is on one scale. A trial's value is the mean of ``eval/Return`` over the last
  :attr:`TuneConfig.last_checks` checks of each training seed (the final one included), averaged
  over its seeds (:func:`seed_score`).
* **Pruning**: the score as it stands (the mean of the last checks so far) is reported on a
  common grid of agent steps (:func:`report_steps`), so that trials whose checks fall at other
  agent steps (episodes vary in length, and ``episodes_per_iteration`` is searched) compare at
  the same steps; Optuna's median pruner then stops a trial below the median of the finished
  ones, once ``startup_trials`` trials have completed and a seed is past ``warmup_share`` of
  its budget. The training stops cleanly: its checkpoint stays, its lock goes.
* **Resuming**: the study lives in ``OUT/tune.db`` (SQLite, transactional: a kill at any moment
  leaves it whole). A search run again with the same settings carries on: finished trials are
  kept and never repeated, a trial that was killed or interrupted runs again with the same
  settings, and its trainings resume from their checkpoints (a run folder is named by the hash
  of its settings). A search whose settings (method, scenario, budget, trials, seeds, checks,
  space, ...) differ from the stored ones is refused, naming what differs: every method gets
  the same search.

Output (:func:`write_outputs`, atomically, after every trial): ``tune.md`` (the trials as a
Markdown table with settings and figures, the trial count and wall time, the best settings),
``trials.csv``, ``tune.json`` and ``best.yaml`` (the best trial's settings, for ``uamp.train``
or a study's ``ppo:``).
"""

from __future__ import annotations

import csv
import dataclasses
import fcntl
import hashlib
import io
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import optuna
import yaml
from optuna.trial import FrozenTrial, TrialState

from uamp.algos.ppo import PPOConfig
from uamp.atomic import jsonable, write_atomic, write_json
from uamp.config import ConfigError, from_dict, to_dict
from uamp.experiments.settings import TUNE_SEED_BASE, TuneConfig  # noqa: F401  (re-exported: a search's settings)
from uamp.experiments.train import TrainConfig, Trainer, read_metrics, standard_reward
from uamp.experiments.workers import refuse_while_bootstrapping


# -- the search space -----------------------------------------------------------------------

@dataclass(frozen=True)
class Float:
    """A real setting drawn from [low, high] (on a log scale when ``log``)."""

    low: float
    high: float
    log: bool = False

    def suggest(self, trial: optuna.Trial, name: str) -> float:
        return trial.suggest_float(name, self.low, self.high, log=self.log)

    def values(self) -> tuple[Any, ...]:
        return (self.low, self.high)

    def describe(self) -> dict[str, Any]:
        return {"float": [self.low, self.high], "log": self.log}


@dataclass(frozen=True)
class Int:
    """An integer setting drawn from low..high (on a log scale when ``log``)."""

    low: int
    high: int
    log: bool = False

    def suggest(self, trial: optuna.Trial, name: str) -> int:
        return trial.suggest_int(name, self.low, self.high, log=self.log)

    def values(self) -> tuple[Any, ...]:
        return (self.low, self.high)

    def describe(self) -> dict[str, Any]:
        return {"int": [self.low, self.high], "log": self.log}


@dataclass(frozen=True)
class Choice:
    """A setting drawn from ``options`` (bools, numbers, strings, or tuples such as layer widths,
    which Optuna sees as labels: ``(128, 128)`` is ``"128x128"``)."""

    options: tuple[Any, ...]

    def suggest(self, trial: optuna.Trial, name: str) -> Any:
        labels = {_label(o): o for o in self.options}
        return labels[trial.suggest_categorical(name, list(labels))]

    def values(self) -> tuple[Any, ...]:
        return self.options

    def describe(self) -> dict[str, Any]:
        return {"choice": [_label(o) for o in self.options]}


Dimension = Float | Int | Choice


def _label(option: Any) -> Any:
    """What Optuna stores for an option: the value itself, a tuple as ``"AxB"``."""
    return "x".join(str(v) for v in option) if isinstance(option, tuple) else option


SEARCH_SPACE: dict[str, Dimension] = {
    # the shared PPO recipe (docs/design.md, "The PPO loop": the defaults are inside every range)
    "ppo.lr": Float(1e-4, 2e-3, log=True),
    "ppo.lr_anneal": Choice((True, False)),
    "ppo.entropy_coef": Float(1e-4, 5e-2, log=True),
    "ppo.gamma": Float(0.95, 0.995),
    "ppo.gae_lambda": Float(0.85, 1.0),
    "ppo.clip_eps": Float(0.1, 0.3),
    "ppo.epochs": Int(3, 10),
    "ppo.minibatches": Choice((1, 2, 4, 8)),
    "episodes_per_iteration": Choice((4, 8, 16)),
    "ppo.hidden": Choice(((64, 64), (128, 128), (256, 256))),
    # reward shaping: the collision weight a trial trains with; every trial is scored on the standard reward
    "reward.collision": Float(5.0, 100.0, log=True),
    # the two observation options (docs/design.md, "Input normalisation" and "Observation")
    "ppo.obs_norm": Choice((False, True)),
    "role_gap_features": Choice((False, True)),
}
"""The search space: setting -> distribution. ``ppo.<field>``: a PPOConfig field; a bare name of
:data:`TRAIN_SETTINGS`: a TrainConfig field; any other name: an env override (a scenario or env
field, ``reward.<term>``), as ``uamp.train(overrides=...)`` takes it."""

TRAIN_SETTINGS = ("episodes_per_iteration",)
"""TrainConfig fields a search may set; the others are the search's budget and checks (the same
for every trial, :class:`TuneConfig`) or name the run"""

def describe_space(space: Mapping[str, Dimension]) -> dict[str, Any]:
    """The space as plain data (a study records it, and refuses to resume with another)."""
    return {name: dim.describe() for name, dim in space.items()}


def apply_params(base: TrainConfig, params: Mapping[str, Any]) -> TrainConfig:
    """``base`` with the settings ``params`` names (setting -> value, as :data:`SEARCH_SPACE`
    names them) put where they belong; a bad value raises :class:`ConfigError` naming it."""
    data = to_dict(base)
    ppo, overrides = dict(data["ppo"]), dict(data["overrides"])
    for name, value in params.items():
        if name.startswith("ppo."):
            ppo[name[len("ppo."):]] = value
        elif name in TRAIN_SETTINGS:
            data[name] = value
        else:
            overrides[name] = value
    config = from_dict(TrainConfig, {**data, "ppo": ppo, "overrides": overrides})
    config.env_config()  # an override that is no setting, or a bad value, is refused here
    return config


def check_space(base: TrainConfig, space: Mapping[str, Dimension]) -> None:
    """Every dimension names a setting a trial may take and every bound or option is a valid value
    of it (checked before the search starts, so that no trial fails on its settings)."""
    fixed = {f.name for f in dataclasses.fields(TrainConfig)} - set(TRAIN_SETTINGS)
    ppo_fields = {f"ppo.{f.name}" for f in dataclasses.fields(PPOConfig)}
    for name, dim in space.items():
        if name in fixed or name == "reward" or (name.startswith("ppo.") and name not in ppo_fields):
            raise ConfigError(f"search space {name}", dim.describe(),
                              "a PPO field (ppo.NAME), " + ", ".join(TRAIN_SETTINGS) + " or an env override "
                              "(reward.TERM, a scenario or env field); the budget and checks are the search's own")
        for value in dim.values():
            apply_params(base, {name: value})


# -- settings (TuneConfig: uamp.experiments.settings) ---------------------------------------

def fairness(cfg: TuneConfig, space: Mapping[str, Dimension]) -> dict[str, Any]:
    """What makes two searches the same search: every setting but where it runs (out, workers)
    and for how long this session (timeout). A study records it; resuming with another is refused."""
    data = {k: v for k, v in to_dict(cfg).items() if k not in ("out", "workers", "timeout_s")}
    data["train_seeds"] = cfg.train_seeds_list()
    data["space"] = describe_space(space)
    data["standard_reward"] = to_dict(standard_reward(cfg.base_train()))
    data["sampler"] = "TPESampler"
    data["pruner"] = "MedianPruner"
    return jsonable(data)


class TuneError(RuntimeError):
    """A search that cannot run: its folder is in use, or it holds another search."""


STUDY_NAME = "uamp-tune"
DB_NAME = "tune.db"
LOCK_NAME = "lock"
SETTINGS_ATTR = "settings"
RETRIED_ATTR = "retried"


# -- scoring --------------------------------------------------------------------------------

FIGURES = ("Return", "R_success", "V_avg", "J_acc", "T_travel")
"""a trial's figures (its user attrs): each the mean over its seeds of the mean over the seed's
last checks; ``Return`` is the objective"""


def _mean(values: Iterable[Any]) -> float:
    finite = [float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(finite)) if finite else math.nan


def seed_score(checks: Sequence[Mapping[str, Any]], last: int) -> dict[str, float]:
    """One training seed's figures from its held-out checks so far: each the mean over the last
    ``last`` checks (fewer when there are fewer; T_travel over those with a successful trip)."""
    tail = list(checks)[-last:]
    return {k: _mean(r.get(f"eval/{k}") for r in tail) for k in FIGURES}


def trial_figures(per_seed: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """A trial's figures: the mean of its seeds' (:func:`seed_score`)."""
    return {k: _mean(s[k] for s in per_seed) for k in FIGURES}


def report_steps(seed_index: int, total_steps: int, points: int, before: int, now: int) -> list[int]:
    """The steps of the common grid a check at ``now`` agent steps reports at, the previous one
    having been at ``before``: grid point k of seed i is at step i * total_steps +
    ceil(k * total_steps / points), k = 1..points, and a check reports at every point in
    (before, now], so every trial has a value at every point its checks passed, whatever agent
    steps they fell on."""
    out = []
    for k in range(1, points + 1):
        at = -(-k * total_steps // points)
        if before < at <= now:
            out.append(seed_index * total_steps + at)
    return out


# -- training -------------------------------------------------------------------------------

TrainFn = Callable[[TrainConfig, Path, Callable[[Mapping[str, Any]], None]], list[dict[str, Any]]]
"""how a trial trains one seed: ``train(config, run_dir, on_row)`` calls ``on_row`` with every
metrics row of the run in order and returns them all (:func:`train_or_resume`; tests pass fakes)"""


def run_key(config: TrainConfig) -> str:
    """A training run's folder name: the hash of its settings (workers aside), so that a trial run
    again with the same settings (a killed one) finds and resumes its runs."""
    data = to_dict(config)
    data.pop("workers")
    return hashlib.sha256(json.dumps(jsonable(data), sort_keys=True).encode()).hexdigest()[:16]


def train_or_resume(config: TrainConfig, run_dir: Path, on_row: Callable[[Mapping[str, Any]], None]
                    ) -> list[dict[str, Any]]:
    """Train ``config`` in ``run_dir``: a finished run there is read, a stopped one resumed from
    its checkpoint, else a new one starts. ``on_row`` sees every metrics row of the run, those of
    earlier sessions first; an exception it raises stops the training cleanly (its last
    checkpoint stays) and propagates."""
    ckpt = Path(run_dir) / "checkpoints"
    if (ckpt / "final.pt").is_file():
        rows = read_metrics(run_dir)
        for row in rows:
            on_row(row)
        return rows
    if (ckpt / "latest.pt").is_file():
        trainer = Trainer.resume_run(run_dir, workers=config.workers,
                                     expect={"method": config.method, "seed": config.seed,
                                             "scenario": config.scenario})
    else:
        trainer = Trainer(config, run_dir)
    try:
        for row in read_metrics(run_dir):  # the rows an earlier session left (a resume cut them to its checkpoint)
            on_row(row)
        trainer.run(progress=on_row)
    finally:
        trainer.close()
    return read_metrics(run_dir)


# -- the search -----------------------------------------------------------------------------

@dataclass
class SearchResult:
    """What a session of a search left behind."""

    out: Path
    trials: list[FrozenTrial]
    best: FrozenTrial | None
    ran: int
    """trials this session ran"""
    wall_s: float
    """this session's wall time [s]"""
    settings: dict[str, Any]


def _lock(out: Path) -> IO[str]:
    """An exclusive ``flock`` on ``out/lock`` (the kernel drops it with its process, a kill included)."""
    fh = open(out / LOCK_NAME, "a+")
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        owner = fh.read().strip()
        fh.close()
        raise TuneError(f"search folder {out} is in use by another uamp tune"
                        f"{f' (process {owner})' if owner.isdigit() else ''}: wait for it to end, or pick "
                        f"another --out") from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"{os.getpid()}\n")
    fh.flush()
    return fh


def _differences(stored: Mapping[str, Any], wanted: Mapping[str, Any]) -> list[str]:
    out = []
    for key in sorted(set(stored) | set(wanted)):
        a, b = stored.get(key), wanted.get(key)
        if a != b:
            if key == "space":
                names = sorted(n for n in set(a or {}) | set(b or {}) if (a or {}).get(n) != (b or {}).get(n))
                out.append(f"space ({', '.join(names)})")
            else:
                out.append(f"{key} (stored {json.dumps(a)}, now {json.dumps(b)})")
    return out


def open_study(cfg: TuneConfig, space: Mapping[str, Dimension]) -> tuple[optuna.Study, dict[str, Any]]:
    """The search's study in ``cfg.out/tune.db``, created, or loaded when its settings are
    ``cfg``'s (:class:`TuneError` naming what differs otherwise). Trials killed or interrupted in
    an earlier session are marked failed and queued again with their settings."""
    settings = fairness(cfg, space)
    db = Path(cfg.out) / DB_NAME
    try:
        storage = optuna.storages.RDBStorage(f"sqlite:///{db.resolve()}")
        existing = {s.study_name for s in storage.get_all_studies()}
    except Exception as exc:  # not SQLite, or a database of something else (sqlalchemy's errors)
        first = (str(exc).splitlines() or [""])[0][:200]
        raise TuneError(f"cannot read {db}: it is not a uamp tune study ({type(exc).__name__}: {first}); pick "
                        f"another --out") from None
    if existing - {STUDY_NAME}:
        raise TuneError(f"{db} holds other studies ({', '.join(sorted(existing))}), not a "
                        f"uamp tune search: pick another --out")
    fresh = STUDY_NAME not in existing
    probe = optuna.load_study(study_name=STUDY_NAME, storage=storage) if not fresh else None
    done = len(probe.get_trials(deepcopy=False)) if probe is not None else 0
    # The sampler's seed: the search's, split by how many trials the study holds, so that a search
    # resumed from the same point proposes the same trials (a fresh one: SeedSequence([seed, 0])).
    sampler_seed = int(np.random.SeedSequence([cfg.seed, done]).generate_state(1)[0])
    sampler = optuna.samplers.TPESampler(seed=sampler_seed, n_startup_trials=cfg.startup_trials)
    pruner = optuna.pruners.MedianPruner(n_startup_trials=cfg.startup_trials, n_warmup_steps=0)
    study = optuna.create_study(study_name=STUDY_NAME, storage=storage, sampler=sampler, pruner=pruner,
                                direction="maximize", load_if_exists=True)
    stored = study.user_attrs.get(SETTINGS_ATTR)
    if stored is None:
        if study.get_trials(deepcopy=False):
            raise TuneError(f"the study in {db} records no settings: it was not made by uamp "
                            f"tune; pick another --out")
        study.set_user_attr(SETTINGS_ATTR, settings)
        study.set_user_attr(RETRIED_ATTR, [])
    else:
        diff = _differences(stored, settings)
        if diff:
            raise TuneError(f"the search in {cfg.out} was started with other settings; it differs in "
                            f"{'; '.join(diff)}. Every method gets the same search: run it with the stored "
                            f"settings, or start another search with another --out")
    _requeue_killed(study, storage)
    return study, settings


def _requeue_killed(study: optuna.Study, storage: optuna.storages.BaseStorage) -> None:
    """Trials still 'running' (their process was killed: the folder's lock says no other runs) are
    marked failed; they and the trials interrupted by Ctrl-C are queued again with the same
    settings, once each, so that the search runs the trials it drew and none is lost."""
    study_id = storage.get_study_id_from_name(STUDY_NAME)
    retried = list(study.user_attrs.get(RETRIED_ATTR, []))
    for t in study.get_trials(deepcopy=False):
        if t.state == TrialState.RUNNING:
            trial_id = storage.get_trial_id_from_study_id_trial_number(study_id, t.number)
            storage.set_trial_user_attr(trial_id, "killed", True)
            storage.set_trial_state_values(trial_id, TrialState.FAIL)
        elif not (t.state == TrialState.FAIL and t.user_attrs.get("interrupted")):
            continue
        if t.number not in retried and t.params:
            study.enqueue_trial(dict(t.params), user_attrs={"retry_of": t.number})
            retried.append(t.number)
    study.set_user_attr(RETRIED_ATTR, retried)


def objective_for(cfg: TuneConfig, space: Mapping[str, Dimension], train: TrainFn,
                  on_event: Callable[[str, Mapping[str, Any]], None] | None = None
                  ) -> Callable[[optuna.Trial], float]:
    """The objective of the search: a trial's settings drawn from ``space``, trained on each
    training seed, scored by :func:`seed_score` on the held-out checks (the standard reward's
    return), reported for pruning on the common grid (:func:`report_steps`)."""
    base = cfg.base_train()

    def event(kind: str, **data: Any) -> None:
        if on_event is not None:
            on_event(kind, data)

    def objective(trial: optuna.Trial) -> float:
        params = {name: dim.suggest(trial, name) for name, dim in space.items()}
        configs = [dataclasses.replace(apply_params(base, params), seed=s) for s in cfg.train_seeds_list()]
        run_dirs = [Path(cfg.out) / "runs" / run_key(c) for c in configs]
        trial.set_user_attr("runs", [str(d.relative_to(cfg.out)) for d in run_dirs])
        event("trial", number=trial.number, params=params)
        per_seed: list[dict[str, float]] = []
        t0 = time.monotonic()
        try:
            for i, (config, run_dir) in enumerate(zip(configs, run_dirs)):
                checks: list[Mapping[str, Any]] = []
                state = {"before": 0}

                def on_row(row: Mapping[str, Any], i: int = i, checks: list = checks, state: dict = state) -> None:
                    if "eval/Return" not in row or (checks and row["iteration"] <= checks[-1]["iteration"]):
                        return
                    checks.append(row)
                    score = seed_score(checks, cfg.last_checks)
                    trial.set_user_attr("figures", trial_figures([*per_seed, score]))
                    steps = report_steps(i, cfg.total_steps, cfg.report_points, state["before"], row["agent_steps"])
                    state["before"] = row["agent_steps"]
                    if math.isfinite(score["Return"]):
                        for step in steps:
                            trial.report(score["Return"], step)
                    event("check", number=trial.number, seed=config.seed, agent_steps=row["agent_steps"],
                          total_steps=cfg.total_steps, score=score)
                    if steps and row["agent_steps"] >= cfg.warmup_share * cfg.total_steps and trial.should_prune():
                        trial.set_user_attr("pruned_at", {"seed": config.seed, "agent_steps": row["agent_steps"]})
                        raise optuna.TrialPruned(f"held-out return {score['Return']:.3f} below the median at "
                                                 f"{row['agent_steps']} agent steps of seed {config.seed}")

                train(config, run_dir, on_row)
                if not checks:
                    raise TuneError(f"trial {trial.number}: the training in {run_dir} made no held-out check")
                per_seed.append(seed_score(checks, cfg.last_checks))
                trial.set_user_attr("agent_steps", [*trial.user_attrs.get("agent_steps", []),
                                                    int(checks[-1]["agent_steps"])])
        except KeyboardInterrupt:
            trial.set_user_attr("interrupted", True)  # queued again when the search resumes
            raise
        finally:
            trial.set_user_attr("wall_s", time.monotonic() - t0)
        figures = trial_figures(per_seed)
        trial.set_user_attr("figures", figures)
        trial.set_user_attr("per_seed", per_seed)
        return figures["Return"]

    return objective


def run_search(cfg: TuneConfig, *, space: Mapping[str, Dimension] | None = None, train: TrainFn = train_or_resume,
               on_event: Callable[[str, Mapping[str, Any]], None] | None = None) -> SearchResult:
    """Run (or resume) the search ``cfg`` until it holds ``cfg.trials`` finished trials or this
    session's ``cfg.timeout_s`` is spent; the tables are written after every trial. A trial that
    fails stops the search (its error propagates, the tables hold the trials before it)."""
    refuse_while_bootstrapping(f"a search in {cfg.out}")
    space = SEARCH_SPACE if space is None else space
    check_space(cfg.base_train(), space)
    t0 = time.monotonic()
    out = Path(cfg.out)
    out.mkdir(exist_ok=True)
    lock = _lock(out)
    try:
        # The command prints its own lines, and a failed trial's error once (Optuna would log its traceback).
        optuna.logging.set_verbosity(optuna.logging.ERROR)
        study, settings = open_study(cfg, space)
        finished = (TrialState.COMPLETE, TrialState.PRUNED)
        before = {t.number for t in study.get_trials(deepcopy=False) if t.state != TrialState.WAITING}
        left = cfg.trials - len(study.get_trials(deepcopy=False, states=finished))
        objective = objective_for(cfg, space, train, on_event)

        def after_trial(s: optuna.Study, t: FrozenTrial) -> None:
            write_outputs(cfg, s, space, session_s=time.monotonic() - t0)
            if on_event is not None:
                on_event("done", {"trial": t, "finished": len(s.get_trials(deepcopy=False, states=finished)),
                                  "trials": cfg.trials})

        write_outputs(cfg, study, space, session_s=0.0)
        if on_event is not None:
            queued = study.get_trials(deepcopy=False, states=(TrialState.WAITING,))
            rerun = [t.user_attrs["retry_of"] for t in queued if "retry_of" in t.user_attrs]
            on_event("open", {"finished": cfg.trials - left, "trials": cfg.trials, "rerun": rerun})
        if left > 0:
            try:
                study.optimize(objective, n_trials=left, timeout=cfg.timeout_s, callbacks=[after_trial],
                               gc_after_trial=True)
            finally:
                write_outputs(cfg, study, space, session_s=time.monotonic() - t0)
        trials = study.get_trials(deepcopy=False)
        return SearchResult(out, trials, best_trial(trials), len({t.number for t in trials} - before),
                            time.monotonic() - t0, settings)
    finally:
        lock.close()


# -- output ---------------------------------------------------------------------------------

def best_trial(trials: Sequence[FrozenTrial]) -> FrozenTrial | None:
    """The finished (not pruned) trial of the highest value; the first of equals."""
    complete = [t for t in trials if t.state == TrialState.COMPLETE and t.value is not None
                and math.isfinite(t.value)]
    return max(complete, key=lambda t: (t.value, -t.number)) if complete else None


def decoded_params(trial: FrozenTrial, space: Mapping[str, Dimension]) -> dict[str, Any]:
    """A trial's settings as the configs take them (a label such as ``"128x128"`` back to its tuple)."""
    out = {}
    for name, value in trial.params.items():
        dim = space.get(name)
        if isinstance(dim, Choice):
            value = {_label(o): o for o in dim.options}.get(value, value)
        out[name] = value
    return out


def best_settings(cfg: TuneConfig, trial: FrozenTrial, space: Mapping[str, Dimension]) -> dict[str, Any]:
    """The best trial's settings as ``uamp.train`` takes them: ``method``, ``scenario``, ``ppo``
    (the fields searched), the TrainConfig fields searched, ``overrides`` (the search's and the
    searched env ones, such as the collision weight)."""
    params = decoded_params(trial, space)
    out: dict[str, Any] = {"method": cfg.method, "scenario": cfg.scenario, "total_steps": cfg.total_steps}
    out["ppo"] = {k[len("ppo."):]: v for k, v in params.items() if k.startswith("ppo.")}
    out.update({k: v for k, v in params.items() if k in TRAIN_SETTINGS})
    overrides = {**cfg.overrides, **{k: v for k, v in params.items() if not k.startswith("ppo.")
                                     and k not in TRAIN_SETTINGS}}
    if overrides:
        out["overrides"] = overrides
    return out


def _state(t: FrozenTrial) -> str:
    if t.state == TrialState.FAIL:
        return "killed" if t.user_attrs.get("killed") else "interrupted" if t.user_attrs.get("interrupted") \
            else "failed"
    return t.state.name.lower()


def _duration_s(t: FrozenTrial) -> float | None:
    """A trial's wall time [s]; None for a killed one (its end is when the search resumed)."""
    if t.user_attrs.get("killed"):
        return None
    wall = t.user_attrs.get("wall_s")
    if wall is not None:
        return float(wall)
    if t.datetime_start is not None and t.datetime_complete is not None:
        return (t.datetime_complete - t.datetime_start).total_seconds()
    return None


def trial_rows(trials: Sequence[FrozenTrial], space: Mapping[str, Dimension]) -> list[dict[str, Any]]:
    """One row per trial: number, state, value, each setting, the figures, agent steps, wall time."""
    rows = []
    for t in trials:
        figures = t.user_attrs.get("figures", {})
        steps = t.user_attrs.get("agent_steps", [])
        row: dict[str, Any] = {"trial": t.number, "state": _state(t), "value": t.value,
                               **{name: t.params.get(name) for name in space},
                               **{k: figures.get(k) for k in FIGURES if k != "Return"},
                               "agent_steps": sum(steps) if steps else None, "wall_s": _duration_s(t),
                               "retry_of": t.user_attrs.get("retry_of")}
        if t.state == TrialState.PRUNED:
            row["value"] = figures.get("Return")  # its score when it was stopped
            row["agent_steps"] = (t.user_attrs.get("pruned_at") or {}).get("agent_steps", row["agent_steps"])
        rows.append(row)
    return rows


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def write_outputs(cfg: TuneConfig, study: optuna.Study, space: Mapping[str, Dimension], *, session_s: float) -> None:
    """The search's tables in ``cfg.out``, each written atomically: ``tune.md``, ``trials.csv``,
    ``tune.json`` and, once a trial finished, ``best.yaml``."""
    out = Path(cfg.out)
    trials = study.get_trials(deepcopy=False)
    rows = trial_rows(trials, space)
    best = best_trial(trials)
    finished = [t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    trial_s = sum(d for d in (_duration_s(t) for t in trials) if d is not None)
    settings = study.user_attrs.get(SETTINGS_ATTR, fairness(cfg, space))
    summary = {"method": cfg.method, "scenario": cfg.scenario, "trials": cfg.trials, "finished": len(finished),
               "complete": sum(t.state == TrialState.COMPLETE for t in trials),
               "pruned": sum(t.state == TrialState.PRUNED for t in trials), "trials_wall_s": trial_s,
               "session_wall_s": session_s}
    best_data = best_settings(cfg, best, space) if best is not None else None
    write_json(out / "tune.json", {"summary": summary, "settings": settings, "storage": f"sqlite:///{DB_NAME}",
                                   "best": None if best is None else {"trial": best.number, "value": best.value,
                                                                      "figures": best.user_attrs.get("figures"),
                                                                      "settings": best_data},
                                   "trials": rows})
    columns = list(rows[0]) if rows else ["trial", "state", "value", *space, *FIGURES[1:], "agent_steps", "wall_s",
                                          "retry_of"]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if v is None else v for k, v in jsonable(row).items()})
    write_atomic(out / "trials.csv", lambda tmp: tmp.write_text(buffer.getvalue()))
    lines = [f"# uamp tune: {cfg.method} on {cfg.scenario}", "",
             f"{len(finished)} of {cfg.trials} trials finished ({summary['complete']} complete, {summary['pruned']} "
             f"pruned), {trial_s / 3600:.2f} h of trials; {cfg.total_steps} agent steps per trial and training seed "
             f"({', '.join(str(s) for s in cfg.train_seeds_list())}), a held-out check of {cfg.eval_episodes} "
             f"episodes every {cfg.eval_every} iterations.", "",
             f"Value: the mean held-out return per AV trip under the scenario's standard reward over the last "
             f"{cfg.last_checks} checks, the mean over the training seeds (a pruned trial: its score when stopped). "
             f"R_success, V_avg [m/s], J_acc [m/s²], T_travel [decisions] are over the same checks.", ""]
    header = ["trial", "state", "value", *space, "R_success", "V_avg", "J_acc", "T_travel", "agent steps", "wall [s]"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        wall = row["wall_s"]
        cells = [row["trial"], row["state"], row["value"], *(row[n] for n in space), row["R_success"], row["V_avg"],
                 row["J_acc"], row["T_travel"], row["agent_steps"], None if wall is None else round(wall)]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    if best is not None:
        best_yaml = yaml.safe_dump(jsonable(best_data), sort_keys=False, default_flow_style=None)
        lines += ["", f"Best: trial {best.number}, value {best.value:.4g}; its settings are in best.yaml:", "",
                  "```yaml", best_yaml.rstrip(), "```"]
        header_text = (f"# uamp tune {cfg.method} on {cfg.scenario}: trial {best.number} of {len(finished)} finished, "
                       f"value {best.value:.4g}\n# (mean held-out return per AV trip, standard reward). "
                       f"uamp.train(**this), or its ppo: in a study file\n")
        text = header_text + best_yaml
        write_atomic(out / "best.yaml", lambda tmp: tmp.write_text(text))
    write_atomic(out / "tune.md", lambda tmp: tmp.write_text("\n".join(lines) + "\n"))


__all__ = ["Choice", "Float", "Int", "SEARCH_SPACE", "SearchResult", "TuneConfig", "TuneError",
           "apply_params", "best_settings", "best_trial", "run_search", "seed_score", "train_or_resume"]
