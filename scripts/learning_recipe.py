"""The learning-recipe sweep of issue 11 (docs/results/learning-recipe/): train, evaluate, record.

    python scripts/learning_recipe.py NAME [NAME ...] [--seeds 0 1] [--steps 200000] [--scenario 3lane]
    python scripts/learning_recipe.py --table     # the runs so far, as the README's table

Each NAME is a setting of ``SETTINGS`` below. A (setting, seed, steps, scenario) already in
``sweep.jsonl`` is skipped, so the sweep resumes. Every run trains from scratch with 2
rollout workers and is evaluated deterministically on the same 20 held-out episodes
(200 AV trips) as ``uamp bench learn``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from uamp.algos.checkpoint import LearnedPolicy
from uamp.config import to_dict
from uamp.provenance import git_revision
from uamp.experiments.bench import LEARN_EVAL_SEED
from uamp.experiments.evaluate import run_episodes, summarize_runs
from uamp.experiments.train import TrainConfig, Trainer, read_metrics
from uamp.algos.ppo_config import PPOConfig

OUT = Path(__file__).resolve().parent.parent / "docs" / "results" / "learning-recipe" / "sweep.jsonl"

# name -> (TrainConfig fields, PPOConfig fields, env overrides)
SETTINGS: dict[str, tuple[dict, dict, dict]] = {
    "wave2-default": ({}, {}, {}),
    "ep4": ({"episodes_per_iteration": 4}, {}, {}),
    "ep4-const-lr": ({"episodes_per_iteration": 4}, {"lr_anneal": False, "lr": 3e-4}, {}),
    "ep4-ent003": ({"episodes_per_iteration": 4}, {"entropy_coef": 0.003}, {}),
    "ep4-ent03": ({"episodes_per_iteration": 4}, {"entropy_coef": 0.03}, {}),
    "ep4-h64": ({"episodes_per_iteration": 4}, {"hidden": (64, 64)}, {}),
    "ep4-nearest": ({"episodes_per_iteration": 4}, {}, {"neighbor_order": "nearest"}),
    "ep4-epochs10": ({"episodes_per_iteration": 4}, {"epochs": 10}, {}),
    "ep2": ({"episodes_per_iteration": 2}, {}, {}),
    "default": ({}, {}, {}),  # the same settings as wave2-default, at a later commit
    "col50": ({}, {}, {"reward.collision": 50.0}),
    "col100": ({}, {}, {"reward.collision": 100.0}),
    "col50-h64-mb2": ({}, {"hidden": (64, 64), "minibatches": 2}, {"reward.collision": 50.0}),
    "col50-const-lr": ({}, {"lr_anneal": False, "lr": 3e-4}, {"reward.collision": 50.0}),
    "col50-nearest": ({}, {}, {"reward.collision": 50.0, "neighbor_order": "nearest"}),
}


def done_keys() -> set[tuple]:
    if not OUT.exists():
        return set()
    rows = [json.loads(line) for line in OUT.read_text().splitlines() if line.strip()]
    return {(r["setting"], r["method"], r["seed"], r["steps"], r["scenario"]) for r in rows}


def run_one(name: str, method: str, seed: int, steps: int, scenario: str, eval_episodes: int) -> dict:
    train_kw, ppo_kw, env_kw = SETTINGS[name]
    cfg = TrainConfig(method=method, scenario=scenario, overrides=dict(env_kw), total_steps=steps, workers=2,
                      seed=seed, eval_every=0, ppo=PPOConfig(**ppo_kw), **train_kw)
    with tempfile.TemporaryDirectory(prefix="uamp-recipe-") as tmp:
        trainer = Trainer(cfg, Path(tmp) / "run")
        t0 = time.perf_counter()
        trainer.run()
        train_s = time.perf_counter() - t0
        rows = read_metrics(Path(tmp) / "run")
    # the training curve, every 10th iteration: stochastic-policy success and speed on its own rollouts
    curve = [{"agent_steps": r["agent_steps"], "success": round(r["rollout/success"], 3),
              "V_avg": round(r["rollout/V_avg"], 2)} for r in rows[9::10]]
    env_config = cfg.env_config()
    policy = LearnedPolicy(trainer.learner, method, env_config)
    t0 = time.perf_counter()
    s = summarize_runs({LEARN_EVAL_SEED: run_episodes(policy, env_config, episodes=eval_episodes,
                                                      seed=LEARN_EVAL_SEED)})
    eval_s = time.perf_counter() - t0
    return {"setting": name, "method": method, "seed": seed, "steps": steps, "scenario": scenario,
            "train": train_kw, "ppo": ppo_kw, "env": env_kw, "train_config": to_dict(cfg),
            "agent_steps": trainer.agent_steps, "iterations": trainer.iteration,
            "train_wall_s": round(train_s, 1), "eval_wall_s": round(eval_s, 1),
            **{k: s[k] for k in ("R_success", "V_avg", "T_travel", "J_acc", "collisions", "timeouts",
                                 "av_trips", "episodes")},
            "collision_causes": s.get("collision_causes"), "degenerate": s.get("degenerate"),
            "action_histogram": s.get("action_histogram"), "reference_match": s.get("reference_match"),
            "curve": curve, "code": git_revision()}


def table() -> str:
    """The sweep so far as a Markdown table, one row per run, in the order they ran."""
    rows = [json.loads(line) for line in OUT.read_text().splitlines() if line.strip()] if OUT.exists() else []
    out = ["| setting | method | scenario | seed | agent steps | train wall [s] | R_success | V_avg [m/s] | "
           "collisions (rear-end / struck / own LC / cut-in) | timeouts | degenerate |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        c = r.get("collision_causes") or {}
        causes = " / ".join(str(c.get(k, 0)) for k in ("rear-end", "struck-from-behind", "own-lane-change", "cut-in"))
        out.append(f"| {r['setting']} | {r['method']} | {r['scenario']} | {r['seed']} | {r['agent_steps']} | "
                   f"{r['train_wall_s']:.0f} | {r['R_success']:.3f} | {r['V_avg']:.2f} | {r['collisions']} ({causes}) | "
                   f"{r['timeouts']} | {r['degenerate'] or '–'} |")
    return "\n".join(out)


def main(argv: list[str]) -> None:
    if argv == ["--table"]:
        print(table())
        return
    p = argparse.ArgumentParser()
    p.add_argument("names", nargs="+", choices=sorted(SETTINGS))
    p.add_argument("--method", default="rmappo")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--steps", type=int, default=200_000)
    p.add_argument("--scenario", default="3lane")
    p.add_argument("--eval-episodes", type=int, default=20)
    a = p.parse_args(argv)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    for seed in a.seeds:
        for name in a.names:
            if (name, a.method, seed, a.steps, a.scenario) in done_keys():
                continue
            row = run_one(name, a.method, seed, a.steps, a.scenario, a.eval_episodes)
            with OUT.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(f"{name:16s} {a.method} seed {seed}: R_success {row['R_success']:.3f} V_avg {row['V_avg']:.2f} "
                  f"degenerate {row['degenerate']} train {row['train_wall_s']:.0f}s", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
