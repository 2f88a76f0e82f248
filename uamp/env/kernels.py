"""Compiled loops for the env's per-decision work: who each ego sees and what it observes.

The env computes them at every decision for a few egos among a few dozen vehicles, where each
numpy call costs more than the arithmetic it does; one compiled loop over egos and vehicles
(numba, cached on disk after the first compilation) does the same arithmetic in a fraction of
the time. The results are bit for bit those of the array functions of :mod:`uamp.env.features`
(:func:`~uamp.env.features.select_slots`, :meth:`~uamp.env.features.ObservationLayout.encode`),
which stay the definition and serve every batch of other shapes; ``tests/env`` checks the two
against each other.

The same float operations in the same order: IEEE arithmetic gives the same bits, so an
observation does not depend on which path computed it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Neighbour-block columns, in the order of uamp.env.features.NEIGHBOR_FEATURES (checked there).
_PRESENT, _DX, _DLANE, _DSPEED, _DACCEL, _LANE, _IS_AV, _DLAT, _VLAT, _BLINKER = range(10)
_N_EGO = 4


@njit(cache=True)
def _slots_of_ego(dx: np.ndarray, dlane: np.ndarray, dist: np.ndarray, k: int, roles: bool,
                  role_of: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` [k] with the candidates of one ego (as select_slots does for one row)."""
    n = dist.shape[0]
    taken = np.zeros(n, dtype=np.bool_)
    first = 0
    if roles:
        n_roles = 6
        for r in range(n_roles):
            out[r] = -1
        best = np.full(n_roles, np.inf)
        for j in range(n):
            d = dist[j]
            if not d < np.inf:
                continue
            offset = min(max(dlane[j], -2), 2) + 2
            r = role_of[offset, 1 if dx[j] <= 0.0 else 0]
            if r >= 0 and d < best[r]:  # strict: the first of equal minima keeps the role
                best[r] = d
                out[r] = j
        for r in range(n_roles):
            if out[r] >= 0:
                taken[out[r]] = True
        first = n_roles
    # The rest by (distance, index): a stable sort's order, one smallest at a time.
    for slot in range(first, k):
        pick = -1
        best_d = np.inf
        for j in range(n):
            if not taken[j] and dist[j] < best_d:
                best_d = dist[j]
                pick = j
        out[slot] = pick
        if pick >= 0:
            taken[pick] = True


@njit(cache=True)
def neighborhood_kernel(x_m: np.ndarray, lane: np.ndarray, speed_mps: np.ndarray, ego_rows: np.ndarray,
                        radius_m: float, k: int, density_scale: float, vehicle_length_m: float,
                        lane_width_m: float, roles: bool, role_of: np.ndarray, rows: np.ndarray,
                        slot_dist_m: np.ndarray, density: np.ndarray, ttc_s: np.ndarray) -> None:
    """:func:`uamp.env.features.neighborhood` into ``rows`` [A, k], ``slot_dist_m`` [A, k],
    ``density`` [A] and ``ttc_s`` [A]; ``density_scale`` is the jam count it divides by."""
    n = x_m.shape[0]
    dx = np.empty(n)
    dlane = np.empty(n, dtype=np.int64)
    dist = np.empty(n)
    for a in range(ego_rows.shape[0]):
        e = ego_rows[a]
        near = 0
        lead_dx = np.inf
        leader = 0
        for j in range(n):
            dx[j] = x_m[j] - x_m[e]
            dlane[j] = lane[j] - lane[e]
            d = math.hypot(dx[j], dlane[j] * lane_width_m)
            dist[j] = d if (j != e and d <= radius_m) else np.inf
            if abs(dx[j]) <= radius_m:
                near += 1
            if dlane[j] == 0 and dx[j] > 0.0 and dx[j] < lead_dx:  # nearest ahead in the lane, any distance
                lead_dx = dx[j]
                leader = j
        _slots_of_ego(dx, dlane, dist, k, roles, role_of, rows[a])
        for s in range(k):
            slot_dist_m[a, s] = dist[rows[a, s]] if rows[a, s] >= 0 else np.inf
        density[a] = min((near - 1) / density_scale, 1.0)
        closing = speed_mps[e] - speed_mps[leader]
        if lead_dx < np.inf and closing > 0.0:
            ttc_s[a] = max(lead_dx - vehicle_length_m, 0.0) / closing
        else:
            ttc_s[a] = np.inf


@njit(cache=True)
def encode_kernel(x_m: np.ndarray, lane: np.ndarray, speed_mps: np.ndarray, accel_mps2: np.ndarray,
                  is_av: np.ndarray, ego_rows: np.ndarray, slot_rows: np.ndarray, density: np.ndarray,
                  lateral: bool, lat_m: np.ndarray, lat_speed_mps: np.ndarray, blinker: np.ndarray,
                  speed_limit_mps: float, lane_scale: float, radius_m: float, accel_scale_mps2: float,
                  lat_scale_m: float, lat_speed_scale_mps: float, role_gaps: bool, role_ahead: np.ndarray,
                  vehicle_length_m: float, ttc_scale_s: float, obs: np.ndarray) -> None:
    """:meth:`uamp.env.features.ObservationLayout.encode_rows` into ``obs`` [A, D] float32.

    An empty slot is the zero that encode stores: its row-0 values times 0.0, which keeps their
    sign (the counterfactual model's 'nearest' order reads it). With ``role_gaps`` the row ends
    with :func:`uamp.env.features.role_gap_values` of slots 0-5 (``role_ahead`` [6]: the role is
    ahead of the ego), the same operations in the same order."""
    width = 10 if lateral else 7
    tail = _N_EGO + slot_rows.shape[1] * width
    for a in range(ego_rows.shape[0]):
        e = ego_rows[a]
        obs[a, 0] = speed_mps[e] / speed_limit_mps
        obs[a, 1] = accel_mps2[e] / accel_scale_mps2
        obs[a, 2] = lane[e] / lane_scale
        obs[a, 3] = density[a]
        for s in range(slot_rows.shape[1]):
            r = slot_rows[a, s]
            on = 1.0 if r >= 0 else 0.0
            if r < 0:
                r = 0
            c = _N_EGO + s * width
            obs[a, c + _PRESENT] = on * on
            obs[a, c + _DX] = (x_m[r] - x_m[e]) / radius_m * on
            obs[a, c + _DLANE] = (float(lane[r]) - float(lane[e])) / lane_scale * on
            obs[a, c + _DSPEED] = (speed_mps[r] - speed_mps[e]) / speed_limit_mps * on
            obs[a, c + _DACCEL] = (accel_mps2[r] - accel_mps2[e]) / accel_scale_mps2 * on
            obs[a, c + _LANE] = lane[r] / lane_scale * on
            obs[a, c + _IS_AV] = (1.0 if is_av[r] else 0.0) * on
            if lateral:
                obs[a, c + _DLAT] = lat_m[r] / lat_scale_m * on
                obs[a, c + _VLAT] = lat_speed_mps[r] / lat_speed_scale_mps * on
                obs[a, c + _BLINKER] = float(blinker[r]) * on
            if role_gaps and s < role_ahead.shape[0]:
                dx = x_m[r] - x_m[e]
                dv = speed_mps[r] - speed_mps[e]
                if role_ahead[s]:
                    gap = dx - vehicle_length_m
                    closing = -dv
                else:
                    gap = -dx - vehicle_length_m
                    closing = dv
                if closing > 0.0:
                    inverse = min(ttc_scale_s * closing / gap, 1.0) if gap > 0.0 else 1.0
                else:
                    inverse = 0.0
                obs[a, tail + 2 * s] = gap / radius_m * on
                obs[a, tail + 2 * s + 1] = inverse * on


@njit(cache=True)
def intent_labels_kernel(lane_before: np.ndarray, lane_after: np.ndarray, speed_before_mps: np.ndarray,
                         speed_after_mps: np.ndarray, rows_before: np.ndarray, rows_after: np.ndarray,
                         interval_s: float, threshold_mps2: float, keep: int, accelerate: int, decelerate: int,
                         left: int, right: int, out: np.ndarray) -> None:
    """:func:`uamp.env.features.intent_labels` of the vehicles at ``rows_before`` of one snapshot
    and ``rows_after`` of the next, into ``out``: a lane change beats a speed change."""
    for i in range(rows_before.shape[0]):
        b, a = rows_before[i], rows_after[i]
        mean_accel = (speed_after_mps[a] - speed_before_mps[b]) / interval_s
        label = keep
        if mean_accel > threshold_mps2:
            label = accelerate
        if mean_accel < -threshold_mps2:
            label = decelerate
        if lane_after[a] > lane_before[b]:
            label = left
        if lane_after[a] < lane_before[b]:
            label = right
        out[i] = label
