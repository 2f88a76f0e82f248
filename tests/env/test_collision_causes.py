"""Every collided exit gets one cause (docs/design.md, "Exits"): the precedence and the window
on hand-made records and snapshots, then each cause forced in a scripted SUMO episode.

In the scripted episodes the test stages the crash through SUMO itself: it inserts an HDV
("hdv_staged") at a chosen place next to, ahead of or behind av_0 on a cleared stretch of
road, then drives av_0 (its actions) and the staged HDV (lane change, speed with SUMO's
checks off) into the collision. The expected cause follows from the script, not from the
code under test, and the SUMO record must name the vehicles the script put in front and
behind.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import pytest

import uamp
from uamp.env.collisions import CAUSE_WINDOW_DECISIONS, collision_cause
from uamp.env.trips import TripRecorder
from uamp.metrics import COLLISION_CAUSES
from uamp.primitives import Primitive
from uamp.scenarios.build import ROUTE_ID
from uamp.sim.highway import CollisionRecord, Snapshot


# -- the rule on hand-made records -------------------------------------------------------------
def _snap(t: float, lanes: dict[str, int]) -> Snapshot:
    ids = list(lanes)
    n = len(ids)
    return Snapshot(t, ids, np.zeros(n), np.array([lanes[v] for v in ids]), np.zeros(n), np.zeros(n),
                    np.array([v.startswith("av_") for v in ids]))


def _record(collider: str, victim: str, lane: int, t: float = 10.5) -> CollisionRecord:
    return CollisionRecord(t, collider, victim, "x", "y", 20.0, 10.0, "collision", f"highway_{lane}", 100.0)


@pytest.mark.parametrize("s1, s0, records, cause", [
    # nobody changed lane: the collider ran into the vehicle ahead, the victim was struck
    ({"av_0": 1, "hdv_1": 1}, {"av_0": 1, "hdv_1": 1}, [_record("av_0", "hdv_1", 1)], "rear-end"),
    ({"av_0": 1, "hdv_1": 1}, {"av_0": 1, "hdv_1": 1}, [_record("hdv_1", "av_0", 1)], "struck-from-behind"),
    # the AV changed lane during the collision interval (S0 shows its old lane) ...
    ({"av_0": 0, "hdv_1": 1}, {"av_0": 0, "hdv_1": 1}, [_record("av_0", "hdv_1", 1)], "own-lane-change"),
    # ... or during the interval before (S1 shows its old lane), struck or not
    ({"av_0": 0, "hdv_1": 1}, {"av_0": 1, "hdv_1": 1}, [_record("hdv_1", "av_0", 1)], "own-lane-change"),
    # the other vehicle changed into the AV's lane, during the interval or the one before
    ({"av_0": 1, "hdv_1": 2}, {"av_0": 1, "hdv_1": 2}, [_record("av_0", "hdv_1", 1)], "cut-in"),
    ({"av_0": 1, "hdv_1": 2}, {"av_0": 1, "hdv_1": 1}, [_record("hdv_1", "av_0", 1)], "cut-in"),
    # both changed: the AV's own lane change comes first
    ({"av_0": 0, "hdv_1": 2}, {"av_0": 1, "hdv_1": 1}, [_record("av_0", "hdv_1", 1)], "own-lane-change"),
    # a vehicle that was not on the road yet did not change lane
    ({"av_0": 1}, {"av_0": 1, "hdv_1": 1}, [_record("av_0", "hdv_1", 1)], "rear-end"),
    # another AV's lane change is a cut-in for this AV (and own-lane-change for that one)
    ({"av_0": 1, "av_1": 0}, {"av_0": 1, "av_1": 1}, [_record("av_0", "av_1", 1)], "cut-in"),
])
def test_precedence_and_window_on_hand_made_records(s1, s0, records, cause):
    recent = [_snap(8.0, s1), _snap(9.0, s0)]
    assert collision_cause("av_0", records, recent) == cause
    assert collision_cause("av_0", records, recent[::-1]) == cause  # the window's order does not matter


def test_a_lane_change_before_the_window_is_not_a_cause():
    # hdv_1 cut in three decisions ago: S1 and S0 both show it in the AV's lane already
    assert CAUSE_WINDOW_DECISIONS == 2
    recent = [_snap(8.0, {"av_0": 1, "hdv_1": 1}), _snap(9.0, {"av_0": 1, "hdv_1": 1})]
    assert collision_cause("av_0", [_record("av_0", "hdv_1", 1)], recent) == "rear-end"


def test_only_the_first_step_with_the_av_counts_and_a_missing_record_is_an_error():
    recent = [_snap(9.0, {"av_0": 1, "hdv_1": 1, "hdv_2": 1})]
    later = [_record("hdv_2", "av_0", 1, t=10.5), _record("av_0", "hdv_1", 1, t=10.6)]
    assert collision_cause("av_0", later, recent) == "struck-from-behind"
    # two records of one step: hit from behind and running into the leader at once
    same_step = [_record("hdv_2", "av_0", 1, t=10.5), _record("av_0", "hdv_1", 1, t=10.5)]
    assert collision_cause("av_0", same_step, recent) == "rear-end"
    with pytest.raises(ValueError, match="no collision record names 'av_0'"):
        collision_cause("av_0", [_record("hdv_2", "hdv_1", 1)], recent)


def test_a_record_names_its_lane_index():
    assert _record("a", "b", 3).lane == 3
    assert CollisionRecord(0.0, "a", "b", "", "", 0.0, 0.0, "side", "my_edge_0", 0.0).lane == 0


# -- each cause forced in SUMO -----------------------------------------------------------------
STAGED = "hdv_staged"
Command = Callable[[Any, dict], None]
"""(SUMO api, staging state) -> None: what the test makes the staged HDV do at one decision"""


def _free_of_others(api, x_m: float, margin_m: float) -> bool:
    """No other AV within ``margin_m`` of av_0 (HDVs there are removed)."""
    return all(abs(api.vehicle.getLanePosition(v) - x_m) >= margin_m
               for v in api.vehicle.getIDList() if v.startswith("av_") and v != "av_0")


Action = Callable[[dict], int]
"""staging state -> av_0's action"""


def staged_crash(env, episode_runner, *, beside: bool, offset_m: float,
                 script: dict[int, tuple[Action | None, Command | None]]):
    """Run one episode in which, at av_0's first decision past 40 m, every HDV within 40 m of
    it is removed and ``hdv_staged`` is inserted ``offset_m`` ahead of it (front to front,
    negative: behind), in the other lane if ``beside``, at av_0's speed. ``script[k]`` is what
    happens ``k`` decisions later: av_0's action (None: keep; a function of the staging state)
    and a SUMO command for the staged HDV. Returns (episode, staging state, SUMO's collision records)."""
    st: dict[str, Any] = {}
    records: list[CollisionRecord] = []

    def watch(env, obs, infos) -> None:
        advance = env._sim.advance

        def recording(n, watch=None):
            events = advance(n, watch)
            records.extend(events.collisions)
            return events
        env._sim.advance = recording

    def before(env, t: int) -> None:
        api = env._sim.api
        if "t0" not in st:
            if "av_0" not in env.agents:
                return
            x, lane = api.vehicle.getLanePosition("av_0"), api.vehicle.getLaneIndex("av_0")
            if x < 40.0 or not _free_of_others(api, x, 60.0):
                return
            other = lane + 1 if lane + 1 < env.config.scenario.lanes else lane - 1
            target = other if beside else lane
            for v in api.vehicle.getIDList():
                if v.startswith("hdv_") and abs(api.vehicle.getLanePosition(v) - x) < 40.0:
                    api.vehicle.remove(v)
            speed = api.vehicle.getSpeed("av_0")
            vtype = next(d.vtype for d in env.demand if not d.is_av)
            # inserted in the next step, when av_0 will have moved speed x step
            api.vehicle.add(STAGED, ROUTE_ID, typeID=vtype, depart="now", departLane=str(target),
                            departPos=f"{x + speed * env.config.step_length_s + offset_m:.2f}",
                            departSpeed=f"{speed:.2f}")
            st.update(t0=t, lane=lane, other=other, speed=speed)
            return
        command = script.get(t - st["t0"], (None, None))[1]
        if command is not None and STAGED in api.vehicle.getIDList():
            command(api, st)

    def policy(agent: str, info: dict, t: int) -> int:
        if agent == "av_0" and "t0" in st:
            action = script.get(t - st["t0"], (None, None))[0]
            if action is not None:
                return action(st)
        return Primitive.KEEP

    ep = episode_runner(env, policy, before_step=before, after_reset=watch)
    return ep, st, records


def hold(api, st) -> None:
    """The staged HDV at av_0's speed with SUMO's checks off (it neither speeds up nor yields)."""
    api.vehicle.setSpeedMode(STAGED, 32)
    api.vehicle.setLaneChangeMode(STAGED, 0)
    api.vehicle.setSpeed(STAGED, st["speed"])


def stop(api, st) -> None:
    api.vehicle.setSpeedMode(STAGED, 32)
    api.vehicle.setSpeed(STAGED, 0.0)  # checks off: it stands at once


def cut_in(api, st) -> None:
    hold(api, st)
    api.vehicle.changeLane(STAGED, st["lane"], 1.0)


def rush(api, st) -> None:
    api.vehicle.setSpeedMode(STAGED, 32)
    api.vehicle.setSpeed(STAGED, st["speed"] + 15.0)


def towards(st) -> int:
    """av_0's lane change towards the staged HDV's lane (lane index + 1 is left)."""
    return int(Primitive.LEFT if st["other"] == st["lane"] + 1 else Primitive.RIGHT)


CASES = {
    # id: (lanes, beside, offset_m, script, expected cause, crash decision after staging, (collider, victim))
    "rear-end": (1, False, 25.0, {1: (None, stop)}, "rear-end", (1, 2), ("av_0", STAGED)),
    "struck-from-behind": (1, False, -25.0, {1: (None, rush)}, "struck-from-behind", (1, 2), (STAGED, "av_0")),
    # av_0 changes lane onto the staged HDV beside it: the crash is in the change's interval
    "own-lane-change (during)": (2, True, 1.0, {1: (towards, hold)}, "own-lane-change", (1, 1), None),
    # av_0 changes lane behind the staged HDV, which stops a decision later: the crash is in
    # the interval right after the change, and av_0 runs into it (SUMO: a rear-end)
    "own-lane-change (right after)": (2, True, 15.0, {1: (towards, hold), 2: (None, stop)}, "own-lane-change",
                                      (2, 2), ("av_0", STAGED)),
    # the same a decision later: the change is outside the window, so it is a plain rear-end
    "rear-end after an old lane change": (2, True, 15.0, {1: (towards, hold), 2: (None, hold), 3: (None, stop)},
                                          "rear-end", (3, 3), ("av_0", STAGED)),
    # the staged HDV changes into av_0's lane onto it
    "cut-in (during)": (2, True, 3.0, {1: (None, cut_in)}, "cut-in", (1, 1), None),
    # the staged HDV changes in 15 m ahead, and stops a decision later
    "cut-in (just before)": (2, True, 15.0, {1: (None, cut_in), 2: (None, stop)}, "cut-in", (2, 2),
                             ("av_0", STAGED)),
    "rear-end after an old cut-in": (2, True, 15.0, {1: (None, cut_in), 2: (None, hold), 3: (None, stop)},
                                     "rear-end", (3, 3), ("av_0", STAGED)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_each_cause_forced_in_a_scripted_episode(case, small, episode_runner):
    lanes, beside, offset_m, script, cause, (first, last), roles = CASES[case]
    # The scripts time their crashes in decisions for lane changes that happen at once (a staged
    # HDV's 4 s lane change switches lanes 2 s in): the causes are classified on the lane
    # index either way.
    env = uamp.make_env("3lane", seed=1, lanes=lanes, lane_change_duration_s=0.0, **small)
    try:
        ep, st, records = staged_crash(env, episode_runner, beside=beside, offset_m=offset_m, script=script)
    finally:
        env.close()
    assert "t0" in st, "the crash could not be staged"
    assert ep.exit_of("av_0") == "collided", f"{case}: av_0 {ep.exit_of('av_0')}"
    (t_hit, _), = ep.exits["av_0"]
    assert first <= t_hit - st["t0"] <= last, f"{case}: crash {t_hit - st['t0']} decisions after staging"
    info = ep.steps[t_hit][4]["av_0"]
    assert info["collision_cause"] == cause and info["trip"]["collision_cause"] == cause
    # SUMO's record names the vehicles the script put behind and in front
    mine = [r for r in records if "av_0" in (r.collider, r.victim)]
    assert mine and {mine[0].collider, mine[0].victim} == {"av_0", STAGED}
    if roles is not None:
        assert (mine[0].collider, mine[0].victim) == roles
    # every other collided exit of the episode has a cause too, and only those
    for agent, [(t, exit_)] in ep.exits.items():
        assert (ep.steps[t][4][agent].get("collision_cause") in COLLISION_CAUSES) == (exit_ == "collided")
        assert ("collision_cause" in ep.steps[t][4][agent]) == (exit_ == "collided")
    # the trip record carries the cause
    recorder = TripRecorder()
    recorder.reset(ep.reset_infos)
    for actions, step in zip(ep.actions, ep.steps):
        recorder.step(list(actions), step[4])
    trip = next(t for t in recorder.trips() if t.agent == "av_0")
    assert trip.exit == "collided" and trip.collision_cause == cause



def test_f_sees_a_staged_4s_cut_in_crash_when_sumo_does(small, episode_runner):
    """Under 4 s lane changes (0.8 m/s sideways) the staged HDV, 3 m ahead beside av_0, starts
    changing into av_0's lane at staging + 1. SUMO counts the collision once the bodies overlap
    sideways, 1.4 m in (docs/design.md, 'Counterfactual transition model'): 1.75 s in, in the
    interval of the decision at staging + 2. f (uamp/algos/counterfactual.py) must agree from the
    observations alone: at staging + 2 the HDV shows ~0.8 m in, moving in, and the lane change
    under way reaches av_0 within one interval whatever its longitudinal intent; at staging + 1
    it is still on its centre line, so even a sampled lane change towards av_0 reaches it only
    within 2 s."""
    from uamp.algos.counterfactual import counterfactual_transition, transition_kwargs
    from uamp.env import features as F

    def slow_cut_in(api, st) -> None:
        hold(api, st)
        api.vehicle.changeLane(STAGED, st["lane"], 10.0)

    env = uamp.make_env("3lane", seed=1, lanes=2, **small)
    try:
        ep, st, records = staged_crash(env, episode_runner, beside=True, offset_m=3.0,
                                       script={1: (None, slow_cut_in)})
    finally:
        env.close()
    assert env.config.scenario.lane_change_duration_s == 4.0 and env.config.lateral_obs
    assert "t0" in st, "the crash could not be staged"
    t0 = st["t0"]
    assert ep.exit_of("av_0") == "collided"
    (t_hit, _), = ep.exits["av_0"]
    assert t_hit == t0 + 2  # the step taken at the decision two after staging
    mine = [r for r in records if "av_0" in (r.collider, r.victim)]
    assert {mine[0].collider, mine[0].victim} == {"av_0", STAGED}
    assert ep.steps[t_hit][4]["av_0"]["collision_cause"] == "cut-in"

    kw = transition_kwargs(env.config)
    layout = F.ObservationLayout.for_env(env.config)
    k = env.config.max_neighbors
    toward = Primitive.LEFT if st["lane"] > st["other"] else Primitive.RIGHT

    def f_crash(t: int, intent: int, **extra) -> bool:
        """f's crash flag from av_0's observation at the decision of step ``t``, every HDV keeping
        but the staged one, which has ``intent``; av_0 keeps, as the script has it."""
        obs, info = ep.steps[t - 1][0]["av_0"], ep.steps[t - 1][4]["av_0"]
        slot = info["neighbor_ids"].index(STAGED)
        side = layout.decode(obs[None])
        joint = np.zeros((1, 1, k), dtype=np.int64)
        joint[0, 0, slot] = intent
        crash = counterfactual_transition(obs[None], np.array([Primitive.KEEP]), joint, **{**kw, **extra}).crash
        return bool(crash[0, 0]), float(side.dlat_m[0, slot]), float(side.vlat_mps[0, slot])

    crash, dlat, vlat = f_crash(t0 + 2, Primitive.KEEP)
    towards_ego = 1.0 if toward == Primitive.LEFT else -1.0
    assert 0.6 <= dlat * towards_ego <= 1.0 and vlat * towards_ego == pytest.approx(0.8, abs=0.05)
    assert crash and f_crash(t0 + 2, Primitive.DECELERATE)[0]
    crash, dlat, vlat = f_crash(t0 + 1, toward)
    assert abs(dlat) < 0.05 and abs(vlat) < 0.05  # the command comes before this step: not yet moving
    assert not crash and not f_crash(t0 + 1, Primitive.KEEP)[0]
    assert f_crash(t0 + 1, toward, horizon_s=2.0)[0]
