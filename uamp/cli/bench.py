"""``uamp bench env | train | infer | learn``: speed and learning benchmarks, as ratios measured in one run.

Each command's settings are a dataclass of :mod:`uamp.experiments.bench`; the
options are derived from it (:mod:`uamp.cli.options`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.table import Table

from uamp.cli.common import METRIC_COLUMNS, JsonOpt, console, format_metric, one_line_errors, progress_bar, save_json
from uamp.cli.options import Group, Settings, with_settings
from uamp.config import ScenarioConfig
from uamp.experiments.bench import (EnvBench, InferBench, LearnBench, TrainBench, bench_env, bench_inference,
                                    bench_learn, bench_train)
from uamp.scenarios import env_config_for

bench_app = typer.Typer(no_args_is_help=True, help="Speed benchmarks (ratios measured in one run).")


def _figures(title: str, header: tuple[str, str], rows: list[tuple[str, str]]) -> Table:
    """A two-column table: a name and its figure (right-aligned)."""
    table = Table(title=title)
    table.add_column(header[0])
    table.add_column(header[1], justify="right")
    for row in rows:
        table.add_row(*row)
    return table


def bench_env_cmd(settings: Settings, overrides: Settings, json_path: JsonOpt = None) -> None:
    """Env decisions per second beside bare libsumo stepping the same scenario with no queries."""
    b = settings.build(EnvBench)
    scenario, episodes, repeats = b.scenario, b.episodes, b.repeats
    cfg = env_config_for(scenario, overrides.overrides())
    with progress_bar() as progress:
        task = progress.add_task("bench env", total=episodes * repeats * 2)
        result = bench_env(cfg, episodes=episodes, seed=b.seed, repeats=repeats,
                           progress=lambda done, total: progress.update(task, completed=done))
    console.print(_figures(
        f"env speed: {scenario}, {cfg.scenario.num_avs} AVs, {cfg.scenario.density_vph:g} veh/h, "
        f"{cfg.decision_interval_s:g} s decisions of {cfg.step_length_s:g} s steps (one core)", ("measure", "value"),
        [("env decisions/s", f"{result['decisions_per_s']:.0f}"),
         ("bare libsumo decisions/s", f"{result['bare_decisions_per_s']:.0f}"),
         ("ratio env / bare", f"{result['ratio']:.2f}"),
         ("agent decisions/s", f"{result['agent_decisions_per_s']:.0f}"),
         ("mean live AVs per decision", f"{result['mean_active_avs']:.2f}"),
         ("decisions timed", str(result["decisions"]))]))
    if json_path:
        save_json(json_path, {"scenario": scenario, **result})




def bench_train_cmd(settings: Settings, json_path: JsonOpt = None) -> None:
    """Agent-steps/s of training with 1 and 2 rollout workers, and where the time goes."""
    b = settings.build(TrainBench)
    method, scenario, iterations, episodes_per_iteration = b.method, b.scenario, b.iterations, b.episodes_per_iteration
    with progress_bar() as progress:
        task = progress.add_task("bench train", total=2 * (iterations + 1))
        result = bench_train(method, scenario, iterations=iterations, episodes_per_iteration=episodes_per_iteration,
                             seed=b.seed,
                             progress=lambda done, total: progress.update(task, completed=done))
    table = Table(title=f"training speed: {method} on {scenario}, {episodes_per_iteration} episodes per iteration")
    table.add_column("measure")
    table.add_column("1 worker", justify="right")
    table.add_column("2 workers", justify="right")
    table.add_row("agent steps/s", f"{result['agent_steps_per_s_1']:.0f}", f"{result['agent_steps_per_s_2']:.0f}")
    for k in ("sim", "inference", "update"):
        table.add_row(f"share of time: {k}", f"{result['shares_1'][k]:.2f}", f"{result['shares_2'][k]:.2f}")
    console.print(table)
    console.print(f"scaling 2 workers / 1 worker: {result['scaling']:.2f}x")
    if json_path:
        save_json(json_path, result)


def bench_infer_cmd(settings: Settings, json_path: JsonOpt = None) -> None:
    """UAMP's inference per decision (intent predictor + policy) beside simulating one decision."""
    b = settings.build(InferBench)
    cfg = env_config_for(b.scenario, {"length_m": b.length_m, "num_avs": b.num_avs})
    with progress_bar() as progress:
        progress.add_task("bench infer", total=None)
        result = bench_inference(cfg, episodes=b.episodes, seed=b.seed, repeats=b.repeats)
    console.print(_figures(
        f"inference per decision: {result['live_avs_per_decision']:.1f} live AVs (of {result['num_avs']}), "
        f"{result['decisions_timed']} decisions, one thread", ("part", "ms per decision"),
        [("intent predictor (LSTM per HDV + graph attention)", f"{result['predictor_ms']:.2f}"),
         ("policy (actor on the augmented observation)", f"{result['policy_ms']:.2f}"),
         ("inference total", f"{result['inference_ms']:.2f}"),
         ("simulating the decision (env.step)", f"{result['simulation_ms']:.2f}")]))
    console.print(f"inference / simulation: {result['inference_over_simulation']:.2f}")
    if json_path:
        save_json(json_path, result)


def bench_learn_cmd(
    settings: Settings,
    run_dir: Annotated[Optional[Path], typer.Option(help="keep the training run here")] = None,
    json_path: JsonOpt = None,
) -> None:
    """Learning benchmark: train, then held-out success of the policy beside a random policy's."""
    b = settings.build(LearnBench)
    method, scenario, steps, workers = b.method, b.scenario, b.steps, b.workers
    with progress_bar() as progress:
        task = progress.add_task(f"train {method}", total=steps)
        result = bench_learn(method, scenario, steps=steps, workers=workers, seed=b.seed,
                             eval_episodes=b.eval_episodes, eval_every=b.eval_every, run_dir=run_dir,
                             progress=lambda row: progress.update(task, completed=min(row["agent_steps"], steps)))
    curve = Table(title=f"learning curve: {method} on {scenario} (held-out success every {b.eval_every} iterations)")
    for col in ("agent steps", "train success", "held-out success"):
        curve.add_column(col, justify="right")
    for point in result["curve"]:
        if point["eval_success"] is not None:
            curve.add_row(str(point["agent_steps"]), f"{point['rollout_success']:.3f}", f"{point['eval_success']:.3f}")
    console.print(curve)
    table = Table(title=f"after {result['budget_agent_steps']} agent steps ({result['train_wall_s'] / 60:.1f} min "
                        f"on {workers} workers): {result['final']['episodes']} held-out episodes")
    table.add_column("policy")
    for _, header, _ in METRIC_COLUMNS:
        table.add_column(header, justify="right")
    table.add_column("collided", justify="right")
    for name, s in ((method, result["final"]), ("random", result["random"])):
        table.add_row(name, *(format_metric(s, k, f) for k, _, f in METRIC_COLUMNS), str(s["collisions"]))
    console.print(table)
    if json_path:
        save_json(json_path, result)


bench_app.command("env")(one_line_errors(with_settings(settings=Group(EnvBench),
                                                      overrides=Group(ScenarioConfig, override=True))(bench_env_cmd)))
bench_app.command("train")(one_line_errors(with_settings(settings=Group(TrainBench))(bench_train_cmd)))
bench_app.command("infer")(one_line_errors(with_settings(settings=Group(InferBench))(bench_infer_cmd)))
bench_app.command("learn")(one_line_errors(with_settings(settings=Group(LearnBench))(bench_learn_cmd)))
