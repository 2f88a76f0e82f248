"""Pure functions from a :class:`~uamp.sim.highway.Snapshot`'s arrays to what an
agent sees: observations, neighbour selection, global state, time to
collision and HDV intent labels. No SUMO calls here.

Observation layout (paper section 2), float32, every feature scaled to about
[-1, 1]:

    ego (4):        speed / v_lim, accel / 3 m/s^2, lane / (lanes-1), local density
    per neighbour:  present, dx / R, dlane / (lanes-1) ... see NEIGHBOR_FEATURES

``R`` is the perception radius, ``v_lim`` the speed limit. Neighbours are the
nearest ``K`` vehicles within ``R`` (Euclidean, lateral offset = lane
difference x lane width), sorted by distance, padded with zeros (present = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uamp.scenarios.build import LANE_WIDTH_M

EGO_FEATURES: tuple[str, ...] = ("speed", "accel", "lane", "density")
NEIGHBOR_FEATURES: tuple[str, ...] = ("present", "dx", "dlane", "dspeed", "daccel", "lane", "is_av")
ACCEL_SCALE_MPS2 = 3.0
"""acceleration that maps to 1.0 in observations and reward terms [m/s^2]"""
JAM_SPACING_M = 7.5
"""road length one vehicle occupies in a jam (5 m car + 2.5 m gap) [m]; density 1.0 = jammed"""
STATE_CELL_M = 50.0
"""length of one cell of the global state's HDV occupancy grid [m]"""

INTENT_KEEP, INTENT_ACCEL, INTENT_DECEL, INTENT_LEFT, INTENT_RIGHT = range(5)


def obs_dim(max_neighbors: int) -> int:
    return len(EGO_FEATURES) + max_neighbors * len(NEIGHBOR_FEATURES)


@dataclass(frozen=True)
class Neighborhood:
    """Who each ego sees: the nearest ``k`` vehicles within the radius, and its leader."""

    rows: np.ndarray
    """[A, k] snapshot rows of the neighbours sorted by distance, -1 = padding"""
    dist_m: np.ndarray
    """[A, k] Euclidean distances, inf = padding"""
    density: np.ndarray
    """[A] vehicles within +-R along the road (all lanes, ego excluded) as a share of jam density"""
    ttc_s: np.ndarray
    """[A] time until the ego reaches its same-lane leader at current speeds, inf if not closing"""


def neighborhood(x_m: np.ndarray, lane: np.ndarray, speed_mps: np.ndarray, ego_rows: np.ndarray, *,
                 radius_m: float, k: int, lanes: int, vehicle_length_m: float = 5.0) -> Neighborhood:
    """Neighbours, local density and time to collision of each ego row, from one
    pairwise distance matrix [A, N]."""
    a = len(ego_rows)
    ar = np.arange(a)
    dx = x_m[None, :] - x_m[ego_rows][:, None]
    dlane = lane[None, :] - lane[ego_rows][:, None]
    dist = np.hypot(dx, dlane * LANE_WIDTH_M)
    dist[ar, ego_rows] = np.inf
    in_range = dist <= radius_m
    density = ((np.abs(dx) <= radius_m).sum(axis=1) - 1) / (lanes * 2.0 * radius_m / JAM_SPACING_M)
    dist = np.where(in_range, dist, np.inf)
    order = np.argsort(dist, axis=1, kind="stable")[:, :k]
    d = dist[ar[:, None], order]
    rows = np.where(np.isfinite(d), order, -1)
    if rows.shape[1] < k:
        pad = k - rows.shape[1]
        rows = np.pad(rows, ((0, 0), (0, pad)), constant_values=-1)
        d = np.pad(d, ((0, 0), (0, pad)), constant_values=np.inf)
    # Leader: nearest vehicle ahead in the same lane (any distance).
    ahead = np.where((dlane == 0) & (dx > 0), dx, np.inf)
    leader = np.argmin(ahead, axis=1)
    gap = np.maximum(ahead[ar, leader] - vehicle_length_m, 0.0)
    closing = speed_mps[ego_rows] - speed_mps[leader]
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(np.isfinite(ahead[ar, leader]) & (closing > 0), gap / closing, np.inf)
    return Neighborhood(rows, d, np.minimum(density, 1.0), ttc)


def observations(x_m: np.ndarray, lane: np.ndarray, speed_mps: np.ndarray, accel_mps2: np.ndarray,
                 is_av: np.ndarray, ego_rows: np.ndarray, neighbor_rows: np.ndarray, density: np.ndarray, *,
                 lanes: int, speed_limit_mps: float, radius_m: float) -> np.ndarray:
    """Observation vectors [A, obs_dim] for the ego rows (module docstring)."""
    a, k = neighbor_rows.shape
    lane_scale = max(lanes - 1, 1)
    obs = np.zeros((a, len(EGO_FEATURES) + k * len(NEIGHBOR_FEATURES)), dtype=np.float32)
    obs[:, 0] = speed_mps[ego_rows] / speed_limit_mps
    obs[:, 1] = accel_mps2[ego_rows] / ACCEL_SCALE_MPS2
    obs[:, 2] = lane[ego_rows] / lane_scale
    obs[:, 3] = density
    present = neighbor_rows >= 0
    rows = np.where(present, neighbor_rows, 0)
    ego = ego_rows[:, None]
    block = np.stack([
        present.astype(np.float64),
        (x_m[rows] - x_m[ego]) / radius_m,
        (lane[rows] - lane[ego]) / lane_scale,
        (speed_mps[rows] - speed_mps[ego]) / speed_limit_mps,
        (accel_mps2[rows] - accel_mps2[ego]) / ACCEL_SCALE_MPS2,
        lane[rows] / lane_scale,
        is_av[rows].astype(np.float64),
    ], axis=-1) * present[..., None]
    obs[:, len(EGO_FEATURES):] = block.reshape(a, -1)
    return obs


def intent_labels(lane_before: np.ndarray, lane_after: np.ndarray, speed_before_mps: np.ndarray,
                  speed_after_mps: np.ndarray, interval_s: float, threshold_mps2: float) -> np.ndarray:
    """The primitive each vehicle performed over one interval (DESIGN.md section 3):
    a lane change if its lane index changed (up = left), else accelerate or
    decelerate if its mean acceleration exceeds ``threshold_mps2``, else keep."""
    mean_accel = (speed_after_mps - speed_before_mps) / interval_s
    labels = np.full(len(lane_before), INTENT_KEEP, dtype=np.int64)
    labels[mean_accel > threshold_mps2] = INTENT_ACCEL
    labels[mean_accel < -threshold_mps2] = INTENT_DECEL
    labels[lane_after > lane_before] = INTENT_LEFT
    labels[lane_after < lane_before] = INTENT_RIGHT
    return labels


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
