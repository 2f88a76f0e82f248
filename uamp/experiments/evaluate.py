"""Run a method's policy on a scenario for N episodes and measure it.

Every method, rule-based or learned, goes through :func:`run_episodes`: the
same env, the same exit classification, the same metrics.

It also watches what the policy does, without changing it. At every decision it
counts the primitive the policy chose (the *action histogram*), and asks each
reference policy (:data:`uamp.algos.rule_based.REFERENCES`: ``keep``,
``max-speed``, ``safe-follow``) what it would do on the same observation and
infos: no second simulation, the references only answer. A learned method is
**degenerate** when its actions match one reference's in
:data:`DEGENERATE_SHARE` (90%) or more of its decisions: :func:`degenerate_reference`
names the reference with the highest share. Rule-based methods are never flagged
(``degenerate`` is None), though their shares are recorded; under the ``idm``
reference SUMO drives and the actions counted are the ignored "keep" the policy returns.

Two actions match when the env applies them alike (:func:`applied_primitive`):
accelerate at the limit, decelerate at standstill and a lane change without a lane
are all held speed, that is keep. So "always accelerate" matches ``max-speed``,
which keeps at the limit, in every decision.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Protocol, Sequence

import numpy as np

from uamp import metrics
from uamp.algos.policy import Policy
from uamp.algos.rule_based import REFERENCES, RULE_BASED
from uamp.config import EnvConfig, build_env_config
from uamp.env import HighwayEnv
from uamp.env.trips import TripRecorder
from uamp.experiments.settings import EvalConfig  # noqa: F401  (re-exported: an evaluation's settings)
from uamp.primitives import ACTIONS, N_PRIMITIVES, Primitive

CI_OVER_SEEDS = ("V_avg", "T_travel", "J_acc", "R_success", "Return")
"""the figures :func:`summarize_runs` gives with a 95% interval over traffic seeds"""
DEGENERATE_SHARE = 0.9
"""a learned method matching a reference policy in this share of its decisions or more is degenerate"""


@dataclass
class EpisodeResult:
    seed: int
    episode: int
    trips: list[metrics.Trip]
    summary: dict[str, Any] = field(default_factory=dict)
    action_counts: tuple[int, ...] = (0,) * N_PRIMITIVES
    """decisions per primitive the policy chose, in :data:`uamp.primitives.ACTIONS` order"""
    reference_matches: dict[str, int] = field(default_factory=dict)
    """per reference policy, the decisions in which the policy's action matched it"""
    method: str = ""
    """the evaluated policy's ``name``"""

    @property
    def decisions(self) -> int:
        return sum(self.action_counts)


def applied_primitive(action: int, speed_mps: float, speed_limit_mps: float, action_mask: Sequence[int]) -> int:
    """The primitive the env actually applies (``HighwayEnv.step``): accelerate at or above
    the limit, decelerate at standstill and a masked (no-op) lane change hold the speed,
    exactly as keep does; every other action is itself."""
    if action == Primitive.ACCELERATE and not speed_mps < speed_limit_mps:
        return int(Primitive.KEEP)
    if action == Primitive.DECELERATE and not speed_mps > 0.0:
        return int(Primitive.KEEP)
    if action in (Primitive.LEFT, Primitive.RIGHT) and not action_mask[action]:
        return int(Primitive.KEEP)
    return int(action)


def degenerate_reference(reference_match: Mapping[str, float], threshold: float = DEGENERATE_SHARE) -> str | None:
    """The reference with the highest match share if that share is at least ``threshold``,
    else None; a tie goes to the reference named first (``reference_match``'s order)."""
    best = max(reference_match, key=lambda r: reference_match[r], default=None)
    return best if best is not None and reference_match[best] >= threshold else None


class EpisodeObserver(Protocol):
    """Watches an evaluation without changing it (e.g. :class:`uamp.experiments.crashes.CrashWatch`)."""

    def episode(self, seed: int, episode: int) -> None: ...

    def decided(self, observations: Mapping[str, Any], infos: Mapping[str, Mapping[str, Any]]) -> None: ...

    def stepped(self, infos: Mapping[str, Mapping[str, Any]]) -> None: ...


def run_episodes(policy: Policy, config: EnvConfig, *, episodes: int, seed: int,
                 progress: Callable[[], None] | None = None,
                 observer: EpisodeObserver | None = None) -> list[EpisodeResult]:
    """``episodes`` episodes of traffic seed sequence ``seed`` (reset(seed) then reset());
    each result also holds the policy's action counts and its matches with the reference
    policies (module docstring). ``observer`` is told of every episode, decision and step."""
    if episodes < 1:
        raise ValueError(f"invalid episodes={episodes}: at least 1")
    config = build_env_config(config, dict(policy.env_overrides))
    references = {name: RULE_BASED[name](config) for name in REFERENCES}
    limit = config.scenario.speed_limit_mps
    env = HighwayEnv(config, seed=seed)
    results: list[EpisodeResult] = []
    try:
        for ep in range(episodes):
            obs, infos = env.reset(seed=seed) if ep == 0 else env.reset()
            policy.reset()
            for ref in references.values():
                ref.reset()
            recorder = TripRecorder()
            recorder.reset(infos)
            counts = np.zeros(N_PRIMITIVES, dtype=np.int64)
            matches = dict.fromkeys(references, 0)
            if observer is not None:
                observer.episode(seed, ep)
            while env.agents:
                live_obs, live_infos = {a: obs[a] for a in env.agents}, {a: infos[a] for a in env.agents}
                if observer is not None:
                    observer.decided(live_obs, live_infos)
                actions = policy.act(live_obs, live_infos)
                acting = list(env.agents)
                # observed only: the references answer on the same inputs, nothing is simulated twice
                applied = {}
                for a in acting:
                    chosen = int(actions.get(a, Primitive.KEEP))  # a missing action is keep
                    counts[chosen] += 1
                    applied[a] = applied_primitive(chosen, live_infos[a]["speed_mps"], limit,
                                                   live_infos[a]["action_mask"])
                for name, ref in references.items():
                    answers = ref.act(live_obs, live_infos)
                    matches[name] += sum(applied_primitive(answers[a], live_infos[a]["speed_mps"], limit,
                                                           live_infos[a]["action_mask"]) == applied[a]
                                         for a in acting)
                obs, _, _, _, infos = env.step(actions)
                recorder.step(acting, infos)
                if observer is not None:
                    observer.stepped(infos)
            trips = recorder.trips(env.early_exits, env.early_exit_causes)
            summary = {**metrics.summarize(trips), "not_departed": len(env.not_departed)}
            results.append(EpisodeResult(seed, ep, trips, summary, tuple(int(c) for c in counts), matches,
                                         policy.name))
            if progress:
                progress()
    finally:
        env.close()
    return results


def summarize_behaviour(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """What the policy did over ``results`` (one method's): ``decisions``, ``action_histogram``
    (primitive name -> decisions), ``reference_match`` (reference -> share of decisions; nan
    without decisions) and ``degenerate`` (:func:`degenerate_reference`; None for a
    rule-based method)."""
    counts = np.sum([r.action_counts for r in results], axis=0, dtype=np.int64) if results else \
        np.zeros(N_PRIMITIVES, dtype=np.int64)
    decisions = int(counts.sum())
    share = {name: (sum(r.reference_matches.get(name, 0) for r in results) / decisions if decisions else float("nan"))
             for name in REFERENCES}
    learned = all(r.method not in RULE_BASED for r in results)
    flag = degenerate_reference(share) if learned and decisions else None
    return {"decisions": decisions, "action_histogram": dict(zip(ACTIONS, (int(c) for c in counts))),
            "reference_match": share, "degenerate": flag}


def summarize_runs(results_by_seed: dict[int, list[EpisodeResult]]) -> dict[str, Any]:
    """Pooled metrics over every trip (with ``collision_causes`` and the return's terms), plus mean
    and 95% interval over seeds of the paper's four and of ``Return`` (:data:`CI_OVER_SEEDS`), and the
    policy's behaviour over every decision (:func:`summarize_behaviour`)."""
    all_trips = [t for results in results_by_seed.values() for r in results for t in r.trips]
    pooled = metrics.summarize(all_trips)
    per_seed = {seed: metrics.summarize([t for r in results for t in r.trips])
                for seed, results in results_by_seed.items()}
    ci = {}
    for key in CI_OVER_SEEDS:
        mean, low, high = metrics.mean_ci95([s[key] for s in per_seed.values()])
        ci[key] = {"mean": mean, "low": low, "high": high}
    not_departed = sum(r.summary["not_departed"] for results in results_by_seed.values() for r in results)
    behaviour = summarize_behaviour([r for results in results_by_seed.values() for r in results])
    return {**pooled, "not_departed": not_departed, "episodes": sum(len(r) for r in results_by_seed.values()),
            "seeds": sorted(results_by_seed), "per_seed": {str(k): v for k, v in per_seed.items()},
            "ci95_over_seeds": ci, **behaviour}


def evaluate_policies(policies: Mapping[str, Policy], config: EnvConfig, *, episodes: int, seeds: Sequence[int],
                      before_seed: Callable[[str, int], None] | None = None,
                      after_seed: Callable[[str, int, list[EpisodeResult]], None] | None = None,
                      progress: Callable[[str], None] | None = None,
                      observers: Mapping[str, EpisodeObserver] | None = None) -> dict[str, dict[str, Any]]:
    """Each policy on ``episodes`` episodes of every traffic seed sequence in ``seeds``: its
    :func:`summarize_runs`, by method name (what ``uamp eval`` and :func:`uamp.evaluate` report).
    ``before_seed(method, seed)`` as each sequence starts, ``after_seed(method, seed, results)`` as it
    ends, ``progress(method)`` after each episode; ``observers[method]`` watches that method's episodes."""
    results: dict[str, dict[str, Any]] = {}
    for method, policy in policies.items():
        by_seed = {}
        for seed in seeds:
            if before_seed is not None:
                before_seed(method, seed)
            by_seed[seed] = run_episodes(policy, config, episodes=episodes, seed=seed,
                                         progress=(lambda m=method: progress(m)) if progress else None,
                                         observer=(observers or {}).get(method))
            if after_seed is not None:
                after_seed(method, seed, by_seed[seed])
        results[method] = summarize_runs(by_seed)
    return results
