"""Run a method's policy on a scenario for N episodes and measure it.

Every method, rule-based or learned, goes through :func:`run_episodes`: the
same env, the same exit classification, the same metrics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from uamp import metrics
from uamp.algos.policy import Policy
from uamp.config import ConfigError, EnvConfig, build_env_config
from uamp.env import HighwayEnv
from uamp.env.trips import TripRecorder
from uamp.scenarios import DEFAULT_PRESET


@dataclass(frozen=True)
class EvalConfig:
    """An evaluation: methods on one scenario, ``episodes`` episodes per traffic seed."""

    methods: tuple[str, ...] = field(default=(), metadata={"cli": "--method", "cli_short": "-m"})
    """method names; repeat the option or comma-separate"""
    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli": "--scenario", "cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    episodes: int = 20
    """episodes per traffic seed"""
    seeds: tuple[int, ...] = field(default=(0,), metadata={"cli": "--seed"})
    """traffic seed(s) (each a sequence of episodes); repeat for several"""

    def __post_init__(self) -> None:
        methods = tuple(m.strip() for item in self.methods for m in str(item).split(",") if m.strip())
        object.__setattr__(self, "methods", methods)
        if not methods:
            raise ConfigError("methods", self.methods, "at least one method name")
        if not (isinstance(self.episodes, int) and not isinstance(self.episodes, bool) and self.episodes >= 1):
            raise ConfigError("episodes", self.episodes, "at least 1")
        if not self.seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in self.seeds):
            raise ConfigError("seeds", self.seeds, "one or more integer seeds >= 0")


@dataclass
class EpisodeResult:
    seed: int
    episode: int
    trips: list[metrics.Trip]
    summary: dict[str, Any] = field(default_factory=dict)


def run_episodes(policy: Policy, config: EnvConfig, *, episodes: int, seed: int,
                 progress: Callable[[], None] | None = None) -> list[EpisodeResult]:
    """``episodes`` episodes of traffic seed sequence ``seed`` (reset(seed) then reset())."""
    if episodes < 1:
        raise ValueError(f"invalid episodes={episodes}: at least 1")
    config = build_env_config(config, dict(policy.env_overrides))
    env = HighwayEnv(config, seed=seed)
    results: list[EpisodeResult] = []
    try:
        for ep in range(episodes):
            obs, infos = env.reset(seed=seed) if ep == 0 else env.reset()
            policy.reset()
            recorder = TripRecorder()
            recorder.reset(infos)
            while env.agents:
                actions = policy.act({a: obs[a] for a in env.agents}, {a: infos[a] for a in env.agents})
                acting = list(env.agents)
                obs, _, _, _, infos = env.step(actions)
                recorder.step(acting, infos)
            trips = recorder.trips(env.early_exits)
            summary = {**metrics.summarize(trips), "not_departed": len(env.not_departed)}
            results.append(EpisodeResult(seed, ep, trips, summary))
            if progress:
                progress()
    finally:
        env.close()
    return results


def summarize_runs(results_by_seed: dict[int, list[EpisodeResult]]) -> dict[str, Any]:
    """Pooled metrics over every trip, plus mean and 95% interval over seeds."""
    all_trips = [t for results in results_by_seed.values() for r in results for t in r.trips]
    pooled = metrics.summarize(all_trips)
    per_seed = {seed: metrics.summarize([t for r in results for t in r.trips])
                for seed, results in results_by_seed.items()}
    ci = {}
    for key in ("V_avg", "T_travel", "J_acc", "R_success"):
        mean, low, high = metrics.mean_ci95([s[key] for s in per_seed.values()])
        ci[key] = {"mean": mean, "low": low, "high": high}
    not_departed = sum(r.summary["not_departed"] for results in results_by_seed.values() for r in results)
    return {**pooled, "not_departed": not_departed, "episodes": sum(len(r) for r in results_by_seed.values()),
            "seeds": sorted(results_by_seed), "per_seed": {str(k): v for k, v in per_seed.items()},
            "ci95_over_seeds": ci}
