"""Rule-based baselines: MVCM car following (paper appendix "Baseline Details"),
the ``idm`` reference in which SUMO itself drives the AVs, a random floor, and
the three reference policies a learned method is compared with (``keep``,
``max-speed``, ``safe-follow``; see "Reference policies" below).

MVCM (Wang et al. 2021, ``wang2021mvcm``) is described in the paper only as "a
V2X-based car-following model that incorporates the optimal velocities of
multiple preceding vehicles with memory mechanisms". We could not access the
original article, so :class:`MVCMPolicy` implements *our reading* of it: the
standard form of that model family, an optimal-velocity (OV) car-following
model (Bando et al. 1995) extended to ``m`` preceding vehicles with weights
``beta_j`` (Ge, Dai & Dong 2004; Peng & Sun 2010) and an optimal-velocity-change
memory term (the OVCM of Peng et al.; its multi-vehicle extensions, "MOVCM").

Model, for AV ``n`` at decision time ``t``::

    a_n(t) = kappa * [U_n(t) - v_n(t)] + lambda * sum_j w_j * [V(s_j(t)) - V(s_j(t - tau))]

    U_n(t) = sum_j w_j * V(s_j(t))                      (weighted optimal velocity of m leaders)
    s_1    = dx_1 - L,   s_j = dx_j - dx_{j-1} - L      (net gap in front of the (j-1)-th leader)
    V(s)   = v_max * [tanh((s - s_c) / w) + tanh(s_c / w)] / [1 + tanh(s_c / w)]

``dx_j`` is the distance to the j-th vehicle ahead in the AV's lane (from the
observation), ``L`` the vehicle length. ``V`` is Bando's tanh optimal velocity
with a length scale ``w`` and normalised so that V(0) = 0 and V(inf) = v_max.
``w_j`` are the Ge et al. weights ``beta_j`` renormalised over the headways
actually observed: with fewer than ``m`` leaders within the perception radius
the model uses the ones it sees (one leader: Bando's OVM plus memory; none:
free road, U = v_max). The memory term of headway j is the change of its optimal
velocity over the memory time ``tau``, taken only when the same two vehicles
formed that headway ``tau`` ago (stable ``neighbor_ids``); after a cut-in or
cut-out that headway has no memory and contributes 0.

Parameters (:class:`MVCMParams`), with value and unit:

    m        = 3                            preceding vehicles used
    beta     = (2/3, 2/9, 1/9)              Ge, Dai & Dong 2004: beta_j = (m-1)/m^j, beta_m = 1/m^(m-1)
    kappa    = 0.85 1/s                     sensitivity; Helbing & Tilch 1998 OVM calibration
    lambda   = 0.3 1/s                      memory gain (ours)
    tau      = 1 s                          memory time = one decision interval
    v_max    = speed_limit_mps              35 m/s on the presets (20 on the free-flow ones)
    s_c      = 25 m                         gap at which V = v_max / 2 (ours)
    w        = 10 m                         width of the tanh (ours); V(40 m) = 0.95 v_max
    L        = 5 m                          SUMO's passenger-car length

Sources (cited from the literature as we know it; neither the MVCM nor the OVCM
article was available to us): M. Bando et al., Phys. Rev. E 51 (1995) 1035 (OV
model); D. Helbing, B. Tilch, Phys. Rev. E 58 (1998) 133 (OV calibration);
H.X. Ge, S.Q. Dai, L.Y. Dong, Phys. Rev. E 70 (2004) 066134 and G.H. Peng,
D.H. Sun, Phys. Lett. A 374 (2010) 1694 (several preceding vehicles, weights
beta_j); G.H. Peng et al., the optimal-velocity-changes-with-memory model
(OVCM; Commun. Nonlinear Sci. Numer. Simul. 40 (2016) 197). The values marked
"ours" were chosen for a 20 m/s highway (equilibrium time headway about 2 s
between 15 and 20 m/s) and are not from the MVCM article.

From acceleration to primitives. Each decision the continuous ``a_n`` is turned
into the primitive (keep, accelerate +accel_mps2, decelerate -decel_mps2 for one
interval, speed capped at the limit) whose speed at the end of the interval is
closest to ``v + a_n * dt``; ties go to keep. The AV never changes lane (MVCM is
a car-following model).

Safety rule. The primitives are coarse and agent-controlled AVs run with
SUMO's safety checks off (``uamp.sim.highway.SPEED_MODE_ALL_CHECKS_OFF``), so an
unsafe choice really crashes. A primitive is allowed only if, with the leader
braking at ``leader_brake_mps2`` = 4.5 m/s^2 (SUMO's default passenger
``decel``; our HDV types keep it) from now on, (i) the gap at the end of the
interval is at least ``min_gap_m`` = 2 m and (ii) the AV can still stop behind
the leader with the decelerate primitive (``decel_mps2``) afterwards, keeping
``min_gap_m`` at the closest point. With no leader in the observation the AV
assumes a stopped vehicle at the limit of what it can see ("drive within
sight"): the perception radius, or, when all K neighbour slots are filled, the
distance of the K-th neighbour, since a leader can be crowded out of the K
nearest by dense adjacent lanes (:func:`sight_distance_m`).
If the MVCM choice fails, it is downgraded accelerate -> keep -> decelerate;
decelerate is the fallback.

Reference policies. ``keep`` always keeps (holds the speed of the AV's first
decision, its entry speed); ``max-speed`` accelerates while below the limit, then
keeps; ``safe-follow`` is ``max-speed`` downgraded by MVCM's safety rule
(:func:`safety_rule`, the same function MVCM uses). None changes lane. A learned
method whose greedy actions match one of them in 90% or more of its decisions is
flagged degenerate (:mod:`uamp.experiments.evaluate`).

Limitation: the rule protects against the leader only. An HDV in the next lane that
changes in close ahead and much slower (SUMO's LC2013 judges the AV's gap with the AV
vType's ``decel`` of 4.5 m/s^2, more than the 3 m/s^2 of the decelerate primitive)
can leave a gap that no primitive absorbs. Guarding adjacent lanes as well would
make the AV crawl past every slow car beside it, so we do not.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from uamp.algos.primitive_reference import PrimitiveReferencePolicy
from uamp.algos.safety import (braking_motion, downgrade, min_gap_while_braking, primitive_is_safe,  # noqa: F401 (re-exported)
                               primitive_motion)
from uamp.config import EnvConfig
from uamp.env import features as F
from uamp.primitives import N_PRIMITIVES, Primitive
from uamp.scenarios.build import LANE_WIDTH_M

FOLLOWING: tuple[Primitive, ...] = (Primitive.KEEP, Primitive.ACCELERATE, Primitive.DECELERATE)
"""the only primitives a car-following model uses (never a lane change)"""


@dataclass(frozen=True)
class MVCMParams:
    """Parameters of our reading of MVCM (module docstring)."""

    weights: tuple[float, ...] = (2 / 3, 2 / 9, 1 / 9)
    """beta_j of the m preceding vehicles, nearest first (Ge, Dai & Dong 2004; m = len)"""
    sensitivity_per_s: float = 0.85
    """kappa: relaxation rate towards the optimal velocity [1/s] (Helbing & Tilch 1998)"""
    memory_gain_per_s: float = 0.3
    """lambda: gain of the optimal-velocity change over the memory time [1/s] (ours)"""
    memory_s: float = 1.0
    """tau: memory time, a multiple of the decision interval [s]"""
    ov_inflection_m: float = 25.0
    """s_c: gap at which the optimal velocity is v_max / 2 [m] (ours)"""
    ov_width_m: float = 10.0
    """w: length scale of the tanh optimal velocity [m] (ours)"""
    vehicle_length_m: float = 5.0
    """L: length of the vehicle ahead, subtracted from dx to give the net gap [m]"""
    leader_brake_mps2: float = 4.5
    """safety rule: worst-case braking of the leader [m/s^2] (SUMO passenger 'decel')"""
    min_gap_m: float = 2.0
    """safety rule: smallest net gap allowed, now and in the stopping manoeuvre [m]"""

    def __post_init__(self) -> None:
        if not self.weights or any(b <= 0 for b in self.weights):
            raise ValueError(f"invalid weights={self.weights!r}: one or more positive weights")
        for name in ("sensitivity_per_s", "memory_s", "ov_width_m", "leader_brake_mps2"):
            if not getattr(self, name) > 0:
                raise ValueError(f"invalid {name}={getattr(self, name)!r}: a positive number")
        for name in ("memory_gain_per_s", "ov_inflection_m", "vehicle_length_m", "min_gap_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"invalid {name}={getattr(self, name)!r}: a non-negative number")


# -- pure model ----------------------------------------------------------------
def optimal_velocity(gap_m: float | np.ndarray, v_max_mps: float, inflection_m: float,
                     width_m: float) -> float | np.ndarray:
    """Bando's tanh optimal velocity of a net gap, normalised to V(0) = 0, V(inf) = v_max [m/s].
    Negative gaps (overlap) give 0."""
    t0 = math.tanh(inflection_m / width_m)
    s = np.maximum(gap_m, 0.0)
    return v_max_mps * (np.tanh((s - inflection_m) / width_m) + t0) / (1.0 + t0)


def mvcm_acceleration(speed_mps: float, gaps_m: Sequence[float], past_gaps_m: Sequence[float],
                      params: MVCMParams, v_max_mps: float) -> float:
    """MVCM desired acceleration [m/s^2] (module docstring formula).

    ``gaps_m`` are the observed headways s_1..s_k (k <= m, nearest first);
    ``past_gaps_m[j]`` is the same headway ``tau`` ago, NaN when there is no
    memory of it. Weights are renormalised over the k observed headways; with
    none the optimal velocity is v_max (free road).
    """
    k = min(len(gaps_m), len(params.weights))
    if k == 0:
        return params.sensitivity_per_s * (v_max_mps - speed_mps)
    w = np.asarray(params.weights[:k], dtype=np.float64)
    w = w / w.sum()
    ov = lambda s: optimal_velocity(np.asarray(s, dtype=np.float64), v_max_mps,  # noqa: E731
                                    params.ov_inflection_m, params.ov_width_m)
    ov_now = ov(gaps_m[:k])
    past = np.asarray(past_gaps_m[:k], dtype=np.float64)
    remembered = np.isfinite(past)
    change = np.where(remembered, ov_now - ov(np.where(remembered, past, 0.0)), 0.0)
    return float(params.sensitivity_per_s * (w @ ov_now - speed_mps) + params.memory_gain_per_s * (w @ change))


def nearest_primitive(desired_accel_mps2: float, speed_mps: float, *, interval_s: float,
                      speed_limit_mps: float, accel_mps2: float, decel_mps2: float) -> int:
    """The primitive whose speed after one interval is closest to v + a * dt (ties: keep)."""
    target = min(max(speed_mps + desired_accel_mps2 * interval_s, 0.0), speed_limit_mps)
    end_speed = {
        Primitive.KEEP: speed_mps,
        Primitive.ACCELERATE: min(speed_mps + accel_mps2 * interval_s, speed_limit_mps),
        Primitive.DECELERATE: max(speed_mps - decel_mps2 * interval_s, 0.0),
    }
    return int(min(FOLLOWING, key=lambda p: (abs(end_speed[p] - target), p != Primitive.KEEP)))


@dataclass(frozen=True)
class Leader:
    """One vehicle ahead in the ego's lane, read from the observation."""

    slot: int
    """index of its neighbour block in the observation"""
    dx_m: float
    """distance from the ego's front to its front [m]"""
    speed_mps: float


def leaders_in_lane(seen: F.DecodedObs) -> list[Leader]:
    """Vehicles ahead in the ego's lane (present, dlane == 0, dx > 0), nearest first, in
    one decoded observation (``ObservationLayout.decode`` of a single ``[D]`` vector)."""
    slots = np.flatnonzero(seen.present & (seen.dlane == 0) & (seen.dx_m > 0))
    slots = slots[np.argsort(seen.dx_m[slots], kind="stable")]
    return [Leader(int(k), float(seen.dx_m[k]), float(seen.speed_mps[k])) for k in slots]


def sight_distance_m(observation: np.ndarray, layout: F.ObservationLayout) -> float:
    """How far ahead in its own lane the AV can be sure the road is empty when it sees no leader [m].

    The observation holds the nearest K vehicles within the radius. When all K
    slots are filled, a same-lane vehicle that is not among them can be as close
    as the K-th neighbour's (Euclidean) distance, not only at the radius:
    in dense adjacent lanes the leader is crowded out of the observation.
    """
    seen = layout.decode(observation)
    if not seen.present.all():
        return layout.radius_m
    # The lateral offset is the stored dlane times the lane scale, not the rounded lane
    # difference of seen.distance_m: the same on 2, 3 and 5 lanes, but on 4 and 6 lanes
    # 1/3 and 1/5 are inexact in float32 and the two differ in the last bits. Kept as
    # MVCM has always computed it.
    stored_dlane = layout.blocks(np.asarray(observation, dtype=np.float64))[:, F.NEIGHBOR_COLUMN["dlane"]]
    lateral_m = stored_dlane * layout.lane_scale * LANE_WIDTH_M
    return float(min(np.hypot(seen.dx_m, lateral_m).max(), layout.radius_m))


def headways(leaders: Sequence[Leader], ids: Sequence[str] | None, m: int,
             vehicle_length_m: float) -> dict[tuple[str, str], float]:
    """Net gaps s_1..s_m keyed by the pair (vehicle behind, vehicle ahead); "ego" is the AV.

    Without neighbour ids the pair is named by leader rank, so memory then
    follows the j-th headway whoever forms it.
    """
    out: dict[tuple[str, str], float] = {}
    behind, x_behind = "ego", 0.0
    for j, leader in enumerate(leaders[:m]):
        name = ids[leader.slot] if ids is not None and ids[leader.slot] else f"#{j + 1}"
        out[(behind, name)] = leader.dx_m - x_behind - vehicle_length_m
        behind, x_behind = name, leader.dx_m
    return out


def safety_rule(action: int, observation: np.ndarray, layout: F.ObservationLayout, env_config: EnvConfig,
                params: MVCMParams) -> int:
    """``action`` (a car-following primitive) after the safety rule (module docstring): with
    the nearest leader in the ego's lane, or a stopped car at the edge of sight, downgraded
    accelerate -> keep -> decelerate until :func:`primitive_is_safe`; decelerate is the fallback.
    Shared by MVCM and the ``safe-follow`` reference."""
    cfg, p = env_config, params
    seen = layout.decode(observation)
    speed = float(seen.ego_speed_mps)
    leaders = leaders_in_lane(seen)
    if leaders:
        gap, v_leader = leaders[0].dx_m - p.vehicle_length_m, leaders[0].speed_mps
    else:  # drive within sight: a stopped vehicle may be just beyond what the AV sees
        gap = sight_distance_m(observation, layout) - p.vehicle_length_m
        v_leader = 0.0
    return downgrade(action, speed, gap, v_leader, cfg, p)


# -- policies ------------------------------------------------------------------
class MVCMPolicy:
    """MVCM car following with the safety rule (module docstring); never changes lane."""

    name = "mvcm"
    paper_name = "MVCM"
    env_overrides: Mapping[str, Any] = MappingProxyType({})

    def __init__(self, env_config: EnvConfig, params: MVCMParams | None = None) -> None:
        self.env_config = env_config
        self.params = params or MVCMParams()
        self.layout = F.ObservationLayout.for_env(env_config)
        steps = self.params.memory_s / env_config.decision_interval_s
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ValueError(f"invalid memory_s={self.params.memory_s!r}: a positive multiple of "
                             f"decision_interval_s={env_config.decision_interval_s}")
        self.memory_steps = int(round(steps))
        self.history: dict[str, deque[tuple[np.ndarray, tuple[str, ...] | None]]] = {}
        """per agent: its last ``memory_steps`` (observation, neighbour ids), oldest first"""

    def reset(self) -> None:
        self.history.clear()

    def desired_acceleration(self, agent: str, observation: np.ndarray,
                             ids: Sequence[str] | None) -> float:
        """MVCM acceleration of ``agent`` now, using its memory (does not update it)."""
        cfg, p = self.env_config, self.params
        m = len(p.weights)
        seen = self.layout.decode(observation)
        now = headways(leaders_in_lane(seen), ids, m, p.vehicle_length_m)
        past: dict[tuple[str, str], float] = {}
        hist = self.history.get(agent)
        if hist is not None and len(hist) == self.memory_steps:
            old_obs, old_ids = hist[0]
            past = headways(leaders_in_lane(self.layout.decode(old_obs)), old_ids, m, p.vehicle_length_m)
        return mvcm_acceleration(float(seen.ego_speed_mps), list(now.values()),
                                 [past.get(pair, math.nan) for pair in now], p, cfg.scenario.speed_limit_mps)

    def choose(self, agent: str, observation: np.ndarray, ids: Sequence[str] | None) -> int:
        """MVCM's primitive, downgraded by the safety rule."""
        cfg, p = self.env_config, self.params
        v_lim = cfg.scenario.speed_limit_mps
        seen = self.layout.decode(observation)
        speed = float(seen.ego_speed_mps)
        a_des = self.desired_acceleration(agent, observation, ids)
        action = nearest_primitive(a_des, speed, interval_s=cfg.decision_interval_s, speed_limit_mps=v_lim,
                                   accel_mps2=cfg.accel_mps2, decel_mps2=cfg.decel_mps2)
        return safety_rule(action, observation, self.layout, cfg, p)

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]]) -> dict[str, int]:
        actions: dict[str, int] = {}
        for agent, obs in observations.items():
            info = infos.get(agent, {})
            ids = tuple(info["neighbor_ids"]) if "neighbor_ids" in info else None
            actions[agent] = self.choose(agent, obs, ids)
            self.history.setdefault(agent, deque(maxlen=self.memory_steps)).append(
                (np.array(obs, dtype=np.float32, copy=True), ids))
        for agent in [a for a in self.history if a not in observations]:  # left the road: never returns
            del self.history[agent]
        return actions


class RandomPolicy:
    """Reference floor for learning curves: a uniformly random allowed primitive,
    from its own generator (seeded, reset with the policy)."""

    name = "random"
    paper_name = "Random"
    env_overrides: Mapping[str, Any] = MappingProxyType({})

    def __init__(self, env_config: EnvConfig | None = None, seed: int = 0) -> None:
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]]) -> dict[str, int]:
        actions = {}
        for agent in observations:
            mask = np.asarray(infos.get(agent, {}).get("action_mask", np.ones(N_PRIMITIVES)), dtype=bool)
            actions[agent] = int(self._rng.choice(np.flatnonzero(mask)))
        return actions


# -- reference policies ----------------------------------------------------------
# Fixed behaviours a learned policy is compared with: a learned method whose greedy actions
# match one of them in 90% or more of its decisions is flagged degenerate
# (uamp.experiments.evaluate). None of them ever changes lane.
class KeepPolicy:
    """Reference ``keep``: always the keep primitive, so every AV holds the speed it had at
    its first decision (SUMO drives it until then: its entry speed)."""

    name = "keep"
    paper_name = "Keep"
    env_overrides: Mapping[str, Any] = MappingProxyType({})

    def __init__(self, env_config: EnvConfig | None = None) -> None:
        self.env_config = env_config

    def reset(self) -> None:
        pass

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]]) -> dict[str, int]:
        return {agent: int(Primitive.KEEP) for agent in observations}


class IDMPolicy(KeepPolicy):
    """The "human-like AV" reference: SUMO's IDM and LC2013 drive the AVs
    (``av_control='sumo'``, the env ignores actions); ``act`` returns keep."""

    name = "idm"
    paper_name = "IDM (SUMO)"
    env_overrides: Mapping[str, Any] = MappingProxyType({"av_control": "sumo"})


class MaxSpeedPolicy:
    """Reference ``max-speed``: accelerate while below the speed limit, then keep; it never
    brakes and never changes lane."""

    name = "max-speed"
    paper_name = "Max-speed"
    env_overrides: Mapping[str, Any] = MappingProxyType({})

    def __init__(self, env_config: EnvConfig) -> None:
        self.env_config = env_config
        self.layout = F.ObservationLayout.for_env(env_config)

    def reset(self) -> None:
        pass

    def choose(self, observation: np.ndarray, info: Mapping[str, Any]) -> int:
        # The env's own speed reading when there is one: the observation's v / v_lim is
        # float32, and the env accelerates only while v < v_lim exactly.
        speed = float(info["speed_mps"]) if "speed_mps" in info else float(self.layout.decode(observation).ego_speed_mps)
        below = speed < self.env_config.scenario.speed_limit_mps
        return int(Primitive.ACCELERATE if below else Primitive.KEEP)

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]]) -> dict[str, int]:
        return {agent: self.choose(obs, infos.get(agent, {})) for agent, obs in observations.items()}


class SafeFollowPolicy(MaxSpeedPolicy):
    """Reference ``safe-follow``: ``max-speed``'s choice unless MVCM's safety rule objects,
    then whatever the rule requires (:func:`safety_rule`: keep, else decelerate); never
    changes lane. At the limit it starts from keep, which the env applies exactly as it
    applies accelerate there, so this is "accelerate unless the rule objects"."""

    name = "safe-follow"
    paper_name = "Safe-follow"

    def __init__(self, env_config: EnvConfig, params: MVCMParams | None = None) -> None:
        super().__init__(env_config)
        self.params = params or MVCMParams()

    def choose(self, observation: np.ndarray, info: Mapping[str, Any]) -> int:
        return safety_rule(super().choose(observation, info), observation, self.layout, self.env_config, self.params)


REFERENCES: tuple[str, ...] = (KeepPolicy.name, MaxSpeedPolicy.name, SafeFollowPolicy.name)
"""the reference policies a learned method's actions are compared with (degenerate flag)"""

RuleBasedPolicy = (MVCMPolicy | IDMPolicy | RandomPolicy | KeepPolicy | MaxSpeedPolicy | SafeFollowPolicy
                   | PrimitiveReferencePolicy)
RULE_BASED: dict[str, Callable[[EnvConfig], RuleBasedPolicy]] = {
    cls.name: cls for cls in (MVCMPolicy, IDMPolicy, RandomPolicy, KeepPolicy, MaxSpeedPolicy, SafeFollowPolicy,
                              PrimitiveReferencePolicy)}
"""Rule-based methods by name; each is built as ``cls(env_config)``."""
