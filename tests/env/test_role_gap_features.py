"""The role gap features (``EnvConfig.role_gap_features``; docs/design.md, 'Observation'): the
net gap and the bounded inverse time to collision of each role slot, against hand-computed
values on a scripted road, the env's compiled encoder against the array definition bit for bit,
the counterfactual model's rebuilt observations, and observations without the option exactly as
they were before it existed."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

import uamp
from uamp.algos.counterfactual import counterfactual_transition, transition_kwargs
from uamp.config import ConfigError, EnvConfig
from uamp.env import features as F

R_M, V_LIM = 100.0, 20.0


def _scripted_road() -> tuple[np.ndarray, ...]:
    """Two egos on a 3-lane road (rows 0 and 8); every role case by hand:

    ego 0: x 200 m, lane 1, 20 m/s
      1 leader          x 230, lane 1, 15 m/s: gap 230 - 5 - 200 = 25 m, closing 5 m/s, TTC 5 s -> 0.2
      2 (second ahead)  x 260, lane 1: not a role, a rest slot
      3 follower        x 180, lane 1, 25 m/s: gap 200 - 5 - 180 = 15 m, closing 5 m/s, TTC 3 s -> 1/3
      4 left_leader     x 203, lane 2, 18 m/s: gap 203 - 5 - 200 = -2 m (alongside), closing 2 m/s -> 1
      5 left_follower   x 160, lane 2, 10 m/s: gap 35 m, falling back (closing -10 m/s) -> 0
      6 right_leader    x 210, lane 0, 12 m/s: gap 5 m, closing 8 m/s, TTC 0.625 s -> capped at 1
      7 right_follower  x 150, lane 0, 20 m/s: gap 45 m, the same speed (closing 0) -> 0
    ego 8: x 500 m, lane 2 (the leftmost: no left roles), 10 m/s
      9 leader          x 540, lane 2, 10 m/s: gap 35 m, closing 0 -> 0
     10 follower        x 480, lane 2, 14 m/s: gap 15 m, closing 4 m/s, TTC 3.75 s -> 0.2667
     11 right_leader    x 505, lane 1, 9 m/s: gap 0 m (bumper to bumper), closing 1 m/s -> 1
        right_follower: nobody in lane 1 behind within R -> empty
     12 (beyond R)      x 800, lane 2
    """
    x = np.array([200.0, 230.0, 260.0, 180.0, 203.0, 160.0, 210.0, 150.0, 500.0, 540.0, 480.0, 505.0, 800.0])
    lane = np.array([1, 1, 1, 1, 2, 2, 0, 0, 2, 2, 2, 1, 2])
    speed = np.array([20.0, 15.0, 19.0, 25.0, 18.0, 10.0, 12.0, 20.0, 10.0, 10.0, 14.0, 9.0, 10.0])
    accel = np.zeros(len(x))
    is_av = np.zeros(len(x), dtype=bool)
    is_av[[0, 8]] = True
    return x, lane, speed, accel, is_av


# per ego, per role (ROLE_SLOTS' order): (row, net gap [m], inverse TTC [1/s]); row -1: empty
EXPECTED = [
    [(1, 25.0, 0.2), (3, 15.0, 1.0 / 3.0), (4, -2.0, 1.0), (5, 35.0, 0.0), (6, 5.0, 1.0), (7, 45.0, 0.0)],
    [(9, 35.0, 0.0), (10, 15.0, 4.0 / 15.0), (-1, 0.0, 0.0), (-1, 0.0, 0.0), (11, 0.0, 1.0), (-1, 0.0, 0.0)],
]


def test_role_gap_features_are_the_hand_computed_gaps_and_inverse_ttcs() -> None:
    x, lane, speed, accel, is_av = _scripted_road()
    ego = np.array([0, 8])
    hood = F.neighborhood(x, lane, speed, ego, radius_m=R_M, k=8, lanes=3)
    assert hood.rows[:, :6].tolist() == [[row for row, _, _ in roles] for roles in EXPECTED]
    obs = F.observations(x, lane, speed, accel, is_av, ego, hood.rows, hood.density, lanes=3,
                         speed_limit_mps=V_LIM, radius_m=R_M, role_gaps=True)
    layout = F.ObservationLayout(8, 3, V_LIM, R_M, role_gaps=True)
    assert obs.shape == (2, layout.dim) == (2, 4 + 8 * 7 + 12)
    gap_m = np.array([[g for _, g, _ in roles] for roles in EXPECTED])
    inv_ttc = np.array([[t for _, _, t in roles] for roles in EXPECTED])
    stored = obs[:, layout.role_gaps_column:].reshape(2, 6, 2)  # role by role: gap / R, then min(1 s / TTC, 1)
    np.testing.assert_allclose(stored[..., 0], gap_m / R_M, rtol=0, atol=1e-7)
    np.testing.assert_allclose(stored[..., 1], inv_ttc * F.TTC_SCALE_S, rtol=0, atol=1e-7)
    assert np.array_equal(layout.role_gap_columns(obs), stored)
    seen = layout.decode(obs)
    np.testing.assert_allclose(seen.role_gap_m, gap_m, rtol=0, atol=1e-5)
    np.testing.assert_allclose(seen.role_inv_ttc_per_s, inv_ttc, rtol=0, atol=1e-6)
    assert (stored[hood.rows[:, :6] < 0] == 0.0).all()  # empty roles are zeros
    # The blocks are the observation without the option, bit for bit: the features only follow them.
    plain = F.observations(x, lane, speed, accel, is_av, ego, hood.rows, hood.density, lanes=3,
                           speed_limit_mps=V_LIM, radius_m=R_M)
    assert np.array_equal(obs[:, :layout.role_gaps_column].view(np.uint32), plain.view(np.uint32))
    assert np.array_equal(F.without_role_gaps(obs, 8), plain)
    assert np.array_equal(layout.blocks(obs), F.ObservationLayout(8, 3, V_LIM, R_M).blocks(plain))
    # The array definition (encode) from the same fields gives the same values.
    r = np.where(hood.rows >= 0, hood.rows, 0)
    values = F.role_gap_values(x[r] - x[ego][:, None], speed[r] - speed[ego][:, None], hood.rows >= 0, R_M)
    np.testing.assert_allclose(values[..., 0] * R_M, gap_m, atol=1e-12)
    np.testing.assert_allclose(values[..., 1], inv_ttc, atol=1e-12)


def _random_road(rng: np.random.Generator, lanes: int, n: int) -> tuple[np.ndarray, ...]:
    # positions on a 0.5 m grid and speeds on a 0.5 m/s grid: gaps of exactly 0 (dx = 5 m) and
    # closing speeds of exactly 0 occur, and must take the same branch in both paths
    x = np.round(rng.uniform(0.0, 300.0, n) * 2.0) / 2.0
    lane = rng.integers(0, lanes, n)
    speed = np.round(rng.uniform(0.0, 25.0, n) * 2.0) / 2.0
    return x, lane, speed, rng.uniform(-4.5, 2.6, n), rng.random(n) < 0.3


@pytest.mark.parametrize("lateral", [False, True])
def test_the_compiled_encoder_gives_the_array_definition_bit_for_bit(lateral: bool) -> None:
    """encode_rows (the env's, numba) and encode (the definition, numpy) of the same fields store
    the same bits, role gap features included, on random roads with every case of the features."""
    rng = np.random.default_rng(11)
    cases = {"closing": 0, "capped": 0, "overlap": 0, "not_closing": 0, "empty": 0, "zero_gap": 0}
    for trial in range(150):
        lanes, n, k = int(rng.integers(1, 5)), int(rng.integers(2, 50)), int(rng.integers(6, 11))
        x, lane, speed, accel, is_av = _random_road(rng, lanes, n)
        lat, vlat, blinker = rng.uniform(-1.6, 1.6, n), rng.uniform(-1.0, 1.0, n), rng.integers(-1, 2, n)
        ego = rng.choice(n, size=int(rng.integers(1, min(n, 8) + 1)), replace=False)
        hood = F.neighborhood(x, lane, speed, ego, radius_m=R_M, k=k, lanes=lanes)
        layout = F.ObservationLayout(k, lanes, V_LIM, R_M, lateral, role_gaps=True)
        side = dict(lat_m=lat, lat_speed_mps=vlat, blinker=blinker) if lateral else {}
        fast = layout.encode_rows(x_m=x, lane=lane, speed_mps=speed, accel_mps2=accel, is_av=is_av, ego_rows=ego,
                                  slot_rows=hood.rows, density=hood.density, **side)
        r, e = np.where(hood.rows >= 0, hood.rows, 0), ego[:, None]
        lateral_fields = dict(dlat_m=lat[r], vlat_mps=vlat[r], blinker=blinker[r]) if lateral else {}
        slow = layout.encode(ego_speed_mps=speed[ego], ego_accel_mps2=accel[ego], ego_lane=lane[ego],
                             density=hood.density, present=hood.rows >= 0, dx_m=x[r] - x[e], dlane=lane[r] - lane[e],
                             dspeed_mps=speed[r] - speed[e], daccel_mps2=accel[r] - accel[e], lane=lane[r],
                             is_av=is_av[r], **lateral_fields)
        assert fast.shape == slow.shape == (len(ego), layout.dim)
        assert np.array_equal(fast.view(np.uint32), slow.view(np.uint32)), trial
        roles = layout.role_gap_columns(fast)
        filled = hood.rows[:, :6] >= 0
        gap, inverse = roles[..., 0][filled], roles[..., 1][filled]
        cases["closing"] += int(((inverse > 0) & (inverse < 1)).sum())
        cases["capped"] += int(((inverse == 1) & (gap > 0)).sum())
        cases["overlap"] += int((gap < 0).sum())
        cases["zero_gap"] += int((gap == 0).sum())
        cases["not_closing"] += int((inverse == 0).sum())
        cases["empty"] += int((~filled).sum())
    assert min(cases.values()) >= 5, cases  # the random roads exercised every branch


def test_the_counterfactual_model_rebuilds_the_role_gap_features() -> None:
    """f (uamp.algos.counterfactual) on observations with role gap features: the same blocks as
    on the observations without them, and the features of its rebuilt role slots."""
    cfg = dataclasses.replace(EnvConfig(), role_gap_features=True)
    x, lane, speed, accel, is_av = _random_road(np.random.default_rng(5), 3, 40)
    ego = np.arange(0, 40, 5)
    hood = F.neighborhood(x, lane, speed, ego, radius_m=R_M, k=cfg.max_neighbors, lanes=3)
    side = dict(lat_m=np.zeros(40), lat_speed_mps=np.zeros(40), blinker=np.zeros(40, dtype=np.int64))
    obs = F.observations(x, lane, speed, accel, is_av, ego, hood.rows, hood.density, lanes=3,
                         speed_limit_mps=V_LIM, radius_m=R_M, role_gaps=True, **side)
    plain = F.without_role_gaps(obs, cfg.max_neighbors, lateral=True)
    rng = np.random.default_rng(6)
    actions = rng.integers(0, 5, len(ego))
    joint = rng.integers(0, 5, (len(ego), 4, cfg.max_neighbors))
    kw = transition_kwargs(cfg)
    assert kw["role_gaps"] is True and "role_gaps" not in transition_kwargs(EnvConfig())
    got = counterfactual_transition(obs, actions, joint, **kw)
    want = counterfactual_transition(plain, actions, joint, **{**kw, "role_gaps": False})
    layout = F.ObservationLayout.for_env(cfg)
    assert got.obs.shape == (len(ego), 4, layout.dim)
    assert np.array_equal(got.source_slot, want.source_slot) and np.array_equal(got.crash, want.crash)
    assert np.array_equal(F.without_role_gaps(got.obs, cfg.max_neighbors, True), want.obs)
    seen = layout.decode(got.obs)
    again = F.role_gap_values(seen.dx_m, seen.dspeed_mps, seen.present, R_M)
    np.testing.assert_allclose(layout.role_gap_columns(got.obs), again, atol=1e-5)
    assert (layout.role_gap_columns(got.obs)[..., 1] > 0).any()


def test_the_option_is_checked_and_sets_the_observation_space() -> None:
    with pytest.raises(ConfigError, match=r"invalid role_gap_features=True: True only with neighbor_order='roles'"):
        EnvConfig(neighbor_order="nearest", role_gap_features=True)
    with pytest.raises(ConfigError, match=r"invalid role_gap_features=1: True or False"):
        EnvConfig(role_gap_features=1)
    with pytest.raises(ValueError, match="at least 6 with role gap features"):
        F.ObservationLayout(5, 3, V_LIM, R_M, role_gaps=True)
    env = uamp.make_env("3lane", seed=0, role_gap_features=True)  # SUMO starts in reset
    assert env.observation_space(env.possible_agents[0]).shape == (4 + 8 * 10 + 12,)
    assert uamp.make_env("3lane", seed=0).observation_space("av_0").shape == (4 + 8 * 10,)


def test_an_episode_with_the_option_observes_the_same_blocks_and_the_features() -> None:
    """The same episode with and without the option: the observations' blocks bit for bit, and the
    role gap features those of the vehicles in the role slots."""
    kw = dict(length_m=300.0, num_avs=3, density_vph=1600)
    runs = []
    for on in (False, True):
        env = uamp.make_env("3lane", seed=0, role_gap_features=on, **kw)
        obs, infos = env.reset(seed=3)
        seen: list[np.ndarray] = []
        step = 0
        while env.agents:
            seen += [obs[a] for a in sorted(obs)]
            obs, _, _, _, infos = env.step({a: (step + i) % 3 for i, a in enumerate(sorted(env.agents))})
            step += 1
        env.close()
        runs.append(np.stack(seen))
    plain, with_gaps = runs
    layout = F.ObservationLayout.for_env(uamp.make_env("3lane", seed=0, role_gap_features=True, **kw).config)
    assert layout.role_gaps and with_gaps.shape == (len(plain), layout.dim)
    assert np.array_equal(with_gaps[:, :layout.role_gaps_column].view(np.uint32), plain.view(np.uint32))
    seen = layout.decode(with_gaps)
    np.testing.assert_allclose(layout.role_gap_columns(with_gaps),
                               F.role_gap_values(seen.dx_m, seen.dspeed_mps, seen.present, layout.radius_m), atol=1e-5)
    assert (seen.role_inv_ttc_per_s > 0).any() and (seen.role_gap_m[seen.present[:, :6]] > -F.VEHICLE_LENGTH_M).all()


def _digest() -> str:
    """Observations of random roads through the env's path (neighbourhood, compiled encoder), both
    orders, with and without the lateral features."""
    h = hashlib.sha256()
    rng = np.random.default_rng(2027)
    for lanes, k, order, lateral in [(3, 8, "roles", True), (3, 8, "roles", False), (2, 6, "roles", True),
                                     (4, 5, "nearest", True), (3, 8, "nearest", False)]:
        n = 50
        x = np.round(rng.uniform(0.0, 600.0, n) * 4.0) / 4.0
        lane = rng.integers(0, lanes, n)
        speed = rng.uniform(0.0, 25.0, n)
        accel = rng.uniform(-4.5, 2.6, n)
        is_av = rng.random(n) < 0.3
        lat, vlat, blink = rng.uniform(-1.6, 1.6, n), rng.uniform(-1.0, 1.0, n), rng.integers(-1, 2, n)
        ego = np.arange(0, n, 4)
        hood = F.neighborhood(x, lane, speed, ego, radius_m=100.0, k=k, lanes=lanes, neighbor_order=order)
        side = dict(lat_m=lat, lat_speed_mps=vlat, blinker=blink) if lateral else {}
        obs = F.observations(x, lane, speed, accel, is_av, ego, hood.rows, hood.density, lanes=lanes,
                             speed_limit_mps=20.0, radius_m=100.0, **side)
        h.update(obs.tobytes())
    return h.hexdigest()


def test_observations_without_the_option_are_the_encoding_before_it() -> None:
    """The digest of these observations computed by the code before role gap features existed
    (git 4d67c7c): without the option every bit is as it was."""
    assert _digest() == "7c67c1c1453bfa597c8c5c4dfa438b48003e088ec508a6dd2635ea737cd874f0"
