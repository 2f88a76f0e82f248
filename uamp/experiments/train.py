"""Training runs: the PPO loop over parallel, crash-proof rollout workers.

One iteration: every worker process (one SUMO each) plays its share of the
iteration's episodes with the current weights and streams back each episode
as it finishes; the learner builds one batch (GAE over the method's TD
target) and runs the PPO epochs; then metrics, TensorBoard scalars and an
atomic checkpoint. The held-out check of the weights an iteration ends with
(every ``eval_every`` iterations, and at the end of the budget) plays its
episodes on the workers beside the next iteration's collection, which uses
the same weights, so no worker idles while the main process waits for it;
its figures join that iteration's metrics line (and TensorBoard, at that
iteration's agent steps) when they arrive. The last iteration's check runs
on its own before the run ends. A worker that dies or hangs is restarted by
:class:`~uamp.experiments.workers.WorkerPool`: the episode it was playing is
dropped and counted, and replacement episodes get new traffic seeds.

Seeding (docs/design.md, "Seeding"): every random choice derives from the run's root seed
through ``numpy.random.SeedSequence`` with a tag per use: training traffic
``(seed, 1, iteration, episode index, attempt, 0)`` below 2**31, action sampling
in the worker from the same traffic seed, minibatch order ``(seed, 2,
iteration)``, network initialisation ``(seed, 3)``. Evaluation traffic seeds
start at 2**31, so training never sees them. Nothing carries over between
iterations but the learner's state, so a run resumed from a checkpoint ends
exactly as one that was never stopped. A run stopped before the held-out
check of its checkpointed iteration ended has that iteration's line without
``eval/`` figures: the resumed run plays the check with the checkpoint's
weights, the ones it checks, and fills them in.

Run folder::

    config.json        resolved settings, versions, git revision
    metrics.jsonl      one line per iteration (rollout/, train/, time/, workers/, eval/)
    tb/                TensorBoard scalars, same names, and the settings as hyper-parameters (HParams)
    checkpoints/latest.pt, checkpoints/final.pt
    lock               locked (fcntl.flock) by the process training in the folder; holds its pid

One run at a time per folder: a :class:`Trainer` takes the folder's lock before it
reads or writes anything there and keeps it until :meth:`Trainer.run` returns
(:class:`RunFolderBusy` for a second one). The kernel drops the lock when its
process ends, however it ends, so a killed run leaves no stale lock and resumes.
A new run in a folder with no checkpoint starts its metrics afresh: lines there
belong to a run none of whose iterations was saved.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import os
import pickle
import time
from pathlib import Path
from typing import IO, Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np
import torch

from uamp import metrics
from uamp.atomic import jsonable, names_path, write_atomic, write_json
from uamp.algos.checkpoint import (CheckpointError, LearnedPolicy, learner_from_checkpoint, load_checkpoint,
                                   save_checkpoint)
from uamp.algos.ppo import PPOConfig, PPOLearner, build_batch
from uamp.algos.registry import MethodError
from uamp.algos.rollout import EpisodeRollout, run_episode
from uamp.algos.variants import VARIANTS
from uamp.config import ConfigError, EnvConfig, RewardConfig, from_dict, to_dict
from uamp.env import HighwayEnv
from uamp.env import features as F
from uamp.experiments.convergence import flattened
from uamp.experiments.evaluate import EpisodeResult, run_episodes, summarize_behaviour
from uamp.experiments.intent import (IntentTrainConfig, accuracy, concat_datasets, fit_epochs,
                                     negative_log_likelihood)
from uamp.experiments.settings import EVAL_SEED_BASE, TrainConfig  # noqa: F401  (re-exported: the run's settings)
from uamp.experiments.workers import Task, WorkerPool, refuse_while_bootstrapping
from uamp.models.intent import PredictorConfig, feature_dim, load_predictor
from uamp.models.intent_rows import rows_dataset
from uamp.primitives import N_PRIMITIVES
from uamp.provenance import versions
from uamp.scenarios import env_config_for

EVAL_FN = "uamp.experiments.train:eval_job"
"""the worker task that plays one held-out episode of a check during training ('module:function')"""
HPARAM_METRICS = ("eval/R_success", "eval/V_avg", "eval/T_travel", "eval/J_acc", "eval/Return", "rollout/success",
                  "rollout/return_per_av")
"""the scalars TensorBoard's HParams dashboard shows beside each run's settings"""


def standard_reward(config: TrainConfig) -> RewardConfig:
    """The scenario's standard reward: its preset's weights, whatever ``reward.*`` overrides the run
    trains with. The held-out checks during training are played under it (their ``eval/Return``), so
    that runs trained with other weights (a tuned collision weight) are scored on one scale. The
    reward changes no observation and no action, so a check plays the same episodes under either."""
    return env_config_for(config.scenario).reward


def default_run_dir(config: TrainConfig) -> Path:
    """Where a run goes unless told: ``runs/METHOD-SCENARIO-sSEED``."""
    return Path("runs") / f"{config.method}-{config.scenario}-s{config.seed}"


def run_hparams(config: TrainConfig, env_config: EnvConfig) -> dict[str, bool | int | float | str]:
    """A run's settings as TensorBoard hyper-parameters: the training fields (``ppo.`` for PPO's)
    and the resolved env (``env.``, which holds the overrides), by dotted name; a value that is
    no scalar (a tuple, None) as its JSON text, since TensorBoard takes scalars only."""
    train = to_dict(config)
    train.pop("overrides")  # the resolved env below holds them
    flat: dict[str, bool | int | float | str] = {}

    def put(prefix: str, values: Mapping[str, Any]) -> None:
        for key, value in values.items():
            if isinstance(value, Mapping):
                put(f"{prefix}{key}.", value)
            else:
                flat[prefix + key] = value if isinstance(value, (bool, int, float, str)) else json.dumps(value)

    put("", train)
    put("env.", to_dict(env_config))
    return flat


class RunFolderBusy(RuntimeError):
    """Another run (in this process or another) holds the run folder's lock."""


RUN_LOCK = "lock"
"""the run folder's lock file (:func:`lock_run_folder`)"""


def lock_run_folder(run_dir: Path) -> IO[str]:
    """Take ``run_dir``'s lock: an exclusive ``fcntl.flock`` on ``run_dir/lock``, held by the
    open file returned (closing it releases the lock, and so does the end of the process, a
    kill included). The file holds the owner's pid, for the message a second run gets:
    :class:`RunFolderBusy`. The lock file is not inherited by the rollout workers (they are
    spawned, and Python's files are close-on-exec), so a killed trainer's lock goes with it."""
    refuse_while_bootstrapping(f"a training run in {run_dir}")
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    fh = open(run_dir / RUN_LOCK, "a+")  # not truncated: the owner's pid stays readable until we hold it
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        owner = fh.read().strip()
        fh.close()
        raise RunFolderBusy(f"run folder {run_dir} is in use by another run"
                            f"{f' (process {owner})' if owner.isdigit() else ''}: wait for it to end, or train "
                            f"in another folder") from None
    except BaseException:
        fh.close()
        raise
    fh.seek(0)
    fh.truncate()
    fh.write(f"{os.getpid()}\n")
    fh.flush()
    return fh


def train_seed(root: int, iteration: int, worker: int, attempt: int, episode: int) -> int:
    return int(np.random.SeedSequence([root, 1, iteration, worker, attempt, episode]).generate_state(1)[0]) & 0x7FFFFFFF


# -- worker side -------------------------------------------------------------------

_CACHE: dict[str, Any] = {}


def _worker_env_and_learner(args: Mapping[str, Any]) -> tuple[HighwayEnv, PPOLearner]:
    torch.set_num_threads(1)
    env_key = json.dumps(args["env"], sort_keys=True)
    if _CACHE.get("env_key") != env_key:
        if "env" in _CACHE:
            _CACHE["env"].close()
        _CACHE["env"] = HighwayEnv(from_dict(EnvConfig, args["env"]))
        _CACHE["env_key"] = env_key
    learner_key = json.dumps([args["variant"], args["dims"], args["ppo"]], sort_keys=True)
    if _CACHE.get("learner_key") != learner_key:
        obs_dim, state_dim, n_actions, predictor_features = args["dims"]
        _CACHE["learner"] = PPOLearner(VARIANTS[args["variant"]], obs_dim, state_dim, n_actions,
                                       from_dict(PPOConfig, args["ppo"]), predictor_features)
        _CACHE["learner_key"] = learner_key
    learner: PPOLearner = _CACHE["learner"]
    blob = args["weights"]  # pickled once per iteration by the parent (:func:`_weights_blob`)
    if _CACHE.get("weights") != blob or _CACHE.get("weights_learner") is not learner:
        # an iteration's tasks share one blob: load it once per worker (networks, value and input
        # normalisers, predictor: the worker never updates the normalisers itself)
        learner.load_weights(pickle.loads(blob))
        _CACHE["weights"], _CACHE["weights_learner"] = blob, learner
    return _CACHE["env"], learner


def _weights_blob(learner: PPOLearner) -> bytes:
    """The weights a worker needs, pickled once for all of an iteration's tasks (each task would
    otherwise pickle, send and load its own copy, about 1 MB for rMAPPO)."""
    return pickle.dumps(learner.weights(), protocol=pickle.HIGHEST_PROTOCOL)


def rollout_job(args: Mapping[str, Any], attempt: int, skip: int) -> Iterator[EpisodeRollout]:
    """Worker task: this worker's training episodes of one iteration, one at a time."""
    env, learner = _worker_env_and_learner(args)
    for j in range(skip, args["episodes"]):
        seed = train_seed(args["seed"], args["iteration"], args["worker"], attempt, j)
        yield run_episode(env, learner, seed, np.random.default_rng(seed))


def eval_job(args: Mapping[str, Any], attempt: int, skip: int) -> Iterator[EpisodeResult]:
    """Worker task: deterministic episodes on held-out traffic, through the evaluation path
    (each with its trips, action counts and reference matches)."""
    env, learner = _worker_env_and_learner(args)
    env.close()  # run_episodes opens its own env (one libsumo simulation per process)
    _CACHE.pop("env_key", None)
    _CACHE.pop("env", None)
    cfg = from_dict(EnvConfig, args["env"])
    policy = LearnedPolicy(learner, args["method"], cfg)
    for k in range(skip, args["episodes"]):
        yield run_episodes(policy, cfg, episodes=1, seed=EVAL_SEED_BASE + args["first"] + k)[0]


# -- parent side -------------------------------------------------------------------

def held_out_figures(episodes: Sequence[EpisodeResult]) -> dict[str, Any]:
    """The ``eval/`` figures of a metrics line from a held-out check's episodes, in episode order
    (the pooled trips' metrics, exits, the return per AV trip and its terms, actions, reference
    matches and the degenerate flag). The return is the trips' own, so under the reward the episodes
    were played with: the scenario's standard one in a check (:func:`standard_reward`)."""
    s = metrics.summarize([t for ep in episodes for t in ep.trips])
    b = summarize_behaviour(episodes)
    return {"eval/R_success": s["R_success"], "eval/V_avg": s["V_avg"], "eval/T_travel": s["T_travel"],
            "eval/J_acc": s["J_acc"], "eval/collisions": s["collisions"], "eval/timeouts": s["timeouts"],
            "eval/av_trips": s["av_trips"], **{f"eval/{k}": s[k] for k in metrics.RETURN_KEYS},
            "eval/degenerate": b["degenerate"],
            **{f"eval/actions/{a}": n for a, n in b["action_histogram"].items()},
            **{f"eval/match/{r}": share for r, share in b["reference_match"].items()}}


class Trainer:
    """A training run in ``run_dir``; :meth:`run` trains until the budget is spent."""

    def __init__(self, config: TrainConfig, run_dir: Path, *, resume: bool = False,
                 total_steps: int | None = None) -> None:
        """``resume``: continue the run in ``run_dir`` with its stored settings; only
        ``workers`` (from ``config``) and ``total_steps`` (if given) may change. Takes the
        folder's lock (:class:`RunFolderBusy` if another run holds it) and keeps it until
        :meth:`run` returns or :meth:`close`."""
        # The update runs while the rollout workers wait, so it uses as many threads as
        # there are workers (the cores the run was given): 0.44 s instead of 0.57 s per
        # update with 2. Not more: with a core busy elsewhere every parallel region
        # waits for a descheduled thread (measured 6.3 s with 2 threads, 0.5 s with 1).
        if not config.learned:
            raise MethodError(f"method {config.method!r} cannot be trained: one of {', '.join(VARIANTS)}")
        torch.set_num_threads(max(1, min(config.workers, os.cpu_count() or 1)))
        self.run_dir = Path(run_dir)
        self.ckpt_dir = self.run_dir / "checkpoints"
        self.env_config = config.env_config()
        sc = self.env_config.scenario
        # the held-out checks' env: the run's, under the scenario's standard reward (its eval/Return)
        self.check_env_config = dataclasses.replace(self.env_config, reward=standard_reward(config))
        # (observation, global state, primitives, intent-predictor input): the widths of the learner
        self.dims = (VARIANTS[config.method].obs_dim(self.env_config),
                     F.state_dim(sc.num_avs, sc.lanes, sc.length_m), N_PRIMITIVES,
                     feature_dim(self.env_config.lateral_obs))
        self.iteration = 0
        self.stopped_flat = False
        """the run stopped (or stops after the iteration running) because its curve flattened"""
        self.agent_steps = 0
        self.metrics_path = self.run_dir / "metrics.jsonl"
        self._lock: IO[str] | None = None
        if resume:
            _check_resumable(self.run_dir)
            self._lock = lock_run_folder(self.run_dir)  # before the checkpoint is read and the metrics cut
            try:
                payload = load_checkpoint(self.ckpt_dir / "latest.pt")
                stored = from_dict(TrainConfig, payload["extra"]["train_config"])
                if stored.method != config.method or stored.seed != config.seed or stored.scenario != config.scenario:
                    raise CheckpointError(f"run {self.run_dir} was started as {stored.method}/{stored.scenario}/seed "
                                          f"{stored.seed}; resume it with the same settings")
                budget = stored.total_steps if total_steps is None else total_steps  # 0 is refused, not the default
                self.config = dataclasses.replace(stored, total_steps=budget, workers=config.workers)
                self.learner = learner_from_checkpoint(payload, method=config.method, obs_dim=self.dims[0],
                                                       state_dim=self.dims[1])
                self.iteration = payload["iteration"]
                self.agent_steps = payload["agent_steps"]
                torch.set_rng_state(payload["rng"]["torch"])
                self._truncate_metrics(self.iteration)
            except BaseException:
                self.close()
                raise
        else:
            budget = config.total_steps if total_steps is None else total_steps  # 0 is refused, not the default
            self.config = dataclasses.replace(config, total_steps=budget)
            torch.manual_seed(int(np.random.SeedSequence([config.seed, 3]).generate_state(1)[0]))
            self.learner = PPOLearner.for_env(VARIANTS[config.method], self.env_config, config.ppo)
            if config.predictor is not None:
                _warm_start_predictor(self.learner, Path(config.predictor), self.env_config)
            self._lock = lock_run_folder(self.run_dir)  # creates the folder: only once the settings are good
            try:
                if any((self.ckpt_dir / name).exists() for name in ("latest.pt", "final.pt")):
                    raise CheckpointError(f"{self.run_dir} already holds a run; use --resume or another --run-dir")
                # No checkpoint: whatever metrics are there are of a run none of whose iterations was
                # saved (it crashed before its first checkpoint): this run's lines must not follow them.
                # Its TensorBoard events are hidden by the writer's purge from step 0 (_tensorboard).
                self.metrics_path.unlink(missing_ok=True)
                write_json(self.run_dir / "config.json", {
                    "train": to_dict(self.config), "env": to_dict(self.env_config), "versions": versions(),
                    "command": os.environ.get("UAMP_COMMAND", "")})
            except BaseException:
                self.close()
                raise
        self._writer = None
        self._resumed = resume
        # TensorBoard hides the events at or after this step that an earlier session left (the
        # writer's purge_step): a resumed run keeps its checkpointed iteration's scalars (a held-out
        # check it completes is written at that iteration's step) and repeats the later ones; a new
        # run hides all of an earlier run in the folder that saved no checkpoint.
        self._tb_purge_step = self.agent_steps + 1 if resume else 0
        self._pending: dict[str, Any] | None = None
        """the metrics line of the latest iteration while its held-out check has not ended"""
        self.interrupted = False
        self.on_episode: Callable[[WorkerPool, EpisodeRollout], None] | None = None
        """called in this process as each training episode arrives (progress, tests)"""
        self.last_episode_seeds: list[int] = []
        """traffic seeds of the episodes in the latest batch, in batch order"""
        self.saved_iteration: int | None = None
        """after Ctrl-C: the iteration of the checkpoint on disk (None: none completed)"""
        self._checkpointed_iteration: int | None = self.iteration if resume else None
        self.rollout_fn = "uamp.experiments.train:rollout_job"
        """the worker task that plays one training episode ('module:function')"""

    @classmethod
    def resume_run(cls, run_dir: Path, *, workers: int | None = None, total_steps: int | None = None,
                   expect: Mapping[str, Any] | None = None) -> "Trainer":
        """Continue the run in ``run_dir`` with its stored settings; ``expect`` (e.g. a
        method or seed the user named) must agree with them."""
        _check_resumable(Path(run_dir))
        payload = load_checkpoint(Path(run_dir) / "checkpoints" / "latest.pt")
        stored = from_dict(TrainConfig, payload["extra"]["train_config"])
        for key, value in (expect or {}).items():
            if value is not None and getattr(stored, key) != value:
                raise CheckpointError(f"run {run_dir} has {key}={getattr(stored, key)!r}, not {value!r}")
        config = dataclasses.replace(stored, workers=stored.workers if workers is None else workers)
        return cls(config, run_dir, resume=True, total_steps=total_steps)

    def close(self) -> None:
        """Release the run folder's lock (:meth:`run` does when it returns; idempotent)."""
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    # -- the loop ---------------------------------------------------------------
    def run(self, progress: Callable[[dict[str, Any]], None] | None = None,
            stop_after_iterations: int | None = None) -> dict[str, Any]:
        """Train until ``total_steps`` (or ``stop_after_iterations`` more iterations).

        Every completed iteration ends with an atomic checkpoint, so on Ctrl-C the
        checkpoint of the last completed iteration is already on disk; the metrics
        of a half-done iteration are dropped so that ``--resume`` repeats it, and a held-out
        check of the checkpointed iteration that had not ended is played on resume. Every line
        returned or passed to ``progress`` is complete (held-out figures included), so a line
        with a check comes once that check ended, during the next iteration. Holds the run
        folder's lock throughout and releases it on return (a second call takes it again)."""
        if self._lock is None:
            self._lock = lock_run_folder(self.run_dir)
        try:
            return self._run(progress, stop_after_iterations)
        finally:
            self.close()

    def _run(self, progress: Callable[[dict[str, Any]], None] | None,
             stop_after_iterations: int | None) -> dict[str, Any]:
        cfg = self.config
        last: dict[str, Any] = {}
        # before the undone check, which may be the final one; a run at its cap stopped for that
        self.stopped_flat = self.agent_steps < cfg.total_steps and self._flat_now()
        self._pending = self._undone_check()
        with WorkerPool(cfg.workers, hang_timeout_s=cfg.hang_timeout_s) as pool:
            try:
                ran = 0
                while self.agent_steps < cfg.total_steps and not self.stopped_flat:
                    if stop_after_iterations is not None and ran >= stop_after_iterations:
                        break
                    for last in self._iteration(pool):  # the lines this iteration completed
                        if progress:
                            progress(last)
                    ran += 1
                if self._pending is not None:
                    # The last iteration's check (every line ends complete), or the one a stopped
                    # run left undone (its checkpoint holds the weights it checks): on its own,
                    # since no collection follows. At the end of the budget this is the final
                    # evaluation, merged into the last metrics line.
                    last = self._complete_check(self._play_checks(pool, _weights_blob(self.learner)))
                    if progress:
                        progress(last)
                elif not ran and (self.agent_steps >= cfg.total_steps or self.stopped_flat):
                    # A run resumed with its budget already spent and evaluated: its last line stays.
                    last = dict((read_metrics(self.run_dir) or [{}])[-1])
                if self.agent_steps >= cfg.total_steps or self.stopped_flat:
                    save_checkpoint(self.ckpt_dir / "final.pt", self.learner, method=cfg.method,
                                    env_config=to_dict(self.env_config), iteration=self.iteration,
                                    agent_steps=self.agent_steps, extra={"train_config": to_dict(cfg)})
                    self._hparams(end=True)
            except KeyboardInterrupt:
                self.interrupted = True
                self.saved_iteration = self._checkpointed_iteration
                self._truncate_metrics(self._checkpointed_iteration or 0)
                raise
            finally:
                if self._writer is not None:
                    self._writer.close()
        return last

    def _iteration(self, pool: WorkerPool) -> list[dict[str, Any]]:
        """One PPO iteration. Returns the metrics lines it completed, in order: the previous
        iteration's, if its held-out check ran beside this collection, and its own unless its
        check is due (that one runs beside the next collection, or alone at the end)."""
        cfg = self.config
        it = self.iteration
        t0 = time.perf_counter()
        weights = _weights_blob(self.learner)
        base = {"env": to_dict(self.env_config), "variant": cfg.method, "ppo": to_dict(cfg.ppo),
                "dims": list(self.dims), "weights": weights, "iteration": it, "seed": cfg.seed}
        # One task per episode: free workers take the next one (load balancing), and each
        # episode's seed depends on its index, never on which process played it.
        tasks = [Task(self.rollout_fn, {**base, "worker": j, "episodes": 1}, units=1)
                 for j in range(cfg.episodes_per_iteration)]
        # The previous iteration's held-out check checks these very weights: its episodes join this
        # collection, handed out first (longest first, for the shortest tail: a held-out episode
        # also asks every reference policy at each decision).
        checks = self._check_tasks(weights) if self._pending is not None else []
        n_checks = len(checks)
        hook = self.on_episode
        restarts = pool.restarts
        results = pool.run([*checks, *tasks], on_item=(lambda i, ep: hook(pool, ep) if i >= n_checks else None)
                           if hook else None)
        restarts = pool.restarts - restarts
        held_out, collected = results[:n_checks], results[n_checks:]
        # A held-out episode whose worker died is replayed as it was (its seed is its index's):
        # only training episodes are dropped.
        dropped = sum(r.dropped for r in collected)
        episodes: list[EpisodeRollout] = [ep for r in collected for ep in r.items]
        self.last_episode_seeds = [ep.seed for ep in episodes]
        t_collect = time.perf_counter() - t0
        # Before this iteration's update: the checked weights are still the learner's, and the line
        # completed now is the last one in the log, after the checkpoint of its iteration.
        done = [self._complete_check([ep for r in held_out for ep in r.items])] if checks else []

        t1 = time.perf_counter()
        trajectories = [tr for ep in episodes for tr in ep.trajectories]
        variant = self.learner.variant
        target_context = variant.target.context(self.env_config, cfg.ppo, variant.augmentation)
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 5, it]))
        batch = build_batch(self.learner, trajectories, target_context, rng)
        lr = self.learner.set_progress(min(self.agent_steps / cfg.total_steps, 1.0))
        gen = torch.Generator().manual_seed(int(np.random.SeedSequence([cfg.seed, 2, it]).generate_state(1)[0]))
        train_stats = self.learner.update(batch, gen)
        t_update = time.perf_counter() - t1
        t2 = time.perf_counter()
        intent_stats = self._train_predictor(episodes, it) if variant.uses_predictor else {}
        t_predictor = time.perf_counter() - t2

        steps = sum(ep.agent_steps for ep in episodes)
        self.agent_steps += steps
        self.iteration += 1
        trips = [t for ep in episodes for t in ep.trips]
        summary = metrics.summarize(trips)
        sim_s = sum(ep.sim_time_s for ep in episodes)
        inf_s = sum(ep.inference_time_s for ep in episodes)
        busy = sim_s + inf_s + t_update + t_predictor
        wall = time.perf_counter() - t0
        row: dict[str, Any] = {
            "iteration": self.iteration, "agent_steps": self.agent_steps,
            "rollout/episodes": len(episodes), "rollout/agent_steps": steps,
            "rollout/return": float(np.mean([ep.episode_return for ep in episodes])),
            "rollout/return_per_av": float(sum(ep.episode_return for ep in episodes) / max(len(trips), 1)),
            "rollout/success": summary["R_success"], "rollout/collision_rate": summary["collisions"] / max(len(trips), 1),
            "rollout/timeout_rate": summary["timeouts"] / max(len(trips), 1),
            "rollout/V_avg": summary["V_avg"], "rollout/T_travel": summary["T_travel"], "rollout/J_acc": summary["J_acc"],
            **{f"train/{k}": v for k, v in train_stats.items()},
            "train/lr": lr, "train/explained_variance": batch.stats["explained_variance"],
            **{k: v for k, v in batch.stats.items() if k.startswith("ucvl/")}, **intent_stats,
            "workers/restarts": restarts, "workers/dropped_episodes": dropped,
            "time/steps_per_s": steps / wall, "time/collect_s": t_collect, "time/update_s": t_update,
            "time/sim_share": sim_s / busy, "time/inference_share": inf_s / busy, "time/update_share": t_update / busy,
            "time/predictor_s": t_predictor,
        }
        # Logged and checkpointed now, its check (if due) still to come: a run stopped before that
        # check ends resumes from this checkpoint and plays the check then (_undone_check).
        self._log(row)
        save_checkpoint(self.ckpt_dir / "latest.pt", self.learner, method=cfg.method,
                        env_config=to_dict(self.env_config), iteration=self.iteration, agent_steps=self.agent_steps,
                        extra={"train_config": to_dict(cfg)})
        self._checkpointed_iteration = self.iteration
        if self._check_due(row):
            self._pending = row
        else:
            done.append(row)
        return done

    def _train_predictor(self, episodes: list[EpisodeRollout], it: int) -> dict[str, float]:
        """Score the predictor on this iteration's rollouts as it predicted them online (before
        seeing their labels), then fit it on them: ``ppo.predictor_epochs`` passes."""
        learner, cfg = self.learner, self.config
        parts = [ep for ep in episodes if ep.intent_rows is not None]
        if not parts:
            return {}
        probs = np.concatenate([ep.predicted[0] for ep in parts])
        labels = np.concatenate([ep.predicted[1] for ep in parts])
        stats: dict[str, float] = {"intent/labels": float(len(labels))}
        if len(labels):
            stats["intent/accuracy"] = accuracy(probs, labels)
            stats["intent/nll"] = negative_log_likelihood(probs, labels)
            stats["intent/keep_rate"] = float(np.mean(labels == 0))
        if cfg.ppo.predictor_epochs == 0 or not len(labels):
            return stats
        data = concat_datasets([rows_dataset(ep.intent_rows, self.env_config, episode=i) for i, ep in enumerate(parts)])
        icfg = IntentTrainConfig(hidden=cfg.ppo.predictor_hidden, lr=cfg.ppo.predictor_lr)
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # tiny per-step ops: one thread (experiments.intent)
        try:
            losses = fit_epochs(learner.predictor, learner.predictor_optimizer, data, icfg,
                                seed_tags=(cfg.seed, 6, it), epochs=cfg.ppo.predictor_epochs)
        finally:
            torch.set_num_threads(threads)
        if losses:
            stats["intent/train_loss"] = losses[-1]
        return stats

    # -- held-out checks ------------------------------------------------------------
    def _check_due(self, row: Mapping[str, Any]) -> bool:
        """Whether the weights after ``row``'s iteration get a held-out check: every ``eval_every``
        iterations, and once the budget is spent or the curve has flattened (the final evaluation)."""
        cfg = self.config
        return (bool(cfg.eval_every and row["iteration"] % cfg.eval_every == 0)
                or row["agent_steps"] >= cfg.total_steps or self.stopped_flat)

    def _flat_now(self) -> bool:
        """With ``until_flat``, whether the held-out curve logged so far has flattened
        (:func:`uamp.experiments.convergence.flattened`): the run stops after the iteration running."""
        if not self.config.until_flat:
            return False
        return flattened([r["eval/R_success"] for r in read_metrics(self.run_dir) if "eval/R_success" in r]) is True

    def _undone_check(self) -> dict[str, Any] | None:
        """The metrics line of the checkpointed iteration if its held-out check is due and not in
        it: the run stopped before the check ended (at most the last line is so)."""
        rows = read_metrics(self.run_dir)
        if not rows or rows[-1]["iteration"] != self.iteration:
            return None
        return rows[-1] if "eval/R_success" not in rows[-1] and self._check_due(rows[-1]) else None

    def _check_tasks(self, weights: bytes) -> list[Task]:
        """The held-out check of ``weights``: one task per episode, so that free workers share
        them out; episode k's traffic is EVAL_SEED_BASE + k whichever worker plays it. Played under
        the scenario's standard reward (:func:`standard_reward`), which changes the episodes' returns
        only: the same traffic, observations and actions as under the run's own reward."""
        cfg = self.config
        base = {"env": to_dict(self.check_env_config), "variant": cfg.method, "method": cfg.method,
                "ppo": to_dict(cfg.ppo), "dims": list(self.dims), "weights": weights}
        return [Task(EVAL_FN, {**base, "first": k, "episodes": 1}, units=1) for k in range(cfg.eval_episodes)]

    def _play_checks(self, pool: WorkerPool, weights: bytes) -> list[EpisodeResult]:
        """A held-out check on its own (no collection to join): its episodes, in order."""
        return [ep for r in pool.run(self._check_tasks(weights)) for ep in r.items]

    def _complete_check(self, episodes: Sequence[EpisodeResult]) -> dict[str, Any]:
        """Put the held-out figures of ``episodes`` into the pending metrics line (the last one in
        the log) and TensorBoard, at that line's agent steps; the completed line."""
        assert self._pending is not None
        figures = held_out_figures(episodes)
        row = {**self._pending, **figures}
        self._log(row, replace_last=True, scalars=figures)
        self._pending = None
        self.stopped_flat = self.stopped_flat or (self.agent_steps < self.config.total_steps and self._flat_now())
        return row

    # -- persistence --------------------------------------------------------------
    def _log(self, row: dict[str, Any], *, replace_last: bool = False, scalars: Iterable[str] | None = None) -> None:
        """Append ``row`` to metrics.jsonl, or with ``replace_last`` put it in place of the last
        line (its iteration's), in one atomic write (a crash leaves the old line or the new one);
        write its scalars (``scalars``: only those keys) to TensorBoard at its agent steps."""
        line = json.dumps(jsonable(row)) + "\n"
        if replace_last:
            kept = [text for text in self.metrics_path.read_text().splitlines()
                    if text and json.loads(text)["iteration"] < row["iteration"]]
            write_atomic(self.metrics_path, lambda tmp: tmp.write_text("".join(t + "\n" for t in kept) + line))
        else:
            with names_path(self.metrics_path), open(self.metrics_path, "a") as fh:  # a full disk names the file
                fh.write(line)
        writer = self._tensorboard()
        for key in row if scalars is None else scalars:
            value = row[key]
            if "/" in key and isinstance(value, (int, float)) and np.isfinite(value):
                writer.add_scalar(key, value, row["agent_steps"])
        writer.flush()

    def _tensorboard(self):
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter  # heavy (tensorboard): only once a run logs

            # purge_step drops events of iterations after the checkpoint a resume started from, and
            # for a new run (step 0) those of an earlier run in the folder that saved no checkpoint.
            self._writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=self._tb_purge_step)
            if not self._resumed:  # a resumed run's settings were written when it started
                self._hparams(end=False)
        return self._writer

    def _hparams(self, *, end: bool) -> None:
        """The run's settings for TensorBoard's HParams dashboard, in the run's own ``tb/`` (not
        a sub-run, as ``SummaryWriter.add_hparams`` would make), with :data:`HPARAM_METRICS` as
        its metrics: the session's start when the run starts, its end when the budget is spent."""
        from torch.utils.tensorboard.summary import hparams  # heavy (tensorboard), as above

        experiment, start, finish = hparams(run_hparams(self.config, self.env_config),
                                            {tag: 0.0 for tag in HPARAM_METRICS})
        writer = self._tensorboard()
        for summary in ((finish,) if end else (experiment, start)):
            writer.file_writer.add_summary(summary)
        writer.flush()

    def _truncate_metrics(self, iteration: int) -> None:
        """Keep the metrics lines of iterations up to ``iteration`` (a resume repeats the rest)."""
        path = self.run_dir / "metrics.jsonl"
        if not path.exists():
            return
        kept = [line for line in path.read_text().splitlines() if line and json.loads(line)["iteration"] <= iteration]
        write_atomic(path, lambda tmp: tmp.write_text("".join(line + "\n" for line in kept)))


def _check_resumable(run_dir: Path) -> None:
    """A run folder without ``checkpoints/latest.pt`` has nothing to resume: say so, and what to do."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise CheckpointError(f"cannot resume {run_dir}: there is no such run folder")
    if not (run_dir / "checkpoints" / "latest.pt").is_file():
        raise CheckpointError(f"cannot resume {run_dir}: it holds no checkpoint (no iteration of a run there was "
                              f"saved); start a new run in it with --run-dir {run_dir}")


def _warm_start_predictor(learner: PPOLearner, path: Path, env_config: EnvConfig) -> None:
    """Load a predictor trained by `uamp intent train` into the learner, after checking it fits."""
    predictor, pcfg, _ = load_predictor(path)
    want = PredictorConfig.for_env(env_config, hidden=learner.config.predictor_hidden)
    if pcfg != want:
        diff = {k: (getattr(pcfg, k), getattr(want, k)) for k in dataclasses.asdict(want)
                if getattr(pcfg, k) != getattr(want, k)}
        raise ConfigError("predictor", str(path), "a predictor for this scenario and ppo.predictor_hidden; it differs "
                          "in " + ", ".join(f"{k} (file {a}, run {b})" for k, (a, b) in diff.items()))
    learner.predictor.load_state_dict(predictor.state_dict())


def read_metrics(run_dir: Path) -> list[dict[str, Any]]:
    """The metrics.jsonl rows of a run."""
    path = Path(run_dir) / "metrics.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line] if path.exists() else []
