"""Why UAMP learns slowly on 2 lanes (docs/results/ucvl-stall-2lane/): short training runs of UAMP and
UAMP w/o UCVL on the 2-lane preset, with the collision penalty and the value of a crashed counterfactual
varied, and a table of their rollout success, speed and UCVL's robustness gap as training goes.

    python scripts/ucvl_stall.py [NAME ...] [--steps 50000] [--seed 0] [--scenario 2lane]   # train the runs not done yet
    python scripts/ucvl_stall.py --table                                 # the table of the runs done

Each run trains from scratch on 1 rollout worker, without held-out checks, into
``docs/results/ucvl-stall-2lane/training/SCENARIO/NAME-sSEED/`` (its ``metrics.jsonl`` and ``config.json`` are kept; the
checkpoints and TensorBoard files are not committed). A run whose ``metrics.jsonl`` reaches the budget is
skipped, so the sweep resumes (one sweep at a time: an unfinished run's folder is cleared and trained again). The figures are the training rollouts' (stochastic policy), averaged over
the iterations within 5k agent steps of each mark.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from uamp.algos.ppo_config import PPOConfig
from uamp.experiments.train import TrainConfig, Trainer, read_metrics

OUT = Path(__file__).resolve().parent.parent / "docs" / "results" / "ucvl-stall-2lane"

# name -> (method, env overrides, PPOConfig fields)
RUNS: dict[str, tuple[str, dict, dict]] = {
    "uamp": ("uamp", {}, {}),
    "uamp-cf-crash-critic": ("uamp", {}, {"ucvl_crashes": False}),
    "uamp-col100": ("uamp", {"reward.collision": 100.0}, {}),
    "uamp-col100-cf-crash-critic": ("uamp", {"reward.collision": 100.0}, {"ucvl_crashes": False}),
    "uamp-centred": ("uamp", {}, {"ucvl_target": "centred"}),  # the batch's mean gap taken out
    "no-ucvl": ("uamp-no-ucvl", {}, {}),
    "no-ucvl-col100": ("uamp-no-ucvl", {"reward.collision": 100.0}, {}),
}
MARKS = (10_000, 20_000, 30_000, 40_000, 50_000)


SCENARIOS = ("2lane", "3lane", "4lane")


def run_dir(name: str, scenario: str, seed: int) -> Path:
    return OUT / "training" / scenario / f"{name}-s{seed}"


def done(name: str, scenario: str, seed: int, steps: int) -> bool:
    folder = run_dir(name, scenario, seed)
    rows = read_metrics(folder) if (folder / "metrics.jsonl").exists() else []
    return bool(rows) and rows[-1]["agent_steps"] >= steps


def train(name: str, scenario: str, seed: int, steps: int) -> None:
    method, env_kw, ppo_kw = RUNS[name]
    folder = run_dir(name, scenario, seed)
    if folder.exists():
        shutil.rmtree(folder)  # an unfinished run starts again: this sweep keeps no checkpoints
    cfg = TrainConfig(method=method, scenario=scenario, overrides=dict(env_kw), total_steps=steps, workers=1,
                      seed=seed, eval_every=0, ppo=PPOConfig(**ppo_kw))
    Trainer(cfg, folder).run()
    for heavy in ("checkpoints", "tb"):
        shutil.rmtree(folder / heavy, ignore_errors=True)
    (folder / "lock").unlink(missing_ok=True)  # the run's own lock, released when it ended


def table() -> str:
    lines = ["| road | run | method | TD target | collision penalty | crashed counterfactual worth | "
             + " | ".join(f"{m // 1000}k: success / V_avg / gap" for m in MARKS) + " | ε (last 10k) |",
             "|---|---|---|---|---|---|" + "---|" * len(MARKS) + "---|"]
    for scenario, (name, (method, env_kw, ppo_kw)) in ((sc, run) for sc in SCENARIOS for run in RUNS.items()):
        for folder in sorted((OUT / "training" / scenario).glob(f"{name}-s*")):
            if folder.name[len(name):len(name) + 2] != "-s" or not folder.name[len(name) + 2:].isdigit():
                continue
            rows = read_metrics(folder) if (folder / "metrics.jsonl").exists() else []
            if not rows:
                continue
            cells = []
            for mark in MARKS:
                near = [r for r in rows if abs(r["agent_steps"] - mark) < 5_000]
                if not near:
                    cells.append("–")
                    continue
                def mean(k: str) -> float:  # over the iterations that logged it
                    xs = [r[k] for r in near if r.get(k) is not None]
                    return sum(xs) / len(xs) if xs else float("nan")
                gap = f"{mean('ucvl/gap_mean'):.2f}" if "ucvl/gap_mean" in near[0] else "–"
                cells.append(f"{mean('rollout/success'):.2f} / {mean('rollout/V_avg'):.1f} / {gap}")
            last = [r for r in rows if r["agent_steps"] > rows[-1]["agent_steps"] - 10_000]
            eps = (f"{sum(r['ucvl/eps_mean'] for r in last) / len(last):.3f}" if "ucvl/eps_mean" in last[0] else "–")
            col = env_kw.get("reward.collision", 20.0)
            worth = ("–" if method == "uamp-no-ucvl" else
                     "the critic's value" if ppo_kw.get("ucvl_crashes") is False else f"−{col:g} (terminal)")
            target = "standard" if method == "uamp-no-ucvl" else ppo_kw.get("ucvl_target", "anchored")
            lines.append(f"| {scenario} | {folder.name} | {method} | {target} | {col:g} | {worth} | " + " | ".join(cells)
                         + f" | {eps} |")
    return "\n".join(lines)


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"runs, of {', '.join(RUNS)} (default all)")
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenario", default="2lane", choices=SCENARIOS, help="the preset (default 2lane)")
    parser.add_argument("--table", action="store_true", help="print the table of the runs done")
    args = parser.parse_args(argv)
    if unknown := [n for n in args.names if n not in RUNS]:
        parser.error(f"unknown run {', '.join(unknown)}: one of {', '.join(RUNS)}")
    if args.table:
        print(table())
        return
    for name in args.names or list(RUNS):
        if done(name, args.scenario, args.seed, args.steps):
            print(f"{name} {args.scenario} seed {args.seed}: done", flush=True)
            continue
        print(f"{name} {args.scenario} seed {args.seed}: training {args.steps} agent steps", flush=True)
        train(name, args.scenario, args.seed, args.steps)


if __name__ == "__main__":
    main(sys.argv[1:])
