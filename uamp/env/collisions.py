"""Why an AV collided: one cause per collided exit, from SUMO's collision records and the
lane history of the decision snapshots (docs/design.md, "Exits").

A pure function of :class:`~uamp.sim.highway.CollisionRecord` s and
:class:`~uamp.sim.highway.Snapshot` s; the env calls it on the step an AV collides
and puts the answer in ``infos[agent]["collision_cause"]``.

Time is counted in decisions. The AV collides in the interval that follows one of
its decisions, the *collision interval*; snapshot S0 is the one of that decision
(the start of the collision interval), S1 the one of the decision before (the
start of the interval before). A vehicle *changed into the collision lane within
the window* when S0 or S1 shows it on another lane than the lane of its collision
record: it changed lane during the collision interval (seen in S0) or during the
interval before it (seen in S1), so at most one decision lies between the lane
change and the collision interval. A vehicle absent from a snapshot (not yet on
the road) shows nothing there: entering the road is not a lane change.

The four causes, in this precedence (the first that applies wins):

1. ``own-lane-change``: the AV itself changed into the collision lane within the
   window ("during or right after" its lane change; whether it then hit or was hit).
2. ``cut-in``: the other vehicle of one of its records changed into the collision
   lane within the window ("just before"): an HDV's lane change, or another AV's,
   which that AV's own record calls ``own-lane-change``.
3. ``rear-end``: the AV is the collider of a record (SUMO's collider is the vehicle
   behind: the AV ran into the vehicle ahead).
4. ``struck-from-behind``: otherwise; the AV is only a victim (hit by the vehicle behind).

Lanes come from the snapshots, not from the actions: a commanded lane change counts
once SUMO executed it, and the ``idm`` reference, whose lane changes SUMO makes, is
classified the same way. Without the sublane model SUMO changes lanes within one
step, so a lane change never straddles two snapshots.
"""

from __future__ import annotations

from typing import Sequence

from uamp.metrics import COLLISION_CAUSES
from uamp.sim.highway import CollisionRecord, Snapshot

CAUSE_WINDOW_DECISIONS = 2
"""snapshots a lane change is looked for in: that of the decision starting the collision
interval and that of the decision before it (docs/design.md, "Exits")"""

__all__ = ["CAUSE_WINDOW_DECISIONS", "COLLISION_CAUSES", "collision_cause"]


def _changed_into(vehicle: str, lane: int, recent: Sequence[Snapshot]) -> bool:
    """Does any snapshot of ``recent`` show ``vehicle`` on another lane than ``lane``?"""
    for snap in recent:
        row = snap.row_of.get(vehicle)
        if row is not None and int(snap.lane[row]) != lane:
            return True
    return False


def collision_cause(agent: str, records: Sequence[CollisionRecord], recent: Sequence[Snapshot]) -> str:
    """The cause of ``agent``'s collision (module docstring): ``records`` are SUMO's collision
    records of the interval (or more), ``recent`` the decision snapshots of the window, S1
    and S0 in either order (at most :data:`CAUSE_WINDOW_DECISIONS`).

    Only the records of the first step in which the AV appears count (after it SUMO removes
    it). SUMO names every colliding vehicle in a record; an AV without one is a
    programming error.
    """
    mine = [r for r in records if agent in (r.collider, r.victim)]
    if not mine:
        raise ValueError(f"no collision record names {agent!r}: SUMO lists every colliding vehicle in one")
    first = mine[0].time_s
    mine = [r for r in mine if r.time_s == first]
    if any(_changed_into(agent, r.lane, recent) for r in mine):
        return "own-lane-change"
    if any(_changed_into(r.victim if r.collider == agent else r.collider, r.lane, recent) for r in mine):
        return "cut-in"
    if any(r.collider == agent for r in mine):
        return "rear-end"
    return "struck-from-behind"
