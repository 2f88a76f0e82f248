"""The SUMO side of the highway: start, insert the demand, advance one decision
interval while watching every SUMO step for exits, and read one snapshot of
all vehicles when a decision needs it.

Everything here talks to SUMO; everything the env computes from it works on
the arrays of :class:`Snapshot`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uamp.config import EnvConfig
from uamp.scenarios.build import ROUTE_ID, BuiltScenario, Departure
from uamp.sim.session import SumoSession

SPEED_MODE_ALL_CHECKS_OFF = 32
"""SUMO speed mode with every safety check off: ``setSpeed`` is applied exactly,
so an AV that acts unsafely can crash (docs/design.md, "Controlling an AV")."""
LANE_CHANGE_MODE_TRACI_ONLY = 0
"""No autonomous lane changes and TraCI requests executed without regard for
others, so SUMO's LC2013 can neither override nor undo an agent's choice."""


def sumo_args(cfg: EnvConfig, built: BuiltScenario, sumo_seed: int) -> list[str]:
    """Command-line options; every default that would hide a crash is set explicitly."""
    return [
        "--net-file", str(built.net_file),
        "--additional-files", str(built.vtypes_file),
        "--step-length", f"{cfg.step_length_s:g}",
        "--seed", str(int(sumo_seed) % (2**31 - 1)),
        "--begin", "0",
        # Crashes: remove both participants (the default 'teleport' hides them),
        # count only true overlaps (the default mingap factor turns a minGap
        # breach into a 'collision'), and check junctions too.
        "--collision.action", cfg.collision_action,
        "--collision.mingap-factor", "0",
        "--collision.check-junctions", "true",
        "--time-to-teleport", f"{cfg.time_to_teleport_s:g}",
        "--max-depart-delay", "-1",
        "--no-step-log", "true",
        "--no-warnings", "true",
        "--duration-log.disable", "true",
        "--quit-on-end", "true" if cfg.gui else "false",
        *(["--start", "true", "--delay", "50"] if cfg.gui else []),
        # Lane changes with lateral motion (ScenarioConfig.lane_change_duration_s); 0 keeps
        # SUMO's instantaneous ones and wave 1's command line.
        *(["--lanechange.duration", f"{cfg.scenario.lane_change_duration_s:g}"]
          if cfg.scenario.lane_change_duration_s > 0 else []),
    ]



@dataclass
class Snapshot:
    """All vehicles on the road at one decision point; row i is ``ids[i]``."""

    time_s: float
    ids: list[str]
    x_m: np.ndarray
    """longitudinal position from the entry [m]"""
    lane: np.ndarray
    """SUMO lane index, 0 = rightmost"""
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    is_av: np.ndarray
    row_of: dict[str, int] = field(default_factory=dict)
    lat_m: np.ndarray | None = None
    """offset from the lane's centre line, + = left [m] (``EnvConfig.lateral_obs``, else None)"""
    lat_speed_mps: np.ndarray | None = None
    """lateral speed, + = left [m/s] (``EnvConfig.lateral_obs``, else None)"""
    blinker: np.ndarray | None = None
    """int64 blinker: +1 left, -1 right, 0 off (``EnvConfig.lateral_obs``, else None)"""

    def __post_init__(self) -> None:
        if not self.row_of:
            self.row_of = {vid: i for i, vid in enumerate(self.ids)}


@dataclass(frozen=True)
class CollisionRecord:
    """One of SUMO's collision records (``simulation.getCollisions()``) of one step.

    On a straight edge without the sublane model SUMO checks each lane's consecutive
    vehicles, so ``collider`` is the vehicle behind, which ran into ``victim``, the one
    ahead; both are on ``lane_id`` after the step's lane changes."""

    time_s: float
    """simulation time at the end of the step in which the vehicles collided [s]"""
    collider: str
    victim: str
    collider_type: str
    victim_type: str
    collider_speed_mps: float
    victim_speed_mps: float
    kind: str
    """SUMO's collision type ('collision' on a straight edge; 'frontal', 'junction', ...)"""
    lane_id: str
    pos_m: float
    """collider's position on the lane [m]"""

    @property
    def lane(self) -> int:
        """Lane index of ``lane_id`` (SUMO names lanes ``<edge>_<index>``, 0 = rightmost)."""
        return int(self.lane_id.rsplit("_", 1)[1])


@dataclass
class IntervalEvents:
    """What happened to vehicles during one decision interval."""

    collided: set[str] = field(default_factory=set)
    teleported: set[str] = field(default_factory=set)
    arrived: set[str] = field(default_factory=set)
    departed: list[str] = field(default_factory=list)
    collisions: list[CollisionRecord] = field(default_factory=list)
    """SUMO's collision records of the interval, in the order SUMO reported them"""

    def update(self, later: "IntervalEvents") -> None:
        """Add the events of a later interval."""
        self.collided |= later.collided
        self.teleported |= later.teleported
        self.arrived |= later.arrived
        self.departed.extend(later.departed)
        self.collisions.extend(later.collisions)


class HighwaySim:
    """One episode's simulation."""

    def __init__(self, cfg: EnvConfig, built: BuiltScenario, demand: list[Departure], sumo_seed: int) -> None:
        self.cfg = cfg
        self.session = SumoSession(cfg.backend, sumo_args(cfg, built, sumo_seed), gui=cfg.gui)
        self.api = self.session.api
        try:
            for d in demand:
                self.api.vehicle.add(d.veh_id, ROUTE_ID, typeID=d.vtype, depart=f"{d.depart_s:.1f}",
                                     departLane=str(d.lane), departSpeed="max")
        except BaseException:
            self.session.close()
            raise
        self.dt_s = cfg.step_length_s

    @property
    def time_s(self) -> float:
        return float(self.api.simulation.getTime())

    def take_control(self, veh_id: str) -> None:
        """Hand an AV to the agent: SUMO's speed and lane-change logic off.

        Its declared braking ability becomes the 'decelerate' primitive's, since
        HDVs judge whether a cut-in in front of it is safe by that value; with
        the vType's 4.5 m/s^2 they would accept gaps the AV cannot absorb.
        """
        self.api.vehicle.setSpeedMode(veh_id, SPEED_MODE_ALL_CHECKS_OFF)
        self.api.vehicle.setLaneChangeMode(veh_id, LANE_CHANGE_MODE_TRACI_ONLY)
        self.api.vehicle.setDecel(veh_id, self.cfg.decel_mps2)

    def change_lane(self, veh_id: str, lane: int) -> None:
        self.api.vehicle.changeLane(veh_id, int(lane), self.cfg.decision_interval_s)

    def hold_speed(self, veh_id: str, speed_mps: float) -> None:
        """Drive at exactly ``speed_mps`` until told otherwise."""
        self.api.vehicle.setSpeed(veh_id, float(speed_mps))

    def accelerate(self, veh_id: str, accel_mps2: float, duration_s: float) -> None:
        """Constant acceleration for ``duration_s``: SUMO's ``setAcceleration`` changes
        the speed by exactly accel x step per step (measured), one call per decision
        instead of a ``setSpeed`` every step; ``slowDown`` would brake harder than asked
        even in speed mode 32 (docs/design.md, "Controlling an AV")."""
        self.api.vehicle.setAcceleration(veh_id, float(accel_mps2), float(duration_s))

    def warm_up(self, n_steps: int) -> None:
        """Run ``n_steps`` SUMO steps in one call, SUMO looping by itself, reading no events: for the
        warm-up before the first AV departs, when nothing happens that the env classifies (no AV is
        on the road; an HDV crash removes the HDVs either way). The same steps as ``advance(n_steps)``."""
        if n_steps > 0:
            # SUMO runs steps until its clock reaches the target (it rounds seconds to whole milliseconds)
            self.api.simulationStep(self.time_s + n_steps * self.dt_s)

    def advance(self, n_steps: int, watch: set[str] | None = None) -> IntervalEvents:
        """Run ``n_steps`` SUMO steps.

        Collisions, teleports, arrivals and departures are read every step,
        because SUMO reports them for the last step only (one cheap counter call
        each, the list only when it is non-empty; on a collision also SUMO's
        collision records, :class:`CollisionRecord`); a collided or teleported
        vehicle also shows up as arrived in that step, so callers must classify
        in that order. ``watch`` (AV ids) limits teleport handling to those vehicles.
        """
        events = IntervalEvents()
        api = self.api
        sim = api.simulation
        step = api.simulationStep
        for _ in range(n_steps):
            step()
            if sim.getCollidingVehiclesNumber():
                hit = sim.getCollidingVehiclesIDList()
                events.collided.update(hit)
                now = sim.getTime()
                events.collisions.extend(
                    CollisionRecord(now, c.collider, c.victim, c.colliderType, c.victimType, float(c.colliderSpeed),
                                    float(c.victimSpeed), c.type, c.lane, float(c.pos))
                    for c in sim.getCollisions())
                if self.cfg.collision_action == "warn":
                    # SUMO keeps both vehicles; a crashed AV's trip is over, so it
                    # must not drive on as an agent-less ghost blocking others.
                    for vid in hit:
                        if watch is not None and vid in watch:
                            try:
                                api.vehicle.remove(vid)
                            except Exception:
                                pass
            if sim.getStartingTeleportNumber():
                for vid in sim.getStartingTeleportIDList():
                    if watch is None or vid in watch:
                        events.teleported.add(vid)
                        try:  # a teleported AV's trip is over: it must not reappear and 'arrive'
                            api.vehicle.remove(vid)
                        except Exception:
                            pass
            if sim.getArrivedNumber():
                events.arrived.update(sim.getArrivedIDList())
            if sim.getDepartedNumber():
                events.departed.extend(sim.getDepartedIDList())
        return events

    def snapshot(self) -> Snapshot:
        """Positions, lanes, speeds and accelerations of every vehicle on the road: four getters
        per vehicle, queried once per decision only; with ``EnvConfig.lateral_obs`` three more,
        the lateral offset, lateral speed and blinker (SUMO signal bits 0 right, 1 left)."""
        v = self.api.vehicle
        ids = list(v.getIDList())
        # One list per variable (a comprehension over bound getters, then one array), not an array
        # element written per vehicle and variable: the snapshot is read at every decision.
        get_x, get_lane, get_speed, get_accel = v.getLanePosition, v.getLaneIndex, v.getSpeed, v.getAcceleration
        x = np.array([get_x(vid) for vid in ids], dtype=np.float64)
        lane = np.array([get_lane(vid) for vid in ids], dtype=np.int64)
        speed = np.array([get_speed(vid) for vid in ids], dtype=np.float64)
        accel = np.array([get_accel(vid) for vid in ids], dtype=np.float64)
        is_av = np.array([vid.startswith("av_") for vid in ids], dtype=bool)
        snap = Snapshot(self.time_s, ids, x, lane, speed, accel, is_av)
        if self.cfg.lateral_obs:
            get_lat, get_lat_speed, get_signals = v.getLateralLanePosition, v.getLateralSpeed, v.getSignals
            snap.lat_m = np.array([get_lat(vid) for vid in ids], dtype=np.float64)
            snap.lat_speed_mps = np.array([get_lat_speed(vid) for vid in ids], dtype=np.float64)
            signals = np.array([get_signals(vid) for vid in ids], dtype=np.int64)
            snap.blinker = ((signals >> 1) & 1) - (signals & 1)
        return snap

    def close(self) -> None:
        self.session.close()
