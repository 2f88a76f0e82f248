"""The HDV driving styles really differ in SUMO (docs/design.md, "Driver imperfection: sigma": IDM and EIDM
ignore ``sigma``, so uamp.scenarios.styles realises it through EIDM's driver errors)."""

from __future__ import annotations

import numpy as np
import pytest

from uamp.config import STYLES, EnvConfig, ScenarioConfig
from uamp.scenarios.build import build_scenario, generate_demand
from uamp.scenarios.styles import DRIVING_STYLES, av_vtype_attributes
from uamp.sim.highway import HighwaySim

SETTLE_STEPS = 600  # 60 s at 0.1 s: the 1 km road fills before measuring
MEASURE_STEPS = 1200  # 120 s, every step


def _hdv_accel_std(style: str, seed: int) -> float:
    """Acceleration standard deviation [m/s^2] of single-style HDV traffic on a 1 km,
    3-lane road at the paper's medium density, 1200 veh/h (about 20 vehicles on the road)."""
    mix = tuple(1.0 if s == style else 0.0 for s in STYLES)
    sc = ScenarioConfig(lanes=3, length_m=1000.0, density_vph=1200.0, num_avs=1, style_mix=mix,
                        warmup_s=0.0, av_window_s=900.0, max_episode_s=SETTLE_STEPS / 10 + MEASURE_STEPS / 10)
    cfg = EnvConfig(scenario=sc)
    demand = [d for d in generate_demand(sc, seed) if not d.is_av]  # HDVs only
    assert {d.style for d in demand} == {style}
    sim = HighwaySim(cfg, build_scenario(sc), demand, sumo_seed=seed)
    samples = []
    try:
        sim.advance(SETTLE_STEPS)
        for _ in range(MEASURE_STEPS):
            sim.advance(1)
            snap = sim.snapshot()
            samples.append(snap.accel_mps2[~snap.is_av])
    finally:
        sim.close()
    accel = np.concatenate(samples)
    assert accel.size > 10_000
    return float(accel.std())


def test_styles_differ_in_acceleration_spread():
    # Measured on SUMO 1.28, seeds 0 / 1 / 2, with sigmagap = sigmaleader = sigma and
    # sigmaerror = 0: aggressive 0.62 / 0.85 / 0.77, normal 0.51 / 0.51 / 0.54, cautious
    # 0.29 / 0.36 / 0.35 m/s^2; mean 0.75 > 0.52 > 0.34. (With sigmaerror = sigma too:
    # 1.63 / 1.49 / 1.65 > 1.12 / 1.17 / 1.26 > 0.60 / 0.65 / 0.62, but HDVs then crash.)
    # These errors are estimation errors of the gap and the leader's speed, so they show
    # in car following: at 800 veh/h aggressive and normal overlap (0.41-0.49 vs 0.36-0.52).
    std = {s: float(np.mean([_hdv_accel_std(s, seed) for seed in (0, 1, 2)])) for s in STYLES}
    assert std["aggressive"] > 1.2 * std["normal"], std
    assert std["normal"] > 1.3 * std["cautious"], std
    assert std["cautious"] > 0.15, std  # even cautious drivers are not noise-free (no errors: ~0.2)


def test_style_parameters_follow_the_paper():
    assert tuple(DRIVING_STYLES) == STYLES
    paper = {"aggressive": (0.8, 1.6), "normal": (0.5, 2.0), "cautious": (0.25, 2.6)}
    for name, (sigma, min_gap_m) in paper.items():
        style = DRIVING_STYLES[name]
        assert (style.sigma, style.min_gap_m) == (sigma, min_gap_m)
        attrs = style.vtype_attributes(speed_factor=0.38, speed_dev=0.12)
        assert attrs["carFollowModel"] == "EIDM"  # IDM would ignore sigma
        assert attrs["speedFactor"] == "normc(0.38,0.12,0.2,2)"  # SUMO: normal(mean, dev) cut to [0.2, 2]
        assert float(attrs["sigma"]) == float(attrs["sigmagap"]) == float(attrs["sigmaleader"]) == sigma
    # more eager and more assertive lane changes for aggressive drivers
    lc = [DRIVING_STYLES[s].lc_speed_gain for s in STYLES]
    assert lc == sorted(lc, reverse=True)


def test_av_vtype_is_noise_free_and_capped_at_the_speed_limit():
    attrs = av_vtype_attributes(25.0)
    assert attrs["sigma"] == "0" and attrs["speedDev"] == "0"
    assert float(attrs["maxSpeed"]) == pytest.approx(25.0)
