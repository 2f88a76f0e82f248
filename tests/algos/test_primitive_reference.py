"""The primitive reference (uamp/algos/primitive_reference.py): it changes lane only into a gap
its rule calls safe, counts a cut-in as a leader, and waits between lane changes. Thresholds are
worked out by hand from the rule's formulas (module docstring), on observations of a scripted road."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uamp.algos.primitive_reference import PrimitiveReferenceParams, PrimitiveReferencePolicy, occupied_lanes
from uamp.algos.rule_based import RULE_BASED
from uamp.config import EnvConfig
from uamp.env import features as F
from uamp.primitives import Primitive

CFG = EnvConfig()  # 3 lanes, 20 m/s limit, R = 100 m, K = 8, lateral features, +2 / -3 m/s^2, 1 s decisions
LAYOUT = F.ObservationLayout.for_env(CFG)
EGO_SPEED = 15.0
OWN_LEADER = (20.0, 0, 10.0)  # 15 m net ahead at 10 m/s: the ego is held back
BESIDE_RIGHT = (0.0, -1, 15.0)  # a car level with the ego on its right: the right lane is never safe


def make_obs(speed_mps: float, neighbors: list[tuple[float, ...]], lane: int = 1) -> np.ndarray:
    """An observation of the scripted road; neighbours are (dx [m], lane offset, speed [m/s]) and
    optionally (lateral offset [m], lateral speed [m/s]); no accelerations."""
    k = CFG.max_neighbors
    rows = np.zeros((k, 5))
    rows[:, 2] = speed_mps
    for i, n in enumerate(sorted(neighbors, key=lambda n: math.hypot(n[0], n[1] * 3.2))):
        rows[i, :len(n)] = n
    zeros = np.zeros(k)
    return LAYOUT.encode(ego_speed_mps=speed_mps, ego_accel_mps2=0.0, ego_lane=lane, density=0.0,
                         present=np.arange(k) < len(neighbors), dx_m=rows[:, 0], dlane=rows[:, 1],
                         dspeed_mps=rows[:, 2] - speed_mps, daccel_mps2=zeros, lane=lane + rows[:, 1], is_av=zeros,
                         dlat_m=rows[:, 3], vlat_mps=rows[:, 4], blinker=zeros)


def choose(neighbors: list[tuple[float, ...]], policy: PrimitiveReferencePolicy | None = None) -> int:
    policy = policy or PrimitiveReferencePolicy(CFG)
    return policy.act({"av_0": make_obs(EGO_SPEED, neighbors)}, {"av_0": {"speed_mps": EGO_SPEED}})["av_0"]


def test_it_is_a_rule_based_method() -> None:
    assert RULE_BASED["primitive-ref"] is PrimitiveReferencePolicy


def test_it_changes_lane_only_when_the_target_followers_gap_is_safe() -> None:
    # Left follower at 20 m/s, d m behind (front to front). After the 1-s interval the net gap is
    # (d - 5) + 15 - 20 = d - 10; it closes at 5 m/s, so it needs 5 * 0.5 + 5^2 / (2 * 3) m to react
    # and match the ego's speed, and must keep 2 m + 0.5 s * 20 m/s: d >= 28.667 m.
    threshold = 10.0 + 2.5 + 25.0 / 6.0 + 2.0 + 10.0
    assert choose([OWN_LEADER, BESIDE_RIGHT, (-(threshold + 0.2), 1, 20.0)]) == Primitive.LEFT
    assert choose([OWN_LEADER, BESIDE_RIGHT, (-(threshold - 0.2), 1, 20.0)]) != Primitive.LEFT


def test_it_changes_lane_only_when_the_target_leaders_gap_is_safe() -> None:
    # Left leader at 14 m/s braking at 4.5 m/s^2: after the interval it has moved 14 - 2.25 = 11.75 m
    # and drives 9.5 m/s while the ego, holding 15 m/s, moved 15 m; then the ego stops in 15^2 / 6 m,
    # the leader in 9.5^2 / 9 m; 2 m must remain: net gap >= 2 + 3.25 + 37.5 - 10.028 = 32.72 m.
    # It is within the 3-s look-ahead (45 m), so the lane promises 14 m/s, 4 more than the own lane.
    net = 2.0 + (15.0 - 11.75) + 15.0 ** 2 / 6.0 - 9.5 ** 2 / 9.0
    assert choose([OWN_LEADER, BESIDE_RIGHT, (net + 5.0 + 0.3, 1, 14.0)]) == Primitive.LEFT
    assert choose([OWN_LEADER, BESIDE_RIGHT, (net + 5.0 - 0.3, 1, 14.0)]) != Primitive.LEFT


def test_it_changes_lane_only_for_a_faster_lane() -> None:
    # a left leader at 11.9 m/s promises 1.9 m/s more: below the 2 m/s gain; at 12.1 the lane is worth it
    assert choose([OWN_LEADER, BESIDE_RIGHT, (45.0, 1, 11.9)]) != Primitive.LEFT
    assert choose([OWN_LEADER, BESIDE_RIGHT, (45.0, 1, 12.1)]) == Primitive.LEFT
    # Not held back (own leader beyond the 3-s look-ahead: 50 m net > 45 m), so it stays in lane,
    # though the empty left lane promises the limit. It follows: accelerating would end the interval
    # 50 + 7.75 - 16.1 m behind that leader braking at 4.5, too close to stop from 17 m/s (48.2 m)
    # with 2 m left (the leader stops in 6.25 m), so it keeps.
    assert choose([(55.0, 0, 10.0), BESIDE_RIGHT]) == Primitive.KEEP


def test_a_cut_in_is_a_leader_of_the_egos_lane() -> None:
    # A car on the left, 12 m ahead at the ego's speed, moving right at 0.8 m/s and 0.5 m right of its
    # lane's centre (its lane index not yet switched): with 7 m of net gap the ego must brake.
    cut_in = (12.0, 1, 15.0, -0.5, -0.8)
    assert choose([cut_in, BESIDE_RIGHT]) == Primitive.DECELERATE
    # the same car holding its lane leaves the ego's lane empty: accelerate
    assert choose([(12.0, 1, 15.0, 0.0, 0.0), BESIDE_RIGHT]) == Primitive.ACCELERATE


def test_occupied_lanes_before_and_after_the_lane_index_switches() -> None:
    seen = LAYOUT.decode(make_obs(EGO_SPEED, [(30.0, 1, 15.0, -0.5, -0.8),  # heading right, not yet switched
                                              (50.0, 0, 15.0, 0.8, -0.8),  # switched into the ego's lane from the left
                                              (70.0, -1, 15.0, 0.0, 0.05)]))  # drifting: too slow to count
    occupies = occupied_lanes(seen, lateral_speed_mps=0.1)
    order = np.argsort(seen.dx_m[:3])
    assert occupies[:3][order].tolist() == [[False, True, True], [False, True, True], [True, False, False]]
    assert not occupies[3:].any()  # empty slots occupy nothing


def test_it_waits_between_lane_changes() -> None:
    policy = PrimitiveReferencePolicy(CFG, PrimitiveReferenceParams(cooldown_decisions=2))
    road = [OWN_LEADER, BESIDE_RIGHT]
    assert [choose(road, policy) for _ in range(4)] == [Primitive.LEFT, Primitive.DECELERATE, Primitive.DECELERATE,
                                                         Primitive.LEFT]
    policy.reset()
    assert choose(road, policy) == Primitive.LEFT


def test_bad_settings_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="invalid follower_brake_mps2=0: a positive number"):
        PrimitiveReferenceParams(follower_brake_mps2=0)
    with pytest.raises(ValueError, match="invalid look_ahead_s=-1: a non-negative number"):
        PrimitiveReferenceParams(look_ahead_s=-1)
