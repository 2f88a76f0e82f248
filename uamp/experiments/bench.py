"""Speed benchmarks, measured as ratios within one run (machines are shared and noisy).

``bench_env``: decisions per second of the env beside bare libsumo stepping the
same scenario (same demand, same SUMO seed, same simulated span, same decision
interval) with no queries at all.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from uamp.config import EnvConfig
from uamp.env import HighwayEnv
from uamp.scenarios.build import build_scenario, generate_demand
from uamp.sim.highway import HighwaySim


def bench_env(config: EnvConfig, *, episodes: int = 3, seed: int = 0, repeats: int = 3,
              progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Time env episodes (reset + steps; the policy's own time excluded) and bare
    SUMO over the same episodes, alternating, ``repeats`` times; report the
    best of each (the least disturbed by other load).

    The env is driven by the MVCM baseline, so AVs make whole trips as under a
    real policy; the policy's own time is not counted.
    """
    from uamp.algos.rule_based import MVCMPolicy

    if config.backend != "libsumo":
        raise ValueError("bench env measures libsumo; use backend='libsumo'")
    built = build_scenario(config.scenario)
    env_times: list[float] = []
    bare_times: list[float] = []
    decisions = agent_decisions = 0
    end_steps: list[int] = []
    total = repeats * episodes * 2
    done = 0
    for rep in range(repeats):
        env = HighwayEnv(config, seed=seed)
        policy = MVCMPolicy(config)
        env_t = 0.0
        decisions = agent_decisions = 0
        end_steps = []
        episode_seeds = []
        for ep in range(episodes):
            t0 = time.perf_counter()
            obs, infos = env.reset(seed=seed + ep)
            env_t += time.perf_counter() - t0
            policy.reset()
            episode_seeds.append(env.episode_seed)
            sumo_seed = int(np.random.SeedSequence([seed + ep, 0]).generate_state(2)[1])
            while env.agents:
                actions = policy.act(obs, infos)
                agent_decisions += len(actions)
                decisions += 1
                t0 = time.perf_counter()
                obs, _, _, _, infos = env.step(actions)
                env_t += time.perf_counter() - t0
            end_steps.append(int(round(env.sim_time_s / config.step_length_s)))
            episode_seeds[-1] = (episode_seeds[-1], sumo_seed)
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
