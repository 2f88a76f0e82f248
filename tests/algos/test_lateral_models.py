"""What the models make of the lateral features: P-DRL's physics predicts a lane change
under way, and f's successors carry the lateral features (its assumption 10). Hand-built
observations on 3 lanes, 20 m/s, R = 100 m, K = 8."""

from __future__ import annotations

import numpy as np
import pytest

from uamp.algos.counterfactual import counterfactual_transition, transition_kwargs
from uamp.algos.physics_prediction import predicted_labels
from uamp.config import EnvConfig, ScenarioConfig
from uamp.env import features as F
from uamp.primitives import Primitive

CFG = EnvConfig(scenario=ScenarioConfig(speed_limit_mps=20.0), lateral_obs=True)
K = CFG.max_neighbors
LAYOUT = F.ObservationLayout.for_env(CFG)


def observe(dlat_m: float, vlat_mps: float, blinker: int, hdv_lane: int = 0) -> np.ndarray:
    """Ego at 15 m/s one lane left of an HDV on ``hdv_lane``, 40 m ahead, at 15 m/s, with the given
    lateral offset, lateral speed and blinker; the other slots empty."""
    present = np.zeros((1, K), bool)
    present[0, 0] = True
    z = np.zeros((1, K))
    one = lambda v: np.where(present, v, 0.0)  # noqa: E731
    return LAYOUT.encode(ego_speed_mps=np.array([15.0]), ego_accel_mps2=np.array([0.0]), ego_lane=np.array([hdv_lane + 1]),
                         density=np.array([0.1]), present=present, dx_m=one(40.0), dlane=one(-1).astype(int),
                         dspeed_mps=z, daccel_mps2=z, lane=np.full((1, K), hdv_lane), is_av=np.zeros((1, K), bool),
                         dlat_m=one(dlat_m), vlat_mps=one(vlat_mps), blinker=one(blinker).astype(int))


def test_physics_predicts_a_lane_change_under_way_and_only_that():
    # 1.0 m left of its centre, moving left at 0.8 m/s: 1.8 m after one second, past the
    # 1.6 m where SUMO switches its lane index -> left.
    assert predicted_labels(observe(1.0, 0.8, 1), CFG)[0, 0] == Primitive.LEFT
    # The same offset but 0.4 m/s: 1.4 m after one second, still on its lane.
    assert predicted_labels(observe(1.0, 0.4, 1), CFG)[0, 0] != Primitive.LEFT
    # Moving back to its centre (the second half of a change that switched already): no change.
    assert predicted_labels(observe(1.0, -0.8, -1), CFG)[0, 0] not in (Primitive.LEFT, Primitive.RIGHT)
    # Right: -1.2 m moving right at 0.8 m/s reaches -2.0 m.
    assert predicted_labels(observe(-1.2, -0.8, -1), CFG)[0, 0] == Primitive.RIGHT


def successors(obs: np.ndarray, intents: list[int], ego: int = Primitive.KEEP, **kw) -> tuple:
    """f's successors of ``obs`` for each intent of slot 0 (one sample each): decoded
    observations, the slot the HDV ended in (-1: gone) and the crash flags."""
    joint = np.zeros((1, len(intents), K), dtype=np.int64)
    joint[0, :, 0] = intents
    cf = counterfactual_transition(obs, np.array([ego]), joint, **{**transition_kwargs(CFG), **kw})
    where = [int(np.flatnonzero(cf.source_slot[0, i] == 0)[0]) if (cf.source_slot[0, i] == 0).any() else -1
             for i in range(len(intents))]
    return LAYOUT.decode(cf.obs[0]), where, cf.crash[0]


def test_f_moves_a_lane_change_under_way_at_its_speed_and_switches_the_lane_halfway():
    # Lane 1, 1.0 m left of its centre, moving left at 0.8 m/s, blinker left (the first half of a
    # left change). Keep (longitudinal keep: the lateral motion goes on) and left: 1.8 m after 1 s,
    # past the 1.6 m of half a lane, so on lane 2 at 1.8 - 3.2 = -1.4 m, still moving, blinker on.
    # Right reverses it at 0.8 m/s: back to 0.2 m, on lane 1, blinker right.
    succ, slot, _ = successors(observe(1.0, 0.8, 1, hdv_lane=1), [Primitive.KEEP, Primitive.LEFT, Primitive.RIGHT])
    for i in (0, 1):
        assert succ.lane[i, slot[i]] == 2 and succ.dlat_m[i, slot[i]] == pytest.approx(-1.4, abs=1e-5)
        assert succ.vlat_mps[i, slot[i]] == pytest.approx(0.8, abs=1e-6) and succ.blinker[i, slot[i]] == 1
    assert succ.lane[2, slot[2]] == 1 and succ.dlat_m[2, slot[2]] == pytest.approx(0.2, abs=1e-5)
    assert succ.vlat_mps[2, slot[2]] == pytest.approx(-0.8, abs=1e-6) and succ.blinker[2, slot[2]] == -1
    assert LAYOUT.decode(observe(1.0, 0.8, 1)).dlat_m[0, 0] == pytest.approx(1.0, abs=1e-6)


def test_f_starts_a_lane_change_from_rest_and_ends_it_on_the_new_centre_line():
    # On its centre, no lateral motion. Keep holds it; left starts a change at 3.2 m / 4 s = 0.8 m/s:
    # 0.8 m after 1 s (lane 0); 2.4 m after 3 s (lane 1, at -0.8 m); done after 4 s (lane 1's
    # centre, lateral speed 0, blinker off) and still there after 5 s.
    for horizon, lane, dlat, vlat, blinker in ((1.0, 0, 0.8, 0.8, 1), (3.0, 1, -0.8, 0.8, 1),
                                               (5.0, 1, 0.0, 0.0, 0)):
        succ, slot, _ = successors(observe(0.0, 0.0, 0), [Primitive.KEEP, Primitive.LEFT], horizon_s=horizon)
        assert succ.lane[0, slot[0]] == 0 and succ.dlat_m[0, slot[0]] == 0.0 and succ.blinker[0, slot[0]] == 0
        assert succ.vlat_mps[0, slot[0]] == 0.0
        assert succ.lane[1, slot[1]] == lane and succ.dlat_m[1, slot[1]] == pytest.approx(dlat, abs=1e-5)
        assert succ.vlat_mps[1, slot[1]] == pytest.approx(vlat, abs=1e-6) and succ.blinker[1, slot[1]] == blinker
    # No lane right of lane 0: a sampled right is no lane change, so nothing moves sideways. But on
    # lane 0, as on lane 1, a right reverses a left change in its first half: it heads back to its
    # own centre line, which is there (0.2 m after 1 s), whatever the lane index.
    succ, slot, _ = successors(observe(0.0, 0.0, 0), [Primitive.RIGHT])
    assert succ.lane[0, slot[0]] == 0 and succ.dlat_m[0, slot[0]] == 0.0 and succ.vlat_mps[0, slot[0]] == 0.0
    succ, slot, _ = successors(observe(1.0, 0.8, 1), [Primitive.RIGHT])
    assert succ.lane[0, slot[0]] == 0 and succ.dlat_m[0, slot[0]] == pytest.approx(0.2, abs=1e-5)
    assert succ.vlat_mps[0, slot[0]] == pytest.approx(-0.8, abs=1e-6) and succ.blinker[0, slot[0]] == -1
    # A change under way faster than 0.8 m/s keeps its speed when sampled: 0.2 + 1.2 = 1.4 m.
    succ, slot, _ = successors(observe(0.2, 1.2, 1), [Primitive.LEFT])
    assert succ.lane[0, slot[0]] == 0 and succ.dlat_m[0, slot[0]] == pytest.approx(1.4, abs=1e-5)
    assert succ.vlat_mps[0, slot[0]] == pytest.approx(1.2, abs=1e-6)


def test_f_does_not_move_an_av_neighbour_sideways():
    # An AV's lane change ends within its decision, so f holds its offset and blinker and gives it
    # no lateral speed, whatever the observation says and whatever its slot's intent.
    obs = observe(1.0, 0.8, 1)
    LAYOUT.blocks(obs)[0, 0, F.NEIGHBOR_COLUMN["is_av"]] = 1.0
    succ, slot, _ = successors(obs, [Primitive.KEEP, Primitive.LEFT])
    for i in (0, 1):
        assert succ.is_av[i, slot[i]] and succ.lane[i, slot[i]] == 0
        assert succ.dlat_m[i, slot[i]] == pytest.approx(1.0, abs=1e-5) and succ.vlat_mps[i, slot[i]] == 0.0


def test_f_with_instantaneous_lane_changes_ends_them_on_the_new_centre_at_once():
    # Without a lane-change speed (SUMO's instantaneous changes) a sampled left is on lane 1's
    # centre after one interval, with no lateral speed and blinker off; keep holds the features.
    obs = observe(-0.9, -0.8, -1)
    succ, slot, _ = successors(obs, [Primitive.KEEP, Primitive.LEFT], lane_change_speed_mps=None)
    assert succ.lane[0, slot[0]] == 0 and succ.lane[1, slot[1]] == 1
    assert np.isclose(succ.dlat_m[0, slot[0]], -0.9, atol=1e-6) and np.isclose(succ.vlat_mps[0, slot[0]], -0.8, atol=1e-6)
    assert succ.blinker[0, slot[0]] == -1
    assert succ.dlat_m[1, slot[1]] == 0.0 and succ.vlat_mps[1, slot[1]] == 0.0 and succ.blinker[1, slot[1]] == 0
    assert LAYOUT.dim == 4 + 10 * K


def beside(dlat_m: float, vlat_mps: float, blinker: int, dx_m: float = 2.0) -> np.ndarray:
    """Ego on lane 2 at 15 m/s; one HDV on lane 1, ``dx_m`` ahead (front bumpers), at 15 m/s."""
    obs = observe(dlat_m, vlat_mps, blinker, hdv_lane=1)
    block = LAYOUT.blocks(obs)[0, 0]
    block[F.NEIGHBOR_COLUMN["dx"]] = dx_m / CFG.perception_radius_m
    return obs


def test_f_counts_a_cut_in_as_a_crash_only_once_the_bodies_overlap_sideways():
    # Alongside (2 m ahead), centres 3.2 m apart. Bodies 1.8 m wide touch when the HDV is 1.4 m
    # towards the ego, the rule SUMO applies (module docstring). From its centre a left at 0.8 m/s
    # gets there after 1.75 s: no crash within 1 s, a crash within 2 s.
    _, _, crash = successors(beside(0.0, 0.0, 0), [Primitive.KEEP, Primitive.LEFT])
    assert crash.tolist() == [False, False]
    _, _, crash = successors(beside(0.0, 0.0, 0), [Primitive.KEEP, Primitive.LEFT], horizon_s=2.0)
    assert crash.tolist() == [False, True]
    # 0.7 m over already, moving in at 0.8 m/s: the overlap starts after (1.4 - 0.7) / 0.8 = 0.875 s.
    # Its body already crosses the marking (0.7 + 0.9 = 1.6 m), which is not yet a crash: 0.6 s is.
    _, _, crash = successors(beside(0.7, 0.8, 1), [Primitive.KEEP, Primitive.RIGHT, Primitive.LEFT])
    assert crash.tolist() == [True, False, True]  # a sampled right reverses the manoeuvre
    _, _, crash = successors(beside(0.7, 0.8, 1), [Primitive.KEEP], horizon_s=0.8)
    assert crash.tolist() == [False]
    # The same lateral state 10 m ahead never overlaps the ego along the road.
    _, _, crash = successors(beside(0.7, 0.8, 1, dx_m=10.0), [Primitive.KEEP, Primitive.LEFT], horizon_s=3.0)
    assert crash.tolist() == [False, False]


def around(dx_m: float, dspeed_mps: float, hdv_lane: int, dlat_m: float, vlat_mps: float) -> np.ndarray:
    """Ego on lane 1 at 15 m/s; one HDV on ``hdv_lane``, ``dx_m`` ahead, ``dspeed_mps`` faster,
    with the given offset and lateral speed, blinker that way."""
    present = np.zeros((1, K), bool)
    present[0, 0] = True
    z = np.zeros((1, K))
    one = lambda v: np.where(present, v, 0.0)  # noqa: E731
    return LAYOUT.encode(ego_speed_mps=np.array([15.0]), ego_accel_mps2=np.array([0.0]), ego_lane=np.array([1]),
                         density=np.array([0.1]), present=present, dx_m=one(dx_m),
                         dlane=one(hdv_lane - 1).astype(int), dspeed_mps=one(dspeed_mps), daccel_mps2=z,
                         lane=one(hdv_lane).astype(int), is_av=np.zeros((1, K), bool), dlat_m=one(dlat_m),
                         vlat_mps=one(vlat_mps), blinker=one(np.sign(vlat_mps)).astype(int))


def test_a_follower_leaving_the_egos_lane_is_not_a_crash_but_one_cutting_in_from_behind_is():
    # 6 m behind in the ego's lane, 5 m/s faster, 1.0 m over to the left and moving on at 0.8 m/s:
    # after 0.75 s it is past 1.6 m (on lane 2) with its centre 1.6-1.8 m from the ego's while
    # dx = -6 + 5 t > -5: bodies that touch. But a follower brakes for the ego it follows, in SUMO
    # while it leaves the lane too, so f's open-loop follower running into it is no crash.
    _, _, crash = successors(around(-6.0, 5.0, 1, 1.0, 0.8), [Primitive.KEEP, Primitive.LEFT])
    assert crash.tolist() == [False, False]
    # The same vehicle on lane 2 moving into the ego's lane (-1.0 m, -0.8 m/s) is a cut-in from
    # behind: its centre is 3.2 - 1.0 - 0.8 t from the ego's, under 1.8 m after 0.5 s, at dx = -3.5 m.
    _, _, crash = successors(around(-6.0, 5.0, 2, -1.0, -0.8), [Primitive.KEEP, Primitive.RIGHT, Primitive.LEFT])
    assert crash.tolist() == [True, True, False]  # a sampled left reverses it


def test_f_needs_both_overlaps_at_the_same_time():
    # On lane 0, 2 m ahead and 10 m/s faster, 0.5 m over towards the ego and moving in at 0.8 m/s:
    # sideways it touches the ego after (1.4 - 0.5) / 0.8 = 1.125 s, but by then it is
    # 2 + 11.25 = 13.25 m ahead, past the ego's front: no crash within 2 s. 1 m ahead at the ego's
    # speed it is still alongside then: a crash.
    _, _, crash = successors(around(2.0, 10.0, 0, 0.5, 0.8), [Primitive.KEEP], horizon_s=2.0)
    assert crash.tolist() == [False]
    _, _, crash = successors(around(1.0, 0.0, 0, 0.5, 0.8), [Primitive.KEEP], horizon_s=2.0)
    assert crash.tolist() == [True]
