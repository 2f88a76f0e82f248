"""How each rear-end crash came about (``uamp eval --crashes``): could the AV have stopped in time?

A rear-end crash is the AV running into the vehicle ahead in its lane (docs/design.md, "Exits").
For each one, :class:`CrashWatch` looks back over the AV's last :data:`WINDOW_DECISIONS`
decisions for the vehicle it hit (the nearest vehicle ahead in its lane at its last decision, or in any lane if none was, followed
back by its id in ``infos[agent]["neighbor_ids"]``) and reports the first decision that showed it
and the first that showed it in the AV's lane (a vehicle first seen beside the AV came in later),
and at the latter the net gap, both speeds and the gap the AV needed then to shed the closing
speed at the decelerate primitive's rate,

    needed = (v_ego - v_leader)^2 / (2 b) + min gap        (the leader holding its speed),

beside the same at SUMO's passenger braking of 4.5 m/s^2, which the ``idm`` reference brakes
with. A crash whose first in-lane sighting was closer than the primitive's need could not be avoided
by any choice of primitives from then on: what the action space (its braking) and the perception
radius stop, not the policy. The leader is assumed to hold its speed, so "needed" is a lower
bound: a leader that brakes makes the crash harder to avoid, never easier.

Not judged: an AV that crashed before its first decision (an early exit: no observation to look
back over), and one that saw nothing ahead at its last decision.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, fields
from typing import Any, Mapping, NamedTuple

import numpy as np

from uamp.algos.rule_based import MVCMParams
from uamp.config import EnvConfig
from uamp.env import features as F

WINDOW_DECISIONS = 10
"""how many of an AV's last decisions are searched for the first sighting of the vehicle it hit"""
MIN_GAP_M = MVCMParams().min_gap_m
"""the net gap a stop must leave (the safety rule's, docs/design.md "MVCM")"""
SUMO_BRAKE_MPS2 = 4.5
"""SUMO's passenger-car ``decel``, the ``idm`` reference's braking"""
VERDICTS: tuple[str, ...] = ("unseen cut-in", "beyond 4.5", "beyond decel", "avoidable")
"""what a first sighting allowed (:attr:`Approach.verdict`)"""


class Sighting(NamedTuple):
    """The struck vehicle as one of the AV's observations showed it."""

    decisions_before: int
    """decisions between this observation and the one of the crash interval (0: that one)"""
    gap_m: float
    """net gap from the AV's front to the vehicle's rear [m]"""
    ego_speed_mps: float
    leader_speed_mps: float
    in_lane: bool
    """the vehicle was in the AV's lane"""


@dataclass(frozen=True)
class Approach:
    """One rear-end crash, from the sightings of the vehicle the AV hit (module docstring)."""

    seed: int
    episode: int
    agent: str
    first: Sighting
    """the first decision of the window that showed the vehicle"""
    first_in_lane: Sighting | None
    """the first that showed it in the AV's lane; None if it came in during the crash interval"""
    needed_gap_m: float | None
    """gap needed at ``first_in_lane`` with the decelerate primitive [m]"""
    needed_gap_sumo_m: float | None
    """the same at SUMO's 4.5 m/s^2 [m]"""

    @property
    def verdict(self) -> str:
        """From the first decision that showed the vehicle in the AV's lane: ``beyond 4.5`` (closer
        than even SUMO's 4.5 m/s^2 needed), ``beyond decel`` (closer than the decelerate primitive
        needed, not 4.5 m/s^2), ``avoidable`` (the policy braked too late), or ``unseen cut-in``
        (it came into the lane during the crash interval: no decision saw it there)."""
        if self.first_in_lane is None:
            return "unseen cut-in"
        if self.first_in_lane.gap_m < self.needed_gap_sumo_m:
            return "beyond 4.5"
        if self.first_in_lane.gap_m < self.needed_gap_m:
            return "beyond decel"
        return "avoidable"

    def as_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["first"] = self.first._asdict()
        out["first_in_lane"] = None if self.first_in_lane is None else self.first_in_lane._asdict()
        return {**out, "verdict": self.verdict}


def needed_gap_m(ego_speed_mps: float, leader_speed_mps: float, brake_mps2: float) -> float:
    """The net gap an AV needs to shed its closing speed at ``brake_mps2`` behind a leader holding its
    speed, and keep :data:`MIN_GAP_M` (module docstring)."""
    closing = max(ego_speed_mps - leader_speed_mps, 0.0)
    return closing ** 2 / (2.0 * brake_mps2) + MIN_GAP_M


class CrashWatch:
    """Watches an evaluation (``run_episodes(observer=...)``) and keeps an :class:`Approach` per
    rear-end crash."""

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.layout = F.ObservationLayout.for_env(config)
        self.approaches: list[Approach] = []
        self._seen: dict[str, deque[dict[str, Sighting]]] = {}
        self._where: tuple[int, int] = (0, 0)

    def episode(self, seed: int, episode: int) -> None:
        """An episode starts."""
        self._where = (seed, episode)
        self._seen.clear()

    def decided(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]]) -> None:
        """The acting AVs' observations and infos at a decision."""
        for agent, obs in observations.items():
            seen = self.layout.decode(obs)
            ids = infos[agent].get("neighbor_ids", ())
            now = {ids[k]: Sighting(0, float(seen.dx_m[k]) - F.VEHICLE_LENGTH_M, float(seen.ego_speed_mps),
                                    float(seen.speed_mps[k]), int(seen.dlane[k]) == 0)
                   for k in np.flatnonzero(seen.present) if k < len(ids) and ids[k] and seen.dx_m[k] > 0}
            self._seen.setdefault(agent, deque(maxlen=WINDOW_DECISIONS)).append(now)

    def stepped(self, infos: Mapping[str, Mapping[str, Any]]) -> None:
        """The infos the step returned: every rear-end crash among them becomes an :class:`Approach`."""
        for agent, info in infos.items():
            if info.get("collision_cause") == "rear-end" and agent in self._seen:
                approach = self._approach(agent, list(self._seen.pop(agent)))
                if approach is not None:
                    self.approaches.append(approach)

    def _approach(self, agent: str, window: list[dict[str, Sighting]]) -> Approach | None:
        last = {v: s for v, s in window[-1].items() if s.in_lane} or window[-1]
        if not last:
            return None  # nothing ahead at its last decision: no vehicle to follow back
        struck = min(last, key=lambda v: last[v].gap_m)
        shown = []  # the decisions that showed it, latest first, back to the first of the run
        for back, sightings in enumerate(reversed(window)):
            if struck not in sightings:
                break
            shown.append(sightings[struck]._replace(decisions_before=back))
        in_lane = [s for s in shown if s.in_lane]
        first_in_lane = in_lane[-1] if in_lane else None
        need = {brake: needed_gap_m(first_in_lane.ego_speed_mps, first_in_lane.leader_speed_mps, brake)
                if first_in_lane is not None else None for brake in (self.config.decel_mps2, SUMO_BRAKE_MPS2)}
        return Approach(self._where[0], self._where[1], agent, shown[-1], first_in_lane,
                        need[self.config.decel_mps2], need[SUMO_BRAKE_MPS2])


def verdict_counts(approaches: list[Approach]) -> dict[str, int]:
    """Rear-end crashes per verdict, every verdict a key."""
    counts = dict.fromkeys(VERDICTS, 0)
    for a in approaches:
        counts[a.verdict] += 1
    return counts
