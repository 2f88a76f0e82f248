"""Typed, frozen configuration: the single source of truth for every setting.

Each field carries its unit in its name or docstring. Presets (YAML files in
``uamp/scenarios/presets``) only override fields; derived quantities are
properties; validation happens in ``__post_init__`` and raises
:class:`ConfigError` naming the field, the value and what is allowed.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import functools
import inspect
import math
import numbers
import textwrap
import types
import typing
from dataclasses import dataclass, field, fields
from typing import Any, Iterable, Mapping, TypeVar

from uamp.primitives import ACTIONS  # noqa: F401  (re-exported: the primitives' names)

STYLES: tuple[str, ...] = ("aggressive", "normal", "cautious")
"""HDV driving styles, in the order used by every style mix."""

STYLE_MIXES: dict[str, tuple[float, float, float]] = {
    # Paper appendix A: shares of (aggressive, normal, cautious) drivers.
    "balanced": (0.2, 0.6, 0.2),
    "aggressive": (0.6, 0.3, 0.1),
    "cautious": (0.1, 0.3, 0.6),
}
"""Named HDV style mixes of the paper's appendix."""

DENSITIES_VPH: dict[str, float] = {"low": 800.0, "medium": 1200.0, "high": 1600.0}
"""Named traffic densities of the paper's appendix [veh/h]."""

SPEED_FACTOR_MIN, SPEED_FACTOR_MAX = 0.2, 2.0
"""SUMO's default cut of a vehicle's speed factor: draws outside [0.2, 2] are redrawn [-]."""
AV_LANE_CHANGE_S = 0.8
"""how long an AV's lane change takes when lane changes have a duration (``ScenarioConfig.
lane_change_duration_s`` > 0): an agent's lane change is one primitive, done before the next
decision (so decisions are at least this long), hence a lateral speed of 3.2 m / 0.8 s = 4 m/s.
Written as the vType's ``maxSpeedLat``, which SUMO prefers to the global duration (measured on
1.28: 8 steps of 0.1 s; ``vehicle.setMaxSpeedLat`` instead falls back to 1 m/s after the lane
index switches)."""

ROLE_SLOTS: tuple[str, ...] = ("leader", "follower", "left_leader", "left_follower", "right_leader",
                               "right_follower")
"""The fixed roles of the first neighbour slots under ``neighbor_order='roles'``, slot i holding
role i: the nearest vehicle ahead (dx > 0) and behind (dx <= 0) in the ego's lane, the lane to
its left (lane index + 1) and to its right (index - 1), within the perception radius
(docs/design.md, "Observation"; selected in :func:`uamp.env.features.select_slots`)."""

NEIGHBOR_ORDERS: tuple[str, ...] = ("roles", "nearest")
"""How neighbours are assigned to observation slots (``EnvConfig.neighbor_order``)."""

DEFAULT_ALPHA_PER_M: float = 0.05
"""Default spatial decay alpha of the proximity weights (6) [1/m]: a neighbour's
weight halves every ln 2 / 0.05 = 13.9 m, so within the default 100 m
perception radius the nearest few HDVs dominate (e^-5 = 0.7% at 100 m relative
to one at 0 m). Here, not in :mod:`uamp.uncertainty` (which re-exports it), so that the
settings that default to it (``PPOConfig``, ``uamp intent eval``) import without torch."""

PREDICTOR_HIDDEN: int = 32
"""Default LSTM and attention width H of the intent predictor (``PredictorConfig.hidden``,
``PPOConfig.predictor_hidden``, ``uamp intent train --hidden``); here so that those settings
import without torch."""



class ConfigError(ValueError):
    """A configuration value is invalid; the message names field, value and what is allowed."""

    def __init__(self, field_name: str, value: Any, allowed: str) -> None:
        self.field_name = field_name
        self.value = value
        self.allowed = allowed
        super().__init__(f"invalid {field_name}={value!r}: {allowed}")


def did_you_mean(value: Any, names: Iterable[str]) -> str:
    """``"did you mean 'NAME'? "`` for the one of ``names`` closest to a mistyped ``value``
    (:func:`difflib.get_close_matches`), or ``""`` when none is close: the start of an error's
    "allowed" part, before the list of the names."""
    close = difflib.get_close_matches(str(value), list(names), n=1)
    return f"did you mean {close[0]!r}? " if close else ""


def _require(ok: bool, field_name: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(field_name, value, allowed)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def is_integer(value: Any) -> bool:
    """An integer setting's value: an int, never a bool (Python counts True as 1) and never a
    float (1.5 is not truncated to 1)."""
    return isinstance(value, int) and not isinstance(value, bool)


SEED_ALLOWED = "an integer >= 0"
"""what every seed setting allows (numpy.random.SeedSequence takes no negative entropy)"""


def is_seed(value: Any) -> bool:
    """A seed: an integer >= 0 (numpy's too), never a bool or a float."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool) and value >= 0


def check_seed(field_name: str, value: Any) -> int:
    """``value`` as a seed, or :class:`ConfigError` naming ``field_name``: every seed is split with
    ``numpy.random.SeedSequence``, which refuses a negative one with a bare ValueError."""
    _require(is_seed(value), field_name, value, SEED_ALLOWED)
    return int(value)


def resolve_style_mix(value: Any) -> tuple[float, float, float]:
    """A style mix from a name (``balanced``, ``aggressive``, ``cautious``) or three shares."""
    if isinstance(value, str):
        if "," in value:  # the command line's "a,n,c"
            try:
                value = [float(x) for x in value.split(",")]
            except ValueError:
                raise ConfigError("style_mix", value,
                                  "a name or three comma-separated shares, e.g. 0.2,0.6,0.2") from None
        elif value not in STYLE_MIXES:
            raise ConfigError("style_mix", value, f"one of {sorted(STYLE_MIXES)} or three shares summing to 1")
        else:
            return STYLE_MIXES[value]
    try:
        shares = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise ConfigError("style_mix", value, "a name or three shares (aggressive, normal, cautious)") from None
    if len(shares) != 3:
        raise ConfigError("style_mix", value, "three shares (aggressive, normal, cautious)")
    return shares  # type: ignore[return-value]


def resolve_density(value: Any) -> float:
    """A density in veh/h from a name (``low``, ``medium``, ``high``) or a number."""
    if isinstance(value, str):
        if value in DENSITIES_VPH:
            return DENSITIES_VPH[value]
        try:
            return float(value)
        except ValueError:
            raise ConfigError("density_vph", value, f"a number of veh/h or one of {sorted(DENSITIES_VPH)}") from None
    return value


@dataclass(frozen=True)
class ScenarioConfig:
    """A straight mixed-traffic highway (paper appendix A)."""

    lanes: int = 3
    """number of lanes (1 to 6); SUMO lane 0 is the rightmost"""
    length_m: float = 1000.0
    """road length from the entry to the AVs' goal [m]"""
    speed_limit_mps: float = 20.0
    """speed limit of every lane [m/s]"""
    density_vph: float = field(default=1200.0, metadata={"cli": "--density", "cli_type": str})
    """total vehicle generation rate, AVs included [veh/h] (paper: 800/1200/1600); or low, medium, high"""
    num_avs: int = 10
    """number of AVs; they replace part of the flow, total demand unchanged (paper: 5/10/20)"""
    style_mix: tuple[float, float, float] = field(default=STYLE_MIXES["balanced"], metadata={"cli_type": str})
    """shares of aggressive, normal and cautious HDVs: balanced, aggressive, cautious, or 'a,n,c' summing to 1"""
    warmup_s: float = 60.0
    """HDV-only traffic before the first AV may depart, so the road is populated [s]"""
    av_window_s: float = 90.0
    """AVs depart evenly among the vehicles entering in this window after warm-up [s]"""
    max_episode_s: float = 200.0
    """episode time limit counted from the end of warm-up; AVs still driving then time out [s]"""
    hdv_speed_factor: float = 1.0
    """mean HDV desired speed as a multiple of the speed limit [-] (SUMO vType speedFactor; 1.0 is
    SUMO's default); HDVs also enter at their desired speed, if it is safe"""
    hdv_speed_dev: float = 0.1
    """standard deviation across HDVs of that multiple [-] (SUMO speedDev; 0.1 is SUMO's default),
    normal, redrawn outside [0.2, 2]"""
    lane_change_duration_s: float = 4.0
    """how long an HDV's lane change takes, moving sideways at lane width / duration [s] (SUMO
    --lanechange.duration; drivers take 3 to 6 s, docs/design.md, 'Lane changes that show'); 0 =
    instantaneous, SUMO's default and wave 1's. The lane index switches halfway through."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "style_mix", resolve_style_mix(self.style_mix))
        object.__setattr__(self, "density_vph", resolve_density(self.density_vph))
        _require(is_integer(self.lanes) and 1 <= self.lanes <= 6,
                 "lanes", self.lanes, "an integer from 1 to 6")
        _require(_is_number(self.length_m) and 100.0 <= self.length_m <= 20_000.0,
                 "length_m", self.length_m, "a length from 100 to 20000 m")
        _require(_is_number(self.speed_limit_mps) and 1.0 <= self.speed_limit_mps <= 70.0,
                 "speed_limit_mps", self.speed_limit_mps, "a speed from 1 to 70 m/s")
        _require(_is_number(self.density_vph) and 0.0 < self.density_vph <= 3000.0 * self.lanes,
                 "density_vph", self.density_vph,
                 f"a positive rate of at most {3000 * self.lanes} veh/h for {self.lanes} lane(s)")
        _require(all(_is_number(s) and s >= 0.0 for s in self.style_mix) and abs(sum(self.style_mix) - 1.0) < 1e-6,
                 "style_mix", self.style_mix, "three non-negative shares (aggressive, normal, cautious) summing to 1")
        _require(_is_number(self.warmup_s) and self.warmup_s >= 0.0, "warmup_s", self.warmup_s, "a duration >= 0 s")
        _require(_is_number(self.av_window_s) and self.av_window_s > 0.0,
                 "av_window_s", self.av_window_s, "a positive duration in s")
        _require(_is_number(self.max_episode_s) and self.max_episode_s > 0.0,
                 "max_episode_s", self.max_episode_s, "a positive duration in s")
        _require(_is_number(self.hdv_speed_factor) and SPEED_FACTOR_MIN <= self.hdv_speed_factor <= SPEED_FACTOR_MAX,
                 "hdv_speed_factor", self.hdv_speed_factor,
                 f"a multiple of the speed limit from {SPEED_FACTOR_MIN:g} to {SPEED_FACTOR_MAX:g} "
                 f"(SUMO's cut of the speed factor)")
        _require(_is_number(self.hdv_speed_dev) and 0.0 <= self.hdv_speed_dev <= 1.0,
                 "hdv_speed_dev", self.hdv_speed_dev, "a standard deviation from 0 to 1 (a multiple of the limit)")
        _require(_is_number(self.lane_change_duration_s) and 0.0 <= self.lane_change_duration_s <= 10.0,
                 "lane_change_duration_s", self.lane_change_duration_s,
                 "a duration from 0 (instantaneous) to 10 s")
        _require(is_integer(self.num_avs) and self.num_avs >= 1,
                 "num_avs", self.num_avs, "an integer >= 1")
        _require(self.num_avs <= self.max_avs, "num_avs", self.num_avs,
                 f"at most {self.max_avs}: the vehicles that {self.density_vph:g} veh/h brings in "
                 f"the {min(self.av_window_s, self.max_episode_s):g} s AV window (av_window_s, cut at "
                 f"max_episode_s; raise density_vph, av_window_s or max_episode_s)")

    @property
    def max_avs(self) -> int:
        """Most AVs the demand allows: the expected number of vehicles entering in the AV window.

        The demand ends at the horizon, so a window longer than ``max_episode_s``
        only holds the vehicles of ``max_episode_s``."""
        return int(self.density_vph * min(self.av_window_s, self.max_episode_s) / 3600.0)

    @property
    def horizon_s(self) -> float:
        """Simulated time at which an episode is cut [s]."""
        return self.warmup_s + self.max_episode_s


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the named reward terms (paper section 2, 'Reward Function'; docs/design.md,
    "Reward"; the terms in :func:`uamp.env.rewards.reward_terms`).

    Rewards are dimensionless, paid per AV and decision. The defaults pay for speed (a
    faster safe trip earns more undiscounted return, proved in :mod:`uamp.env.rewards`);
    ``efficiency_exponent=1.0, arrival=5.0`` give the reward of wave 1 exactly.
    """

    efficiency: float = 1.0
    """weight w_e of the efficiency term w_e * (v / v_lim)^p, paid every decision [reward per decision]"""
    efficiency_exponent: float = 2.0
    """p of the efficiency term, >= 1 [-]: a trip of length L at constant speed v earns about
    w_e * (L / (v_lim * decision interval)) * (v / v_lim)^(p - 1), so p > 1 pays for speed; 1.0 is
    wave 1's term, whose trip sum is the same at every speed"""
    collision: float = 20.0
    """penalty for a collision, paid once, on the step the AV collided (enters with a negative sign) [reward]"""
    arrival: float = 0.0
    """bonus for reaching the goal without collision, paid once [reward]; 0: not in the paper, and not
    needed to prefer the faster trip when p > 1 (wave 1: 5.0)"""
    accel: float = 0.1
    """weight of the penalty (a / 3 m/s^2)^2 on the interval-mean longitudinal acceleration a [reward per decision]"""
    jerk: float = 0.05
    """weight of the penalty (j / 3 m/s^3)^2 on the longitudinal jerk j between decisions [reward per decision]"""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            _require(_is_number(value) and value >= 0.0, f"reward.{f.name}", value, "a non-negative number")
        _require(self.efficiency_exponent >= 1.0, "reward.efficiency_exponent", self.efficiency_exponent,
                 "a number >= 1 (below 1 the efficiency term would pay for driving slowly)")


@dataclass(frozen=True)
class EnvConfig:
    """The multi-agent environment over SUMO (docs/design.md, "Environment")."""

    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    """the traffic scenario"""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """reward term weights"""
    step_length_s: float = 0.1
    """SUMO simulation step [s]"""
    decision_interval_s: float = 1.0
    """time one motion primitive is applied for [s]"""
    perception_radius_m: float = 100.0
    """AVs observe vehicles within this Euclidean distance [m]"""
    max_neighbors: int = 8
    """K, the observed neighbour slots (padded and masked); which vehicle sits in which slot is
    neighbor_order's"""
    lateral_obs: bool = True
    """each neighbour block ends with the vehicle's lateral offset in its lane, its lateral speed
    and its blinker (uamp.env.features.LATERAL_FEATURES), so a lane change shows before the lane
    index switches; False: wave 1's blocks, without them"""
    neighbor_order: str = "roles"
    """'roles': slots 0-5 hold the leader and follower in the ego's lane, the left lane and the right
    lane (each empty when absent, beyond the perception radius or when the lane does not exist),
    the other K - 6 slots the nearest of the rest; 'nearest': the nearest K by distance (wave 1)"""
    role_gap_features: bool = False
    """end the observation with two features per role slot (leader, follower, left_leader,
    left_follower, right_leader, right_follower): the net gap, bumper to bumper, / R, and the bounded
    inverse time to collision min(1 s / TTC, 1), 0 when not closing; zeros for an empty role
    (uamp.env.features.role_gap_values); needs neighbor_order 'roles'"""
    accel_mps2: float = 2.0
    """acceleration of the 'accelerate' primitive [m/s^2]"""
    decel_mps2: float = 3.0
    """deceleration of the 'decelerate' primitive [m/s^2]"""
    intent_threshold_mps2: float = 0.5
    """mean |acceleration| over an interval above which an HDV's intent is accelerate/decelerate [m/s^2]"""
    av_control: str = "agent"
    """'agent': actions drive the AVs, SUMO's safety checks off; 'sumo': SUMO's IDM/LC2013 drives them"""
    backend: str = "libsumo"
    """'libsumo' (in-process, fast) or 'traci' (socket; needed for sumo-gui)"""
    gui: bool = False
    """open sumo-gui (requires backend 'traci' and a display)"""
    time_to_teleport_s: float = -1.0
    """SUMO --time-to-teleport; -1 disables jam teleports [s]"""
    collision_action: str = "remove"
    """SUMO --collision.action: 'remove' or 'warn' ('teleport' and 'none' would hide crashes)"""

    def __post_init__(self) -> None:
        _require(isinstance(self.scenario, ScenarioConfig), "scenario", self.scenario, "a ScenarioConfig")
        _require(isinstance(self.reward, RewardConfig), "reward", self.reward, "a RewardConfig")
        _require(_is_number(self.step_length_s) and 0.01 <= self.step_length_s <= 1.0,
                 "step_length_s", self.step_length_s, "a step from 0.01 to 1 s")
        _require(_is_number(self.decision_interval_s) and self.decision_interval_s >= self.step_length_s
                 and abs(self.substeps * self.step_length_s - self.decision_interval_s) < 1e-9,
                 "decision_interval_s", self.decision_interval_s,
                 f"a positive multiple of step_length_s={self.step_length_s}")
        _require(_is_number(self.perception_radius_m) and self.perception_radius_m > 0,
                 "perception_radius_m", self.perception_radius_m, "a positive distance in m")
        _require(is_integer(self.max_neighbors) and 1 <= self.max_neighbors <= 64,
                 "max_neighbors", self.max_neighbors, "an integer from 1 to 64")
        _require(isinstance(self.lateral_obs, bool), "lateral_obs", self.lateral_obs, "True or False")
        _require(self.scenario.lane_change_duration_s == 0 or self.decision_interval_s >= AV_LANE_CHANGE_S - 1e-9,
                 "decision_interval_s", self.decision_interval_s,
                 f"at least {AV_LANE_CHANGE_S:g} s when lane changes last (scenario.lane_change_duration_s > 0): "
                 f"an AV's lane change takes {AV_LANE_CHANGE_S:g} s and must end before the next decision")
        _require(self.neighbor_order in NEIGHBOR_ORDERS, "neighbor_order", self.neighbor_order,
                 " or ".join(repr(o) for o in NEIGHBOR_ORDERS))
        _require(isinstance(self.role_gap_features, bool), "role_gap_features", self.role_gap_features,
                 "True or False")
        _require(not self.role_gap_features or self.neighbor_order == "roles", "role_gap_features",
                 self.role_gap_features, "True only with neighbor_order='roles' (the features are the role slots')")
        _require(self.neighbor_order != "roles" or self.max_neighbors >= len(ROLE_SLOTS),
                 "max_neighbors", self.max_neighbors,
                 f"at least {len(ROLE_SLOTS)} with neighbor_order='roles' (one slot per role: "
                 f"{', '.join(ROLE_SLOTS)}), or any from 1 to 64 with neighbor_order='nearest'")
        _require(_is_number(self.accel_mps2) and 0 < self.accel_mps2 <= 10,
                 "accel_mps2", self.accel_mps2, "from 0 (exclusive) to 10 m/s^2")
        _require(_is_number(self.decel_mps2) and 0 < self.decel_mps2 <= 10,
                 "decel_mps2", self.decel_mps2, "from 0 (exclusive) to 10 m/s^2")
        _require(_is_number(self.intent_threshold_mps2) and self.intent_threshold_mps2 > 0,
                 "intent_threshold_mps2", self.intent_threshold_mps2, "a positive acceleration in m/s^2")
        _require(self.av_control in ("agent", "sumo"), "av_control", self.av_control, "'agent' or 'sumo'")
        _require(self.backend in ("libsumo", "traci"), "backend", self.backend, "'libsumo' or 'traci'")
        _require(isinstance(self.gui, bool), "gui", self.gui, "True or False")
        _require(not self.gui or self.backend == "traci", "gui", self.gui, "True only with backend='traci'")
        _require(_is_number(self.time_to_teleport_s) and (self.time_to_teleport_s == -1 or self.time_to_teleport_s > 0),
                 "time_to_teleport_s", self.time_to_teleport_s, "-1 (off) or a positive duration in s")
        _require(self.collision_action in ("remove", "warn"), "collision_action", self.collision_action,
                 "'remove' or 'warn' (SUMO's 'teleport' and 'none' hide crashes)")

    @property
    def substeps(self) -> int:
        """SUMO steps per decision."""
        return max(1, round(self.decision_interval_s / self.step_length_s))

    @property
    def max_decisions(self) -> int:
        """Decision steps after warm-up before the episode is cut."""
        return math.ceil(self.scenario.max_episode_s / self.decision_interval_s)


def _field_names(cls: type) -> set[str]:
    return {f.name for f in fields(cls)}


def build_env_config(base: EnvConfig | None = None, overrides: Mapping[str, Any] | None = None) -> EnvConfig:
    """Apply flat overrides to ``base``: scenario fields, env fields, or ``reward.<term>``.

    Unknown names are refused with the list of allowed ones.
    """
    base = base or EnvConfig()
    scenario_kw: dict[str, Any] = {}
    reward_kw: dict[str, Any] = {}
    env_kw: dict[str, Any] = {}
    scenario_names = _field_names(ScenarioConfig)
    env_names = _field_names(EnvConfig) - {"scenario", "reward"}
    reward_names = _field_names(RewardConfig)
    for name, value in (overrides or {}).items():
        if name in scenario_names:
            scenario_kw[name] = value
        elif name in env_names:
            env_kw[name] = value
        elif name.startswith("reward.") and name[len("reward."):] in reward_names:
            reward_kw[name[len("reward."):]] = value
        elif name == "reward" and isinstance(value, Mapping):
            for term, weight in value.items():
                if term not in reward_names:
                    raise ConfigError(f"reward.{term}", weight, f"not a reward term; allowed: "
                                      f"{', '.join(sorted(reward_names))}")
            reward_kw.update(value)
        else:
            allowed = sorted(scenario_names | env_names | {f"reward.{n}" for n in reward_names})
            raise ConfigError(name, value, f"not a setting; allowed: {', '.join(allowed)}")
    scenario = dataclasses.replace(base.scenario, **scenario_kw)
    reward = dataclasses.replace(base.reward, **reward_kw)
    return dataclasses.replace(base, scenario=scenario, reward=reward, **env_kw)


def to_dict(config: Any) -> dict[str, Any]:
    """A JSON-ready dict of a (nested) config dataclass; :func:`from_dict` is its inverse."""
    return dataclasses.asdict(config)


C = TypeVar("C")


def from_dict(cls: type[C], data: Mapping[str, Any], *, prefix: str = "") -> C:
    """The config dataclass ``cls`` from a plain dict (JSON, YAML, a worker's arguments).

    The inverse of :func:`to_dict`: nested dataclasses are rebuilt from their dicts and
    lists become the tuples the field types name. Missing fields take their defaults;
    an unknown name is refused with the allowed ones (``prefix`` names the enclosing
    field in the message, e.g. ``ppo.``)."""
    if not isinstance(data, Mapping):
        raise ConfigError(prefix.rstrip(".") or cls.__name__, data, f"a mapping of {cls.__name__} fields")
    hints = _type_hints(cls)
    names = [f.name for f in fields(cls)]
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in hints or key not in names:
            raise ConfigError(f"{prefix}{key}", value, f"not a setting; allowed: {', '.join(names)}")
        kwargs[key] = _coerce(hints[key], value, f"{prefix}{key}.")
    return cls(**kwargs)


def _coerce(hint: Any, value: Any, prefix: str) -> Any:
    """``value`` as field type ``hint`` expects it: a nested dataclass from a dict, a tuple from a list."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        for arm in typing.get_args(hint):
            if arm is not type(None) and (dataclasses.is_dataclass(arm) or typing.get_origin(arm) is tuple):
                return value if value is None else _coerce(arm, value, prefix)
        return value
    if dataclasses.is_dataclass(hint) and isinstance(value, Mapping):
        return from_dict(hint, value, prefix=prefix)
    if origin is tuple and isinstance(value, list):
        return tuple(value)
    return value


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


@functools.cache
def _top_level_classes(source_file: str) -> dict[str, ast.ClassDef]:
    """The classes defined at the top of a module's source, by name: one parse per module, where
    ``inspect.getsource`` parses the whole module again for every class (Python 3.11), which made
    building the command line's options take most of its start-up."""
    with open(source_file, encoding="utf-8") as fh:
        tree = ast.parse(fh.read())
    return {node.name: node for node in tree.body if isinstance(node, ast.ClassDef)}


def _class_node(klass: type) -> ast.ClassDef:
    """The definition of ``klass`` in its module's source."""
    source_file = inspect.getsourcefile(klass)
    if source_file is not None and "." not in klass.__qualname__:
        node = _top_level_classes(source_file).get(klass.__name__)
        if node is not None:
            return node
    return ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0]  # type: ignore[return-value]  # a nested class


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring (the string literal under it in the class body), by field name.

    The command line takes its help texts from here, so a setting is described once,
    where it is defined (as CleanRL's tyro does)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        body = _class_node(klass).body
        for node, nxt in zip(body, body[1:]):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def field_default(cls: type, name: str) -> Any:
    """The default of field ``name`` of dataclass ``cls`` (calling its factory if it has one)."""
    for f in fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
            raise ConfigError(name, None, f"a value: {cls.__name__}.{name} has no default")
    raise ConfigError(name, None, f"a field of {cls.__name__}")

