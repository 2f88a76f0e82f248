"""The evaluation harness: same seed, same metrics; different seeds differ; every AV counted."""

from __future__ import annotations

import math

import pytest

from uamp.algos.checkpoint import CheckpointError

from uamp.algos.registry import MethodError, env_overrides_for, make_policy
from uamp.config import build_env_config
from uamp.env import HighwayEnv
from uamp.env.trips import TripRecorder
from uamp.experiments.evaluate import (DEGENERATE_SHARE, EpisodeResult, applied_primitive, degenerate_reference,
                                       run_episodes, summarize_runs)
from uamp.metrics import Trip, mean_ci95
from uamp.primitives import ACTIONS, Primitive
from uamp.scenarios import load_preset


def _config(small, **extra):
    return build_env_config(None, {**load_preset("3lane"), **small, **extra})


@pytest.mark.parametrize("method", ["mvcm", "idm"])
def test_same_seed_gives_the_same_metrics_and_different_seeds_differ(small, method):
    cfg = _config(small)
    policy = make_policy(method, cfg)
    first = run_episodes(policy, cfg, episodes=2, seed=5)
    again = run_episodes(policy, cfg, episodes=2, seed=5)
    other = run_episodes(policy, cfg, episodes=2, seed=6)
    assert [r.summary for r in first] == [r.summary for r in again]
    assert [r.trips for r in first] == [r.trips for r in again]
    assert [r.summary["V_avg"] for r in first] != [r.summary["V_avg"] for r in other]
    # The two episodes of one seed are different traffic too.
    assert first[0].summary["V_avg"] != first[1].summary["V_avg"]


def test_every_av_trip_is_counted_once_with_its_exit(small):
    cfg = _config(small)
    results = run_episodes(make_policy("mvcm", cfg), cfg, episodes=2, seed=0)
    for r in results:
        agents = [t.agent for t in r.trips]
        assert len(agents) == len(set(agents))
        assert r.summary["av_trips"] + r.summary["not_departed"] == cfg.scenario.num_avs
        assert sum(r.summary[k] for k in ("arrived", "collisions", "teleports", "timeouts")) == len(r.trips)
        for t in r.trips:
            assert t.decisions == len(t.speeds_mps) == len(t.accels_mps2)
            assert all(0.0 <= v <= cfg.scenario.speed_limit_mps + 1e-9 for v in t.speeds_mps)


def test_idm_reference_hands_the_avs_to_sumo_and_mvcm_does_not(small):
    assert env_overrides_for("idm") == {"av_control": "sumo"}
    assert env_overrides_for("mvcm") == {}
    with pytest.raises(MethodError, match="unknown method 'nope'"):
        env_overrides_for("nope")


def test_learning_methods_are_refused_until_trained(small):
    cfg = _config(small)
    with pytest.raises(MethodError, match="learning method: give a trained --checkpoint"):
        make_policy("rmappo", cfg)
    with pytest.raises(MethodError, match="learning method: give a trained --checkpoint"):
        make_policy("uamp", cfg)
    with pytest.raises(CheckpointError, match="checkpoint x.pt does not exist"):
        make_policy("uamp", cfg, checkpoint="x.pt")
    with pytest.raises(MethodError, match="takes no checkpoint"):
        make_policy("mvcm", cfg, checkpoint="x.pt")


def test_every_learning_method_is_a_variant_of_the_one_loop():
    from uamp.algos.registry import LEARNED_METHODS
    from uamp.algos.variants import VARIANTS

    assert set(LEARNED_METHODS) == set(VARIANTS)


def test_summary_over_seeds_has_a_95_interval(small):
    cfg = _config(small)
    policy = make_policy("idm", cfg)
    by_seed = {s: run_episodes(policy, cfg, episodes=1, seed=s) for s in (0, 1, 2)}
    summary = summarize_runs(by_seed)
    ci = summary["ci95_over_seeds"]["V_avg"]
    per_seed = [summary["per_seed"][str(s)]["V_avg"] for s in (0, 1, 2)]
    assert math.isclose(ci["mean"], sum(per_seed) / 3)
    assert ci["low"] < ci["mean"] < ci["high"]
    assert summary["episodes"] == 3 and summary["seeds"] == [0, 1, 2]


def test_the_interval_of_return_over_seeds_is_mean_ci95_of_each_seeds_return_per_trip():
    def trip(agent: str, efficiency: float, collided: bool = False) -> Trip:
        return Trip(agent, "collided" if collided else "arrived", (10.0,), (0.0,),
                    collision_cause="rear-end" if collided else None,
                    return_terms={"efficiency": efficiency, "collision": -20.0 if collided else 0.0})

    by_seed = {0: [EpisodeResult(0, 0, [trip("av_0", 14.0), trip("av_1", 3.0, collided=True)]),
                   EpisodeResult(0, 1, [trip("av_0", 13.0), Trip("av_1", "collided", (), ())])],  # an early exit
               1: [EpisodeResult(1, 0, [trip("av_0", 12.5), trip("av_1", 12.0)])],
               2: [EpisodeResult(2, 0, [trip("av_0", 11.0), trip("av_1", 2.0, collided=True), trip("av_2", 14.0)])]}
    for results in by_seed.values():
        for r in results:
            r.summary["not_departed"] = 0
    per_seed = [(14.0 - 17.0 + 13.0 + 0.0) / 4, (12.5 + 12.0) / 2, (11.0 - 18.0 + 14.0) / 3]  # by hand
    summary = summarize_runs(by_seed)
    mean, low, high = mean_ci95(per_seed)
    assert summary["ci95_over_seeds"]["Return"] == pytest.approx({"mean": mean, "low": low, "high": high})
    assert [summary["per_seed"][str(s)]["Return"] for s in (0, 1, 2)] == pytest.approx(per_seed)
    assert low < mean < high and summary["Return"] == pytest.approx((10.0 + 24.5 + 7.0) / 9)  # pooled over trips
    assert summary["Return_collision"] == pytest.approx(-40.0 / 9)


def test_episodes_must_be_positive(small):
    cfg = _config(small)
    with pytest.raises(ValueError, match="episodes=0"):
        run_episodes(make_policy("idm", cfg), cfg, episodes=0, seed=0)


# -- what the policy did: action histogram, reference matches, the degenerate flag ------------------
class Scripted:
    """A "learned" method (its name is no rule-based method's) that plays a script and counts
    what it returned, and how often the AV was at the limit, independently of the evaluator."""

    env_overrides: dict = {}

    def __init__(self, name: str, script, limit_mps: float) -> None:
        self.name, self.script, self.limit_mps = name, script, limit_mps
        self.counts = [0] * len(ACTIONS)
        self.at_limit = 0
        self._t: dict[str, int] = {}

    def reset(self) -> None:
        self._t = {}

    def act(self, observations, infos):
        out = {}
        for agent in observations:
            k = self._t[agent] = self._t.get(agent, -1) + 1
            out[agent] = int(self.script(k, infos[agent]))
            self.counts[out[agent]] += 1
            self.at_limit += infos[agent]["speed_mps"] >= self.limit_mps
        return out


def test_always_accelerate_is_flagged_max_speed_and_its_histogram_is_its_own(small):
    cfg = _config(small)
    limit = cfg.scenario.speed_limit_mps
    policy = Scripted("always-accelerate", lambda k, info: Primitive.ACCELERATE, limit)
    s = summarize_runs({1: run_episodes(policy, cfg, episodes=2, seed=1)})
    n = policy.counts[Primitive.ACCELERATE]
    assert n > 50 and s["decisions"] == n
    assert s["action_histogram"] == {"keep": 0, "accelerate": n, "decelerate": 0, "left": 0, "right": 0}
    # accelerate below the limit and (applied as keep) at it: max-speed in every decision; keep
    # exactly in those at the limit
    assert s["reference_match"]["max-speed"] == 1.0
    assert s["reference_match"]["keep"] == pytest.approx(policy.at_limit / n) and 0 < policy.at_limit < n
    assert s["degenerate"] == "max-speed"


def test_mvcm_and_a_varied_policy_are_not_flagged(small):
    cfg = _config(small)
    s = summarize_runs({1: run_episodes(make_policy("mvcm", cfg), cfg, episodes=2, seed=1)})
    # a rule-based method is never flagged, though its shares are recorded: MVCM is close to
    # safe-follow (the same safety rule) on free-flowing roads
    assert s["degenerate"] is None and s["decisions"] > 50
    assert 0.0 < s["reference_match"]["safe-follow"] <= 1.0
    # a policy cycling keep, accelerate, decelerate, keep matches keep in at most 3/4 of its
    # decisions (decelerate at standstill is keep), max-speed and safe-follow in at most
    # 3/4 too (they never decelerate and keep only at the limit or when braking is due)
    cycle = (Primitive.KEEP, Primitive.ACCELERATE, Primitive.DECELERATE, Primitive.KEEP)
    policy = Scripted("cycling", lambda k, info: cycle[k % 4], cfg.scenario.speed_limit_mps)
    s = summarize_runs({1: run_episodes(policy, cfg, episodes=2, seed=1)})
    assert s["action_histogram"] == dict(zip(ACTIONS, policy.counts))
    assert policy.counts[Primitive.LEFT] == policy.counts[Primitive.RIGHT] == 0
    assert max(s["reference_match"].values()) < 0.9 and s["degenerate"] is None


def test_the_histogram_counts_every_primitive_a_script_chose(small):
    cfg = _config(small, lanes=2)

    def script(k: int, info: dict) -> int:  # lane changes only where there is a lane to go to
        if k % 7 == 3:
            return Primitive.LEFT if info["action_mask"][Primitive.LEFT] else Primitive.RIGHT
        return (Primitive.KEEP, Primitive.ACCELERATE, Primitive.DECELERATE)[k % 3]

    policy = Scripted("scripted", script, cfg.scenario.speed_limit_mps)
    results = run_episodes(policy, cfg, episodes=2, seed=3)
    s = summarize_runs({3: results})
    assert s["action_histogram"] == dict(zip(ACTIONS, policy.counts))
    assert all(policy.counts) and s["decisions"] == sum(policy.counts)
    assert sum(r.decisions for r in results) == sum(policy.counts)
    assert sum(len(t.speeds_mps) for r in results for t in r.trips) == sum(policy.counts)  # one per decision


def test_watching_the_references_changes_nothing(small):
    """The evaluation's trips are those of a bare loop (env, policy, recorder) on the same seed."""
    cfg = _config(small)
    policy = make_policy("mvcm", cfg)
    watched = run_episodes(policy, cfg, episodes=2, seed=4)
    env = HighwayEnv(cfg, seed=4)
    bare = []
    try:
        for ep in range(2):
            obs, infos = env.reset(seed=4) if ep == 0 else env.reset()
            policy.reset()
            recorder = TripRecorder()
            recorder.reset(infos)
            while env.agents:
                acting = list(env.agents)
                obs, _, _, _, infos = env.step(policy.act({a: obs[a] for a in acting}, {a: infos[a] for a in acting}))
                recorder.step(acting, infos)
            bare.append(recorder.trips(env.early_exits, env.early_exit_causes))
    finally:
        env.close()
    assert [r.trips for r in watched] == bare


def test_applied_primitive_and_the_flag_on_hand_values():
    mask = [1, 1, 1, 0, 1]  # leftmost lane
    assert applied_primitive(Primitive.ACCELERATE, 19.9, 20.0, mask) == Primitive.ACCELERATE
    assert applied_primitive(Primitive.ACCELERATE, 20.0, 20.0, mask) == Primitive.KEEP
    assert applied_primitive(Primitive.DECELERATE, 0.0, 20.0, mask) == Primitive.KEEP
    assert applied_primitive(Primitive.DECELERATE, 0.1, 20.0, mask) == Primitive.DECELERATE
    assert applied_primitive(Primitive.LEFT, 10.0, 20.0, mask) == Primitive.KEEP  # no lane: a no-op
    assert applied_primitive(Primitive.RIGHT, 10.0, 20.0, mask) == Primitive.RIGHT
    assert DEGENERATE_SHARE == 0.9
    assert degenerate_reference({"keep": 0.2, "max-speed": 0.9, "safe-follow": 0.5}) == "max-speed"
    assert degenerate_reference({"keep": 0.2, "max-speed": 0.89, "safe-follow": 0.5}) is None
    assert degenerate_reference({"keep": 0.95, "max-speed": 0.95, "safe-follow": 0.97}) == "safe-follow"
    assert degenerate_reference({"keep": 0.95, "max-speed": 0.95, "safe-follow": 0.2}) == "keep"  # tie: first
