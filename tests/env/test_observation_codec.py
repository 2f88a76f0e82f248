"""The observation codec (uamp/env/features.py, ObservationLayout; docs/design.md,
'Observation'): decoded fields against hand-computed values, encode and decode as
inverses on snapshot arrays, exact lane indices, and the layout of the env."""

from __future__ import annotations

import math

import numpy as np
import pytest

import uamp
from uamp.env import features as F
from uamp.scenarios.build import LANE_WIDTH_M

R_M, V_LIM = 100.0, 20.0
ENCODED = ("ego_speed_mps", "ego_accel_mps2", "ego_lane", "density", "present", "dx_m", "dlane", "dspeed_mps",
           "daccel_mps2", "lane", "is_av")
"""the fields of DecodedObs that ObservationLayout.encode takes"""


def test_decoded_fields_hand_values() -> None:
    # Ego at x = 100 m in lane 1 of 3, 15 m/s, +0.6 m/s^2; slots: HDV 10 m ahead, HDV 50 m
    # ahead one lane left, AV 5 m ahead; one padding slot.
    x = np.array([100.0, 110.0, 150.0, 105.0])
    lane = np.array([1, 1, 2, 1])
    speed = np.array([15.0, 18.0, 12.0, 15.0])
    accel = np.array([0.6, 1.5, -3.0, 0.0])
    is_av = np.array([True, False, False, True])
    rows = np.array([[1, 2, 3, -1]])
    obs = F.observations(x, lane, speed, accel, is_av, np.array([0]), rows, np.array([0.3]),
                         lanes=3, speed_limit_mps=V_LIM, radius_m=R_M)
    seen = F.ObservationLayout(4, 3, V_LIM, R_M).decode(obs)
    assert seen.ego_speed_mps[0] == pytest.approx(15.0) and seen.ego_accel_mps2[0] == pytest.approx(0.6)
    assert seen.ego_lane.tolist() == [1] and seen.density[0] == pytest.approx(0.3)
    assert seen.present.tolist() == [[True, True, True, False]]
    assert seen.is_av.tolist() == [[False, False, True, False]]
    assert seen.hdv.tolist() == [[True, True, False, False]]
    assert seen.dlane.tolist() == [[0, 1, 0, 0]] and seen.lane.tolist() == [[1, 2, 1, 0]]
    np.testing.assert_allclose(seen.dx_m[0, :3], [10.0, 50.0, 5.0], atol=1e-5)
    np.testing.assert_allclose(seen.dspeed_mps[0, :3], [3.0, -3.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(seen.speed_mps[0, :3], [18.0, 12.0, 15.0], atol=1e-5)
    np.testing.assert_allclose(seen.daccel_mps2[0, :3], [0.9, -3.6, -0.6], atol=1e-5)
    np.testing.assert_allclose(seen.accel_mps2[0, :3], [1.5, -3.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(seen.distance_m[0, :3], [10.0, math.hypot(50.0, LANE_WIDTH_M), 5.0], atol=1e-5)
    assert seen.distance_m[0, 3] == np.inf
    assert all(np.asarray(f).dtype == np.float64 for f in (seen.dx_m, seen.speed_mps, seen.distance_m))
    assert seen.lane.dtype == seen.dlane.dtype == seen.ego_lane.dtype == np.int64
    # A slot's own acceleration is summed in observation units, then scaled (what the
    # transition model has always read), not ego_accel_mps2 + daccel_mps2.
    stored = obs.astype(np.float64)
    assert np.array_equal(seen.accel_mps2, (stored[:, 1, None] + F.neighbor_blocks(stored)[..., 4]) * 3.0)


def _snapshot(lanes: int, n: int = 60, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return (rng.uniform(0.0, 2000.0, n), rng.integers(0, lanes, n), rng.uniform(0.0, 25.0, n),
            rng.uniform(-4.5, 2.6, n), rng.random(n) < 0.3)


@pytest.mark.parametrize("lanes, k, order", [(1, 8, "roles"), (2, 8, "roles"), (3, 8, "roles"), (3, 8, "nearest"),
                                             (4, 8, "roles"), (4, 3, "nearest"), (5, 12, "roles"), (6, 12, "nearest")])
def test_encode_then_decode_round_trips_the_snapshot_arrays(lanes: int, k: int, order: str) -> None:
    """The codec is the same for both neighbour orders: only which vehicle fills a slot differs."""
    x, lane, speed, accel, is_av = _snapshot(lanes)
    ego = np.arange(0, len(x), 3)
    hood = F.neighborhood(x, lane, speed, ego, radius_m=R_M, k=k, lanes=lanes, neighbor_order=order)
    obs = F.observations(x, lane, speed, accel, is_av, ego, hood.rows, hood.density, lanes=lanes,
                         speed_limit_mps=V_LIM, radius_m=R_M)
    layout = F.ObservationLayout(k, lanes, V_LIM, R_M)
    assert obs.shape == (len(ego), layout.dim) and obs.dtype == np.float32
    seen = layout.decode(obs)
    present = hood.rows >= 0
    assert present.any() and not present.all()  # both vehicles and padding are exercised
    rows, me = np.where(present, hood.rows, 0), ego[:, None]
    # Flags and lane indices come back exactly.
    assert np.array_equal(seen.present, present)
    assert np.array_equal(seen.is_av, is_av[rows] & present)
    assert np.array_equal(seen.ego_lane, lane[ego])
    assert np.array_equal(seen.lane[present], lane[rows][present])
    assert np.array_equal(seen.dlane[present], (lane[rows] - lane[me])[present])
    # Continuous fields up to the float32 rounding of the scaled value.
    np.testing.assert_allclose(seen.ego_speed_mps, speed[ego], rtol=1e-6)
    np.testing.assert_allclose(seen.ego_accel_mps2, accel[ego], atol=1e-6)
    np.testing.assert_allclose(seen.density, hood.density, atol=1e-7)
    for decoded, truth in ((seen.dx_m, x[rows] - x[me]), (seen.dspeed_mps, speed[rows] - speed[me]),
                           (seen.daccel_mps2, accel[rows] - accel[me]), (seen.speed_mps, speed[rows]),
                           (seen.accel_mps2, accel[rows]), (seen.distance_m, hood.dist_m)):
        np.testing.assert_allclose(decoded[present], truth[present], atol=1e-5)
    assert np.all(seen.distance_m[~present] == np.inf)
    # And back: re-encoding the decoded fields gives the observation again, value for value.
    assert np.array_equal(layout.encode(**{name: getattr(seen, name) for name in ENCODED}), obs)


@pytest.mark.parametrize("lanes", range(1, 7))
def test_every_lane_index_and_offset_decodes_exactly(lanes: int) -> None:
    """lane / (lanes - 1) is inexact in float32 for 4 and 6 lanes; rounding recovers it."""
    offsets = np.arange(-(lanes - 1), lanes)  # every dlane the road allows
    layout = F.ObservationLayout(len(offsets), lanes, V_LIM, R_M)
    ego_lane = np.arange(lanes)
    k = len(offsets)
    zeros = np.zeros((lanes, k))
    obs = layout.encode(ego_speed_mps=np.zeros(lanes), ego_accel_mps2=np.zeros(lanes), ego_lane=ego_lane,
                        density=np.zeros(lanes), present=np.ones((lanes, k), dtype=bool), dx_m=zeros,
                        dlane=np.broadcast_to(offsets, (lanes, k)), dspeed_mps=zeros, daccel_mps2=zeros,
                        lane=np.broadcast_to(np.arange(k) % lanes, (lanes, k)), is_av=zeros)
    seen = layout.decode(obs)
    assert seen.ego_lane.tolist() == ego_lane.tolist()
    assert seen.dlane.tolist() == [offsets.tolist()] * lanes
    assert seen.lane.tolist() == [(np.arange(k) % lanes).tolist()] * lanes


def test_layout_is_the_envs_and_refuses_bad_settings_and_widths() -> None:
    env = uamp.make_env("4lane", seed=0, max_neighbors=5, neighbor_order="nearest")  # SUMO starts in reset
    layout = F.ObservationLayout.for_env(env.config)
    assert (layout.max_neighbors, layout.lanes, layout.lane_scale) == (5, 4, 3)
    assert (layout.speed_limit_mps, layout.radius_m) == (env.config.scenario.speed_limit_mps,
                                                         env.config.perception_radius_m)
    assert env.observation_space(env.possible_agents[0]).shape == (layout.dim,) == (4 + 5 * 10,)
    assert layout.lateral and layout.features[-3:] == ("dlat", "vlat", "blinker")
    assert F.EGO_COLUMN["density"] == 3 and F.NEIGHBOR_COLUMN["is_av"] == 6 and F.NEIGHBOR_COLUMN["blinker"] == 9
    assert F.ObservationLayout.for_obs(np.zeros((2, 4 + 3 * 10)), lanes=3, speed_limit_mps=V_LIM, radius_m=R_M,
                                       lateral=True).max_neighbors == 3
    assert F.ObservationLayout.for_obs(np.zeros((2, 4 + 3 * 7)), lanes=3, speed_limit_mps=V_LIM,
                                       radius_m=R_M).max_neighbors == 3
    with pytest.raises(ValueError, match=r"obs has shape \(2, 10\): expected \[N, 4 \+ K \* 7\]"):
        F.ObservationLayout.for_obs(np.zeros((2, 10)), lanes=3, speed_limit_mps=V_LIM, radius_m=R_M)
    with pytest.raises(ValueError, match=r"obs has shape \(1, 39\): .* with K = max_neighbors = 8"):
        F.ObservationLayout(8, 3, V_LIM, R_M).decode(np.zeros((1, 39)))
    with pytest.raises(ValueError, match=r"present has shape \(1, 2\): expected \[\.\.\., 3\]"):
        F.ObservationLayout(3, 3, V_LIM, R_M).encode(
            ego_speed_mps=0.0, ego_accel_mps2=0.0, ego_lane=0, density=0.0, present=np.ones((1, 2), dtype=bool),
            dx_m=0.0, dlane=0, dspeed_mps=0.0, daccel_mps2=0.0, lane=0, is_av=False)
    for args, message in (((8, 0, V_LIM, R_M), "invalid lanes=0: an integer >= 1"),
                          ((-1, 3, V_LIM, R_M), "invalid max_neighbors=-1: an integer >= 0"),
                          ((8, 3, 0.0, R_M), "invalid speed_limit_mps=0.0: a positive speed in m/s"),
                          ((8, 3, V_LIM, -5.0), "invalid radius_m=-5.0: a positive distance in m")):
        with pytest.raises(ValueError, match=message):
            F.ObservationLayout(*args)


@pytest.mark.parametrize("lateral", [False, True])
def test_encode_rows_is_encode_of_the_gathered_fields_bit_for_bit(lateral: bool) -> None:
    """The env's encoder (encode_rows, from per-vehicle arrays and slot rows) stores exactly what
    encode stores for the same fields gathered one by one, down to the sign of an emptied slot's
    zero (what the counterfactual model's 'nearest' order relies on)."""
    lanes, k = 3, 8
    x, lane, speed, accel, is_av = _snapshot(lanes, n=40, seed=7)
    rng = np.random.default_rng(8)
    lat, vlat, blinker = rng.uniform(-1.6, 1.6, 40), rng.uniform(-1.0, 1.0, 40), rng.integers(-1, 2, 40)
    ego = np.array([3, 17, 0, 39])
    slots = rng.integers(-1, 40, size=(4, k))
    slots[0] = -1  # an ego that sees nobody
    density = rng.uniform(0.0, 1.0, 4)
    layout = F.ObservationLayout(k, lanes, V_LIM, R_M, lateral)
    side = dict(lat_m=lat, lat_speed_mps=vlat, blinker=blinker) if lateral else {}
    fast = layout.encode_rows(x_m=x, lane=lane, speed_mps=speed, accel_mps2=accel, is_av=is_av, ego_rows=ego,
                              slot_rows=slots, density=density, **side)
    r = np.where(slots >= 0, slots, 0)
    e = ego[:, None]
    lateral_fields = dict(dlat_m=lat[r], vlat_mps=vlat[r], blinker=blinker[r]) if lateral else {}
    slow = layout.encode(ego_speed_mps=speed[ego], ego_accel_mps2=accel[ego], ego_lane=lane[ego], density=density,
                         present=slots >= 0, dx_m=x[r] - x[e], dlane=lane[r] - lane[e],
                         dspeed_mps=speed[r] - speed[e], daccel_mps2=accel[r] - accel[e], lane=lane[r],
                         is_av=is_av[r], **lateral_fields)
    assert fast.dtype == np.float32 and fast.shape == (4, layout.dim)
    assert np.array_equal(fast.view(np.uint32), slow.view(np.uint32))
    assert np.signbit(fast[0, 4:]).any()  # emptied slots keep a negative zero, as encode's do
    seen = layout.decode(fast)
    np.testing.assert_allclose(seen.dx_m[1][slots[1] >= 0], (x[slots[1]] - x[17])[slots[1] >= 0], atol=1e-4)
    with pytest.raises(ValueError, match="lat_m, lat_speed_mps and blinker are required with lateral features"):
        layout.encode_rows(x_m=x, lane=lane, speed_mps=speed, accel_mps2=accel, is_av=is_av, ego_rows=ego,
                           slot_rows=slots, density=density, **({} if lateral else dict(lat_m=lat, lat_speed_mps=vlat,
                                                                                      blinker=blinker)))
