"""MVCM at each preset beside the paper's Table 1, with the traffic it drives in
(docs/design.md, "Operating point"; ``uamp calibrate``).

For each preset, two passes over the same episodes (the env is deterministic per
seed, and the second pass checks that it saw as many AV decisions as the first):

1. :func:`uamp.experiments.evaluate.run_episodes` with
   :class:`uamp.algos.rule_based.MVCMPolicy`, the path of ``uamp eval``, gives
   V_avg and T_travel, compared with the paper's MVCM row as ours / paper - 1;
2. the env driven by the same policy, read at every decision point, gives what
   the traffic is like: the HDVs' lane changes per vehicle-km
   (:func:`hdv_lane_changes`, from consecutive :meth:`HighwayEnv.road_view`
   snapshots) and the share of AV decisions with an HDV within 20 m
   (:func:`hdv_within`, Euclidean slot distance of the observation).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Callable, Mapping

import numpy as np

from uamp.algos.rule_based import MVCMPolicy
from uamp.config import EnvConfig, build_env_config
from uamp.env import HighwayEnv
from uamp.env import features as F
from uamp.experiments.evaluate import run_episodes, summarize_runs
from uamp.experiments.settings import CALIBRATED_PRESETS, CalibrationConfig  # noqa: F401  (re-exported: what runs)
from uamp.scenarios import env_config_for

PAPER_MVCM: dict[int, tuple[float, float, float]] = {2: (13.236, 38.40, 0.551), 3: (14.739, 34.70, 0.368),
                                                     4: (20.529, 25.50, 0.617)}
"""The paper's Table 1, MVCM: V_avg [m/s], T_travel [decisions] and J_acc [m/s^2] by lane count
(medium density, balanced mix, 10 AVs)."""
PROXIMITY_M = 20.0
"""an HDV this close to the AV (Euclidean slot distance) counts as interacting [m]"""


def hdv_lane_changes(before: Mapping[str, Any], after: Mapping[str, Any]) -> tuple[int, float]:
    """(lane changes, metres driven) of the HDVs on the road in both views, between two
    :meth:`HighwayEnv.road_view` snapshots: a change counts |lane after - lane before|
    (LC2013 changes one lane at a time; a change and its reversal within one interval go
    unseen), metres are x after - x before. HDVs that enter or leave in between are not counted."""
    row = {vid: i for i, vid in enumerate(before["ids"])}
    changes, metres = 0, 0.0
    for j, vid in enumerate(after["ids"]):
        i = row.get(vid)
        if i is None or before["is_av"][i]:
            continue
        changes += abs(int(after["lane"][j]) - int(before["lane"][i]))
        metres += max(float(after["x_m"][j]) - float(before["x_m"][i]), 0.0)
    return changes, metres


def hdv_within(decoded: F.DecodedObs, radius_m: float = PROXIMITY_M) -> np.ndarray:
    """``[...]`` bool: some HDV slot of the observation is within ``radius_m`` (Euclidean
    slot distance; padding slots are at infinity)."""
    return np.any(decoded.present & ~decoded.is_av & (decoded.distance_m <= radius_m), axis=-1)


@dataclass
class TrafficFigures:
    """What the AVs met over a preset's episodes (pass 2, module docstring)."""

    decisions: int
    """AV decisions"""
    decisions_hdv_within: int
    """AV decisions with an HDV within PROXIMITY_M"""
    hdv_lane_changes: int
    """HDV lane changes seen between consecutive decision points"""
    hdv_km: float
    """HDV vehicle-km over the same intervals [km]"""

    @property
    def share_hdv_within(self) -> float:
        return self.decisions_hdv_within / self.decisions if self.decisions else float("nan")

    @property
    def lane_changes_per_veh_km(self) -> float:
        return self.hdv_lane_changes / self.hdv_km if self.hdv_km > 0 else float("nan")


def traffic_figures(config: EnvConfig, *, episodes: int, seed: int,
                    progress: Callable[[], None] | None = None) -> TrafficFigures:
    """MVCM drives ``episodes`` episodes of seed ``seed`` as in :func:`run_episodes`; the
    traffic is read at every decision point (module docstring, pass 2)."""
    policy = MVCMPolicy(config)
    config = build_env_config(config, dict(policy.env_overrides))
    layout = F.ObservationLayout.for_env(config)
    figures = TrafficFigures(0, 0, 0, 0.0)
    env = HighwayEnv(config, seed=seed)
    try:
        for ep in range(episodes):
            obs, infos = env.reset(seed=seed) if ep == 0 else env.reset()
            policy.reset()
            view = env.road_view()
            while env.agents:
                acting = list(env.agents)
                near = hdv_within(layout.decode(np.stack([obs[a] for a in acting])))
                figures.decisions += len(acting)
                figures.decisions_hdv_within += int(near.sum())
                actions = policy.act({a: obs[a] for a in acting}, {a: infos[a] for a in acting})
                obs, _, _, _, infos = env.step(actions)
                later = env.road_view()
                changes, metres = hdv_lane_changes(view, later)
                figures.hdv_lane_changes += changes
                figures.hdv_km += metres / 1000.0
                view = later
            if progress:
                progress()
    finally:
        env.close()
    return figures


def calibrate_preset(preset: str, *, episodes: int, seed: int, overrides: Mapping[str, Any] | None = None,
                     progress: Callable[[], None] | None = None) -> dict[str, Any]:
    """One row of the calibration table: MVCM's figures on ``preset`` beside the paper's."""
    config = env_config_for(preset, overrides)
    sc = config.scenario
    results = run_episodes(MVCMPolicy(config), config, episodes=episodes, seed=seed, progress=progress)
    summary = summarize_runs({seed: results})
    traffic = traffic_figures(config, episodes=episodes, seed=seed, progress=progress)
    decisions = sum(len(t.speeds_mps) for r in results for t in r.trips)
    if decisions != traffic.decisions:
        raise RuntimeError(f"{preset}: the evaluation saw {decisions} AV decisions, the traffic pass "
                           f"{traffic.decisions}; the episodes of seed {seed} are not reproducible")
    paper_v, paper_t, paper_j = PAPER_MVCM.get(sc.lanes, (float("nan"),) * 3)
    v, t, j = summary["V_avg"], summary["T_travel"], summary["J_acc"]
    return {
        "preset": preset, "lanes": sc.lanes,
        "V_avg": v, "paper_V_avg": paper_v, "V_avg_deviation": v / paper_v - 1.0,
        "T_travel": t, "paper_T_travel": paper_t, "T_travel_deviation": t / paper_t - 1.0,
        "J_acc": j, "paper_J_acc": paper_j, "J_acc_deviation": j / paper_j - 1.0,
        "primitives_mps2": {"accel": config.accel_mps2, "decel": config.decel_mps2},
        "hdv_lane_changes_per_veh_km": traffic.lane_changes_per_veh_km,
        "share_decisions_hdv_within_20m": traffic.share_hdv_within,
        "R_success": summary["R_success"], "collisions": summary["collisions"], "av_trips": summary["av_trips"],
        "traffic": asdict(traffic),
        "scenario": {"length_m": sc.length_m, "speed_limit_mps": sc.speed_limit_mps, "density_vph": sc.density_vph,
                     "num_avs": sc.num_avs, "style_mix": list(sc.style_mix), "hdv_speed_factor": sc.hdv_speed_factor,
                     "hdv_speed_dev": sc.hdv_speed_dev},
    }


def calibrate(config: CalibrationConfig, overrides: Mapping[str, Any] | None = None,
              progress: Callable[[], None] | None = None) -> dict[str, Any]:
    """Every preset's row (:func:`calibrate_preset`); ``progress`` is called twice per episode."""
    rows = [calibrate_preset(p, episodes=config.episodes, seed=config.seed, overrides=overrides, progress=progress)
            for p in config.presets]
    worst = max((abs(r[k]) for r in rows for k in ("V_avg_deviation", "T_travel_deviation")
                 if np.isfinite(r[k])), default=float("nan"))
    return {"episodes": config.episodes, "seed": config.seed, "overrides": dict(overrides or {}),
            "proximity_m": PROXIMITY_M, "presets": rows, "worst_deviation": worst}
