"""Pure functions from a :class:`~uamp.sim.highway.Snapshot`'s arrays to what an
agent sees: observations, neighbour selection, global state, time to
collision and HDV intent labels. No SUMO calls here.

This module owns the observation codec: :class:`ObservationLayout` encodes
physical quantities into an observation and decodes one back
(:class:`DecodedObs`), with the same column names and scales both ways. Every
module that reads an observation decodes it here.

Observation layout (paper section 2; docs/design.md, 'Observation'), float32,
every feature scaled to about [-1, 1]:

    ego (4):        speed / v_lim, accel / 3 m/s^2, lane / (lanes-1), local density
    per neighbour:  present, dx / R, dlane / (lanes-1) ... see NEIGHBOR_FEATURES,
                    then, with ``EnvConfig.lateral_obs``, the LATERAL_FEATURES:
                    dlat / 1.6 m (the vehicle's offset from its lane's centre line,
                    + = left), vlat / 1 m/s (its lateral speed, + = left) and its
                    blinker (+1 left, -1 right, 0 off)
    roles (12):     with ``EnvConfig.role_gap_features``, after the blocks, per role slot of
                    :data:`ROLE_SLOTS` the :data:`ROLE_GAP_FEATURES`: the net gap
                    (bumper to bumper) / R and min(1 s / TTC, 1), the bounded inverse time to
                    collision (0 when not closing); zeros for an empty role (:func:`role_gap_values`)

``R`` is the perception radius, ``v_lim`` the speed limit. Which vehicle sits
in which slot is :func:`select_slots`' (``EnvConfig.neighbor_order``), among the
vehicles within ``R`` (Euclidean, lateral offset = lane difference x lane
width, :func:`slot_distance_m`):

    roles (default)  slots 0-5 the :data:`ROLE_SLOTS` -- leader and follower in the
                     ego's lane, the left lane and the right lane -- then the nearest
                     of the rest; a role nobody fills is an empty slot
    nearest          the nearest K, sorted by distance (wave 1's layout)

Empty slots are zeros (present = 0). The width and the meaning of every
feature are the same under both orders: only the assignment of vehicles to
slots differs, so the codec (:class:`ObservationLayout`) serves both. The role
features need the roles order (slots 0-5 hold the roles). They come last, so the
ego and neighbour blocks are the same columns with or without them
(:func:`without_role_gaps`).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping, NamedTuple

import numpy as np

from uamp.config import NEIGHBOR_ORDERS, ROLE_SLOTS, EnvConfig
from uamp.primitives import Primitive
from uamp.scenarios.build import LANE_WIDTH_M

EGO_FEATURES: tuple[str, ...] = ("speed", "accel", "lane", "density")
BASE_NEIGHBOR_FEATURES: tuple[str, ...] = ("present", "dx", "dlane", "dspeed", "daccel", "lane", "is_av")
"""the features of every neighbour block (wave 1's whole block)"""
LATERAL_FEATURES: tuple[str, ...] = ("dlat", "vlat", "blinker")
"""the features a block ends with under ``EnvConfig.lateral_obs``: how a lane change shows
before the lane index switches (docs/design.md, 'Observation')"""
NEIGHBOR_FEATURES: tuple[str, ...] = BASE_NEIGHBOR_FEATURES + LATERAL_FEATURES
"""the columns of a neighbour block with lateral features; without, its first 7"""
ROLE_GAP_FEATURES: tuple[str, ...] = ("gap", "ttc")
"""the features of each role slot the observation ends with under ``EnvConfig.role_gap_features``
(docs/design.md, 'Observation'), role by role in :data:`ROLE_SLOTS`' order: the net gap / R and
the bounded inverse time to collision (:func:`role_gap_values`)"""
ROLE_GAP_COLUMN: Mapping[str, int] = MappingProxyType({name: i for i, name in enumerate(ROLE_GAP_FEATURES)})
"""index of each role gap feature in a role's pair of columns"""
EGO_COLUMN: Mapping[str, int] = MappingProxyType({name: i for i, name in enumerate(EGO_FEATURES)})
"""index of each ego feature in the observation"""
NEIGHBOR_COLUMN: Mapping[str, int] = MappingProxyType({name: i for i, name in enumerate(NEIGHBOR_FEATURES)})
"""index of each neighbour feature in a neighbour block"""
ROLE_SLOT: Mapping[str, int] = MappingProxyType({name: i for i, name in enumerate(ROLE_SLOTS)})
"""slot of each role of :data:`~uamp.config.ROLE_SLOTS` under ``neighbor_order='roles'``"""
_ROLE_GEOMETRY: Mapping[str, tuple[int, bool]] = MappingProxyType({
    "leader": (0, True), "follower": (0, False), "left_leader": (1, True), "left_follower": (1, False),
    "right_leader": (-1, True), "right_follower": (-1, False)})
"""per role: (lane offset, ahead); index + 1 is the lane to the left (SUMO lane 0 is the rightmost)"""
_ROLE_OF = np.full((6, 2), -1, dtype=np.int64)
"""role index (into :data:`~uamp.config.ROLE_SLOTS`) of a candidate by [lane offset clipped to
-2..2, plus 2 (5: not a whole number of lanes)][behind], -1 for none: :data:`_ROLE_GEOMETRY` as a
lookup table"""
for _i, _role in enumerate(ROLE_SLOTS):
    _ROLE_OF[_ROLE_GEOMETRY[_role][0] + 2, int(not _ROLE_GEOMETRY[_role][1])] = _i
_ROLE_AHEAD = np.array([_ROLE_GEOMETRY[role][1] for role in ROLE_SLOTS], dtype=np.bool_)
"""per role slot: the role's vehicle is ahead of the ego (a leader), else behind (a follower)"""
_ROLE_INDEX = np.arange(len(ROLE_SLOTS))[:, None]
LATERAL_OFFSET_SCALE_M = LANE_WIDTH_M / 2.0
"""lateral offset from the lane's centre that maps to 1.0: half a lane [m]"""
LATERAL_SPEED_SCALE_MPS = 1.0
"""lateral speed that maps to 1.0 [m/s] (an HDV changing lane moves sideways at 3.2 m / the
manoeuvre's duration, 0.8 m/s for 4 s)"""
ACCEL_SCALE_MPS2 = 3.0
"""acceleration that maps to 1.0 in observations and reward terms [m/s^2]"""
JAM_SPACING_M = 7.5
"""road length one vehicle occupies in a jam (5 m car + 2.5 m gap) [m]; density 1.0 = jammed"""
STATE_CELL_M = 50.0
"""length of one cell of the global state's HDV occupancy grid [m]"""
VEHICLE_LENGTH_M = 5.0
"""length of every vehicle [m]: SUMO's passenger default, which no vType of the scenarios changes;
positions are front bumpers, so a net gap is the front-to-front distance minus one length"""
TTC_SCALE_S = 1.0
"""the time to collision whose inverse feature is 1.0, and below which it stays 1.0 [s]: the
feature is min(TTC_SCALE_S / TTC, 1) (:func:`role_gap_values`)"""

_N_EGO = len(EGO_FEATURES)
_N_NB = len(BASE_NEIGHBOR_FEATURES)
# The order uamp.env.kernels writes the columns in (it cannot import this module: this one imports it).
assert NEIGHBOR_FEATURES == ("present", "dx", "dlane", "dspeed", "daccel", "lane", "is_av", "dlat", "vlat", "blinker")
assert EGO_FEATURES == ("speed", "accel", "lane", "density")
assert ROLE_GAP_FEATURES == ("gap", "ttc")  # the kernel writes a role's gap, then its ttc


def block_width(lateral: bool = False) -> int:
    """Columns of one neighbour block: 7, or 10 with the lateral features."""
    return _N_NB + (len(LATERAL_FEATURES) if lateral else 0)


def role_gaps_width(role_gaps: bool = False) -> int:
    """Columns of the role gap features the observation ends with: 12, or none without them."""
    return len(ROLE_SLOTS) * len(ROLE_GAP_FEATURES) if role_gaps else 0


def obs_dim(max_neighbors: int, lateral: bool = False, role_gaps: bool = False) -> int:
    return _N_EGO + max_neighbors * block_width(lateral) + role_gaps_width(role_gaps)


def without_role_gaps(obs: np.ndarray, max_neighbors: int, lateral: bool = False) -> np.ndarray:
    """The ego and neighbour blocks of observations ``[..., D]`` (a view): the observations
    themselves, or without the role gap features they end with (``EnvConfig.role_gap_features``).
    What reads only the blocks (the intent predictor, the proximity weights of epsilon) reads
    this, the same columns under both settings."""
    obs = np.asarray(obs)
    width = obs.shape[-1] if obs.ndim else -1
    base = obs_dim(max_neighbors, lateral)
    if width == base:
        return obs
    if width == base + role_gaps_width(True):
        return obs[..., :base]
    raise ValueError(f"obs has shape {obs.shape}: expected [..., {base}] (K = {max_neighbors} blocks"
                     f"{' with the lateral features' if lateral else ''}) or [..., {base + role_gaps_width(True)}] "
                     f"(then the role gap features)")


def role_gap_values(dx_m: np.ndarray, dspeed_mps: np.ndarray, present: np.ndarray, radius_m: float) -> np.ndarray:
    """The role gap features ``[..., 6, 2]`` (float64, scaled) of the role slots, from the slot
    fields ``[..., K]`` (K >= 6, slots 0-5 the :data:`ROLE_SLOTS`) of :class:`DecodedObs`: per role

    * ``gap``: the net gap (bumper to bumper) / R: dx - L for a role ahead (the vehicle's rear to
      the ego's front), -dx - L for one behind (the ego's rear to the vehicle's front), L =
      :data:`VEHICLE_LENGTH_M`; negative while the two overlap along the road (a vehicle alongside
      in the next lane), so within [-L / R, 1];
    * ``ttc``: min(TTC_SCALE_S / TTC, 1) with TTC = gap / closing speed, the closing speed v_ego - v
      for a role ahead and v - v_ego for one behind: 0 when not closing (closing speed <= 0), 1
      at TTC <= 1 s and when closing while overlapping (gap <= 0), so within [0, 1];

    both times ``present``: zeros for an empty role. This is the definition the env's compiled
    encoder (:mod:`uamp.env.kernels`) follows operation for operation."""
    present = np.asarray(present, dtype=bool)
    n = len(ROLE_SLOTS)
    if present.shape[-1] < n:
        raise ValueError(f"present has shape {present.shape}: the role gap features need the {n} role slots")
    on = present[..., :n]
    dx = np.broadcast_to(np.asarray(dx_m, dtype=np.float64), present.shape)[..., :n]
    dv = np.broadcast_to(np.asarray(dspeed_mps, dtype=np.float64), present.shape)[..., :n]
    gap = np.where(_ROLE_AHEAD, dx - VEHICLE_LENGTH_M, -dx - VEHICLE_LENGTH_M)
    closing = np.where(_ROLE_AHEAD, -dv, dv)
    inverse = np.where(closing > 0.0, np.where(gap > 0.0, np.minimum(
        TTC_SCALE_S * closing / np.where(gap > 0.0, gap, 1.0), 1.0), 1.0), 0.0)
    return np.stack([gap / radius_m * on, inverse * on], axis=-1)


def slot_distance_m(dx_m: np.ndarray, dlane: np.ndarray) -> np.ndarray:
    """Euclidean distance [m] of a vehicle ``dx_m`` ahead and ``dlane`` lanes over
    (lateral offset = lane difference x lane width): the distance neighbours are
    selected and sorted by."""
    return np.hypot(dx_m, dlane * LANE_WIDTH_M)


def neighbor_blocks(obs: np.ndarray, max_neighbors: int | None = None, *, lateral: bool = False,
                    role_gaps: bool = False) -> np.ndarray:
    """The neighbour blocks ``[..., K, block_width(lateral)]`` of observations ``[..., D]``, as
    they are stored (scaled, same dtype); K from the width, or checked against ``max_neighbors``;
    ``role_gaps``: the observations end with the role gap features (not part of a block)."""
    obs = np.asarray(obs)
    width, tail = block_width(lateral), role_gaps_width(role_gaps)
    k, rest = divmod((obs.shape[-1] if obs.ndim else 0) - _N_EGO - tail, width)
    if obs.ndim < 1 or rest or k < 0 or (max_neighbors is not None and k != max_neighbors):
        raise ValueError(f"obs has shape {obs.shape}: expected [..., {_N_EGO} + K * {width}"
                         + (f" + {tail}]" if tail else "]")
                         + (" (neighbour blocks with the lateral features)" if lateral else "")
                         + (" (then the role gap features)" if tail else "")
                         + (f" with K = max_neighbors = {max_neighbors}" if max_neighbors is not None else ""))
    return obs[..., _N_EGO:_N_EGO + k * width].reshape(*obs.shape[:-1], k, width)


class DecodedObs(NamedTuple):
    """Observations ``[..., D]`` in physical units, float64 (lane indices int64).

    Slot fields are ``[..., K]``. They are decoded for padding slots too (from
    the zeros stored there: dx 0, the ego's speed): read them where ``present``.
    """

    ego_speed_mps: np.ndarray
    """[...] ego speed [m/s]"""
    ego_accel_mps2: np.ndarray
    """[...] ego longitudinal acceleration (SUMO's last step) [m/s^2]"""
    ego_lane: np.ndarray
    """[...] int64 ego lane index, 0 = rightmost"""
    density: np.ndarray
    """[...] local density, share of jam density (unscaled in the observation)"""
    present: np.ndarray
    """[..., K] bool: the slot holds a vehicle"""
    dx_m: np.ndarray
    """[..., K] x_v - x_ego, front to front along the road [m]"""
    dlane: np.ndarray
    """[..., K] int64 lane_v - lane_ego (positive = to the left)"""
    dspeed_mps: np.ndarray
    """[..., K] v_v - v_ego [m/s]"""
    daccel_mps2: np.ndarray
    """[..., K] a_v - a_ego [m/s^2]"""
    lane: np.ndarray
    """[..., K] int64 lane index of the vehicle"""
    is_av: np.ndarray
    """[..., K] bool: the slot holds an AV (False for padding)"""
    speed_mps: np.ndarray
    """[..., K] the vehicle's speed, ego_speed_mps + dspeed_mps [m/s]"""
    accel_mps2: np.ndarray
    """[..., K] the vehicle's acceleration [m/s^2]: ego and relative acceleration added in
    observation units, then scaled, so it can differ from ego_accel_mps2 + daccel_mps2 in
    the last bit (the transition model of ``uamp.algos.counterfactual`` reads it so)"""
    distance_m: np.ndarray
    """[..., K] Euclidean distance from the ego (:func:`slot_distance_m`) [m], inf for padding"""
    dlat_m: np.ndarray
    """[..., K] the vehicle's offset from its lane's centre line [m], + = left (0 without lateral features)"""
    vlat_mps: np.ndarray
    """[..., K] the vehicle's lateral speed [m/s], + = left (0 without lateral features)"""
    blinker: np.ndarray
    """[..., K] int64 its blinker: +1 left, -1 right, 0 off (0 without lateral features)"""
    role_gap_m: np.ndarray
    """[..., 6] per role slot (:data:`ROLE_SLOTS`) the net gap, bumper to bumper [m], negative
    while overlapping along the road; 0 for an empty role and without role gap features"""
    role_inv_ttc_per_s: np.ndarray
    """[..., 6] per role slot the inverse time to collision [1/s], capped at 1 / TTC_SCALE_S
    (reached also when closing while overlapping); 0 when not closing, for an empty role and
    without role gap features"""

    @property
    def hdv(self) -> np.ndarray:
        """[..., K] bool: the slot holds an HDV."""
        return self.present & ~self.is_av


def _is_int(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


@dataclass(frozen=True)
class ObservationLayout:
    """The observation codec: where each feature sits and how it is scaled (module docstring).

    :meth:`encode` and :meth:`decode` are inverses up to float32 rounding; lane
    indices and flags come back exactly.
    """

    max_neighbors: int
    """K, the neighbour slots"""
    lanes: int
    """lane count of the road; lane features are scaled by max(lanes - 1, 1)"""
    speed_limit_mps: float
    """v_lim, the scale of speeds [m/s]"""
    radius_m: float
    """R, the perception radius and the scale of dx [m]"""
    lateral: bool = False
    """the blocks end with the :data:`LATERAL_FEATURES` (``EnvConfig.lateral_obs``)"""
    role_gaps: bool = False
    """the observation ends with the :data:`ROLE_GAP_FEATURES` of the six role slots
    (``EnvConfig.role_gap_features``; slots 0-5 hold the roles, ``neighbor_order='roles'``)"""

    def __post_init__(self) -> None:
        checks = (("max_neighbors", _is_int(self.max_neighbors) and self.max_neighbors >= 0, "an integer >= 0"),
                  ("lanes", _is_int(self.lanes) and self.lanes >= 1, "an integer >= 1"),
                  ("speed_limit_mps", self.speed_limit_mps > 0, "a positive speed in m/s"),
                  ("radius_m", self.radius_m > 0, "a positive distance in m"),
                  ("lateral", isinstance(self.lateral, (bool, np.bool_)), "True or False"),
                  ("role_gaps", isinstance(self.role_gaps, (bool, np.bool_)), "True or False"),
                  ("max_neighbors", not self.role_gaps or (_is_int(self.max_neighbors)
                                                           and self.max_neighbors >= len(ROLE_SLOTS)),
                   f"at least {len(ROLE_SLOTS)} with role gap features (one slot per role)"))
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"invalid {name}={getattr(self, name)!r}: {allowed}")

    @classmethod
    def for_env(cls, config: EnvConfig) -> ObservationLayout:
        """The layout of the env's observations."""
        sc = config.scenario
        return cls(config.max_neighbors, sc.lanes, sc.speed_limit_mps, config.perception_radius_m,
                   config.lateral_obs, config.role_gap_features)

    @classmethod
    def for_obs(cls, obs: np.ndarray, *, lanes: int, speed_limit_mps: float, radius_m: float,
                lateral: bool = False, role_gaps: bool = False) -> ObservationLayout:
        """The layout of an observation batch ``[N, D]``, K from its width."""
        shape = np.shape(obs)
        width, tail = block_width(lateral), role_gaps_width(role_gaps)
        if len(shape) != 2 or shape[1] < _N_EGO + tail or (shape[1] - _N_EGO - tail) % width:
            raise ValueError(f"obs has shape {shape}: expected [N, {_N_EGO} + K * {width}"
                             + (f" + {tail}]" if tail else "]")
                             + (" (neighbour blocks with the lateral features)" if lateral else "")
                             + (" (then the role gap features)" if tail else ""))
        return cls((shape[1] - _N_EGO - tail) // width, lanes, speed_limit_mps, radius_m, lateral, role_gaps)

    @property
    def dim(self) -> int:
        """D, the width of one observation."""
        return obs_dim(self.max_neighbors, self.lateral, self.role_gaps)

    @property
    def role_gaps_column(self) -> int:
        """The first column of the role gap features (the end of the blocks)."""
        return obs_dim(self.max_neighbors, self.lateral)

    @property
    def features(self) -> tuple[str, ...]:
        """The columns of one neighbour block."""
        return NEIGHBOR_FEATURES[:block_width(self.lateral)]

    def blocks(self, obs: np.ndarray) -> np.ndarray:
        """The stored neighbour blocks ``[..., K, len(features)]`` of observations ``[..., D]``."""
        return neighbor_blocks(obs, self.max_neighbors, lateral=self.lateral, role_gaps=self.role_gaps)

    def role_gap_columns(self, obs: np.ndarray) -> np.ndarray:
        """The stored role gap features ``[..., 6, 2]`` of observations ``[..., D]`` (a layout
        with ``role_gaps``)."""
        if not self.role_gaps:
            raise ValueError("this layout has no role gap features (role_gaps=False)")
        obs = np.asarray(obs)
        self.blocks(obs)  # checks the width
        return obs[..., self.role_gaps_column:].reshape(*obs.shape[:-1], len(ROLE_SLOTS), len(ROLE_GAP_FEATURES))

    @property
    def lane_scale(self) -> int:
        """What lane indices and offsets are divided by: max(lanes - 1, 1)."""
        return max(self.lanes - 1, 1)

    def encode(self, *, ego_speed_mps: np.ndarray, ego_accel_mps2: np.ndarray, ego_lane: np.ndarray,
               density: np.ndarray, present: np.ndarray, dx_m: np.ndarray, dlane: np.ndarray,
               dspeed_mps: np.ndarray, daccel_mps2: np.ndarray, lane: np.ndarray,
               is_av: np.ndarray, dlat_m: np.ndarray | None = None, vlat_mps: np.ndarray | None = None,
               blinker: np.ndarray | None = None) -> np.ndarray:
        """Observations ``[..., D]`` float32 from the fields of :class:`DecodedObs`: the slot
        fields ``[..., K]``, the ego fields broadcast against their leading shape ``[...]``.
        Slots that are not ``present`` are stored as zeros. The lateral fields are required
        with ``lateral`` and refused without it. With ``role_gaps`` the role gap features are
        computed from the role slots' fields (:func:`role_gap_values`)."""
        given = [name for name, value in (("dlat_m", dlat_m), ("vlat_mps", vlat_mps), ("blinker", blinker))
                 if value is not None]
        if self.lateral and len(given) < 3:
            raise ValueError("a layout with lateral features needs dlat_m, vlat_mps and blinker")
        if not self.lateral and given:
            raise ValueError(f"{', '.join(given)} given to a layout without lateral features (lateral=False)")
        present = np.asarray(present, dtype=bool)
        if present.shape[-1:] != (self.max_neighbors,):
            raise ValueError(f"present has shape {present.shape}: expected [..., {self.max_neighbors}]")
        lead = present.shape[:-1]
        obs = np.zeros((*lead, self.dim), dtype=np.float32)
        ego = {"speed": ego_speed_mps / self.speed_limit_mps, "accel": ego_accel_mps2 / ACCEL_SCALE_MPS2,
               "lane": ego_lane / self.lane_scale, "density": density}
        for name, value in ego.items():
            obs[..., EGO_COLUMN[name]] = value
        slot = {"present": present.astype(np.float64), "dx": dx_m / self.radius_m, "dlane": dlane / self.lane_scale,
                "dspeed": dspeed_mps / self.speed_limit_mps, "daccel": daccel_mps2 / ACCEL_SCALE_MPS2,
                "lane": lane / self.lane_scale, "is_av": np.asarray(is_av).astype(np.float64)}
        if self.lateral:
            slot.update(dlat=dlat_m / LATERAL_OFFSET_SCALE_M, vlat=vlat_mps / LATERAL_SPEED_SCALE_MPS,
                        blinker=np.asarray(blinker).astype(np.float64))
        block = np.stack([np.broadcast_to(slot[name], present.shape) for name in self.features],
                         axis=-1) * present[..., None]
        obs[..., _N_EGO:self.role_gaps_column] = block.reshape(*lead, -1)
        if self.role_gaps:
            obs[..., self.role_gaps_column:] = role_gap_values(dx_m, dspeed_mps, present,
                                                               self.radius_m).reshape(*lead, -1)
        return obs

    def encode_rows(self, *, x_m: np.ndarray, lane: np.ndarray, speed_mps: np.ndarray, accel_mps2: np.ndarray,
                    is_av: np.ndarray, ego_rows: np.ndarray, slot_rows: np.ndarray, density: np.ndarray,
                    lat_m: np.ndarray | None = None, lat_speed_mps: np.ndarray | None = None,
                    blinker: np.ndarray | None = None) -> np.ndarray:
        """Observations ``[A, D]`` of the vehicles ``ego_rows`` [A] whose slots hold the vehicles
        ``slot_rows`` [A, K] (-1 = empty), from per-vehicle arrays [N] (a snapshot's): bit for bit
        :meth:`encode` of the gathered fields (relative fields subtracted first, then scaled; empty
        slots multiplied by 0), by one compiled loop (:mod:`uamp.env.kernels`), since the env
        encodes at every decision."""
        if (lat_m is not None) != self.lateral:
            raise ValueError("lat_m, lat_speed_mps and blinker are required with lateral features and refused "
                             f"without them (lateral={self.lateral})")
        import uamp.env.kernels as kernels  # numba (heavy to import): loaded with the first observation

        ego_rows = np.ascontiguousarray(ego_rows, dtype=np.int64)
        slot_rows = np.ascontiguousarray(slot_rows, dtype=np.int64)
        if slot_rows.shape != (len(ego_rows), self.max_neighbors):
            raise ValueError(f"slot_rows has shape {slot_rows.shape}: expected [{len(ego_rows)}, {self.max_neighbors}]")
        none = np.zeros(0)
        obs = np.empty((len(ego_rows), self.dim), dtype=np.float32)
        kernels.encode_kernel(
            np.ascontiguousarray(x_m, dtype=np.float64), np.ascontiguousarray(lane, dtype=np.int64),
            np.ascontiguousarray(speed_mps, dtype=np.float64), np.ascontiguousarray(accel_mps2, dtype=np.float64),
            np.ascontiguousarray(is_av, dtype=np.bool_), ego_rows, slot_rows,
            np.ascontiguousarray(density, dtype=np.float64), self.lateral,
            none if lat_m is None else np.ascontiguousarray(lat_m, dtype=np.float64),
            none if lat_speed_mps is None else np.ascontiguousarray(lat_speed_mps, dtype=np.float64),
            np.zeros(0, dtype=np.int64) if blinker is None else np.ascontiguousarray(blinker, dtype=np.int64),
            float(self.speed_limit_mps), float(self.lane_scale), float(self.radius_m), ACCEL_SCALE_MPS2,
            LATERAL_OFFSET_SCALE_M, LATERAL_SPEED_SCALE_MPS, bool(self.role_gaps), _ROLE_AHEAD, VEHICLE_LENGTH_M,
            TTC_SCALE_S, obs)
        return obs

    def decode(self, obs: np.ndarray) -> DecodedObs:
        """The physical fields of observations ``[..., D]`` (computed in float64)."""
        obs = np.asarray(obs, dtype=np.float64)
        nb = self.blocks(obs)
        ego = {name: obs[..., i] for name, i in EGO_COLUMN.items()}
        slot = {name: nb[..., i] for i, name in enumerate(self.features)}
        if not self.lateral:
            slot.update({name: np.zeros(nb.shape[:-1]) for name in LATERAL_FEATURES})
        v_lim, scale = self.speed_limit_mps, self.lane_scale
        ego_speed = ego["speed"] * v_lim
        present = slot["present"] > 0.5
        dx_m = slot["dx"] * self.radius_m
        dlane = np.rint(slot["dlane"] * scale).astype(np.int64)
        dspeed = slot["dspeed"] * v_lim
        if self.role_gaps:
            roles = self.role_gap_columns(obs)
            role_gap_m = roles[..., ROLE_GAP_COLUMN["gap"]] * self.radius_m
            role_inv_ttc = roles[..., ROLE_GAP_COLUMN["ttc"]] / TTC_SCALE_S
        else:
            role_gap_m = role_inv_ttc = np.zeros((*obs.shape[:-1], len(ROLE_SLOTS)))
        return DecodedObs(
            ego_speed_mps=ego_speed,
            ego_accel_mps2=ego["accel"] * ACCEL_SCALE_MPS2,
            ego_lane=np.rint(ego["lane"] * scale).astype(np.int64),
            density=ego["density"],
            present=present,
            dx_m=dx_m,
            dlane=dlane,
            dspeed_mps=dspeed,
            daccel_mps2=slot["daccel"] * ACCEL_SCALE_MPS2,
            lane=np.rint(slot["lane"] * scale).astype(np.int64),
            is_av=present & (slot["is_av"] > 0.5),
            speed_mps=ego_speed[..., None] + dspeed,
            accel_mps2=(ego["accel"][..., None] + slot["daccel"]) * ACCEL_SCALE_MPS2,
            distance_m=np.where(present, slot_distance_m(dx_m, dlane), np.inf),
            dlat_m=slot["dlat"] * LATERAL_OFFSET_SCALE_M,
            vlat_mps=slot["vlat"] * LATERAL_SPEED_SCALE_MPS,
            blinker=np.rint(slot["blinker"]).astype(np.int64),
            role_gap_m=role_gap_m,
            role_inv_ttc_per_s=role_inv_ttc,
        )


def select_slots(dx_m: np.ndarray, dlane: np.ndarray, dist_m: np.ndarray, k: int,
                 neighbor_order: str = EnvConfig.neighbor_order) -> np.ndarray:
    """Which candidate sits in each of the ``k`` neighbour slots: indices ``[..., k]`` into the
    candidates' last axis, -1 = empty slot.

    ``dx_m``, ``dlane`` and ``dist_m`` ``[..., N]`` describe each candidate relative to the
    ego (x_v - x_ego [m], lane_v - lane_ego, :func:`slot_distance_m` [m]); ``dist_m`` is inf for
    a candidate that cannot be seen (the ego itself, beyond the radius, gone).

    * ``'nearest'``: the ``k`` nearest, by distance.
    * ``'roles'``: slot i holds role i of :data:`~uamp.config.ROLE_SLOTS`, the nearest seen
      candidate ahead (dx > 0) or behind (dx <= 0) in the lane ``dlane`` = 0, +1 (left) or -1
      (right) -- empty if there is none, which is also the case when that lane does not
      exist -- and the other ``k - 6`` slots the nearest of the candidates left over.

    Ties keep the candidates' order (stable sort, first minimum), which for the env is SUMO's.
    """
    dist_m = np.asarray(dist_m)
    n = dist_m.shape[-1]
    if neighbor_order == "nearest":
        return _nearest(dist_m, k)
    if neighbor_order != "roles":
        raise ValueError(f"invalid neighbor_order={neighbor_order!r}: one of {', '.join(NEIGHBOR_ORDERS)}")
    if k < len(ROLE_SLOTS):
        raise ValueError(f"invalid k={k}: at least {len(ROLE_SLOTS)} slots with neighbor_order='roles' "
                         f"(one per role: {', '.join(ROLE_SLOTS)})")
    if n == 0:
        return np.full((*dist_m.shape[:-1], k), -1, dtype=np.int64)
    # Each seen candidate has at most one role, by its lane offset and whether it is ahead; one
    # [..., roles, N] comparison then picks every role's nearest at once.
    offset = np.minimum(np.maximum(dlane, -2), 2) + 2
    if offset.dtype.kind != "i":  # lane offsets given as floats: only a whole one has a role
        offset = np.where(offset == np.rint(offset), offset, 5).astype(np.int64)
    role = np.where(np.isfinite(dist_m), _ROLE_OF.ravel()[2 * offset + (dx_m <= 0)], -1)
    key = np.where(role[..., None, :] == _ROLE_INDEX, dist_m[..., None, :], np.inf)  # [..., roles, N]
    j = key.argmin(axis=-1)  # the first of equal minima: ties keep the candidates' order
    filled = np.isfinite(key.min(axis=-1))
    roles = np.where(filled, j, -1)
    taken = ((np.arange(n) == j[..., None]) & filled[..., None]).any(axis=-2)
    rest = _nearest(np.where(taken, np.inf, dist_m), k - len(ROLE_SLOTS))
    return np.concatenate([roles, rest], axis=-1)


def _nearest(dist_m: np.ndarray, k: int) -> np.ndarray:
    """The ``k`` nearest candidates ``[..., k]`` (-1 = empty) by ``dist_m`` ``[..., N]``, inf = unseen."""
    order = np.argsort(dist_m, axis=-1, kind="stable")[..., :k]
    d = _along_last(dist_m, order)
    rows = np.where(np.isfinite(d), order, -1)
    if rows.shape[-1] < k:
        pad = [(0, 0)] * (rows.ndim - 1) + [(0, k - rows.shape[-1])]
        rows = np.pad(rows, pad, constant_values=-1)
    return rows


def _along_last(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``np.take_along_axis(values, index, axis=-1)``, by plain indexing for the env's [A, N]
    (take_along_axis's own set-up costs more than the gather on arrays this small)."""
    if values.ndim == 2:
        return values[np.arange(len(values))[:, None], index]
    return np.take_along_axis(values, index, axis=-1)


@dataclass(frozen=True)
class Neighborhood:
    """Who each ego sees: its ``k`` neighbour slots, the local density, and its leader's time to collision."""

    rows: np.ndarray
    """[A, k] snapshot rows of the vehicles in the neighbour slots (:func:`select_slots`), -1 = empty"""
    dist_m: np.ndarray
    """[A, k] Euclidean distances of the slots, inf = empty"""
    density: np.ndarray
    """[A] vehicles within +-R along the road (all lanes, ego excluded) as a share of jam density"""
    ttc_s: np.ndarray
    """[A] time until the ego reaches its same-lane leader at current speeds, inf if not closing"""


def neighborhood(x_m: np.ndarray, lane: np.ndarray, speed_mps: np.ndarray, ego_rows: np.ndarray, *,
                 radius_m: float, k: int, lanes: int, vehicle_length_m: float = VEHICLE_LENGTH_M,
                 neighbor_order: str = EnvConfig.neighbor_order) -> Neighborhood:
    """Neighbour slots (:func:`select_slots`), local density and time to collision of each ego
    row among the snapshot's vehicles, by one compiled loop over egos and vehicles
    (:mod:`uamp.env.kernels`)."""
    import uamp.env.kernels as kernels  # numba (heavy to import): loaded with the first observation

    if neighbor_order not in NEIGHBOR_ORDERS:
        raise ValueError(f"invalid neighbor_order={neighbor_order!r}: one of {', '.join(NEIGHBOR_ORDERS)}")
    roles = neighbor_order == "roles"
    if roles and k < len(ROLE_SLOTS):
        raise ValueError(f"invalid k={k}: at least {len(ROLE_SLOTS)} slots with neighbor_order='roles' "
                         f"(one per role: {', '.join(ROLE_SLOTS)})")
    ego_rows = np.ascontiguousarray(ego_rows, dtype=np.int64)
    a = len(ego_rows)
    rows = np.empty((a, k), dtype=np.int64)
    dist, density, ttc = np.empty((a, k)), np.empty(a), np.empty(a)
    kernels.neighborhood_kernel(
        np.ascontiguousarray(x_m, dtype=np.float64), np.ascontiguousarray(lane, dtype=np.int64),
        np.ascontiguousarray(speed_mps, dtype=np.float64), ego_rows, float(radius_m), int(k),
        lanes * 2.0 * radius_m / JAM_SPACING_M, float(vehicle_length_m), LANE_WIDTH_M, roles, _ROLE_OF,
        rows, dist, density, ttc)
    return Neighborhood(rows, dist, density, ttc)


def observations(x_m: np.ndarray, lane: np.ndarray, speed_mps: np.ndarray, accel_mps2: np.ndarray,
                 is_av: np.ndarray, ego_rows: np.ndarray, neighbor_rows: np.ndarray, density: np.ndarray, *,
                 lanes: int, speed_limit_mps: float, radius_m: float, lat_m: np.ndarray | None = None,
                 lat_speed_mps: np.ndarray | None = None, blinker: np.ndarray | None = None,
                 role_gaps: bool = False) -> np.ndarray:
    """Observation vectors [A, obs_dim] for the ego rows (module docstring); with the per-vehicle
    ``lat_m``, ``lat_speed_mps`` and ``blinker`` (:class:`~uamp.sim.highway.Snapshot`) the blocks
    carry the lateral features; with ``role_gaps`` (slots 0-5 the role slots) the observation ends
    with the role gap features."""
    layout = ObservationLayout(neighbor_rows.shape[1], lanes, speed_limit_mps, radius_m, lat_m is not None,
                               role_gaps)
    return layout.encode_rows(x_m=x_m, lane=lane, speed_mps=speed_mps, accel_mps2=accel_mps2, is_av=is_av,
                              ego_rows=ego_rows, slot_rows=neighbor_rows, density=density, lat_m=lat_m,
                              lat_speed_mps=lat_speed_mps, blinker=blinker)


def intent_labels(lane_before: np.ndarray, lane_after: np.ndarray, speed_before_mps: np.ndarray,
                  speed_after_mps: np.ndarray, interval_s: float, threshold_mps2: float) -> np.ndarray:
    """The :class:`~uamp.primitives.Primitive` each vehicle performed over one interval
    (docs/design.md, 'HDV intent labels'): a lane change if its lane index changed
    (up = left), else accelerate or decelerate if its mean acceleration exceeds
    ``threshold_mps2``, else keep."""
    mean_accel = (speed_after_mps - speed_before_mps) / interval_s
    labels = np.full(len(lane_before), Primitive.KEEP, dtype=np.int64)
    labels[mean_accel > threshold_mps2] = Primitive.ACCELERATE
    labels[mean_accel < -threshold_mps2] = Primitive.DECELERATE
    labels[lane_after > lane_before] = Primitive.LEFT
    labels[lane_after < lane_before] = Primitive.RIGHT
    return labels


def intent_labels_of_rows(lane_before: np.ndarray, lane_after: np.ndarray, speed_before_mps: np.ndarray,
                          speed_after_mps: np.ndarray, rows_before: np.ndarray, rows_after: np.ndarray,
                          interval_s: float, threshold_mps2: float) -> np.ndarray:
    """:func:`intent_labels` of the vehicles at ``rows_before`` of one snapshot's arrays and
    ``rows_after`` of the next one's, by one compiled loop (:mod:`uamp.env.kernels`): the env
    labels its HDVs at every decision."""
    import uamp.env.kernels as kernels  # numba (heavy to import): loaded with the first observation

    out = np.empty(len(rows_before), dtype=np.int64)
    kernels.intent_labels_kernel(
        np.ascontiguousarray(lane_before, dtype=np.int64), np.ascontiguousarray(lane_after, dtype=np.int64),
        np.ascontiguousarray(speed_before_mps, dtype=np.float64),
        np.ascontiguousarray(speed_after_mps, dtype=np.float64), np.ascontiguousarray(rows_before, dtype=np.int64),
        np.ascontiguousarray(rows_after, dtype=np.int64), float(interval_s), float(threshold_mps2),
        int(Primitive.KEEP), int(Primitive.ACCELERATE), int(Primitive.DECELERATE), int(Primitive.LEFT),
        int(Primitive.RIGHT), out)
    return out


def global_state(x_m: np.ndarray, lane: np.ndarray, speed_mps: np.ndarray, accel_mps2: np.ndarray,
                 av_slot: np.ndarray, *, num_avs: int, lanes: int, length_m: float,
                 speed_limit_mps: float) -> np.ndarray:
    """Fixed-size global state for centralised critics.

    Per AV slot (in ``possible_agents`` order): active, x / L, lane, speed,
    accel. Then an HDV occupancy grid of ``STATE_CELL_M`` cells per lane:
    share of jam density and mean speed / v_lim. ``av_slot[i]`` is the AV
    index of row i, or -1 for an HDV.
    """
    lane_scale = max(lanes - 1, 1)
    avs = np.zeros((num_avs, 5), dtype=np.float32)
    is_av = av_slot >= 0
    slots = av_slot[is_av]
    avs[slots, 0] = 1.0
    avs[slots, 1] = x_m[is_av] / length_m
    avs[slots, 2] = lane[is_av] / lane_scale
    avs[slots, 3] = speed_mps[is_av] / speed_limit_mps
    avs[slots, 4] = accel_mps2[is_av] / ACCEL_SCALE_MPS2
    n_cells = int(np.ceil(length_m / STATE_CELL_M))
    count = np.zeros((lanes, n_cells), dtype=np.float32)
    speed_sum = np.zeros((lanes, n_cells), dtype=np.float32)
    hdv = ~is_av
    cell = np.clip((x_m[hdv] / STATE_CELL_M).astype(np.int64), 0, n_cells - 1)
    np.add.at(count, (lane[hdv], cell), 1.0)
    np.add.at(speed_sum, (lane[hdv], cell), speed_mps[hdv])
    mean_speed = np.divide(speed_sum, count, out=np.zeros_like(speed_sum), where=count > 0) / speed_limit_mps
    occupancy = count * JAM_SPACING_M / STATE_CELL_M
    return np.concatenate([avs.ravel(), occupancy.ravel(), mean_speed.ravel()]).astype(np.float32)


def state_dim(num_avs: int, lanes: int, length_m: float) -> int:
    return num_avs * 5 + 2 * lanes * int(np.ceil(length_m / STATE_CELL_M))
