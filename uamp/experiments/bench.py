"""Speed benchmarks, measured as ratios within one run (machines are shared and noisy).

``bench_env``: decisions per second of the env beside bare libsumo stepping the
same scenario (same demand, same SUMO seed, same simulated span, same decision
interval) with no queries at all.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from uamp.algos.checkpoint import LearnedPolicy
from uamp.algos.ppo import PPOConfig, PPOLearner
from uamp.algos.rule_based import MVCMPolicy, RandomPolicy
from uamp.algos.variants import VARIANTS
from uamp.config import ConfigError, EnvConfig
from uamp.env import features as F
from uamp.experiments.evaluate import run_episodes, summarize_runs
from uamp.experiments.train import TrainConfig, Trainer, read_metrics
from uamp.primitives import N_PRIMITIVES
from uamp.scenarios import DEFAULT_PRESET
from uamp.env import HighwayEnv
from uamp.scenarios.build import build_scenario, generate_demand
from uamp.sim.highway import HighwaySim


@dataclass(frozen=True)
class EnvBench:
    """``uamp bench env``: the env beside bare libsumo."""

    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    episodes: int = 3
    """episodes per repeat"""
    repeats: int = 3
    """alternating repeats; the best of each side is reported"""
    seed: int = 0
    """traffic seed of the first episode"""

    def __post_init__(self) -> None:
        _at_least_one(self, "episodes", "repeats")


@dataclass(frozen=True)
class TrainBench:
    """``uamp bench train``: training speed with 1 and 2 rollout workers."""

    method: str = field(default=TrainConfig.method, metadata={"cli_short": "-m"})
    """learning method"""
    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    iterations: int = 4
    """timed PPO iterations per worker count"""
    episodes_per_iteration: int = TrainConfig.episodes_per_iteration
    """episodes per iteration"""
    seed: int = 0
    """root seed of the timed runs"""

    def __post_init__(self) -> None:
        _at_least_one(self, "iterations", "episodes_per_iteration")


@dataclass(frozen=True)
class InferBench:
    """``uamp bench infer``: UAMP's inference per decision beside simulating it."""

    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    num_avs: int = 20
    """AVs in the scenario"""
    length_m: float = 2000.0
    """road length [m]; 2000 puts all 20 AVs on the road at once"""
    episodes: int = 2
    """episodes to record decisions from"""
    seed: int = 0
    """traffic seed of the recorded episodes"""
    repeats: int = 20
    """timed repeats of each recorded decision"""

    def __post_init__(self) -> None:
        _at_least_one(self, "episodes", "repeats", "num_avs")


@dataclass(frozen=True)
class LearnBench:
    """``uamp bench learn``: held-out success after a fixed training budget."""

    method: str = field(default=TrainConfig.method, metadata={"cli_short": "-m"})
    """learning method"""
    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    steps: int = 600_000
    """training budget in agent decisions"""
    workers: int = 2
    """rollout workers"""
    seed: int = 0
    """root seed of the training run"""
    eval_episodes: int = 20
    """held-out episodes for the final evaluation"""
    eval_every: int = TrainConfig.eval_every
    """held-out evaluation every this many iterations (the learning curve)"""

    def __post_init__(self) -> None:
        _at_least_one(self, "steps", "workers", "eval_episodes")


def _at_least_one(settings: Any, *names: str) -> None:
    for name in names:
        value = getattr(settings, name)
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
            raise ConfigError(name, value, "an integer >= 1")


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
    total = repeats * episodes * 2
    done = 0
    for _ in range(repeats):
        env = HighwayEnv(config, seed=seed)
        policy = MVCMPolicy(config)
        env_t = 0.0
        decisions = agent_decisions = 0  # the same in every repeat: same seeds, same policy
        end_steps: list[int] = []
        episode_seeds: list[tuple[int, int]] = []
        for ep in range(episodes):
            t0 = time.perf_counter()
            obs, infos = env.reset(seed=seed + ep)
            env_t += time.perf_counter() - t0
            policy.reset()
            episode_seeds.append((env.episode_seed, env.episode_sumo_seed))
            while env.agents:
                live = env.agents
                actions = policy.act({a: obs[a] for a in live}, {a: infos[a] for a in live})
                agent_decisions += len(live)
                decisions += 1
                t0 = time.perf_counter()
                obs, _, _, _, infos = env.step(actions)
                env_t += time.perf_counter() - t0
            end_steps.append(int(round(env.sim_time_s / config.step_length_s)))
            done += 1
            if progress:
                progress(done, total)
        env.close()
        env_times.append(env_t)

        bare_t = 0.0
        for (traffic_seed, sumo_seed), n_steps in zip(episode_seeds, end_steps):
            demand = generate_demand(config.scenario, traffic_seed)
            t0 = time.perf_counter()
            sim = HighwaySim(config, built, demand, sumo_seed)
            step = sim.api.simulationStep
            for _ in range(n_steps // config.substeps):
                for _ in range(config.substeps):
                    step()
            sim.close()
            bare_t += time.perf_counter() - t0
            done += 1
            if progress:
                progress(done, total)
        bare_times.append(bare_t)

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
        "env_seconds": env_times,
        "bare_seconds": bare_times,
    }


def bench_train(method: str = TrainBench.method, scenario: str = TrainBench.scenario, *,
                iterations: int = TrainBench.iterations,
                episodes_per_iteration: int = TrainBench.episodes_per_iteration, seed: int = TrainBench.seed,
                overrides: dict[str, Any] | None = None,
                progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Agent-steps per second of training with 1 and with 2 rollout workers.

    Each measurement runs ``iterations + 1`` PPO iterations of the same method
    and batch size; the first (worker start-up, imports) is not timed. The
    per-iteration wall time covers collection, batch building and the update.
    Shares of time are of the busy time: SUMO (env reset/step, summed over
    workers), policy and critic inference (summed over workers), and the update.
    """

    out: dict[str, Any] = {"method": method, "scenario": scenario, "iterations_timed": iterations,
                           "episodes_per_iteration": episodes_per_iteration}
    done = 0
    for workers in (1, 2):
        cfg = TrainConfig(method=method, scenario=scenario, overrides=dict(overrides or {}), total_steps=10**12,
                          workers=workers, seed=seed, episodes_per_iteration=episodes_per_iteration, eval_every=0)
        with tempfile.TemporaryDirectory(prefix="uamp-bench-train-") as tmp:
            trainer = Trainer(cfg, Path(tmp) / "run")

            def tick(_row: dict[str, Any]) -> None:
                nonlocal done
                done += 1
                if progress:
                    progress(done, 2 * (iterations + 1))

            trainer.run(progress=tick, stop_after_iterations=iterations + 1)
            rows = read_metrics(Path(tmp) / "run")[1:]
        steps = sum(r["rollout/agent_steps"] for r in rows)
        wall = sum(r["rollout/agent_steps"] / r["time/steps_per_s"] for r in rows)
        out[f"agent_steps_per_s_{workers}"] = steps / wall
        out[f"shares_{workers}"] = {k: float(np.mean([r[f"time/{k}_share"] for r in rows]))
                                    for k in ("sim", "inference", "update")}
    out["scaling"] = out["agent_steps_per_s_2"] / out["agent_steps_per_s_1"]
    out["share_sim"], out["share_inference"], out["share_update"] = (out["shares_2"][k] for k in
                                                                      ("sim", "inference", "update"))
    return out


LEARN_EVAL_SEED = 2**31 + 1_000_000
"""first traffic seed of the learning benchmark's held-out evaluation (training seeds are < 2**31)"""


def bench_learn(method: str = LearnBench.method, scenario: str = LearnBench.scenario, *,
                steps: int = LearnBench.steps, workers: int = LearnBench.workers, seed: int = LearnBench.seed,
                eval_episodes: int = LearnBench.eval_episodes, eval_every: int = LearnBench.eval_every, run_dir: Path | None = None,
                overrides: dict[str, Any] | None = None,
                progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Train ``method`` for ``steps`` agent decisions, then evaluate the final policy
    and a uniformly random policy on the same held-out traffic; returns the
    budget, the wall time, the learning curve (held-out success during training)
    and the final figures of both."""

    cfg = TrainConfig(method=method, scenario=scenario, overrides=dict(overrides or {}), total_steps=steps,
                      workers=workers, seed=seed, eval_every=eval_every, eval_episodes=4)
    with tempfile.TemporaryDirectory(prefix="uamp-bench-learn-") as tmp:
        folder = Path(run_dir) if run_dir is not None else Path(tmp) / "run"
        trainer = Trainer(cfg, folder)
        t0 = time.perf_counter()
        trainer.run(progress=progress)
        train_s = time.perf_counter() - t0
        rows = read_metrics(folder)
    env_config = cfg.env_config()
    policy = LearnedPolicy(trainer.learner, method, env_config)
    final = summarize_runs({LEARN_EVAL_SEED: run_episodes(policy, env_config, episodes=eval_episodes,
                                                          seed=LEARN_EVAL_SEED)})
    random = summarize_runs({LEARN_EVAL_SEED: run_episodes(RandomPolicy(env_config), env_config,
                                                           episodes=eval_episodes, seed=LEARN_EVAL_SEED)})
    keys = ("V_avg", "T_travel", "J_acc", "R_success", "collisions", "timeouts", "av_trips", "episodes")
    return {
        "method": method, "scenario": scenario, "seed": seed, "workers": workers,
        "budget_agent_steps": trainer.agent_steps, "iterations": trainer.iteration, "train_wall_s": train_s,
        "curve": [{"agent_steps": r["agent_steps"], "rollout_success": r["rollout/success"],
                   "eval_success": r.get("eval/R_success")} for r in rows],
        "final": {k: final[k] for k in keys}, "random": {k: random[k] for k in keys},
    }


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
    learner = PPOLearner(VARIANTS["uamp"], VARIANTS["uamp"].obs_dim(config),
                         F.state_dim(sc.num_avs, sc.lanes, sc.length_m), N_PRIMITIVES, PPOConfig())
    augmenter = VARIANTS["uamp"].augmentation.make(config, learner.predictor)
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
            learner.act(aug, mask, learner.actor.initial_state(len(agents)), None, deterministic=True)
            t2 = time.perf_counter()
            predictor_s += t1 - t0
            policy_s += t2 - t1
            calls += 1
    sim_s = float(np.mean([t for _n, t, *_ in chosen]))
    return {"num_avs": sc.num_avs, "live_avs_per_decision": float(np.mean([n for n, *_ in chosen])),
            "decisions_timed": len(chosen), "predictor_ms": 1e3 * predictor_s / calls,
            "policy_ms": 1e3 * policy_s / calls, "inference_ms": 1e3 * (predictor_s + policy_s) / calls,
            "simulation_ms": 1e3 * sim_s, "inference_over_simulation": (predictor_s + policy_s) / calls / sim_s}
