"""Decision traces of a learned policy (``uamp eval --trace PATH``): where did it become cautious?

One JSON line per (episode, decision, AV) with what the AV saw and thought:
its position, speed, lane and chosen primitive; the critic's value of its
observation (and progress along the road); for methods with the intent predictor, the predicted
distribution of every HDV neighbour (vehicle id, style, distance,
probabilities) and the uncertainty radius ε; and for those of them whose
critic reads the local observation (UAMP and its ablations) the nominal and
the robust value of the chosen primitive over the sampled joint
HDV intents, ``E_P[V(õ)]`` and ``min_{Q in U} E_Q[V(õ)]``, whose difference
is the robustness gap that UCVL subtracts from the TD target. The file is
written atomically when the evaluation ends.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from uamp.algos.augment import PredictedIntents
from uamp.algos.rollout import progress_of
from uamp.algos.ucvl import (UCVLContext, counterfactuals, crash_soon, gap_diagnostics, learner_critic_value,
                             step_epsilon)
from uamp.atomic import jsonable, write_atomic
from uamp.config import EnvConfig, build_env_config
from uamp.env import features as F
from uamp.models.intent import hdv_mask, slot_distances_m
from uamp.primitives import ACTIONS


SPEED_BANDS = (0.0, 0.5, 0.75, 0.9, math.inf)
"""edges of the ego-speed bands of a trace's gap summary, as shares of the speed limit"""


def _num(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), 6)


class Tracer:
    """Collects trace rows from a :class:`~uamp.algos.checkpoint.LearnedPolicy` (its ``tracer``)."""

    def __init__(self, env_config: EnvConfig, *, seed: int = 0) -> None:
        """``seed``: of the joint intents sampled for the nominal and robust values (the
        method's own ``ucvl_samples`` and proximity decay are used)."""
        self.env_config = env_config
        self.rng = np.random.default_rng(seed)
        self.rows: list[dict[str, Any]] = []
        self.seed: int | None = None
        """traffic seed of the episodes being traced (set by the caller)"""
        self.episode = -1
        self._step = 0

    def begin_episode(self) -> None:
        self.episode += 1
        self._step = 0

    def record(self, policy, agents: list[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]],
               actions: Mapping[str, int]) -> None:
        """One decision of ``agents`` with the observations ``obs`` their actor saw."""
        learner = policy.learner
        variant = learner.variant
        aug = policy.augmenter
        has_predictor = isinstance(aug, PredictedIntents)
        act = np.array([actions[a] for a in agents], dtype=np.int64)
        # the env the harness built for this policy (its observation options, e.g. role gap features)
        cfg = build_env_config(self.env_config, dict(policy.env_overrides))
        base_dim = obs.shape[1] - aug.extra_dim
        base = obs[:, :base_dim]
        values = np.full(len(agents), np.nan)
        eps = np.full(len(agents), np.nan)
        nominal = np.full(len(agents), np.nan)
        robust = np.full(len(agents), np.nan)
        critic_in = variant.critic_inputs(obs, None, progress_of(agents, infos, cfg)) \
            if not variant.centralized_critic else None
        if critic_in is not None and not variant.recurrent:
            with torch.inference_mode():
                values = learner_critic_value(learner)(critic_in)
        if has_predictor:
            probs = aug.last_probs
            ctx = UCVLContext.for_method(cfg, learner.config,
                                         append_intents=variant.augmentation.carries_distributions)
            eps = step_epsilon(base, probs, ctx)
            if not variant.centralized_critic and not variant.recurrent:
                cf = counterfactuals(learner_critic_value(learner), critic_in, act, probs, ctx, self.rng)
                nominal, robust = cf.nominal_and_robust()
            blocks = F.without_role_gaps(base, cfg.max_neighbors, cfg.lateral_obs)
            mask = hdv_mask(blocks, cfg.lateral_obs)
            dist = slot_distances_m(blocks, radius_m=cfg.perception_radius_m, lanes=cfg.scenario.lanes,
                                    lateral=cfg.lateral_obs)
        for i, a in enumerate(agents):
            info = infos[a]
            row: dict[str, Any] = {
                "seed": self.seed, "episode": self.episode, "step": self._step, "agent": a,
                "x_m": _num(info.get("x_m")), "lane": info.get("lane"), "speed_mps": _num(info.get("speed_mps")),
                "ttc_s": _num(info.get("ttc_s")), "action": ACTIONS[int(act[i])], "value": _num(values[i]),
            }
            if has_predictor:
                row["eps"] = _num(eps[i])
                row["nominal_value"] = _num(nominal[i])
                row["robust_value"] = _num(robust[i])
                row["hdv_intents"] = [
                    {"id": info["neighbor_ids"][s], "style": info["neighbor_styles"][s],
                     "dist_m": _num(dist[i, s]), "probs": [round(float(p), 4) for p in probs[i, s]]}
                    for s in np.flatnonzero(mask[i])]
            self.rows.append(row)
        self._step += 1

    def end_episodes(self, results: list[Any]) -> None:
        """Mark each AV's last traced decision with its trip's exit, for the episodes just traced
        (``results``: their :class:`~uamp.experiments.evaluate.EpisodeResult` s, in order)."""
        first = self.episode - len(results) + 1
        last_row: dict[tuple[int, str], dict[str, Any]] = {}
        for r in self.rows:
            if r["episode"] >= first:
                last_row[(r["episode"], r["agent"])] = r  # rows are in decision order
        for k, res in enumerate(results):
            for trip in res.trips:
                row = last_row.get((first + k, trip.agent))
                if row is not None:
                    row["exit"] = trip.exit

    def write(self, path: Path) -> Path:
        rows = self.rows
        return write_atomic(Path(path), lambda tmp: tmp.write_text(
            "".join(json.dumps(jsonable(r)) + "\n" for r in rows)))

    def summary(self) -> dict[str, Any]:
        """Mean ε, the share of decisions where the robust value fell below the nominal, and the
        decisions with the largest robustness gap (where the method became most cautious)."""
        gaps = [(r["nominal_value"] - r["robust_value"], r) for r in self.rows
                if r.get("nominal_value") is not None and r.get("robust_value") is not None]
        eps = [r["eps"] for r in self.rows if r.get("eps") is not None]
        top = sorted(gaps, key=lambda g: -g[0])[:5]
        return {"decisions": len(self.rows), **self._gap_where_it_matters(), "gap_by_speed": self._gap_by_speed(),
                "eps_mean": float(np.mean(eps)) if eps else None,
                "eps_p90": float(np.quantile(eps, 0.9)) if eps else None,
                "gap_mean": float(np.mean([g for g, _ in gaps])) if gaps else None,
                "share_gap_positive": float(np.mean([g > 1e-9 for g, _ in gaps])) if gaps else None,
                "most_cautious": [{"episode": r["episode"], "step": r["step"], "agent": r["agent"], "gap": round(g, 4),
                                   "eps": r["eps"], "action": r["action"], "hdv_neighbours": len(r["hdv_intents"])}
                                  for g, r in top]}

    def _gap_by_speed(self) -> list[dict[str, Any]]:
        """The robustness gap and ε by the ego's speed, in bands of :data:`SPEED_BANDS` (shares of
        the speed limit): a gap that shrinks with speed pays the policy to drive fast, whatever
        it does near a leader."""
        limit = self.env_config.scenario.speed_limit_mps
        rows = [r for r in self.rows if r.get("nominal_value") is not None and r.get("robust_value") is not None]
        out = []
        for lo, hi in zip(SPEED_BANDS[:-1], SPEED_BANDS[1:]):
            band = [r for r in rows if lo * limit <= r["speed_mps"] < hi * limit]
            if band:
                out.append({"from": lo, "to": None if math.isinf(hi) else hi, "decisions": len(band),  # None: open
                            "gap_mean": float(np.mean([r["nominal_value"] - r["robust_value"] for r in band])),
                            "eps_mean": float(np.mean([r["eps"] for r in band]))})
        return out

    def _gap_where_it_matters(self) -> dict[str, Any]:
        """The training log's gap diagnostics (:func:`uamp.algos.ucvl.gap_diagnostics`) over the
        traced decisions: the gap relative to the value by time-to-collision, and its crash AUC."""
        trips: dict[tuple[int, str], list[dict[str, Any]]] = {}
        for r in self.rows:
            trips.setdefault((r["episode"], r["agent"]), []).append(r)
        rows = [r for trip in trips.values() for r in trip]
        if not any(r.get("nominal_value") is not None for r in rows):
            return {}
        nominal = np.array([r["nominal_value"] if r.get("nominal_value") is not None else np.nan for r in rows])
        robust = np.array([r["robust_value"] if r.get("robust_value") is not None else np.nan for r in rows])
        ttc = np.array([r["ttc_s"] if r.get("ttc_s") is not None else np.inf for r in rows])
        sel = np.isfinite(nominal) & np.isfinite(robust)
        soon = np.concatenate([crash_soon(len(trip), trip[-1].get("exit") == "collided") for trip in trips.values()])
        stats = gap_diagnostics(np.where(sel, nominal - robust, 0.0), np.where(sel, nominal, 0.0), sel, ttc, soon)
        return {k.removeprefix("ucvl/"): (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in stats.items()}

