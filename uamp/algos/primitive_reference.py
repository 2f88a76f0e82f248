"""The primitive reference ``primitive-ref``: the best fixed policy we could write in the
learners' own action space (docs/design.md, "The primitive reference").

It sees what a learned policy sees (one observation per decision, the perception radius, the
role slots) and chooses one of the same five 1-s primitives, so it tells how close those
primitives and that decision interval can come to SUMO's own driver (``idm``), which sees every
vehicle ahead at any distance, reacts every 0.1 s and brakes at up to 4.5 m/s^2. It is a
reference: it never counts as a learned method, and no learned method is flagged degenerate
against it.

Each decision, for every AV:

1. **Who is in which lane.** A vehicle occupies its own lane; one moving sideways faster than
   ``lateral_speed_mps`` also occupies the lane it is moving into (before its lane index
   switches) or out of (after), since during its 4-s manoeuvre it covers both. So a cut-in
   counts as a leader of the ego's lane as soon as it starts.
2. **Follow.** ``safe-follow``'s choice (accelerate unless the safety rule objects, then keep,
   then decelerate) behind the nearest occupant ahead in the ego's lane; with none in sight, a
   vehicle at the edge of the perception radius moving at ``unseen_leader_speed_mps``
   (``safe-follow`` assumes a stopped one, which caps its speed on an empty road near 20 m/s
   on a 100-m radius: what a 3 m/s^2 primitive can stop from in that distance after a 1-s
   interval).
3. **Change lane** (left or right, whichever is allowed and better) when the lane is worth it
   and its gaps are safe:
   - *worth it*: the ego is held back in its lane (its leader is within ``look_ahead_s`` of
     time gap and slower than the limit), the target lane's leader, or the limit when it has
     none within that time gap, is at least ``speed_gain_mps`` faster than the own lane's, and
     the AV has not changed lane in the last ``cooldown_decisions`` decisions;
   - *safe ahead*: holding the speed for the interval (the primitive holds it) is safe by the
     safety rule behind the target lane's leader, and leaves at least ``min_gap_m`` to the own
     lane's leader, which the AV leaves during the interval;
   - *safe behind*: the target lane's follower, holding its speed and acceleration through the
     interval, still has ``follower_headway_s`` of time gap plus ``min_gap_m`` after it has
     reacted (``follower_reaction_s``) and matched the AV's speed at ``follower_brake_mps2``.

Ties go to keeping the lane; between two lanes worth it, the faster one, then the left.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from types import MappingProxyType
from typing import Any, Mapping, NamedTuple

import numpy as np

from uamp.algos.safety import braking_motion, downgrade, primitive_is_safe, primitive_motion
from uamp.config import EnvConfig
from uamp.env import features as F
from uamp.primitives import Primitive

_LANE_CHANGES: tuple[tuple[Primitive, int], ...] = ((Primitive.LEFT, 1), (Primitive.RIGHT, -1))
"""each lane change and the lane offset it goes to (index + 1 is the lane to the left)"""


@dataclass(frozen=True)
class PrimitiveReferenceParams:
    """The rule's settings (module docstring); the defaults are the ones chosen on tuning
    traffic (docs/design.md, "The primitive reference")."""

    leader_brake_mps2: float = 4.5
    """worst-case braking of a leader [m/s^2] (SUMO's passenger ``decel``, as MVCM assumes)"""
    min_gap_m: float = 2.0
    """smallest net gap allowed, now and in every stopping manoeuvre [m]"""
    vehicle_length_m: float = F.VEHICLE_LENGTH_M
    """length of every vehicle (SUMO's passenger car) [m]"""
    unseen_leader_speed_mps: float = 28.0
    """speed of the vehicle assumed at the edge of sight when none is seen ahead [m/s]; 0 is
    ``safe-follow``'s stopped car, 28 the fastest that kept R_success at 0.99 or more on every
    layout's tuning traffic (docs/design.md, "The primitive reference")"""
    lateral_speed_mps: float = 0.1
    """a vehicle moving sideways faster than this occupies the lane it moves into or out of [m/s]"""
    look_ahead_s: float = 3.0
    """a leader within this time gap holds the ego back [s]"""
    speed_gain_mps: float = 2.0
    """how much faster the target lane must be to change into it [m/s]"""
    follower_reaction_s: float = 0.5
    """how long the target lane's follower takes to react to the AV (EIDM's reaction time) [s]"""
    follower_brake_mps2: float = 3.0
    """the braking the AV may ask of the target lane's follower [m/s^2]"""
    follower_headway_s: float = 0.5
    """time gap left to the target lane's follower once it has matched the AV's speed [s]"""
    cooldown_decisions: int = 3
    """no lane change within this many decisions of the AV's last one"""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            positive = f.name in ("leader_brake_mps2", "vehicle_length_m", "follower_brake_mps2")
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                    and (value > 0 if positive else value >= 0)):
                raise ValueError(f"invalid {f.name}={value!r}: a {'positive' if positive else 'non-negative'} number")


class Neighbour(NamedTuple):
    """A vehicle ahead or behind in one lane, as the rule sees it."""

    gap_m: float
    """net gap between the two vehicles' bumpers [m] (negative: they overlap)"""
    speed_mps: float
    accel_mps2: float


def occupied_lanes(seen: F.DecodedObs, lateral_speed_mps: float) -> np.ndarray:
    """``[K, 3]`` bool: slot k occupies the lane at offset -1, 0, +1 from the ego (columns in
    that order). A vehicle occupies its own lane, and, moving sideways faster than
    ``lateral_speed_mps``, the lane it heads into (offset and lateral speed of the same sign:
    before its lane index switched) or the one it comes from (opposite signs: after)."""
    present = np.asarray(seen.present, dtype=bool)
    dlane = np.asarray(seen.dlane, dtype=np.int64)
    vlat, dlat = np.asarray(seen.vlat_mps), np.asarray(seen.dlat_m)
    moving = present & (np.abs(vlat) > lateral_speed_mps)
    side = np.where(dlat * vlat >= 0, np.sign(vlat), -np.sign(vlat)).astype(np.int64)
    out = np.zeros((len(present), 3), dtype=bool)
    for offset in (-1, 0, 1):
        out[:, offset + 1] = present & ((dlane == offset) | (moving & (dlane + side == offset)))
    return out


def neighbours_in_lane(seen: F.DecodedObs, occupies: np.ndarray, vehicle_length_m: float
                       ) -> tuple[Neighbour | None, Neighbour | None]:
    """The nearest occupant ahead (dx > 0) and behind (dx <= 0) of one lane (``occupies``: [K]
    bool), or None where the lane has none in sight. Gaps are net: |dx| minus a length."""
    dx = np.asarray(seen.dx_m, dtype=np.float64)
    found = []
    for side in (occupies & (dx > 0), occupies & (dx <= 0)):
        slots = np.flatnonzero(side)
        if not len(slots):
            found.append(None)
            continue
        k = int(slots[np.argmin(np.abs(dx[slots]))])
        found.append(Neighbour(abs(float(dx[k])) - vehicle_length_m, float(seen.speed_mps[k]),
                               float(seen.accel_mps2[k])))
    return found[0], found[1]


class PrimitiveReferencePolicy:
    """The primitive reference (module docstring)."""

    name = "primitive-ref"
    paper_name = "Primitive ref."
    env_overrides: Mapping[str, Any] = MappingProxyType({})

    def __init__(self, env_config: EnvConfig, params: PrimitiveReferenceParams | None = None) -> None:
        self.env_config = env_config
        self.params = params or PrimitiveReferenceParams()
        self.layout = F.ObservationLayout.for_env(env_config)
        self._since_change: dict[str, int] = {}
        """per agent, decisions since its last lane change"""

    def reset(self) -> None:
        self._since_change.clear()

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]]) -> dict[str, int]:
        actions = {agent: self.choose(agent, obs, infos.get(agent, {})) for agent, obs in observations.items()}
        for agent in [a for a in self._since_change if a not in observations]:  # left the road
            del self._since_change[agent]
        return actions

    def choose(self, agent: str, observation: np.ndarray, info: Mapping[str, Any]) -> int:
        seen = self.layout.decode(observation)
        speed = float(info["speed_mps"]) if "speed_mps" in info else float(seen.ego_speed_mps)
        occupies = occupied_lanes(seen, self.params.lateral_speed_mps)
        lanes = {offset: neighbours_in_lane(seen, occupies[:, offset + 1], self.params.vehicle_length_m)
                 for offset in (-1, 0, 1)}
        since = self._since_change.get(agent, self.params.cooldown_decisions)
        change = self._lane_change(speed, lanes, info.get("action_mask"), since)
        self._since_change[agent] = 0 if change is not None else since + 1
        if change is not None:
            return int(change)
        gap, v_leader = self._leader_or_unseen(lanes[0][0])
        below = speed < self.env_config.scenario.speed_limit_mps
        return downgrade(Primitive.ACCELERATE if below else Primitive.KEEP, speed, gap, v_leader,
                         self.env_config, self.params)

    def _leader_or_unseen(self, leader: Neighbour | None) -> tuple[float, float]:
        """Gap [m] and speed [m/s] of the leader the rule follows: the one seen, or the one
        assumed at the edge of sight."""
        if leader is not None:
            return leader.gap_m, leader.speed_mps
        return self.env_config.perception_radius_m - self.params.vehicle_length_m, self.params.unseen_leader_speed_mps

    def _expected_speed(self, leader: Neighbour | None, speed: float) -> float:
        """How fast a lane lets the ego drive: its leader's speed if that leader is within the
        look-ahead time gap, else the limit."""
        limit = self.env_config.scenario.speed_limit_mps
        if leader is None or leader.gap_m > max(speed, 1.0) * self.params.look_ahead_s:
            return limit
        return min(leader.speed_mps, limit)

    def _lane_change(self, speed: float, lanes: Mapping[int, tuple[Neighbour | None, Neighbour | None]],
                     action_mask: Any, since_change: int) -> Primitive | None:
        """The lane change to make now, or None (module docstring, step 3)."""
        p = self.params
        own = self._expected_speed(lanes[0][0], speed)
        if since_change < p.cooldown_decisions or own >= self.env_config.scenario.speed_limit_mps:
            return None
        best: tuple[float, Primitive] | None = None
        for action, offset in _LANE_CHANGES:
            if action_mask is not None and not action_mask[action]:
                continue
            leader, follower = lanes[offset]
            gain = self._expected_speed(leader, speed) - own
            if gain >= p.speed_gain_mps and (best is None or gain > best[0]) \
                    and self._safe_ahead(speed, leader, lanes[0][0]) and self._safe_behind(speed, follower):
                best = (gain, action)
        return None if best is None else best[1]

    def _safe_ahead(self, speed: float, target_leader: Neighbour | None, own_leader: Neighbour | None) -> bool:
        """Holding the speed for the interval is safe behind the target lane's leader (seen or
        unseen) and leaves ``min_gap_m`` to the own lane's."""
        cfg, p = self.env_config, self.params
        gap, v_leader = self._leader_or_unseen(target_leader)
        if not primitive_is_safe(0.0, gap, speed, v_leader, interval_s=cfg.decision_interval_s,
                                 step_s=cfg.step_length_s, speed_limit_mps=cfg.scenario.speed_limit_mps,
                                 ego_brake_mps2=cfg.decel_mps2, params=p):
            return False
        if own_leader is None:
            return True
        d_ego, _ = primitive_motion(speed, 0.0, interval_s=cfg.decision_interval_s, step_s=cfg.step_length_s,
                                    speed_limit_mps=cfg.scenario.speed_limit_mps)
        d_leader, _ = braking_motion(max(own_leader.speed_mps, 0.0), p.leader_brake_mps2, cfg.decision_interval_s)
        return own_leader.gap_m + d_leader - d_ego >= p.min_gap_m

    def _safe_behind(self, speed: float, follower: Neighbour | None) -> bool:
        """The target lane's follower keeps its headway after reacting to the AV."""
        if follower is None:
            return True
        p, t = self.params, self.env_config.decision_interval_s
        v_follow = follower.speed_mps + max(follower.accel_mps2, 0.0) * t
        gap = follower.gap_m + speed * t - (follower.speed_mps + v_follow) / 2.0 * t
        closing = max(v_follow - speed, 0.0)
        needed = closing * p.follower_reaction_s + closing ** 2 / (2.0 * p.follower_brake_mps2)
        return gap - needed >= p.min_gap_m + p.follower_headway_s * v_follow
