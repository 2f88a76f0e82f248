"""Every AV exit is classified exactly once, and crashes and jam teleports are never
successes (docs/design.md, 'Exits' and 'Options set explicitly')."""

from __future__ import annotations

import pytest

import uamp
from uamp.env import EXITS
from uamp.metrics import COLLISION_CAUSES
from uamp.primitives import Primitive



def _leader_of(api, veh_id: str, within_m: float) -> str | None:
    """Same-lane leader within ``within_m`` (libsumo gives ('', -1) for none, TraCI None)."""
    found = api.vehicle.getLeader(veh_id, within_m)
    if not found or not found[0]:
        return None
    return found[0]


def _assert_each_exit_once(env, ep) -> None:
    """Every possible AV left exactly once, with a known exit, and never came back."""
    assert ep.revived == []
    assert set(ep.exits) == set(env.possible_agents), f"AVs without an exit: {set(env.possible_agents) - set(ep.exits)}"
    for agent, seen in ep.exits.items():
        assert len(seen) == 1, f"{agent} exit recorded {len(seen)} times: {seen}"
        (t, exit_), = seen
        assert exit_ in EXITS
        _, rewards, terms, truncs, infos = ep.steps[t]
        assert terms[agent] == (exit_ != "timeout") and truncs[agent] == (exit_ == "timeout")
        assert infos[agent]["trip"]["exit"] == exit_
        # After its exit an AV gets no more rewards, observations or infos.
        for later in ep.steps[t + 1:]:
            assert all(agent not in d for d in later)


def test_av_driven_into_a_stopped_leader_collides_and_never_arrives(small, episode_runner):
    """A tiny situation: on one lane (so av_0 surely has a leader) av_0's leader is
    stopped, and av_0 always accelerates with SUMO's safety checks off, so it must
    rear-end it. The AVs behind keep their speed and may crash into the wreck."""
    env = uamp.make_env("3lane", seed=3, lanes=1, **small)
    state: dict[str, object] = {"leader": None}

    def stop_leader(env, t: int) -> None:
        api = env._sim.api  # libsumo: the test stages the situation through SUMO itself
        if state["leader"] is None and "av_0" in env.agents:
            leader = _leader_of(api, "av_0", 300.0)
            if leader is not None:
                api.vehicle.setLaneChangeMode(leader, 0)
                api.vehicle.setSpeed(leader, 0.0)
                state["leader"], state["t_stop"] = leader, t

    def after(env, t: int, out) -> None:
        if state["leader"] is not None and "av_0" in out[4] and out[4]["av_0"].get("exit") == "collided":
            # --collision.action remove: the leader left the road with av_0
            state["leader_still_on_road"] = env._sim is not None and state["leader"] in env._sim.api.vehicle.getIDList()

    try:
        ep = episode_runner(env, lambda a, info, t: Primitive.ACCELERATE if a == "av_0" else Primitive.KEEP,
                            before_step=stop_leader, after_step=after)
    finally:
        env.close()
    assert state["leader"] is not None and str(state["leader"]).startswith("hdv_")
    assert ep.exit_of("av_0") == "collided"
    (t_hit, _), = ep.exits["av_0"]
    assert t_hit - state["t_stop"] <= 12  # measured 6: the leader stops, av_0 holds ~20 m/s
    _, rewards, terms, truncs, infos = ep.steps[t_hit]
    info = infos["av_0"]
    assert info["rewards"]["collision"] == pytest.approx(-env.config.reward.collision)
    assert info["collision_cause"] == "rear-end"  # one lane: nothing changed lane, av_0 ran into it
    assert info["rewards"]["arrival"] == 0.0
    assert rewards["av_0"] == pytest.approx(sum(info["rewards"].values()))
    assert terms["av_0"] is True and truncs["av_0"] is False
    assert state.get("leader_still_on_road") is False
    _assert_each_exit_once(env, ep)


def test_jam_teleport_is_classified_teleported_never_a_success(small, episode_runner):
    """Held at 0 m/s by 'decelerate', an AV is jam-teleported by SUMO after
    time_to_teleport_s; its trip is over, never counted as arrived."""
    env = uamp.make_env("3lane", seed=0, time_to_teleport_s=3.0, **small)
    try:
        ep = episode_runner(env, lambda a, info, t: Primitive.DECELERATE)
    finally:
        env.close()
    _assert_each_exit_once(env, ep)
    assert {a: ep.exit_of(a) for a in env.possible_agents} == {a: "teleported" for a in env.possible_agents}
    for agent, [(t, _)] in ep.exits.items():
        terms = ep.steps[t][4][agent]["rewards"]
        assert terms["arrival"] == 0.0 and terms["collision"] == 0.0
        assert t >= 4 and ep.steps[t - 1][4][agent]["speed_mps"] == 0.0  # standing when SUMO gave up


def test_without_jam_teleports_stopped_avs_time_out(small, episode_runner):
    """The same stopped AVs with time_to_teleport_s=-1 (the default, docs/design.md,
    'Options set explicitly') stay on the road: no teleport, no arrival; they are
    truncated at the horizon."""
    env = uamp.make_env("3lane", seed=2, **small)
    assert env.config.time_to_teleport_s == -1
    try:
        ep = episode_runner(env, lambda a, info, t: Primitive.DECELERATE)
        horizon_s = env.config.scenario.horizon_s
        assert env.sim_time_s >= horizon_s
    finally:
        env.close()
    _assert_each_exit_once(env, ep)
    assert {ep.exit_of(a) for a in env.possible_agents} == {"timeout"}
    last_infos = ep.steps[-1][4]
    assert all(last_infos[a]["speed_mps"] == 0.0 for a in env.possible_agents)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_always_accelerating_at_high_density_crashes(seed, episode_runner):
    """With SUMO's checks off an AV that never brakes must crash into slower traffic
    at 1600 veh/h (measured: 1 to 7 of 10 AVs per seed, seeds 0-5)."""
    env = uamp.make_env("3lane", seed=seed, density_vph=1600, length_m=1000.0, num_avs=10,
                        warmup_s=20.0, av_window_s=60.0, max_episode_s=120.0)
    try:
        ep = episode_runner(env, lambda a, info, t: Primitive.ACCELERATE)
    finally:
        env.close()
    _assert_each_exit_once(env, ep)
    collided = [a for a in env.possible_agents if ep.exit_of(a) == "collided"]
    assert len(collided) >= 1
    for agent in collided:
        (t, _), = ep.exits[agent]
        assert ep.steps[t][4][agent]["rewards"]["collision"] == pytest.approx(-env.config.reward.collision)
        assert ep.steps[t][4][agent]["collision_cause"] in COLLISION_CAUSES  # one cause per collided exit
    for agent in env.possible_agents:
        if ep.exit_of(agent) != "collided":
            (t, _), = ep.exits[agent]
            assert "collision_cause" not in ep.steps[t][4][agent]
