"""uamp eval --crashes (uamp/experiments/crashes.py): each rear-end crash is followed back to the
decisions that showed the vehicle hit, and judged by the braking its first in-lane sighting needed."""

from __future__ import annotations

import numpy as np
import pytest

from uamp.config import EnvConfig
from uamp.env import features as F
from uamp.experiments.crashes import CrashWatch, verdict_counts

CFG = EnvConfig()  # decelerate primitive 3 m/s^2
LAYOUT = F.ObservationLayout.for_env(CFG)


def observe(speed_mps: float, neighbors: list[tuple[str, float, int, float]]) -> tuple[np.ndarray, dict]:
    """One AV's observation and infos; neighbours are (id, dx [m], lane offset, speed [m/s])."""
    k = CFG.max_neighbors
    rows = np.zeros((k, 3))
    rows[:, 2] = speed_mps
    for i, (_, dx, dlane, v) in enumerate(neighbors):
        rows[i] = (dx, dlane, v)
    zeros = np.zeros(k)
    obs = LAYOUT.encode(ego_speed_mps=speed_mps, ego_accel_mps2=0.0, ego_lane=1, density=0.0,
                        present=np.arange(k) < len(neighbors), dx_m=rows[:, 0], dlane=rows[:, 1],
                        dspeed_mps=rows[:, 2] - speed_mps, daccel_mps2=zeros, lane=1 + rows[:, 1], is_av=zeros,
                        dlat_m=zeros, vlat_mps=zeros, blinker=zeros)
    ids = tuple(n[0] for n in neighbors) + ("",) * (k - len(neighbors))
    return obs, {"neighbor_ids": ids}


def crash(watch: CrashWatch, decisions: list[tuple[float, list[tuple[str, float, int, float]]]],
          cause: str = "rear-end") -> None:
    watch.episode(3, 1)
    for speed, neighbors in decisions:
        obs, info = observe(speed, neighbors)
        watch.decided({"av_0": obs}, {"av_0": info})
        watch.stepped({"av_0": {}})
    watch.stepped({"av_0": {"exit": "collided", "collision_cause": cause}})


def test_a_crash_is_judged_from_the_first_in_lane_sighting() -> None:
    watch = CrashWatch(CFG)
    crash(watch, [(25.0, [("far", 90.0, 0, 10.0)]),  # another vehicle: not the one hit
                  (25.0, [("hdv", 60.0, 1, 10.0)]),  # beside, in the left lane
                  (24.0, [("hdv", 45.0, 0, 10.0)]),  # cut in: 40 m net, closing at 14 m/s
                  (21.0, [("hdv", 20.0, 0, 10.0)])])
    [a] = watch.approaches
    assert (a.seed, a.episode, a.agent) == (3, 1, "av_0")
    assert a.first.decisions_before == 2 and not a.first.in_lane
    assert a.first_in_lane.decisions_before == 1
    assert a.first_in_lane.gap_m == pytest.approx(40.0, abs=1e-3)
    assert a.needed_gap_m == pytest.approx(14 ** 2 / 6 + 2, abs=1e-3)  # 34.7 m < 40 m: the primitive sufficed
    assert a.needed_gap_sumo_m == pytest.approx(14 ** 2 / 9 + 2, abs=1e-3)
    assert a.verdict == "avoidable"


def test_verdicts_by_the_braking_that_was_needed() -> None:
    watch = CrashWatch(CFG)
    crash(watch, [(30.0, [("a", 60.0, 0, 10.0)])])  # 55 m net, closing 20: needs 68.7 at 3, 46.4 at 4.5
    crash(watch, [(30.0, [("b", 45.0, 0, 10.0)])])  # 40 m: beyond even 4.5 m/s^2
    crash(watch, [(30.0, [("c", 20.0, 1, 10.0)])])  # never in the lane at a decision
    crash(watch, [(30.0, [("d", 20.0, 0, 10.0)])], cause="cut-in")  # not a rear-end crash: not judged
    assert [a.verdict for a in watch.approaches] == ["beyond decel", "beyond 4.5", "unseen cut-in"]
    assert verdict_counts(watch.approaches) == {"unseen cut-in": 1, "beyond 4.5": 1, "beyond decel": 1,
                                                "avoidable": 0}
    assert watch.approaches[2].as_dict()["first_in_lane"] is None
    assert watch.approaches[0].as_dict()["first"]["gap_m"] == pytest.approx(55.0, abs=1e-3)
