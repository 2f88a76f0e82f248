"""The multi-agent highway environment: a PettingZoo ``ParallelEnv`` over SUMO.

Contract (docs/design.md, 'Contract'):

* ``possible_agents`` are the AVs ``av_0 .. av_{n-1}``; an AV becomes an agent
  when it enters the road and leaves on arrival, collision, teleport or time-out,
  never to return. Between its departure and its first action SUMO drives it.
* Actions are the five primitives of :class:`uamp.primitives.Primitive`
  (``0 keep, 1 accelerate, 2 decelerate, 3 left, 4 right``) applied for one
  decision interval. "Left" is SUMO lane index + 1 (lane 0 is the rightmost).
  A lane change with no lane to go to is a no-op
  (``infos[a]["lane_change"] == "noop"``) and masked in ``infos[a]["action_mask"]``.
* Every exit is classified exactly once in ``infos[a]["exit"]``: ``collided``
  beats ``teleported`` beats ``arrived`` (SUMO lists a crashed or teleported
  vehicle as arrived too), and AVs still driving at the horizon are
  ``timeout`` (truncated). A collided exit also carries one cause in
  ``infos[a]["collision_cause"]`` (:mod:`uamp.env.collisions`).
* ``infos[a]["rewards"]`` has the named reward terms; ``infos[a]["intent_labels"]``
  the manoeuvre each neighbour of the previous step actually performed (HDV
  ground truth, -1 for padding, AVs and vehicles that left), aligned with the
  previous step's ``neighbor_ids``.

The env reads SUMO once per decision (one snapshot) and never writes files.
``render_mode="rgb_array"`` draws that snapshot (:mod:`uamp.env.frames`);
``"human"`` watches the episode in sumo-gui.
"""

from __future__ import annotations

import os
from collections import deque
from typing import Any, Mapping, NamedTuple

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from uamp.config import EnvConfig, build_env_config, check_seed
from uamp.env import features as F
from uamp.env.frames import road_frame
from uamp.env.collisions import CAUSE_WINDOW_DECISIONS, collision_cause
from uamp.env.rewards import reward_terms
from uamp.primitives import ACTIONS, N_PRIMITIVES, Primitive
from uamp.scenarios.build import BuiltScenario, Departure, build_scenario, generate_demand
from uamp.sim.highway import HighwaySim, IntervalEvents, Snapshot

EXITS: tuple[str, ...] = ("arrived", "collided", "teleported", "timeout")


class _Outcome(NamedTuple):
    """One acting AV's interval: how it left (None: still driving), why it crashed, its reward."""

    exit: str | None
    cause: str | None
    terms: dict[str, float]
    reward: float
    speed_mps: float


class HighwayEnv(ParallelEnv):
    """Mixed-traffic highway with AV agents; see the module docstring."""

    metadata = {"name": "uamp_highway_v0", "render_modes": ["human", "rgb_array"], "is_parallelizable": True,
                "render_fps": 1}

    def __init__(self, config: EnvConfig | None = None, seed: int | None = None,
                 render_mode: str | None = None) -> None:
        self.config = config or EnvConfig()
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode is {render_mode!r}: None, 'rgb_array' or 'human' (sumo-gui)")
        if render_mode == "human":  # sumo-gui shows the simulation as it runs; it needs TraCI and a display
            if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
                raise ValueError("render_mode='human' opens sumo-gui, which needs a display (DISPLAY is not set); "
                                 "use render_mode='rgb_array'")
            self.config = build_env_config(self.config, {"backend": "traci", "gui": True})
        self.render_mode = render_mode
        # one frame per decision: real time when played at one frame per decision interval
        self.metadata = {**HighwayEnv.metadata, "render_fps": 1.0 / self.config.decision_interval_s}
        sc = self.config.scenario
        self.possible_agents: list[str] = [f"av_{k}" for k in range(sc.num_avs)]
        self.agents: list[str] = []
        self._slot = {a: k for k, a in enumerate(self.possible_agents)}
        self._av_ids = set(self.possible_agents)
        # The action mask of an AV in each lane: no left change from the leftmost, no right from lane 0.
        self._lane_masks = [np.ones(N_PRIMITIVES, dtype=np.int8) for _ in range(sc.lanes)]
        for lane, mask in enumerate(self._lane_masks):
            mask[Primitive.LEFT] = lane < sc.lanes - 1
            mask[Primitive.RIGHT] = lane > 0
        self._obs_space = spaces.Box(-10.0, 10.0, shape=(F.ObservationLayout.for_env(self.config).dim,),
                                     dtype=np.float32)
        self._action_space = spaces.Discrete(N_PRIMITIVES)
        self._state_space = spaces.Box(-10.0, 10.0, shape=(F.state_dim(sc.num_avs, sc.lanes, sc.length_m),),
                                       dtype=np.float32)
        # Seeding: a fixed default (never a random seed); reset(seed=s) restarts the
        # episode sequence at s, reset() moves on to the next episode of the sequence.
        self._base_seed = 0 if seed is None else check_seed("seed", seed)
        self._episode = 0
        self._built: BuiltScenario | None = None
        self._sim: HighwaySim | None = None
        self._snap: Snapshot | None = None
        self.demand: list[Departure] = []
        self.episode_seed: int | None = None
        """traffic seed of the current episode (generate_demand)"""
        self.episode_sumo_seed: int | None = None
        """SUMO's --seed of the current episode"""

    # -- spaces ---------------------------------------------------------------
    # One space object per env, so observation_space(a) is observation_space(a) (PettingZoo's
    # cached spaces). Not functools.lru_cache: its cache would hold every env alive, and a
    # dropped env that was never closed would keep its SUMO running.
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._action_space

    @property
    def state_space(self) -> spaces.Box:
        return self._state_space

    @property
    def sim_time_s(self) -> float:
        """Simulated time of the latest decision point [s] (kept after the episode ended)."""
        return self._snap.time_s if self._snap is not None else 0.0

    def road_view(self) -> dict[str, Any]:
        """Every vehicle on the road at the latest decision point (for rendering and
        inspection, not part of any observation): ``time_s`` and per vehicle ``ids``,
        ``x_m``, ``lane``, ``speed_mps``, ``is_av`` and ``style`` ('' for AVs)."""
        snap = self._snap
        if snap is None:
            return {"time_s": 0.0, "ids": [], "x_m": np.zeros(0), "lane": np.zeros(0, dtype=int),
                    "speed_mps": np.zeros(0), "is_av": np.zeros(0, dtype=bool), "style": []}
        return {"time_s": snap.time_s, "ids": list(snap.ids), "x_m": snap.x_m.copy(), "lane": snap.lane.copy(),
                "speed_mps": snap.speed_mps.copy(), "is_av": snap.is_av.copy(),
                "style": [self._style.get(v, "") for v in snap.ids]}

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the road at the latest decision point as an H×W×3 uint8 image
        (:func:`uamp.env.frames.road_frame`; the empty road before the first reset). ``human``
        and None: nothing to return (sumo-gui draws by itself)."""
        if self.render_mode != "rgb_array":
            return None
        view = self.road_view()
        sc = self.config.scenario
        return road_frame(view["x_m"], view["lane"], view["is_av"], view["style"], length_m=sc.length_m,
                          lanes=sc.lanes)

    # -- episode --------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._base_seed = check_seed("seed", seed)
            self._episode = 0
        traffic_seed, sumo_seed = np.random.SeedSequence([self._base_seed, self._episode]).generate_state(2)
        self.episode_seed = int(traffic_seed)
        self.episode_sumo_seed = int(sumo_seed)
        self._episode += 1
        cfg = self.config
        if self._built is None:
            self._built = build_scenario(cfg.scenario)
        self._close_sim()
        self.demand = generate_demand(cfg.scenario, int(traffic_seed))
        self._style = {d.veh_id: d.style for d in self.demand}
        self._sim = HighwaySim(cfg, self._built, self.demand, int(sumo_seed))
        self.agents = []
        self._seen: set[str] = set()
        self._controlled: set[str] = set()
        self._prev_accel: dict[str, float] = {}
        self._decisions: dict[str, int] = {}
        self._depart_time: dict[str, float] = {}
        self._label_snap: Snapshot | None = None
        self._prev_neighbors: dict[str, tuple[str, ...]] = {}
        self._last_obs: dict[str, np.ndarray] = {}
        self._last_info: dict[str, dict[str, Any]] = {}
        self._labels_now: dict[str, int] = {}
        self.early_exits: dict[str, str] = {}
        """AVs that entered and left without a decision (e.g. crashed on entry), with their exit."""
        self.early_exit_causes: dict[str, str] = {}
        """the collision cause of each early exit that collided"""
        self.not_departed: list[str] = []
        """AVs that never entered the road before the episode ended (set at its end)."""
        self._horizon_s = cfg.scenario.horizon_s
        first_av = min(d.depart_s for d in self.demand if d.is_av)
        # Warm-up in one go, then decision by decision until the first AV is on the road.
        self._sim.warm_up(max(0, int(round(first_av / cfg.step_length_s)) - 1))
        joined: list[str] = []
        while not joined and self._sim.time_s < self._horizon_s:
            self._sim.advance(1)
            joined = self._join_new_agents()
        self._snap = self._sim.snapshot()
        self._recent_snaps: deque[Snapshot] = deque([self._snap], maxlen=CAUSE_WINDOW_DECISIONS)
        """the latest decision snapshots, for the collision causes' lane history"""
        obs, infos = self._observe(self.agents)
        if not self.agents:  # the entry stayed blocked up to the horizon
            self.not_departed = [a for a in self.possible_agents if a not in self._seen]
            self._close_sim()
        return obs, infos

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if self._sim is None or self._snap is None:
            raise RuntimeError("call reset() before step()")
        acting = list(self.agents)
        self._check_actions(actions, acting)
        before = self._snap
        lane_change = self._apply_actions(actions, acting, before)
        events, joined = self._advance(acting)
        self._snap = after = self._sim.snapshot()
        timed_out = self._sim.time_s >= self._horizon_s - 1e-9
        joined = self._settle_early_exits(joined, events, after, timed_out)
        outcomes = {agent: self._score(agent, events, before, after, timed_out) for agent in acting}
        self._recent_snaps.append(after)

        rewards = {agent: o.reward for agent, o in outcomes.items()} | dict.fromkeys(joined, 0.0)
        terminations = ({agent: o.exit in ("arrived", "collided", "teleported") for agent, o in outcomes.items()}
                        | dict.fromkeys(joined, False))
        truncations = {agent: o.exit == "timeout" for agent, o in outcomes.items()} | dict.fromkeys(joined, False)
        self.agents = [a for a in acting if outcomes[a].exit is None] + joined
        obs, infos = self._observe([a for a in acting + joined if a in after.row_of])
        for agent in acting:
            if agent not in obs:  # exited and gone: its last observation and infos,
                obs[agent] = self._last_obs[agent]  # with what its neighbours did since
                infos[agent] = self._exit_info(agent)
            self._fill_info(infos[agent], agent, outcomes[agent], lane_change[agent])
        if not self.agents:
            self.not_departed = [a for a in self.possible_agents if a not in self._seen]
            self._close_sim()
        return obs, rewards, terminations, truncations, infos

    # -- the phases of a step ---------------------------------------------------
    def _apply_actions(self, actions: Mapping[str, Any], acting: list[str], snap: Snapshot) -> dict[str, str | None]:
        """Hand each acting AV its primitive for the coming interval; per agent, whether it asked
        for a lane change that is made ("ok") or impossible ("noop"), else None."""
        cfg = self.config
        lanes, limit, interval = cfg.scenario.lanes, cfg.scenario.speed_limit_mps, cfg.decision_interval_s
        lane_change: dict[str, str | None] = {}
        for agent in acting:
            action = int(actions.get(agent, Primitive.KEEP))
            lane_change[agent] = None
            if cfg.av_control == "sumo":
                continue
            if agent not in self._controlled:
                self._sim.take_control(agent)
                self._controlled.add(agent)
            row = snap.row_of[agent]
            v0 = float(snap.speed_mps[row])
            if action in (Primitive.LEFT, Primitive.RIGHT):
                target = int(snap.lane[row]) + (1 if action == Primitive.LEFT else -1)
                if 0 <= target < lanes:
                    self._sim.change_lane(agent, target)
                    lane_change[agent] = "ok"
                else:
                    lane_change[agent] = "noop"
            # Accelerate / decelerate at the primitive's rate, clipped so that the
            # speed ends the interval within [0, speed limit]; keep holds v0 exactly.
            if action == Primitive.ACCELERATE and v0 < limit:
                self._sim.accelerate(agent, min(cfg.accel_mps2, (limit - v0) / interval), interval)
            elif action == Primitive.DECELERATE and v0 > 0.0:
                self._sim.accelerate(agent, -min(cfg.decel_mps2, v0 / interval), interval)
            else:
                self._sim.hold_speed(agent, min(v0, limit))
        return lane_change

    def _advance(self, acting: list[str]) -> tuple[IntervalEvents, list[str]]:
        """Simulate one decision interval; with nobody left on the road but AVs still to come,
        skip ahead interval by interval to the next one. The interval's events and the AVs that
        entered the road."""
        substeps = self.config.substeps
        events = self._sim.advance(substeps, watch=self._av_ids)
        joined = self._join_new_agents(events.departed)
        while (not joined and self._pending_avs() and self._sim.time_s < self._horizon_s
               and all(self._exit_of(a, events) for a in acting)):
            more = self._sim.advance(substeps, watch=self._av_ids)
            events.update(more)
            joined = self._join_new_agents(more.departed)
        return events, joined

    def _settle_early_exits(self, joined: list[str], events: IntervalEvents, after: Snapshot,
                            timed_out: bool) -> list[str]:
        """An AV that entered and left within one interval, or entered at the horizon, never
        acted: its exit is recorded in early_exits, not as an agent. The AVs that join as agents."""
        for agent in joined:
            if agent not in after.row_of:
                self.early_exits[agent] = self._exit_of(agent, events) or "teleported"
                if self.early_exits[agent] == "collided":
                    self.early_exit_causes[agent] = collision_cause(agent, events.collisions, self._recent_snaps)
            elif timed_out:
                self.early_exits[agent] = "timeout"
        return [a for a in joined if a not in self.early_exits]

    def _score(self, agent: str, events: IntervalEvents, before: Snapshot, after: Snapshot,
               timed_out: bool) -> _Outcome:
        """One acting AV's exit (if it left), its collision cause, and its reward for the interval."""
        cfg = self.config
        exit_ = self._exit_of(agent, events)
        if exit_ is None and agent not in after.row_of:
            exit_ = "teleported"  # removed by SUMO without a collision or arrival record
        if exit_ is None and timed_out:
            exit_ = "timeout"
        v_prev = float(before.speed_mps[before.row_of[agent]])
        if agent in after.row_of and exit_ in (None, "timeout"):
            v_now = float(after.speed_mps[after.row_of[agent]])
            accel = (v_now - v_prev) / cfg.decision_interval_s
        else:  # left the road during the interval: no reading after the exit
            v_now, accel = v_prev, 0.0
        jerk = (accel - self._prev_accel.get(agent, 0.0)) / cfg.decision_interval_s
        self._prev_accel[agent] = accel
        self._decisions[agent] = self._decisions.get(agent, 0) + 1
        terms = reward_terms(cfg.reward, speed_mps=v_now, speed_limit_mps=cfg.scenario.speed_limit_mps,
                             accel_mps2=accel, jerk_mps3=jerk, collided=exit_ == "collided",
                             arrived=exit_ == "arrived")
        cause = collision_cause(agent, events.collisions, self._recent_snaps) if exit_ == "collided" else None
        return _Outcome(exit_, cause, terms, float(sum(terms.values())), v_now)

    def _fill_info(self, info: dict[str, Any], agent: str, outcome: _Outcome, lane_change: str | None) -> None:
        """What an acting AV's infos report of the interval it drove: reward terms, lane change,
        speed and acceleration, and on its exit the exit, its trip and any collision cause."""
        info["rewards"] = outcome.terms
        info["lane_change"] = lane_change
        info["speed_mps"] = outcome.speed_mps
        info["accel_mps2"] = self._prev_accel[agent]
        if outcome.exit is not None:
            info["exit"] = outcome.exit
            info["trip"] = {"decisions": self._decisions[agent], "exit": outcome.exit,
                            "depart_time_s": self._depart_time[agent]}
        if outcome.cause is not None:
            info["collision_cause"] = info["trip"]["collision_cause"] = outcome.cause

    def _check_actions(self, actions: Any, acting: list[str]) -> None:
        """Refuse actions that would be dropped or misread: no dict, a key that is no agent of this
        env (a typo, another naming), a bool (True is 1 to Python, "accelerate"), a float or a
        primitive out of range. An acting agent without an action keeps. An action for an AV that is
        not acting now is ignored, as PettingZoo's wrappers do: the step an AV leaves in still
        returns its observation, so a policy mapped over that observation answers for it too."""
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions is {actions!r}: a dict from each acting agent to its action "
                            f"(env.agents; {{}} keeps them all)")
        unknown = [a for a in actions if a not in self._slot]
        if unknown:
            verb = "is" if len(unknown) == 1 else "are"
            raise ValueError(f"actions for {', '.join(map(repr, unknown))}, which {verb} no agent of this env: its "
                             f"agents are {self.possible_agents[0]} .. {self.possible_agents[-1]}, acting now: "
                             f"{', '.join(acting) or 'none'}")
        for agent, action in actions.items():
            if not (isinstance(action, (int, np.integer)) and not isinstance(action, bool)
                    and 0 <= int(action) < N_PRIMITIVES):
                raise ValueError(f"action for {agent} is {action!r}: an integer 0..{N_PRIMITIVES - 1} "
                                 f"({', '.join(f'{i} {n}' for i, n in enumerate(ACTIONS))})")

    def _exit_info(self, agent: str) -> dict[str, Any]:
        """Infos of an AV that left the road this step: those of its last
        observation, with the intent labels of the interval it just drove."""
        info = dict(self._last_info[agent])
        info["intent_labels"] = tuple(self._labels_now.get(v, -1) for v in info["neighbor_ids"])
        return info

    def state(self) -> np.ndarray:
        """Global state for centralised critics (see :func:`uamp.env.features.global_state`)."""
        sc = self.config.scenario
        if self._snap is None:
            return np.zeros(self._state_space.shape, dtype=np.float32)
        snap = self._snap
        av_slot = np.fromiter((self._slot.get(v, -1) for v in snap.ids), dtype=np.int64, count=len(snap.ids))
        return F.global_state(snap.x_m, snap.lane, snap.speed_mps, snap.accel_mps2, av_slot,
                              num_avs=sc.num_avs, lanes=sc.lanes, length_m=sc.length_m,
                              speed_limit_mps=sc.speed_limit_mps)

    def close(self) -> None:
        """Stop SUMO; safe to call more than once."""
        self._close_sim()

    # -- internals ------------------------------------------------------------
    def _close_sim(self) -> None:
        if self._sim is not None:
            self._sim.close()
            self._sim = None

    def _pending_avs(self) -> bool:
        return len(self._seen) < len(self.possible_agents)

    def _join_new_agents(self, departed: list[str] | None = None) -> list[str]:
        if departed is None:
            departed = list(self._sim.api.simulation.getDepartedIDList()) if self._sim else []
        joined = [v for v in departed if v in self._slot and v not in self._seen]
        now = self._sim.time_s if self._sim else 0.0
        for agent in joined:
            self._seen.add(agent)
            self._depart_time[agent] = now
        if joined and not self.agents:
            self.agents = list(joined)
        return joined

    @staticmethod
    def _exit_of(agent: str, events: Any) -> str | None:
        if agent in events.collided:
            return "collided"
        if agent in events.teleported:
            return "teleported"
        if agent in events.arrived:
            return "arrived"
        return None

    def _observe(self, agents: list[str]) -> tuple[dict, dict]:
        cfg = self.config
        sc = cfg.scenario
        snap = self._snap
        assert snap is not None
        labels_now = self._labels_now = self._labels_since_last(snap)
        if not agents:
            return {}, {}
        ego_rows = np.fromiter((snap.row_of[a] for a in agents), dtype=np.int64, count=len(agents))
        hood = F.neighborhood(snap.x_m, snap.lane, snap.speed_mps, ego_rows, radius_m=cfg.perception_radius_m,
                              k=cfg.max_neighbors, lanes=sc.lanes, neighbor_order=cfg.neighbor_order)
        nbr_rows = hood.rows
        obs_arr = F.observations(snap.x_m, snap.lane, snap.speed_mps, snap.accel_mps2, snap.is_av, ego_rows,
                                 nbr_rows, hood.density, lanes=sc.lanes, speed_limit_mps=sc.speed_limit_mps,
                                 radius_m=cfg.perception_radius_m, lat_m=snap.lat_m,
                                 lat_speed_mps=snap.lat_speed_mps, blinker=snap.blinker,
                                 role_gaps=cfg.role_gap_features)
        ttc = hood.ttc_s
        obs: dict[str, np.ndarray] = {}
        out: dict[str, dict] = {}
        ids_all = snap.ids
        lanes_of = snap.lane.tolist()
        speed_of = snap.speed_mps.tolist()
        x_of = snap.x_m.tolist()
        ttc = ttc.tolist()
        no_labels = (-1,) * cfg.max_neighbors
        style = self._style
        masks = self._lane_masks
        for i, (agent, row, nbrs) in enumerate(zip(agents, ego_rows.tolist(), nbr_rows.tolist())):
            lane = lanes_of[row]
            ids = tuple([ids_all[r] if r >= 0 else "" for r in nbrs])
            prev = self._prev_neighbors.get(agent)
            obs[agent] = self._last_obs[agent] = obs_arr[i]
            out[agent] = {
                "action_mask": masks[lane].copy(),
                "neighbor_ids": ids,
                "neighbor_styles": tuple([style.get(v, "") for v in ids]),
                "intent_labels": no_labels if prev is None else tuple([labels_now.get(v, -1) for v in prev]),
                "speed_mps": speed_of[row],
                "lane": lane,
                "x_m": x_of[row],
                "ttc_s": ttc[i],
            }
            self._prev_neighbors[agent] = ids
            self._last_info[agent] = out[agent]
        return obs, out

    def _labels_since_last(self, snap: Snapshot) -> dict[str, int]:
        """Intent labels of the HDVs seen in the previous snapshot that are still on the road."""
        prev = self._label_snap
        self._label_snap = snap
        if prev is None:
            return {}
        row_of, prev_row_of = snap.row_of, prev.row_of
        common = [v for v, av in zip(prev.ids, prev.is_av.tolist()) if not av and v in row_of]
        if not common:
            return {}
        labels = F.intent_labels_of_rows(prev.lane, snap.lane, prev.speed_mps, snap.speed_mps,
                                         np.array([prev_row_of[v] for v in common], dtype=np.int64),
                                         np.array([row_of[v] for v in common], dtype=np.int64),
                                         snap.time_s - prev.time_s, self.config.intent_threshold_mps2)
        return dict(zip(common, labels.tolist()))
