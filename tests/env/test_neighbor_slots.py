"""Which vehicle sits in which neighbour slot (uamp/env/features.py, select_slots;
docs/design.md, "Observation"): the role slots on hand-placed traffic, and over real
episodes against the positions SUMO reports (road_view), for both neighbour orders."""

from __future__ import annotations

import math

import numpy as np
import pytest

import uamp
from uamp.config import ROLE_SLOTS, ConfigError
from uamp.env import features as F
from uamp.scenarios.build import LANE_WIDTH_M

R_M = 100.0


def _slots(vehicles: dict[str, tuple[float, int]], ego: str, *, k: int, lanes: int, order: str) -> list[str]:
    """The ids in each slot of ``ego`` among ``vehicles`` (id -> (x [m], SUMO lane)), '' = empty."""
    ids = list(vehicles)
    x = np.array([vehicles[v][0] for v in ids])
    lane = np.array([vehicles[v][1] for v in ids])
    hood = F.neighborhood(x, lane, np.full(len(ids), 15.0), np.array([ids.index(ego)]), radius_m=R_M, k=k,
                          lanes=lanes, neighbor_order=order)
    return [ids[r] if r >= 0 else "" for r in hood.rows[0]]


# Ego on the middle lane (1) of three, at x = 500 m; lane 2 is to its left, lane 0 to its right.
TRAFFIC = {
    "ego": (500.0, 1),
    "ahead_30": (530.0, 1), "ahead_60": (560.0, 1), "behind_20": (480.0, 1), "behind_95": (405.0, 1),
    "left_ahead_5": (505.0, 2), "left_level": (500.0, 2),  # dx = 0 counts as behind: a follower
    "right_ahead_90": (590.0, 0), "right_behind_50": (450.0, 0), "right_ahead_120": (620.0, 0),  # beyond R
}


def test_role_slots_hand_placed() -> None:
    assert ROLE_SLOTS == ("leader", "follower", "left_leader", "left_follower", "right_leader", "right_follower")
    assert dict(F.ROLE_SLOT) == {role: i for i, role in enumerate(ROLE_SLOTS)}
    slots = _slots(TRAFFIC, "ego", k=8, lanes=3, order="roles")
    assert slots == ["ahead_30", "behind_20", "left_ahead_5", "left_level", "right_ahead_90", "right_behind_50",
                     "ahead_60", "behind_95"]  # then the rest nearest-first: 60 m, 95 m
    # Wave 1's order: the nearest eight by Euclidean distance (3.2, 5.9, 20, 30, 50.1, 60, 90.06, 95 m).
    assert _slots(TRAFFIC, "ego", k=8, lanes=3, order="nearest") == [
        "left_level", "left_ahead_5", "behind_20", "ahead_30", "right_behind_50", "ahead_60", "right_ahead_90",
        "behind_95"]
    # Six slots: the roles only. Twelve: every vehicle within R, the roles first.
    assert _slots(TRAFFIC, "ego", k=6, lanes=3, order="roles") == slots[:6]
    assert _slots(TRAFFIC, "ego", k=12, lanes=3, order="roles") == slots + ["", "", "", ""]


def test_missing_lanes_and_far_vehicles_leave_their_role_empty() -> None:
    # On the leftmost lane there is no left lane: both left roles stay empty, not refilled by others.
    top = {"ego": (500.0, 2), "ahead": (540.0, 2), "right_behind": (490.0, 1), "two_right": (510.0, 0)}
    assert _slots(top, "ego", k=8, lanes=3, order="roles") == ["ahead", "", "", "", "", "right_behind",
                                                                 "two_right", ""]
    # On lane 0 there is no right lane.
    bottom = {"ego": (500.0, 0), "left_ahead": (520.0, 1), "behind": (470.0, 0)}
    assert _slots(bottom, "ego", k=6, lanes=3, order="roles") == ["", "behind", "left_ahead", "", "", ""]
    # A leader beyond the perception radius is no leader (it still sets the time to collision).
    far = {"ego": (500.0, 0), "far_leader": (650.0, 0)}
    assert _slots(far, "ego", k=6, lanes=1, order="roles") == [""] * 6
    x, lane, speed = np.array([500.0, 650.0]), np.array([0, 0]), np.array([20.0, 10.0])
    hood = F.neighborhood(x, lane, speed, np.array([0]), radius_m=R_M, k=6, lanes=1)
    assert hood.ttc_s[0] == pytest.approx((150.0 - 5.0) / 10.0)
    # Two vehicles level with each other (a tie): the first in the snapshot takes the role.
    tie = {"ego": (500.0, 1), "a": (520.0, 2), "b": (520.0, 2)}
    assert _slots(tie, "ego", k=7, lanes=3, order="roles")[2::4] == ["a", "b"]


def test_roles_need_six_slots() -> None:
    with pytest.raises(ConfigError, match=r"invalid max_neighbors=5: at least 6 with neighbor_order='roles' "
                                          r"\(one slot per role: leader, follower, left_leader"):
        uamp.make_env("3lane", max_neighbors=5)
    assert uamp.make_env("3lane", max_neighbors=5, neighbor_order="nearest").config.max_neighbors == 5
    with pytest.raises(ConfigError, match=r"invalid neighbor_order='by_distance': 'roles' or 'nearest'"):
        uamp.make_env("3lane", neighbor_order="by_distance")
    with pytest.raises(ValueError, match=r"invalid k=4: at least 6 slots with neighbor_order='roles'"):
        F.select_slots(np.zeros((1, 3)), np.zeros((1, 3)), np.ones((1, 3)), 4, "roles")


def _expected_slots(view: dict, agent: str, k: int, order: str) -> list[str]:
    """Slot ids of ``agent`` worked out from the decision snapshot, one vehicle at a time."""
    me = view["ids"].index(agent)
    x0, lane0 = float(view["x_m"][me]), int(view["lane"][me])
    others = []
    for vid, x, lane in zip(view["ids"], view["x_m"].tolist(), view["lane"].tolist()):
        dist = math.hypot(x - x0, (lane - lane0) * LANE_WIDTH_M)
        if vid != agent and dist <= R_M:
            others.append((dist, vid, x - x0, lane - lane0))
    nearest_first = [o[1] for o in sorted(others, key=lambda o: o[0])]  # sorted() is stable
    if order == "nearest":
        return (nearest_first + [""] * k)[:k]
    roles = []
    for lane_offset, ahead in ((0, True), (0, False), (1, True), (1, False), (-1, True), (-1, False)):
        fits = [o for o in others if o[3] == lane_offset and ((o[2] > 0) if ahead else (o[2] <= 0))]
        roles.append(min(fits, key=lambda o: o[0])[1] if fits else "")
    rest = [v for v in nearest_first if v not in roles]
    return roles + (rest + [""] * k)[:k - len(ROLE_SLOTS)]


@pytest.mark.parametrize("order", ["roles", "nearest"])
def test_slots_over_a_real_episode_match_the_snapshot(order: str, small, episode_runner, random_policy):
    """Every observation of a 3-lane episode (dense traffic, lane changes): the leader in the
    ego's lane -- the nearest vehicle ahead in its lane within R, read from road_view -- is
    always in slot 0, and every other slot holds what its role (or wave 1's distance order) says;
    the observation's slot 0 holds that leader's dx and speed."""
    env = uamp.make_env("3lane", seed=3, density_vph=3600, neighbor_order=order,
                        **{**small, "length_m": 600.0, "num_avs": 5})
    k = env.config.max_neighbors
    tally = {"observations": 0, "leaders": 0, "crowded_out_of_nearest": 0}

    def check(env, obs: dict, infos: dict) -> None:
        view = env.road_view()
        for agent, info in infos.items():
            if "neighbor_ids" not in info or agent not in view["ids"]:
                continue  # left the road this step: its last observation was checked when it was made
            want = _expected_slots(view, agent, k, order)
            assert list(info["neighbor_ids"]) == want, (agent, view["time_s"])
            me = view["ids"].index(agent)
            leader = want[0] if order == "roles" else next(
                (v for v in want if v and view["lane"][view["ids"].index(v)] == view["lane"][me]
                 and view["x_m"][view["ids"].index(v)] > view["x_m"][me]), "")
            if order == "roles" and leader:
                i = view["ids"].index(leader)
                block = obs[agent][len(F.EGO_FEATURES):].reshape(k, len(F.NEIGHBOR_FEATURES))[0]
                assert block[F.NEIGHBOR_COLUMN["dx"]] * R_M == pytest.approx(view["x_m"][i] - view["x_m"][me],
                                                                               abs=1e-4)
                assert block[F.NEIGHBOR_COLUMN["dlane"]] == 0.0
                v_lim = env.config.scenario.speed_limit_mps
                assert block[F.NEIGHBOR_COLUMN["dspeed"]] * v_lim == pytest.approx(
                    view["speed_mps"][i] - view["speed_mps"][me], abs=1e-4)
            tally["observations"] += 1
            tally["leaders"] += bool(leader)
            tally["crowded_out_of_nearest"] += bool(leader) and leader not in _expected_slots(view, agent, k,
                                                                                            "nearest")

    explore = random_policy(3)  # every third decision random (lane changes included), else keep
    try:
        episode_runner(env, lambda a, info, t: explore(a, info, t) if t % 3 == 0 else 0, after_reset=check,
                       after_step=lambda env, t, out: check(env, out[0], out[4]))
    finally:
        env.close()
    # Measured: 131 observations, 120 with a leader within R (roles), of which 16 had their
    # leader crowded out of the nearest eight (what the role slots are for).
    assert tally["observations"] > 100 and tally["leaders"] > 50, tally
    if order == "roles":
        assert tally["crowded_out_of_nearest"] >= 5, tally
