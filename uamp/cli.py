"""The ``uamp`` command line: scenario, eval, bench.

Every command that prints a table accepts ``--json PATH`` and writes the same
figures there (atomically); bad input ends with a one-line error naming what
was wrong and what is allowed (exit code 2), never a traceback.
"""

from __future__ import annotations

import functools
import math
import os
import sys
from pathlib import Path
from typing import Annotated, Any, Callable, Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from uamp.config import ConfigError, build_env_config

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Uncertainty-aware motion planning for AVs in mixed traffic, on SUMO.")
bench_app = typer.Typer(no_args_is_help=True, help="Speed benchmarks (ratios measured in one run).")
app.add_typer(bench_app, name="bench")
console = Console()
err_console = Console(stderr=True)


class UsageError(Exception):
    """Bad input from the command line."""


def _friendly_errors(fn: Callable) -> Callable:
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from uamp.algos.checkpoint import CheckpointError
        from uamp.algos.registry import MethodError
        from uamp.experiments.intent import IntentDataError
        from uamp.experiments.workers import WorkerError
        from uamp.models.intent import PredictorError

        try:
            return fn(*args, **kwargs)
        except (ConfigError, MethodError, CheckpointError, IntentDataError, PredictorError, UsageError,
                WorkerError) as exc:
            err_console.print(f"[bold red]error:[/] {escape(str(exc))}")
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            err_console.print("[yellow]interrupted[/]")
            raise typer.Exit(130) from None
    return wrapper


def _write_json(path: Path, data: Any) -> None:
    from uamp.atomic import write_json

    write_json(path, data)


def _progress() -> Progress:
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TextColumn("eta"), TimeRemainingColumn(), console=err_console, transient=True)


# Options shared by commands that build a scenario.
ScenarioArg = Annotated[str, typer.Option("--scenario", "-s", help="preset: 2lane, 3lane or 4lane")]
LanesOpt = Annotated[Optional[int], typer.Option(help="number of lanes, 1 to 6 (overrides the preset)")]
LengthOpt = Annotated[Optional[float], typer.Option("--length-m", help="road length [m]")]
SpeedOpt = Annotated[Optional[float], typer.Option("--speed-limit-mps", help="speed limit [m/s]")]
DensityOpt = Annotated[Optional[str], typer.Option(help="veh/h, or low (800), medium (1200), high (1600)")]
AvsOpt = Annotated[Optional[int], typer.Option("--num-avs", help="number of AVs (paper: 5, 10, 20)")]
MixOpt = Annotated[Optional[str], typer.Option(
    "--style-mix", help="balanced, aggressive, cautious, or shares 'a,n,c' summing to 1")]
JsonOpt = Annotated[Optional[Path], typer.Option("--json", help="also write the figures to this JSON file")]


def _overrides(lanes: int | None, length_m: float | None, speed_limit_mps: float | None, density: str | None,
               num_avs: int | None, style_mix: str | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if lanes is not None:
        out["lanes"] = lanes
    if length_m is not None:
        out["length_m"] = length_m
    if speed_limit_mps is not None:
        out["speed_limit_mps"] = speed_limit_mps
    if density is not None:
        out["density_vph"] = density
    if num_avs is not None:
        out["num_avs"] = num_avs
    if style_mix is not None:
        out["style_mix"] = style_mix if "," not in style_mix else _parse_shares(style_mix)
    return out


def _parse_shares(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ConfigError("style_mix", text, "a name or three comma-separated shares, e.g. 0.2,0.6,0.2") from None


def _env_config(scenario: str, overrides: dict[str, Any]):
    from uamp.scenarios import load_preset

    return build_env_config(None, {**load_preset(scenario), **overrides})


@app.command()
@_friendly_errors
def scenario(
    preset: Annotated[str, typer.Argument(help="preset: 2lane, 3lane or 4lane")] = "3lane",
    lanes: LanesOpt = None, length_m: LengthOpt = None, speed_limit_mps: SpeedOpt = None,
    density: DensityOpt = None, num_avs: AvsOpt = None, style_mix: MixOpt = None,
    seed: Annotated[int, typer.Option(help="traffic seed of the demand to describe")] = 0,
    write_routes: Annotated[Optional[Path], typer.Option(help="write the demand as a SUMO .rou.xml here")] = None,
    json_path: JsonOpt = None,
) -> None:
    """Build a scenario (network cached by content) and describe it and one seed's demand."""
    from collections import Counter

    from uamp.scenarios.build import build_scenario, generate_demand, write_routes as write_rou

    cfg = _env_config(preset, _overrides(lanes, length_m, speed_limit_mps, density, num_avs, style_mix))
    sc = cfg.scenario
    built = build_scenario(sc)
    demand = generate_demand(sc, seed)
    styles = Counter(d.style for d in demand)
    avs = [d for d in demand if d.is_av]
    info = {
        "preset": preset, "lanes": sc.lanes, "length_m": sc.length_m, "speed_limit_mps": sc.speed_limit_mps,
        "density_vph": sc.density_vph, "num_avs": sc.num_avs, "max_avs": sc.max_avs,
        "style_mix": dict(zip(("aggressive", "normal", "cautious"), sc.style_mix)),
        "warmup_s": sc.warmup_s, "av_window_s": sc.av_window_s, "horizon_s": sc.horizon_s,
        "net_file": str(built.net_file), "vtypes_file": str(built.vtypes_file), "content_hash": built.content_hash,
        "seed": seed, "vehicles": len(demand), "hdv_styles": {k: styles.get(k, 0) for k in
                                                              ("aggressive", "normal", "cautious")},
        "av_departures_s": [d.depart_s for d in avs],
    }
    if write_routes is not None:
        write_rou(demand, write_routes)
        info["routes_file"] = str(write_routes)
    table = Table(title=f"scenario {preset}", show_header=False)
    for key, value in info.items():
        table.add_row(key, ", ".join(f"{v:g}" for v in value) if key == "av_departures_s" else str(value))
    console.print(table)
    if json_path:
        _write_json(json_path, info)


METRIC_COLUMNS = (("V_avg", "V_avg ↑", "{:.3f}"), ("T_travel", "T_travel ↓", "{:.3f}"),
                  ("J_acc", "J_acc ↓", "{:.3f}"), ("R_success", "R_success ↑", "{:.3f}"))


def _fmt(summary: dict[str, Any], key: str, fmt: str) -> str:
    value = summary[key]
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    text = fmt.format(value)
    ci = summary.get("ci95_over_seeds", {}).get(key)
    if ci and len(summary.get("seeds", [])) > 1 and not math.isnan(ci["mean"]):
        text = f"{fmt.format(ci['mean'])} ± {fmt.format((ci['high'] - ci['low']) / 2)}"
    return text


@app.command("eval")
@_friendly_errors
def eval_cmd(
    method: Annotated[list[str], typer.Option("--method", "-m", help="method name; repeat or comma-separate")],
    scenario: ScenarioArg = "3lane",
    episodes: Annotated[int, typer.Option(help="episodes per seed")] = 20,
    seed: Annotated[list[int], typer.Option(help="traffic seed(s); repeat for several")] = [0],  # noqa: B006
    checkpoint: Annotated[Optional[Path], typer.Option(help="trained policy (learning methods)")] = None,
    trace: Annotated[Optional[Path], typer.Option(
        help="write every decision of the learned method here (JSON lines: intents, ε, nominal and robust "
             "values)")] = None,
    lanes: LanesOpt = None, length_m: LengthOpt = None, speed_limit_mps: SpeedOpt = None,
    density: DensityOpt = None, num_avs: AvsOpt = None, style_mix: MixOpt = None,
    json_path: JsonOpt = None,
) -> None:
    """Evaluate methods on a scenario: the paper's metric table (mean ± 95% interval over seeds)."""
    from uamp.algos.registry import PAPER_NAMES, RULE_BASED_METHODS, check_method, make_policy
    from uamp.experiments.evaluate import run_episodes, summarize_runs

    methods = [m.strip() for item in method for m in item.split(",") if m.strip()]
    for m in methods:
        check_method(m)
    if episodes < 1:
        raise UsageError(f"invalid --episodes={episodes}: at least 1")
    cfg = _env_config(scenario, _overrides(lanes, length_m, speed_limit_mps, density, num_avs, style_mix))
    learned = [m for m in methods if m not in RULE_BASED_METHODS]
    if checkpoint is not None and len(learned) > 1:
        raise UsageError(f"one --checkpoint for several learning methods ({', '.join(learned)}): evaluate them "
                         f"one at a time")
    if trace is not None and len(learned) != 1:
        raise UsageError(f"--trace records one learned method's decisions; got {len(learned)} "
                         f"({', '.join(learned) or 'only rule-based methods'})")
    policies = {m: make_policy(m, cfg, checkpoint if m in learned else None) for m in methods}
    tracer = None
    if trace is not None:
        from uamp.experiments.trace import Tracer

        tracer = Tracer(cfg)
        policies[learned[0]].tracer = tracer
    results: dict[str, Any] = {}
    with _progress() as progress:
        for m, policy in policies.items():
            task = progress.add_task(f"{m} on {scenario}", total=episodes * len(seed))
            by_seed = {}
            for s in seed:
                if tracer is not None:
                    tracer.seed = s
                by_seed[s] = run_episodes(policy, cfg, episodes=episodes, seed=s,
                                          progress=lambda: progress.advance(task))
            results[m] = summarize_runs(by_seed)
    title = (f"{scenario}: {cfg.scenario.lanes} lanes, {cfg.scenario.density_vph:g} veh/h, "
             f"{cfg.scenario.num_avs} AVs — {episodes} episode(s) x {len(seed)} seed(s)")
    table = Table(title=title)
    table.add_column("Method")
    for _, header, _ in METRIC_COLUMNS:
        table.add_column(header, justify="right")
    safety = Table(title="exits and safety (all trips)")
    safety.add_column("Method")
    for header in ("collided", "teleported", "timeout", "AV trips", "min TTC [s]", "hard brakes"):
        safety.add_column(header, justify="right")
    for m, s in results.items():
        table.add_row(PAPER_NAMES[m], *(_fmt(s, k, f) for k, _, f in METRIC_COLUMNS))
        safety.add_row(PAPER_NAMES[m], str(s["collisions"]), str(s["teleports"]), str(s["timeouts"]),
                       str(s["av_trips"]), f"{s['min_ttc_s']:.2f}", str(s["hard_brakes"]))
    console.print(table)
    console.print(safety)
    if tracer is not None:
        tracer.write(trace)
        info = tracer.summary()
        results[learned[0]]["trace"] = {"path": str(trace), **info}
        line = f"trace: {info['decisions']} decisions -> {trace}"
        if info["eps_mean"] is not None:
            line += f"; mean ε {info['eps_mean']:.3f} (p90 {info['eps_p90']:.3f})"
        if info["gap_mean"] is not None:
            line += (f"; robust value below nominal in {100 * info['share_gap_positive']:.0f}% of decisions, "
                     f"mean gap {info['gap_mean']:.3f}")
        console.print(line)
    if json_path:
        payload = {"scenario": scenario, "config": _config_dict(cfg), "episodes_per_seed": episodes,
                   "seeds": seed, "methods": results}
        if len(results) == 1:
            payload.update(next(iter(results.values())))
        _write_json(json_path, payload)


def _config_dict(cfg: Any) -> dict[str, Any]:
    from uamp.config import to_dict

    return to_dict(cfg)


@app.command()
@_friendly_errors
def train(
    method: Annotated[Optional[str], typer.Option(
        "--method", "-m", help="learning method: ippo, rmappo, pdrl, mappo-pis, uamp, uamp-no-intent, "
                               "uamp-no-ucvl [default: rmappo]")] = None,
    scenario: Annotated[Optional[str], typer.Option(
        "--scenario", "-s", help="preset: 2lane, 3lane or 4lane [default: 3lane]")] = None,
    steps: Annotated[Optional[int], typer.Option(
        help="training budget in agent decisions [default: 200000; with --resume: the run's own]")] = None,
    workers: Annotated[int, typer.Option(help="rollout worker processes (one SUMO each)")] = 1,
    seed: Annotated[Optional[int], typer.Option(help="root seed of the run [default: 0]")] = None,
    run_dir: Annotated[Optional[Path], typer.Option(help="run folder (default runs/METHOD-SCENARIO-sSEED)")] = None,
    resume: Annotated[Optional[Path], typer.Option(help="continue the stopped run in this folder")] = None,
    episodes_per_iteration: Annotated[int, typer.Option(help="episodes per PPO iteration")] = 8,
    eval_every: Annotated[int, typer.Option(help="evaluate on held-out traffic every N iterations")] = 10,
    eval_episodes: Annotated[int, typer.Option(help="held-out episodes per evaluation")] = 4,
    lr: Annotated[float, typer.Option(help="Adam learning rate (annealed linearly to 0)")] = 5e-4,
    ucvl_target: Annotated[str, typer.Option(
        help="UAMP's calibrated TD target: anchored (V(o') minus the robustness gap) or literal (paper eq. 13)"
    )] = "anchored",
    ucvl_samples: Annotated[int, typer.Option(help="joint HDV intents sampled per step for UCVL")] = 16,
    predictor: Annotated[Optional[Path], typer.Option(
        help="start the intent predictor from this file (`uamp intent train`); it is trained online either way")
    ] = None,
    predictor_epochs: Annotated[int, typer.Option(
        help="online predictor passes over each iteration's rollouts (0: keep it frozen)")] = 2,
    lanes: LanesOpt = None, length_m: LengthOpt = None, speed_limit_mps: SpeedOpt = None,
    density: DensityOpt = None, num_avs: AvsOpt = None, style_mix: MixOpt = None,
) -> None:
    """Train a learning method with PPO; writes config, metrics.jsonl, TensorBoard and checkpoints."""
    import dataclasses as dc

    from uamp.algos.ppo import PPOConfig
    from uamp.experiments.train import TrainConfig, Trainer

    overrides = _overrides(lanes, length_m, speed_limit_mps, density, num_avs, style_mix)
    os.environ["UAMP_COMMAND"] = " ".join(["uamp", *sys.argv[1:]])
    if resume is not None:
        if overrides:
            raise UsageError("--resume continues a run with its own scenario; drop the scenario options")
        folder = resume
        trainer = Trainer.resume_run(resume, workers=workers, total_steps=steps,
                                     expect={"method": method, "seed": seed, "scenario": scenario})
    else:
        cfg = TrainConfig(method=method or "rmappo", scenario=scenario or "3lane", overrides=overrides,
                          total_steps=steps or 200_000, workers=workers, seed=seed or 0,
                          episodes_per_iteration=episodes_per_iteration, eval_every=eval_every,
                          eval_episodes=eval_episodes,
                          predictor=str(predictor) if predictor is not None else None,
                          ppo=dc.replace(PPOConfig(), lr=lr, ucvl_target=ucvl_target, ucvl_samples=ucvl_samples,
                                         predictor_epochs=predictor_epochs))
        cfg.env_config()  # validate the scenario before anything starts
        folder = run_dir or Path("runs") / f"{cfg.method}-{cfg.scenario}-s{cfg.seed}"
        trainer = Trainer(cfg, folder)
    method, scenario = trainer.config.method, trainer.config.scenario
    console.print(f"run folder: {folder}  (tensorboard --logdir {folder / 'tb'})")
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[rate]:>6.0f} steps/s  success {task.fields[success]}"),
                  TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(), console=err_console) as progress:
        task = progress.add_task(f"{method} on {scenario}", total=trainer.config.total_steps,
                                 completed=trainer.agent_steps, rate=0.0, success="–")

        def update(row: dict[str, Any]) -> None:
            ok = row.get("eval/R_success", row.get("rollout/success"))
            label = "eval" if "eval/R_success" in row else "train"
            progress.update(task, completed=min(row["agent_steps"], trainer.config.total_steps),
                            rate=row["time/steps_per_s"], success=f"{ok:.2f} ({label})")

        try:
            last = trainer.run(progress=update)
        except KeyboardInterrupt:
            progress.stop()
            if trainer.saved_iteration is None:
                err_console.print("[yellow]interrupted[/] before the first iteration finished: nothing saved")
            else:
                err_console.print(f"[yellow]interrupted[/]: checkpoint of iteration {trainer.saved_iteration} "
                                  f"saved; continue with: uamp train --resume {folder}")
            raise typer.Exit(130) from None
    summary = {k: v for k, v in last.items() if k.startswith("eval/")}
    table = Table(title=f"{method} on {scenario}: {trainer.agent_steps} agent steps, held-out evaluation")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for k, v in summary.items():
        table.add_row(k, f"{v:.3f}" if isinstance(v, float) else str(v))
    console.print(table)
    console.print(f"checkpoint: {folder / 'checkpoints' / 'final.pt'}")


@bench_app.command("env")
@_friendly_errors
def bench_env_cmd(
    scenario: ScenarioArg = "3lane",
    num_avs: AvsOpt = 10,
    density: DensityOpt = "medium",
    episodes: Annotated[int, typer.Option(help="episodes per repeat")] = 3,
    repeats: Annotated[int, typer.Option(help="alternating repeats; the best of each side is reported")] = 3,
    seed: int = 0,
    json_path: JsonOpt = None,
) -> None:
    """Env decisions per second beside bare libsumo stepping the same scenario with no queries."""
    from uamp.experiments.bench import bench_env

    if episodes < 1 or repeats < 1:
        raise UsageError("--episodes and --repeats must be at least 1")
    cfg = _env_config(scenario, _overrides(None, None, None, density, num_avs, None))
    with _progress() as progress:
        task = progress.add_task("bench env", total=episodes * repeats * 2)
        result = bench_env(cfg, episodes=episodes, seed=seed, repeats=repeats,
                           progress=lambda done, total: progress.update(task, completed=done))
    table = Table(title=f"env speed: {scenario}, {cfg.scenario.num_avs} AVs, {cfg.scenario.density_vph:g} veh/h, "
                        f"{cfg.decision_interval_s:g} s decisions of {cfg.step_length_s:g} s steps (one core)")
    table.add_column("measure")
    table.add_column("value", justify="right")
    table.add_row("env decisions/s", f"{result['decisions_per_s']:.0f}")
    table.add_row("bare libsumo decisions/s", f"{result['bare_decisions_per_s']:.0f}")
    table.add_row("ratio env / bare", f"{result['ratio']:.2f}")
    table.add_row("agent decisions/s", f"{result['agent_decisions_per_s']:.0f}")
    table.add_row("mean live AVs per decision", f"{result['mean_active_avs']:.2f}")
    table.add_row("decisions timed", str(result["decisions"]))
    console.print(table)
    if json_path:
        _write_json(json_path, {"scenario": scenario, **result})




@bench_app.command("train")
@_friendly_errors
def bench_train_cmd(
    method: Annotated[str, typer.Option("--method", "-m", help="learning method")] = "rmappo",
    scenario: ScenarioArg = "3lane",
    iterations: Annotated[int, typer.Option(help="timed PPO iterations per worker count")] = 4,
    episodes_per_iteration: Annotated[int, typer.Option(help="episodes per iteration")] = 8,
    json_path: JsonOpt = None,
) -> None:
    """Agent-steps/s of training with 1 and 2 rollout workers, and where the time goes."""
    from uamp.experiments.bench import bench_train

    if iterations < 1 or episodes_per_iteration < 1:
        raise UsageError("--iterations and --episodes-per-iteration must be at least 1")
    with _progress() as progress:
        task = progress.add_task("bench train", total=2 * (iterations + 1))
        result = bench_train(method, scenario, iterations=iterations, episodes_per_iteration=episodes_per_iteration,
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
        _write_json(json_path, result)


@bench_app.command("infer")
@_friendly_errors
def bench_infer_cmd(
    scenario: ScenarioArg = "3lane",
    num_avs: AvsOpt = 20,
    length_m: Annotated[Optional[float], typer.Option(
        "--length-m", help="road length [m]; 2000 puts all 20 AVs on the road at once")] = 2000.0,
    episodes: Annotated[int, typer.Option(help="episodes to record decisions from")] = 2,
    json_path: JsonOpt = None,
) -> None:
    """UAMP's inference per decision (intent predictor + policy) beside simulating one decision."""
    from uamp.experiments.bench import bench_inference

    if episodes < 1:
        raise UsageError(f"invalid --episodes={episodes}: at least 1")
    cfg = _env_config(scenario, _overrides(None, length_m, None, None, num_avs, None))
    with _progress() as progress:
        progress.add_task("bench infer", total=None)
        result = bench_inference(cfg, episodes=episodes)
    table = Table(title=f"inference per decision: {result['live_avs_per_decision']:.1f} live AVs "
                        f"(of {result['num_avs']}), {result['decisions_timed']} decisions, one thread")
    table.add_column("part")
    table.add_column("ms per decision", justify="right")
    table.add_row("intent predictor (LSTM per HDV + graph attention)", f"{result['predictor_ms']:.2f}")
    table.add_row("policy (actor on the augmented observation)", f"{result['policy_ms']:.2f}")
    table.add_row("inference total", f"{result['inference_ms']:.2f}")
    table.add_row("simulating the decision (env.step)", f"{result['simulation_ms']:.2f}")
    console.print(table)
    console.print(f"inference / simulation: {result['inference_over_simulation']:.2f}")
    if json_path:
        _write_json(json_path, result)


@bench_app.command("learn")
@_friendly_errors
def bench_learn_cmd(
    method: Annotated[str, typer.Option("--method", "-m", help="learning method")] = "rmappo",
    scenario: ScenarioArg = "3lane",
    steps: Annotated[int, typer.Option(help="training budget in agent decisions")] = 600_000,
    workers: Annotated[int, typer.Option(help="rollout workers")] = 2,
    seed: int = 0,
    eval_episodes: Annotated[int, typer.Option(help="held-out episodes for the final evaluation")] = 20,
    run_dir: Annotated[Optional[Path], typer.Option(help="keep the training run here")] = None,
    json_path: JsonOpt = None,
) -> None:
    """Learning benchmark: train, then held-out success of the policy beside a random policy's."""
    from uamp.experiments.bench import bench_learn

    with _progress() as progress:
        task = progress.add_task(f"train {method}", total=steps)
        result = bench_learn(method, scenario, steps=steps, workers=workers, seed=seed, eval_episodes=eval_episodes,
                             run_dir=run_dir,
                             progress=lambda row: progress.update(task, completed=min(row["agent_steps"], steps)))
    curve = Table(title=f"learning curve: {method} on {scenario} (held-out success every 10 iterations)")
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
        table.add_row(name, *(_fmt(s, k, f) for k, _, f in METRIC_COLUMNS), str(s["collisions"]))
    console.print(table)
    if json_path:
        _write_json(json_path, result)


def _mount_intent_commands() -> None:
    from uamp.cli_intent import intent_app

    app.add_typer(intent_app, name="intent", help="The intent predictor: record data, train, evaluate calibration.")


_mount_intent_commands()


def _mount_grid_commands() -> None:
    from uamp.cli_grid import grid_app, render_cmd, report_cmd

    app.add_typer(grid_app, name="grid", help="The paper's studies as resumable grids of cells.")
    app.command("report")(report_cmd)
    app.command("render")(render_cmd)


_mount_grid_commands()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
