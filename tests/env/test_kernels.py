"""The env's compiled per-decision loops (uamp/env/kernels.py) against the array definitions of
uamp/env/features.py: who each ego sees (select_slots over the pairwise distances), the local
density and the leader's time to collision, bit for bit, on random roads of every shape."""

from __future__ import annotations

import numpy as np
import pytest

from uamp.env import features as F


def _reference(x: np.ndarray, lane: np.ndarray, speed: np.ndarray, ego: np.ndarray, *, radius_m: float, k: int,
               lanes: int, order: str) -> F.Neighborhood:
    """features.neighborhood as whole-array numpy: one [A, N] distance matrix, select_slots on it."""
    ar = np.arange(len(ego))
    dx = x[None, :] - x[ego][:, None]
    dlane = lane[None, :] - lane[ego][:, None]
    dist = F.slot_distance_m(dx, dlane)
    dist[ar, ego] = np.inf
    density = ((np.abs(dx) <= radius_m).sum(axis=1) - 1) / (lanes * 2.0 * radius_m / F.JAM_SPACING_M)
    dist = np.where(dist <= radius_m, dist, np.inf)
    rows = F.select_slots(dx, dlane, dist, k, order)
    d = np.where(rows >= 0, np.take_along_axis(dist, np.maximum(rows, 0), axis=1), np.inf)
    ahead = np.where((dlane == 0) & (dx > 0), dx, np.inf)
    leader = np.argmin(ahead, axis=1)
    gap = np.maximum(ahead[ar, leader] - 5.0, 0.0)
    closing = speed[ego] - speed[leader]
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(np.isfinite(ahead[ar, leader]) & (closing > 0), gap / closing, np.inf)
    return F.Neighborhood(rows, d, np.minimum(density, 1.0), ttc)


@pytest.mark.parametrize("order", ["roles", "nearest"])
def test_compiled_neighbourhood_equals_the_array_definition(order: str) -> None:
    rng = np.random.default_rng(3)
    checked = {"roles_filled": 0, "ties": 0, "finite_ttc": 0, "empty": 0}
    for trial in range(400):
        lanes = int(rng.integers(1, 6))
        n = int(rng.integers(1, 60))
        # positions on a 0.5 m grid, so that equal distances (ties) occur and must keep SUMO's order
        x = np.round(rng.uniform(0.0, 400.0, n) * 2.0) / 2.0
        lane = rng.integers(0, lanes, n)
        speed = rng.uniform(0.0, 30.0, n)
        ego = rng.choice(n, size=int(rng.integers(1, min(n, 12) + 1)), replace=False)
        k = int(rng.integers(6, 14)) if order == "roles" else int(rng.integers(1, 14))
        radius = float(rng.choice([30.0, 100.0]))
        got = F.neighborhood(x, lane, speed, ego, radius_m=radius, k=k, lanes=lanes, neighbor_order=order)
        want = _reference(x, lane, speed, ego, radius_m=radius, k=k, lanes=lanes, order=order)
        assert got.rows.dtype == np.int64 and got.rows.shape == (len(ego), k)
        np.testing.assert_array_equal(got.rows, want.rows)
        for field in ("dist_m", "density", "ttc_s"):
            assert np.array_equal(getattr(got, field).view(np.uint64), getattr(want, field).view(np.uint64)), field
        checked["roles_filled"] += int((got.rows[:, :6] >= 0).sum())
        checked["empty"] += int((got.rows < 0).sum())
        checked["finite_ttc"] += int(np.isfinite(got.ttc_s).sum())
        dists = got.dist_m[np.isfinite(got.dist_m)]
        checked["ties"] += len(dists) - len(np.unique(dists))
    assert min(checked.values()) > 50, checked  # the random roads exercised every case


def test_compiled_neighbourhood_refuses_what_select_slots_refuses() -> None:
    x, lane, speed = np.array([0.0, 10.0]), np.array([0, 0]), np.array([1.0, 2.0])
    with pytest.raises(ValueError, match=r"invalid k=5: at least 6 slots with neighbor_order='roles'"):
        F.neighborhood(x, lane, speed, np.array([0]), radius_m=100.0, k=5, lanes=1)
    with pytest.raises(ValueError, match=r"invalid neighbor_order='closest': one of roles, nearest"):
        F.neighborhood(x, lane, speed, np.array([0]), radius_m=100.0, k=8, lanes=1, neighbor_order="closest")


def test_compiled_intent_labels_equal_the_array_definition() -> None:
    """intent_labels_of_rows (the env's, compiled) labels the matched rows of two snapshots as
    intent_labels does on the gathered arrays, including thresholds hit exactly and a lane change
    that beats a speed change."""
    rng = np.random.default_rng(4)
    n_before, n_after = 40, 35
    lane_b, lane_a = rng.integers(0, 4, n_before), rng.integers(0, 4, n_after)
    speed_b, speed_a = rng.uniform(0.0, 30.0, n_before), rng.uniform(0.0, 30.0, n_after)
    rows_b = rng.choice(n_before, 30, replace=False)
    rows_a = rng.choice(n_after, 30, replace=False)
    # exactly at +-threshold, level, clearly faster, clearly slower, and a lane change while braking
    speed_a[rows_a[:6]] = speed_b[rows_b[:6]] + np.array([0.5, -0.5, 0.0, 2.0, -2.0, -2.0])
    lane_a[rows_a[:5]] = lane_b[rows_b[:5]]
    lane_b[rows_b[5]], lane_a[rows_a[5]] = 1, 2
    got = F.intent_labels_of_rows(lane_b, lane_a, speed_b, speed_a, rows_b, rows_a, 1.0, 0.5)
    want = F.intent_labels(lane_b[rows_b], lane_a[rows_a], speed_b[rows_b], speed_a[rows_a], 1.0, 0.5)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, want)
    assert got[:6].tolist() == [0, 0, 0, 1, 2, 3]  # a mean acceleration equal to the threshold is no speed change
    assert set(got.tolist()) == {0, 1, 2, 3, 4}
