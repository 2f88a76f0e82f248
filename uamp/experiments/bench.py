"""Speed benchmarks, measured as ratios within one run (machines are shared and noisy), and the
learning benchmark.

``bench_env``: decisions per second of the env beside bare libsumo stepping the
same scenario (same demand, same SUMO seed, same simulated span, same decision
interval) with no queries at all.

``bench_train``: agent steps per second of training with 1 and 2 rollout
workers, and each over bare libsumo's agent decisions per second on the same
scenario, measured in the same run (its training efficiency).

``bench_learn``: the learned methods (rMAPPO and IPPO by default, several training
seeds) beside the reference policies ``keep``, ``max-speed``, ``safe-follow`` and
``mvcm`` on each calibrated layout, every cell evaluated on the same held-out
episodes. It is the grid of the study ``bench-learn`` (its profile ``bench``) run
into a results store, so a stopped benchmark resumes; :func:`summarize_learn`
reads the figures from the store only: R_success over training seeds, and the
paired difference from the best fixed reference and from MVCM, episode by episode.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import os
import queue
import signal
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch

from uamp import metrics
from uamp.algos.ppo import PPOConfig, PPOLearner
from uamp.algos.registry import PAPER_NAMES, RULE_BASED_METHODS
from uamp.algos.rule_based import REFERENCES, MVCMPolicy
from uamp.algos.variants import VARIANTS
from uamp.config import ConfigError, EnvConfig, from_dict, to_dict
from uamp.experiments.evaluate import degenerate_reference
from uamp.experiments.grid import Cell, GridReport, UnreadableResult, cell_dir, read_result, run_grid
from uamp.experiments.studies import Profile, Study, check_study, known_cells, study
from uamp.experiments.settings import (LEARN_PROFILE, LEARN_STUDY, EnvBench, InferBench,  # noqa: F401
                                       LearnBench, TrainBench)  # (re-exported: the benchmarks' settings)
from uamp.experiments.train import TrainConfig, Trainer, read_metrics
from uamp.experiments.workers import die_with_parent, start_ignoring_sigint
from uamp.scenarios import env_config_for
from uamp.env import HighwayEnv
from uamp.scenarios.build import build_scenario, generate_demand
from uamp.sim.highway import HighwaySim

LEARN_EVAL_SEED = 2**31 + 1_000_000
"""first traffic seed of the learning benchmark's held-out evaluation (training seeds are < 2**31);
the ``eval_seed`` of the study's profile"""
FIXED_REFERENCES: tuple[str, ...] = ("keep", "max-speed")
"""the fixed references: a learned method is compared with the better of them (by R_success)"""
SAFE_REFERENCE = "mvcm"
"""the safe rule-based planner a learned method is also compared with"""
BOOTSTRAP_SEED = 0
"""seed of the numpy Generator that resamples the episodes of every bootstrap interval"""

_STUDY: Study = study(LEARN_STUDY)
_PROFILE: Profile = _STUDY.profile(LEARN_PROFILE)
LEARN_LAYOUTS: tuple[str, ...] = tuple(label for label, _, _ in _STUDY.conditions)
"""the layouts (the study's conditions, each a calibrated preset of that name)"""
LEARN_REFERENCES: tuple[str, ...] = tuple(m for m in _STUDY.methods if m in RULE_BASED_METHODS)
"""the reference policies evaluated beside the learned methods on every layout"""
LEARN_METHODS: tuple[str, ...] = tuple(m for m in _STUDY.methods if m not in RULE_BASED_METHODS)
"""the learned methods the benchmark trains unless told otherwise"""


def bench_env(config: EnvConfig, *, episodes: int = EnvBench.episodes, seed: int = EnvBench.seed,
              repeats: int = EnvBench.repeats,
              progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Time env episodes (reset + steps; the policy's own time excluded) and bare
    SUMO over the same episodes, alternating, ``repeats`` times; report the
    best of each (the least disturbed by other load).

    The env is driven by the MVCM baseline, so AVs make whole trips as under a
    real policy; the policy's own time is not counted.
    """
    if config.backend != "libsumo":
        raise ValueError("bench env measures libsumo; use backend='libsumo'")
    built = build_scenario(config.scenario)
    env_times: list[float] = []
    bare_times: list[float] = []
    env_cpus: list[float] = []  # CPU time of this process: other load on a shared machine inflates it less
    bare_cpus: list[float] = []
    total = repeats * episodes * 2
    done = 0
    for _ in range(repeats):
        env = HighwayEnv(config, seed=seed)
        policy = MVCMPolicy(config)
        env_t = env_cpu = 0.0
        decisions = agent_decisions = 0  # the same in every repeat: same seeds, same policy
        end_steps: list[int] = []
        episode_seeds: list[tuple[int, int]] = []
        for ep in range(episodes):
            t0, c0 = time.perf_counter(), time.process_time()
            obs, infos = env.reset(seed=seed + ep)
            env_t += time.perf_counter() - t0
            env_cpu += time.process_time() - c0
            policy.reset()
            episode_seeds.append((env.episode_seed, env.episode_sumo_seed))
            while env.agents:
                live = env.agents
                actions = policy.act({a: obs[a] for a in live}, {a: infos[a] for a in live})
                agent_decisions += len(live)
                decisions += 1
                t0, c0 = time.perf_counter(), time.process_time()
                obs, _, _, _, infos = env.step(actions)
                env_t += time.perf_counter() - t0
                env_cpu += time.process_time() - c0
            end_steps.append(int(round(env.sim_time_s / config.step_length_s)))
            done += 1
            if progress:
                progress(done, total)
        env.close()
        env_times.append(env_t)
        env_cpus.append(env_cpu)

        bare_t = bare_cpu = 0.0
        for (traffic_seed, sumo_seed), n_steps in zip(episode_seeds, end_steps):
            demand = generate_demand(config.scenario, traffic_seed)
            t0, c0 = time.perf_counter(), time.process_time()
            sim = HighwaySim(config, built, demand, sumo_seed)
            step = sim.api.simulationStep
            for _ in range(n_steps // config.substeps):
                for _ in range(config.substeps):
                    step()
            sim.close()
            bare_t += time.perf_counter() - t0
            bare_cpu += time.process_time() - c0
            done += 1
            if progress:
                progress(done, total)
        bare_times.append(bare_t)
        bare_cpus.append(bare_cpu)

    env_best, bare_best = min(env_times), min(bare_times)
    return {
        "scenario": {"lanes": config.scenario.lanes, "density_vph": config.scenario.density_vph,
                     "num_avs": config.scenario.num_avs, "length_m": config.scenario.length_m},
        "num_avs": config.scenario.num_avs,
        "decision_interval_s": config.decision_interval_s,
        "step_length_s": config.step_length_s,
        "episodes": episodes,
        "decisions": decisions,
        "mean_active_avs": agent_decisions / max(decisions, 1),
        "decisions_per_s": decisions / env_best,
        "agent_decisions_per_s": agent_decisions / env_best,
        "bare_decisions_per_s": decisions / bare_best,
        "ratio": bare_best / env_best,
        "cpu_ratio": min(bare_cpus) / min(env_cpus),
        "env_seconds": env_times,
        "bare_seconds": bare_times,
        "env_cpu_seconds": env_cpus,
        "bare_cpu_seconds": bare_cpus,
    }


def bare_agent_decisions_per_s(env_result: Mapping[str, Any]) -> float:
    """Agent decisions per second that bare libsumo would serve, from a :func:`bench_env` result:
    its decisions per second times the env's mean live AVs per decision on the same episodes
    (the most a trainer on that scenario could do if the simulator were all it ran)."""
    return float(env_result["bare_decisions_per_s"] * env_result["mean_active_avs"])


def bench_train(method: str = TrainBench.method, scenario: str = TrainBench.scenario, *,
                iterations: int = TrainBench.iterations,
                episodes_per_iteration: int = TrainBench.episodes_per_iteration, seed: int = TrainBench.seed,
                overrides: dict[str, Any] | None = None, bare_episodes: int = TrainBench.bare_episodes,
                bare_repeats: int = TrainBench.bare_repeats,
                progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Agent-steps per second of training with 1 and with 2 rollout workers.

    Each measurement runs ``iterations + 1`` PPO iterations of the same method
    and batch size; the first (worker start-up, imports) is not timed. The
    per-iteration wall time covers collection, batch building and the update.
    Shares of time are of the busy time: SUMO (env reset/step, summed over
    workers), policy and critic inference (summed over workers), and the update.

    The yardstick: :func:`bench_env` on the same scenario (``bare_episodes`` episodes from
    traffic seed ``seed``, best of ``bare_repeats``), its :func:`bare_agent_decisions_per_s`
    under ``bare_agent_decisions_per_s``, and each worker count's agent steps per second over
    it as ``efficiency_1`` and ``efficiency_2`` (the parts under ``bare``); the collection's agent steps per
    second alone over it as ``collect_efficiency_1|2`` (what a free update would leave), and the agent steps
    of a training episode (``agent_steps_per_episode_1|2``) beside the yardstick's
    (``bare_agent_decisions_per_episode``): short episodes pay SUMO's start and the warm-up more often.

    Then two 1-worker runs of the same settings side by side, each in its own
    process, as a grid runs two cells at once (``--cells-at-once 2``, or Ray):
    their agent steps per second together (:func:`side_by_side_rate`), and that
    over one 1-worker run's as ``side_by_side_scaling``.
    """

    out: dict[str, Any] = {"method": method, "scenario": scenario, "iterations_timed": iterations,
                           "episodes_per_iteration": episodes_per_iteration}
    done = 0
    bare_units = 2 * bare_episodes * bare_repeats  # bench_env's progress: env and bare episodes
    total = 3 * (iterations + 1) + bare_units
    for workers in (1, 2):
        cfg = TrainConfig(method=method, scenario=scenario, overrides=dict(overrides or {}), total_steps=10**12,
                          workers=workers, seed=seed, episodes_per_iteration=episodes_per_iteration, eval_every=0)
        with tempfile.TemporaryDirectory(prefix="uamp-bench-train-") as tmp:
            trainer = Trainer(cfg, Path(tmp) / "run")

            def tick(_row: dict[str, Any]) -> None:
                nonlocal done
                done += 1
                if progress:
                    progress(done, total)

            trainer.run(progress=tick, stop_after_iterations=iterations + 1)
            rows = read_metrics(Path(tmp) / "run")[1:]
        steps = sum(r["rollout/agent_steps"] for r in rows)
        wall = sum(r["rollout/agent_steps"] / r["time/steps_per_s"] for r in rows)
        out[f"agent_steps_per_s_{workers}"] = steps / wall
        out[f"shares_{workers}"] = {k: float(np.mean([r[f"time/{k}_share"] for r in rows]))
                                    for k in ("sim", "inference", "update")}
        # Per iteration: collection (workers busy, this process waiting) and the update that follows
        # (this process busy, the workers waiting). Both runs play the same episodes (seeds by index).
        out[f"collect_s_{workers}"] = float(np.mean([r["time/collect_s"] for r in rows]))
        out[f"collect_agent_steps_per_s_{workers}"] = steps / sum(r["time/collect_s"] for r in rows)
        out[f"agent_steps_per_episode_{workers}"] = steps / (len(rows) * episodes_per_iteration)
        out[f"update_s_{workers}"] = float(np.mean([r["time/update_s"] + r["time/predictor_s"] for r in rows]))
    out["scaling"] = out["agent_steps_per_s_2"] / out["agent_steps_per_s_1"]
    out["collect_scaling"] = out["collect_s_1"] / out["collect_s_2"]
    # Amdahl: the update waits for every episode and the next collection waits for the update, so
    # even a collection exactly twice as fast leaves the 2-worker iteration C1 / 2 + U2 long.
    out["scaling_bound"] = ((out["collect_s_1"] + out["update_s_1"])
                            / (out["collect_s_1"] / 2 + out["update_s_2"]))
    out["share_sim"], out["share_inference"], out["share_update"] = (out["shares_2"][k] for k in
                                                                      ("sim", "inference", "update"))
    # The training efficiency: the same scenario (the training runs' env settings), measured here
    # and now, on the machine as loaded as the runs above found it.
    env_config = TrainConfig(method=method, scenario=scenario, overrides=dict(overrides or {})).env_config()
    first = done
    bare = bench_env(env_config, episodes=bare_episodes, seed=seed, repeats=bare_repeats,
                     progress=(lambda d, _total: progress(first + d, total)) if progress else None)
    out["bare"] = {k: bare[k] for k in ("episodes", "decisions", "mean_active_avs", "bare_decisions_per_s",
                                        "bare_seconds")}
    out["bare_agent_decisions_per_s"] = bare_agent_decisions_per_s(bare)
    for workers in (1, 2):
        out[f"efficiency_{workers}"] = out[f"agent_steps_per_s_{workers}"] / out["bare_agent_decisions_per_s"]
        # the collection alone (the workers' episodes, no update): what a faster update could reach at most
        out[f"collect_efficiency_{workers}"] = (out[f"collect_agent_steps_per_s_{workers}"]
                                                / out["bare_agent_decisions_per_s"])
    # the yardstick's episodes (MVCM's, full length) against the training episodes (an untrained policy's, which
    # end early): each episode's fixed cost, SUMO's start and the warm-up, weighs per decision as their ratio
    out["bare_agent_decisions_per_episode"] = bare["decisions"] / bare["episodes"] * bare["mean_active_avs"]
    # What a grid does with the two cores instead: two 1-worker runs side by side (--cells-at-once 2,
    # two grids on one store, or Ray), each one's update overlapping the other's collection.
    one = TrainConfig(method=method, scenario=scenario, overrides=dict(overrides or {}), total_steps=10**12,
                      workers=1, seed=seed, episodes_per_iteration=episodes_per_iteration, eval_every=0)
    runs = side_by_side_runs([one, one], iterations)
    if progress:
        progress(total, total)
    out["side_by_side_runs"] = [{"agent_steps": n, "start_s": a, "end_s": b, "began_s": c} for n, a, b, c in runs]
    out["agent_steps_per_s_side_by_side"] = side_by_side_rate(runs)
    out["side_by_side_scaling"] = out["agent_steps_per_s_side_by_side"] / out["agent_steps_per_s_1"]
    return out


SideRun = tuple[int, float, float, float]
"""one side-by-side run: (timed agent steps, the clock at the start and at the end of its timed iterations,
and when its process began, before its start-up iteration [s])"""


def side_by_side_rate(runs: Sequence[SideRun]) -> float:
    """Agent steps per second of runs sharing the machine: all their timed steps over the span from
    the first timed start to the last end (a run that ends early leaves the other alone for a while,
    which this counts against them, never for them)."""
    if not runs:
        raise ValueError("no side-by-side run to rate")
    span = max(r[2] for r in runs) - min(r[1] for r in runs)
    if span <= 0:
        raise ValueError(f"side-by-side runs span {span} s: their clocks do not follow each other")
    return sum(r[0] for r in runs) / span


def _timed_run(config: dict[str, Any], iterations: int, out: Any, parent_pid: int | None) -> None:
    """One side-by-side run, in its own process: ``iterations + 1`` PPO iterations of a training run
    (the first, start-up, untimed); puts its :data:`SideRun` on ``out`` (or ``("error", why)``).
    ``time.monotonic`` is the system's one monotonic clock, so the runs' stamps compare. It ends
    with the benchmark's process, however that ends; Ctrl-C is the benchmark's to handle."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent_pid)
    began = time.monotonic()
    try:
        stamps: list[float] = []
        with tempfile.TemporaryDirectory(prefix="uamp-bench-side-") as tmp:
            trainer = Trainer(from_dict(TrainConfig, config), Path(tmp) / "run")
            trainer.run(progress=lambda _row: stamps.append(time.monotonic()), stop_after_iterations=iterations + 1)
            steps = sum(r["rollout/agent_steps"] for r in read_metrics(Path(tmp) / "run")[1:])
        out.put((int(steps), stamps[0], stamps[-1], began))
    except BaseException as exc:  # noqa: BLE001 - the parent reports it
        out.put(("error", f"{type(exc).__name__}: {exc}"))


def side_by_side_runs(configs: Sequence[TrainConfig], iterations: int) -> list[SideRun]:
    """Run each of ``configs`` for ``iterations`` timed iterations, all at once, each in its own
    process (one process's update would otherwise hold the others' up); their :data:`SideRun` tuples.
    A run that fails or dies raises ``RuntimeError``; none is left running."""
    ctx = mp.get_context("spawn")  # fork would copy this process's threads and libsumo state
    results: Any = ctx.Queue()
    parent_pid = os.getpid() if threading.current_thread() is threading.main_thread() else None
    procs = [ctx.Process(target=_timed_run, args=(to_dict(c), iterations, results, parent_pid),
                         name=f"uamp-bench-side-{i}") for i, c in enumerate(configs)]
    runs: list[SideRun] = []
    try:
        for p in procs:
            start_ignoring_sigint(p)
        while len(runs) < len(procs):
            try:
                got = results.get(timeout=1.0)
            except queue.Empty:
                dead = [p for p in procs if p.exitcode not in (None, 0)]
                if dead:
                    raise RuntimeError(f"a side-by-side training run died (exit code {dead[0].exitcode})") from None
                continue
            if got[0] == "error":
                raise RuntimeError(f"a side-by-side training run failed: {got[1]}")
            runs.append(got)
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join()
    return runs


def _or_minus_inf(value: float | None) -> float:
    """A success rate to rank by: a reference without a trip (None or nan) ranks last."""
    return -math.inf if value is None or math.isnan(value) else float(value)


def learn_cells(settings: LearnBench, overrides: Mapping[str, Any] | None = None, *,
                episodes_per_iteration: int | None = None) -> tuple[Study, Profile, list[Cell]]:
    """The study, profile and cells of one benchmark: the ``bench-learn`` study restricted to
    ``settings.layouts`` and to the references plus ``settings.methods``, at its ``bench`` profile
    with ``settings``' seeds, budget and held-out episodes. ``overrides`` (scenario settings)
    apply to every layout; ``episodes_per_iteration`` (the profile's, TrainConfig's default,
    unless given) is for tests that train a few thousand steps."""
    overrides = dict(overrides or {})
    if "lanes" in overrides:
        raise ConfigError("lanes", overrides["lanes"], "each layout's own (choose the layouts with --layouts)")
    for label, preset, cond in _STUDY.conditions:  # an error names the option, not the study's file
        if label in settings.layouts:
            env_config_for(preset, {**_PROFILE.overrides, **overrides, **cond})
    profile = dataclasses.replace(
        _PROFILE, steps=settings.steps, seeds=settings.seeds, eval_episodes=settings.eval_episodes,
        overrides={**_PROFILE.overrides, **overrides},
        episodes_per_iteration=episodes_per_iteration or _PROFILE.episodes_per_iteration)
    # the options, not the study file, set budget and seeds
    st = dataclasses.replace(_STUDY, conditions=tuple(c for c in _STUDY.conditions if c[0] in settings.layouts),
                             methods=(*LEARN_REFERENCES, *settings.methods), steps={}, eval_seed={},
                             condition_seeds={}, condition_steps={})
    check_study(st, profile)
    return st, profile, st.cells(profile)


def bench_learn(settings: LearnBench = LearnBench(), overrides: Mapping[str, Any] | None = None, *,
                episodes_per_iteration: int | None = None,
                on_start: Callable[[Cell], None] | None = None,
                on_iteration: Callable[[Cell, dict[str, Any]], None] | None = None,
                on_cell: Callable[[Cell, str], None] | None = None,
                on_episode: Callable[[Cell, int], None] | None = None) -> tuple[dict[str, Any], GridReport]:
    """Run every cell of the benchmark (:func:`learn_cells`) not yet in ``settings.store`` on the
    grid (a finished cell is skipped, a stopped training resumes from its checkpoint), then
    summarise the store (:func:`summarize_learn`). Returns the summary and the grid's report."""
    st, profile, cells = learn_cells(settings, overrides, episodes_per_iteration=episodes_per_iteration)
    report = run_grid(cells, settings.store, workers=settings.workers, cells_at_once=settings.cells_at_once,
                      on_cell=on_cell, on_start=on_start,
                      on_iteration=on_iteration, on_episode=on_episode, known=known_cells())
    # a cell another grid is running is missing from this summary: the benchmark did not complete
    report.failed += [(c, f"{error}; run the benchmark again when it is done") for c, error in report.busy]
    summary = summarize_learn(st, profile, settings.store)
    summary["settings"]["workers"] = settings.workers
    summary["settings"]["cells_at_once"] = settings.cells_at_once
    summary["failed"] = [{"cell": c.label(), "error": error} for c, error in report.failed]
    return summary, report


def _interval(mean: float, low: float | None, high: float | None) -> dict[str, Any]:
    return {"mean": mean, "low": low, "high": high}


def _episode_success(result: Mapping[str, Any]) -> dict[tuple[int, int], tuple[float, int]]:
    """(eval seed, episode) -> (the episode's R_success, its AV trips), from a cell's result."""
    return {(int(e["eval_seed"]), int(e["episode"])):
            (math.nan if e["R_success"] is None else float(e["R_success"]), int(e["av_trips"]))
            for e in result["episodes"]}


def _mean_over_runs(rows: Sequence[Sequence[float]]) -> np.ndarray:
    """Per column, the mean of the rows' values that are not nan (nan where all are)."""
    x = np.asarray(rows, dtype=np.float64)
    n = np.sum(~np.isnan(x), axis=0)
    total = np.nansum(x, axis=0)
    return np.divide(total, n, out=np.full(x.shape[1], math.nan), where=n > 0)


def summarize_learn(st: Study, profile: Profile, store: Path, *, bootstrap_seed: int = BOOTSTRAP_SEED,
                    resamples: int = metrics.BOOTSTRAP_RESAMPLES) -> dict[str, Any]:
    """The benchmark's figures, from the finished cells of ``st`` at ``profile`` in ``store`` only.

    Per layout and method: R_success, V_avg, T_travel and J_acc as mean and 95% interval. For a
    learned method the interval is over training seeds (Student t of each seed's pooled figure);
    a rule-based one has one evaluation: its R_success gets a percentile-bootstrap interval over
    the episodes (each weighted by its trips), the other figures none. Then the paired
    difference in R_success from the better fixed reference (keep or max-speed, whichever has
    the higher R_success on these episodes; a tie goes to keep) and from MVCM: per episode, the
    method's success share (a learned method's averaged over its seeds) minus the reference's
    on the same episode; the mean over the episodes with a paired-bootstrap interval (the
    episodes resampled). Every cell of a layout must have been evaluated on the same episodes
    (ValueError if not). Cells not in the store are listed under ``missing``."""
    store = Path(store)
    cells = st.cells(profile)
    layouts: dict[str, Any] = {}
    info: dict[str, Any] = {}
    missing: list[str] = []
    for label, _preset, _overrides in st.conditions:
        results: dict[str, list[dict[str, Any]]] = {}
        for c in cells:
            if st.condition_of(c) != label:
                continue
            try:  # a result.json that does not read is no result: the cell is missing (grid.read_result)
                results.setdefault(st.row_of(c, profile), []).append(read_result(cell_dir(store, c) / "result.json"))
            except (FileNotFoundError, UnreadableResult):
                missing.append(c.label())
        episodes = {method: [_episode_success(r) for r in runs] for method, runs in results.items()}
        evaluated = {tuple(sorted(e)) for runs in episodes.values() for e in runs}
        if len(evaluated) > 1:
            raise ValueError(f"{label}: the cells were evaluated on different episodes, so they cannot be paired")
        order = list(next(iter(evaluated))) if evaluated else []
        per_episode = {method: _mean_over_runs([[e[k][0] for k in order] for e in runs])
                       for method, runs in episodes.items()}
        entries = {method: _method_entry(method, results[method], episodes[method], bootstrap_seed, resamples)
                   for method in st.methods if method in results}
        best = None
        if all(m in entries for m in FIXED_REFERENCES):  # max keeps the first of equals: a tie goes to keep
            best = max(FIXED_REFERENCES, key=lambda m: _or_minus_inf(entries[m]["R_success"]["mean"]))
        safe = SAFE_REFERENCE if SAFE_REFERENCE in entries else None
        for method, entry in entries.items():
            for key, ref in (("vs_best_fixed", best), ("vs_mvcm", safe)):
                if ref is None or ref == method:
                    entry[key] = None
                    continue
                mean, low, high = metrics.paired_bootstrap_ci95(per_episode[method], per_episode[ref],
                                                                resamples=resamples, seed=bootstrap_seed)
                pairs = int(np.sum(~np.isnan(per_episode[method] - per_episode[ref])))
                entry[key] = {"reference": ref, **_interval(mean, low, high), "episodes": pairs}
        layouts[label] = entries
        info[label] = {"best_fixed": best, "episodes": len(order), "eval_seeds": sorted({k[0] for k in order})}
    return {
        "benchmark": "uamp bench learn", "study": st.name, "profile": profile.name, "store": str(store),
        "settings": {"layouts": [c[0] for c in st.conditions], "references": list(LEARN_REFERENCES),
                     "methods": [m for m in st.methods if m not in RULE_BASED_METHODS], "seeds": list(profile.seeds),
                     "steps": profile.steps, "episodes_per_iteration": profile.episodes_per_iteration,
                     "eval_episodes": profile.eval_episodes, "eval_seed": profile.eval_seed,
                     "overrides": dict(profile.overrides), "ppo": dict(profile.ppo),
                     "bootstrap": {"resamples": resamples, "seed": bootstrap_seed}},
        "layouts": layouts, "layout_info": info, "missing": missing,
    }


def _method_entry(method: str, results: Sequence[Mapping[str, Any]],
                  episodes: Sequence[Mapping[tuple[int, int], tuple[float, int]]], bootstrap_seed: int,
                  resamples: int) -> dict[str, Any]:
    """One method's figures on one layout, from its cells' results (one per training seed)."""
    learned = method not in RULE_BASED_METHODS
    entry: dict[str, Any] = {"name": PAPER_NAMES.get(method, method), "learned": learned,
                             "seeds": sorted(r["cell"]["seed"] for r in results) if learned else [],
                             "cells": len(results)}
    if learned:
        entry["interval"] = f"Student t over {len(results)} training seed(s)"
        for k in ("R_success", "V_avg", "T_travel", "J_acc"):
            entry[k] = _interval(*metrics.mean_ci95(r["metrics"][k] for r in results))
    else:
        (result,), (eps,) = results, episodes
        entry["interval"] = "one evaluation: R_success bootstrapped over its episodes, no interval for the others"
        _, low, high = metrics.bootstrap_ci95([v for v, _ in eps.values()], [n for _, n in eps.values()],
                                              resamples=resamples, seed=bootstrap_seed)
        entry["R_success"] = _interval(result["metrics"]["R_success"], low, high)
        for k in ("V_avg", "T_travel", "J_acc"):
            entry[k] = _interval(result["metrics"][k], None, None)
    entry["collisions"] = sum(int(r["metrics"]["collisions"]) for r in results)
    entry["av_trips"] = sum(int(r["metrics"]["av_trips"]) for r in results)
    entry["collision_causes"] = {cause: sum((r.get("collision_causes") or {}).get(cause, 0) for r in results)
                                 for cause in metrics.COLLISION_CAUSES}
    behaviours = [r.get("behaviour") or {} for r in results]
    decisions = sum(b.get("decisions", 0) for b in behaviours)
    match = {ref: (sum(b["reference_match"][ref] * b["decisions"] for b in behaviours if b.get("decisions"))
                   / decisions if decisions else math.nan) for ref in REFERENCES}
    entry["decisions"] = decisions
    entry["reference_match"] = match
    entry["degenerate"] = degenerate_reference(match) if learned and decisions else None
    entry["degenerate_per_seed"] = [b.get("degenerate") for b in behaviours] if learned else []
    if learned:  # the iterations' wall time over every session (result.json's train_wall_s: the last one's)
        entry["train_wall_s"] = float(np.mean([r["train"].get("wall_s", r["train_wall_s"]) for r in results]))
        entry["agent_steps"] = float(np.mean([r["train"]["agent_steps"] for r in results]))
    else:
        entry["train_wall_s"] = None
        entry["agent_steps"] = 0
    return entry


def bench_inference(config: EnvConfig, *, episodes: int = InferBench.episodes, seed: int = InferBench.seed,
                    min_live: int | None = None, repeats: int = InferBench.repeats) -> dict[str, Any]:
    """Per-decision cost of UAMP's inference (intent predictor + policy) beside the cost
    of simulating that decision.

    MVCM drives ``episodes`` episodes; the decisions with at least ``min_live`` AVs on
    the road (default: 90% of the most seen) are recorded with their observations and
    infos, and the time of each of those ``env.step`` calls is kept. Then UAMP's own
    acting path is timed on the same decisions, ``repeats`` times each, one thread:
    its observation augmenter (the intent tracker: LSTM per HDV + graph attention,
    paper eqs. 2-4) and its actor on the augmented observation (obs + K x 5 intent
    probabilities). Untrained weights: the cost does not depend on them.
    """

    torch.set_num_threads(1)
    env = HighwayEnv(config, seed=seed)
    policy = MVCMPolicy(config)
    recorded: list[tuple[int, float, dict, dict]] = []
    try:
        for ep in range(episodes):
            obs, infos = env.reset(seed=seed + ep)
            policy.reset()
            while env.agents:
                live = list(env.agents)
                step_obs = {a: obs[a] for a in live}
                step_infos = {a: infos[a] for a in live}
                actions = policy.act(step_obs, step_infos)
                t0 = time.perf_counter()
                obs, _, _, _, infos = env.step(actions)
                recorded.append((len(live), time.perf_counter() - t0, step_obs, step_infos))
    finally:
        env.close()
    most = max(n for n, *_ in recorded)
    threshold = int(np.ceil(0.9 * most)) if min_live is None else min_live
    chosen = [r for r in recorded if r[0] >= threshold]
    sc = config.scenario
    learner = PPOLearner.for_env(VARIANTS["uamp"], config, PPOConfig())
    augmenter = VARIANTS["uamp"].augmentation.make(config, learner.predictor)
    acting = learner.acting()  # the numpy actor that rollouts and evaluation run
    predictor_s = policy_s = 0.0
    calls = 0
    for _ in range(repeats):
        augmenter.reset()
        for _n, _t, step_obs, step_infos in chosen:
            agents = list(step_obs)
            t0 = time.perf_counter()
            aug = augmenter(agents, np.stack([step_obs[a] for a in agents]), step_infos)
            t1 = time.perf_counter()
            mask = np.stack([step_infos[a]["action_mask"] for a in agents])
            acting.act(aug, mask, acting.actor.initial_state(len(agents)), None, deterministic=True)
            t2 = time.perf_counter()
            predictor_s += t1 - t0
            policy_s += t2 - t1
            calls += 1
    sim_s = float(np.mean([t for _n, t, *_ in chosen]))
    return {"num_avs": sc.num_avs, "live_avs_per_decision": float(np.mean([n for n, *_ in chosen])),
            "decisions_timed": len(chosen), "predictor_ms": 1e3 * predictor_s / calls,
            "policy_ms": 1e3 * policy_s / calls, "inference_ms": 1e3 * (predictor_s + policy_s) / calls,
            "simulation_ms": 1e3 * sim_s, "inference_over_simulation": (predictor_s + policy_s) / calls / sim_s}
