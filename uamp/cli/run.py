"""``uamp scenario``, ``uamp eval``, ``uamp train``: build a scenario, evaluate methods, train one.

Every setting's option is derived from its config dataclass (:mod:`uamp.cli.options`):
the scenario's fields (:class:`uamp.config.ScenarioConfig`) override the preset,
``eval`` takes :class:`uamp.experiments.settings.EvalConfig`, ``train`` takes
:class:`uamp.experiments.settings.TrainConfig` and :class:`uamp.algos.ppo_config.PPOConfig`.
The modules that do the work (SUMO, torch) are imported by the commands when they run, so
that ``--help`` and a refused option need none of them.
"""

from __future__ import annotations

import os
import shlex
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Optional

import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from uamp.algos.ppo_config import PPOConfig
from uamp.cli.common import (METRIC_COLUMNS, JsonOpt, TrainProgress, UsageError, console, err_console,
                             format_metric, one_line_errors, progress_bar, save_json, sigterm_as_interrupt)
from uamp.cli.options import OUTPUT_FILE, OUTPUT_FOLDER, Group, Settings, check_output, settings_yaml, with_settings
from uamp.config import STYLES, EnvConfig, ScenarioConfig, build_env_config, check_seed, to_dict
from uamp.experiments.settings import EvalConfig, TrainConfig
from uamp.primitives import ACTIONS
from uamp.scenarios import DEFAULT_PRESET, env_config_for

if TYPE_CHECKING:
    from uamp.experiments.crashes import CrashWatch

SCENARIO_OVERRIDES = Group(ScenarioConfig, override=True)
"""every scenario field as an option that overrides the preset"""

TRAIN_FIELDS = Group(TrainConfig, exclude=("overrides", "ppo"))
PPO_FIELDS = Group(PPOConfig)
ENV_OVERRIDES = Group(EnvConfig, override=True, only=("role_gap_features",))
"""the env fields ``uamp train`` takes as options over the preset (the observation's search dimensions)"""


@dataclass(frozen=True)
class ScenarioView:
    """What ``uamp scenario`` describes."""

    preset: str = field(default=DEFAULT_PRESET, metadata={"cli_argument": True})
    """preset: 2lane, 3lane or 4lane"""
    seed: int = 0
    """traffic seed of the demand to describe"""

    def __post_init__(self) -> None:
        check_seed("seed", self.seed)


def scenario(
    view: Settings, overrides: Settings,
    write_routes: Annotated[Optional[Path], typer.Option(
        help="write the demand as a SUMO .rou.xml here, vehicle types included: sumo -n NET_FILE -r FILE "
             "runs it"), OUTPUT_FILE] = None,
    json_path: JsonOpt = None,
) -> None:
    """Build a scenario (network cached by content) and describe it and one seed's demand."""
    # heavy (numpy, SUMO's netconvert): imported when the command runs, not for --help
    from uamp.scenarios.build import build_scenario, generate_demand, write_routes as write_route_file

    preset, seed = view.values["preset"], view.values["seed"]
    cfg = env_config_for(preset, overrides.overrides())
    sc = cfg.scenario
    built = build_scenario(sc)
    demand = generate_demand(sc, seed)
    styles = Counter(d.style for d in demand)
    avs = [d for d in demand if d.is_av]
    info = {
        "preset": preset, "lanes": sc.lanes, "length_m": sc.length_m, "speed_limit_mps": sc.speed_limit_mps,
        "density_vph": sc.density_vph, "num_avs": sc.num_avs, "max_avs": sc.max_avs,
        "style_mix": dict(zip(STYLES, sc.style_mix)),
        "warmup_s": sc.warmup_s, "av_window_s": sc.av_window_s, "horizon_s": sc.horizon_s,
        "net_file": str(built.net_file), "vtypes_file": str(built.vtypes_file), "content_hash": built.content_hash,
        "seed": seed, "vehicles": len(demand), "hdv_styles": {k: styles.get(k, 0) for k in STYLES},
        "av_departures_s": [d.depart_s for d in avs],
    }
    if write_routes is not None:
        write_route_file(sc, demand, write_routes)
        info["routes_file"] = str(write_routes)
        info["run_routes"] = f"sumo -n {built.net_file} -r {write_routes}"
    table = Table(title=f"scenario {preset}", show_header=False)
    for key, value in info.items():
        table.add_row(key, ", ".join(f"{v:g}" for v in value) if key == "av_departures_s" else str(value))
    console.print(table)
    if json_path:
        save_json(json_path, info)


def _print_crashes(watches: dict[str, CrashWatch], results: dict[str, dict]) -> None:
    """``uamp eval --crashes``: each rear-end crash from the first sighting of the vehicle hit
    (uamp.experiments.crashes), into the table and the JSON results."""
    from uamp.experiments.crashes import verdict_counts  # heavy (numpy, the env): when the command runs

    table = Table(title="rear-end crashes: the vehicle hit, first seen and first seen in the AV's lane "
                        "(decisions before the crash interval); at the latter, the net gap [m], the speeds [m/s] "
                        "and the gap needed to shed the closing speed at the decelerate primitive's rate and at "
                        "4.5 m/s²", box=box.SIMPLE_HEAD)
    for header in ("Method", "seed/ep", "AV", "seen", "in lane", "gap", "v AV", "v hit", "need", "need 4.5",
                   "verdict"):
        table.add_column(header, justify="left" if header in ("Method", "AV", "verdict") else "right")
    for m, watch in watches.items():
        results[m]["rear_end_approaches"] = [a.as_dict() for a in watch.approaches]
        results[m]["rear_end_verdicts"] = verdict_counts(watch.approaches)
        for a in watch.approaches:
            f = a.first_in_lane
            at = ("–",) * 6 if f is None else (str(f.decisions_before), f"{f.gap_m:.1f}", f"{f.ego_speed_mps:.1f}",
                                               f"{f.leader_speed_mps:.1f}", f"{a.needed_gap_m:.1f}",
                                               f"{a.needed_gap_sumo_m:.1f}")
            table.add_row(m, f"{a.seed}/{a.episode}", a.agent, str(a.first.decisions_before), *at, a.verdict)
    console.print(table if table.row_count else "rear-end crashes: none")
    for m, watch in watches.items():
        console.print(f"{m}: rear-end crashes by verdict: "
                      + ", ".join(f"{v} {n}" for v, n in results[m]["rear_end_verdicts"].items()))


def eval_cmd(
    evaluation: Settings, overrides: Settings,
    checkpoint: Annotated[Optional[list[Path]], typer.Option(
        help="trained policy of a learning method; repeat for several, one per learning method in the order "
             "the methods are given")] = None,
    trace: Annotated[Optional[Path], typer.Option(
        help="write every decision of the learned method here (JSON lines: intents, ε, nominal and robust "
             "values)"), OUTPUT_FILE] = None,
    crashes: Annotated[bool, typer.Option(
        "--crashes", help="for every rear-end crash, the first sighting of the vehicle hit and whether the "
                          "decelerate primitive could still have stopped in time")] = False,
    json_path: JsonOpt = None,
) -> None:
    """Evaluate methods on a scenario: the paper's metric table and the return per AV trip (mean ± 95% interval
    over seeds), the return by reward term, exits, collision causes and actions."""
    ev = evaluation.build(EvalConfig)
    cfg = env_config_for(ev.scenario, overrides.overrides())  # refused before the imports below
    # heavy (torch, SUMO): imported when the command runs, not for --help or a refused option
    from uamp.algos.registry import PAPER_NAMES, RULE_BASED_METHODS, check_method, make_policy
    from uamp.algos.rule_based import REFERENCES
    from uamp.experiments.crashes import CrashWatch
    from uamp.experiments.evaluate import DEGENERATE_SHARE, evaluate_policies
    from uamp.experiments.trace import Tracer
    from uamp.metrics import COLLISION_CAUSES

    for m in ev.methods:
        check_method(m)
    learned = [m for m in ev.methods if m not in RULE_BASED_METHODS]
    checkpoints = checkpoints_by_method(learned, checkpoint or [])
    if trace is not None and len(learned) != 1:
        raise UsageError(f"--trace records one learned method's decisions; got {len(learned)} "
                         f"({', '.join(learned) or 'only rule-based methods'})")
    policies = {m: make_policy(m, cfg, checkpoints.get(m)) for m in ev.methods}
    tracer = None
    if trace is not None:
        tracer = Tracer(cfg)
        policies[learned[0]].tracer = tracer
    with progress_bar() as progress:
        tasks = {m: progress.add_task(f"{m} on {ev.scenario}", total=ev.episodes * len(ev.seeds)) for m in policies}

        def before_seed(_method: str, seed: int) -> None:
            if tracer is not None:
                tracer.seed = seed

        def after_seed(method: str, _seed: int, episodes: list) -> None:
            if tracer is not None and method == learned[0]:
                tracer.end_episodes(episodes)  # each AV's last traced decision gets its trip's exit

        # each method's own env: a learned policy's observation options (role gap features) widen its observations
        watches = {m: CrashWatch(build_env_config(cfg, dict(p.env_overrides))) for m, p in policies.items()} \
            if crashes else {}
        results = evaluate_policies(policies, cfg, episodes=ev.episodes, seeds=ev.seeds, before_seed=before_seed,
                                    after_seed=after_seed, progress=lambda m: progress.advance(tasks[m]),
                                    observers=watches)
    title = (f"{ev.scenario}: {cfg.scenario.lanes} lanes, {cfg.scenario.density_vph:g} veh/h, "
             f"{cfg.scenario.num_avs} AVs — {ev.episodes} episode(s) x {len(ev.seeds)} seed(s)")
    table = Table(title=title)
    table.add_column("Method")
    for _, header, _ in METRIC_COLUMNS:
        table.add_column(header, justify="right")
    safety = Table(title="exits and safety (all trips)")
    safety.add_column("Method")
    for header in ("collided", "teleported", "timeout", "AV trips", "min TTC [s]", "hard brakes"):
        safety.add_column(header, justify="right")
    for m, s in results.items():
        table.add_row(PAPER_NAMES[m], *(format_metric(s, k, f) for k, _, f in METRIC_COLUMNS))
        safety.add_row(PAPER_NAMES[m], str(s["collisions"]), str(s["teleports"]), str(s["timeouts"]),
                       str(s["av_trips"]), f"{s['min_ttc_s']:.2f}", str(s["hard_brakes"]))
    returns = _returns_table(results)
    causes = Table(title="collision causes (collided trips)")
    causes.add_column("Method")
    for cause in COLLISION_CAUSES:
        causes.add_column(cause, justify="right")
    actions = Table(title="action histogram (decisions per primitive chosen)")
    actions.add_column("Method")
    actions.add_column("decisions", justify="right")
    for name in ACTIONS:
        actions.add_column(name, justify="right")
    references = Table(title=f"share of decisions matching each reference (degenerate: ≥ {DEGENERATE_SHARE:.0%})")
    references.add_column("Method")
    for ref in REFERENCES:
        references.add_column(ref, justify="right")
    references.add_column("degenerate")
    for m, s in results.items():
        causes.add_row(PAPER_NAMES[m], *(str(s["collision_causes"][c]) for c in COLLISION_CAUSES))
        actions.add_row(PAPER_NAMES[m], str(s["decisions"]), *(str(n) for n in s["action_histogram"].values()))
        references.add_row(PAPER_NAMES[m], *(format_share(s["reference_match"][r]) for r in REFERENCES),
                           degenerate_text(m, s["degenerate"]))
    console.print(table)
    console.print(returns)
    console.print(safety)
    console.print(causes)
    console.print(actions)
    console.print(references)
    if watches:
        _print_crashes(watches, results)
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
        if info.get("gap_rel_near") is not None:
            line += f"; gap / |V| {info['gap_rel_near']:.4f} at TTC < 5 s"
        if info.get("gap_rel_far") is not None:
            line += f", {info['gap_rel_far']:.4f} otherwise"
        if info.get("gap_crash_auc") is not None:
            line += f"; crash-within-3-decisions AUC of the gap {info['gap_crash_auc']:.2f}"
        if info["gap_by_speed"]:
            line += "; mean gap by the ego's speed (share of the limit): " + ", ".join(
                f"{_speed_band(b)} {b['gap_mean']:.3f} (ε {b['eps_mean']:.3f}, {b['decisions']} decisions)"
                for b in info["gap_by_speed"])
        console.print(line, soft_wrap=True)
    if json_path:
        payload = {"scenario": ev.scenario, "config": to_dict(cfg), "episodes_per_seed": ev.episodes,
                   "seeds": list(ev.seeds), "methods": results}
        if len(results) == 1:
            payload.update(next(iter(results.values())))
        save_json(json_path, payload)


def _returns_table(results: dict[str, dict[str, Any]]) -> Table:
    """Where each method's Return comes from: each reward term's mean sum per AV trip (pooled over
    every trip), which add up to the pooled Return."""
    from uamp.algos.registry import PAPER_NAMES  # heavy (torch): when the command runs
    from uamp.metrics import REWARD_TERMS  # heavy (scipy): when the command runs

    table = Table(title="return per AV trip by reward term (mean over all trips)")
    table.add_column("Method")
    for term in REWARD_TERMS:
        table.add_column(term, justify="right")
    table.add_column("Return", justify="right")
    for m, s in results.items():
        table.add_row(PAPER_NAMES[m], *(format_metric(s, f"Return_{term}", "{:.2f}") for term in REWARD_TERMS),
                      format_metric({"Return": s["Return"]}, "Return", "{:.2f}"))
    return table


def _speed_band(band: dict[str, Any]) -> str:
    """'0.5–0.75', or '≥ 0.9' for the open top band."""
    lo, hi = band["from"], band["to"]
    return f"≥ {lo:g}" if hi is None else f"{lo:g}–{hi:g}"


def checkpoints_by_method(learned: list[str], checkpoints: list[Path]) -> dict[str, Path]:
    """Each of ``eval``'s learning methods with its checkpoint, the i-th with the i-th: none is
    dropped or ignored (no learning method to take it), none is missing."""
    if checkpoints and not learned:
        raise UsageError(f"--checkpoint {checkpoints[0]} given, but only rule-based methods run, and they take "
                         f"none: add the learning method it was trained with (-m METHOD) or drop --checkpoint")
    if checkpoints and len(checkpoints) != len(learned):
        raise UsageError(f"{len(checkpoints)} --checkpoint for {len(learned)} learning method(s) "
                         f"({', '.join(learned)}): give one per learning method, in the order of the methods")
    return dict(zip(learned, checkpoints))


def histogram_cells(histogram: dict[str, int]) -> list[str]:
    """Each primitive's decisions with its share: ``"412 (83%)"``."""
    total = sum(histogram.values())
    return [f"{n} ({100 * n / total:.0f}%)" if total else str(n) for n in histogram.values()]


def format_share(share: float | None) -> str:
    return "–" if share is None or share != share else f"{share:.2f}"


def degenerate_text(method: str, flag: str | None) -> str:
    """The degenerate column: the matched reference, 'no', or 'rule-based' (never flagged)."""
    from uamp.algos.registry import RULE_BASED_METHODS  # heavy (torch): when the command runs

    if method in RULE_BASED_METHODS:
        return "– (rule-based)"
    return f"yes: {flag}" if flag else "no"


def train(
    run: Settings, ppo: Settings, overrides: Settings, env: Settings,
    run_dir: Annotated[Optional[Path], typer.Option(help="run folder (default runs/METHOD-SCENARIO-sSEED)"),
                       OUTPUT_FOLDER] = None,
    resume: Annotated[Optional[Path], typer.Option(help="continue the stopped run in this folder")] = None,
    print_config: Annotated[bool, typer.Option(
        "--print-config", help="print the settings (the file --config reads: these options without their "
                               "dashes) and exit without training")] = False,
) -> None:
    """Train a learning method with PPO; writes config, metrics.jsonl, TensorBoard and checkpoints."""
    if resume is not None:
        _check_resume(run, ppo, overrides, env, run_dir, print_config)
        check_output(resume, "--resume", folder=True)
    else:
        cfg = _train_config(run, ppo, overrides, env)
        if print_config:
            console.out(settings_yaml((run, ppo, env, overrides), header=SETTINGS_HEADER), end="", highlight=False)
            return
    # heavy (torch, SUMO): imported when the command runs, not for --help or a refused option
    from uamp.experiments.train import Trainer, default_run_dir

    os.environ["UAMP_COMMAND"] = " ".join(["uamp", *sys.argv[1:]])
    if resume is not None:
        folder = resume
        trainer = Trainer.resume_run(
            resume, workers=run.values["workers"] if "workers" in run.given else None,
            total_steps=run.values["total_steps"] if "total_steps" in run.given else None,
            expect={k: run.values[k] for k in ("method", "seed", "scenario") if k in run.given})
    else:
        folder = run_dir or default_run_dir(cfg)
        check_output(folder, "--run-dir", folder=True)  # the default one too, before any SUMO starts
        trainer = Trainer(cfg, folder)
    method, scenario = trainer.config.method, trainer.config.scenario
    console.print(escape(f"run folder: {folder}  (tensorboard --logdir {shlex.quote(str(folder / 'tb'))})"),
                  soft_wrap=True, highlight=False)
    with TrainProgress(method, scenario, trainer.config.total_steps, trainer.agent_steps) as progress, \
            sigterm_as_interrupt() as stop:
        trainer.on_episode = lambda _pool, episode: progress.episode(episode.agent_steps)
        try:
            last = trainer.run(progress=progress.iteration)
        except KeyboardInterrupt:
            progress.stop()
            err_console.print(interrupted_line(trainer.saved_iteration, folder), soft_wrap=True, highlight=False)
            raise typer.Exit(stop.exit_code) from None
    _print_summary(trainer, folder, last)


SETTINGS_HEADER = ("uamp train settings: uamp train --config FILE reads them, an option typed beside it overrides "
                   "the file.\nA key is an option of uamp train --help without its dashes; null: the preset's "
                   "(a scenario field), or none.")
"""the comment lines above the settings ``--print-config`` writes"""


def _check_resume(run: Settings, ppo: Settings, overrides: Settings, env: Settings, run_dir: Path | None,
                  print_config: bool) -> None:
    """``--resume`` continues a run with its own settings: only --workers and --steps may change."""
    allowed = {"workers", "total_steps", "method", "seed", "scenario"}
    extra = [run.flag(f) for f in sorted(run.given - allowed)] + [ppo.flag(f) for f in sorted(ppo.given)] + \
        [overrides.flag(f) for f in sorted(overrides.given)] + [env.flag(f) for f in sorted(env.given)] + \
        (["--run-dir"] if run_dir is not None else []) + (["--print-config"] if print_config else [])
    if extra:
        raise UsageError(f"--resume continues a run in its own folder with its own settings (they are in its "
                         f"config.json); drop {', '.join(extra)} (only --workers and --steps may change)")


def _train_config(run: Settings, ppo: Settings, overrides: Settings, env: Settings) -> TrainConfig:
    """The run's settings, checked: the scenario first (no torch needed to refuse it), then the
    training and PPO settings, the method last (its table imports torch)."""
    scenario_overrides = {**overrides.overrides(), **env.overrides()}
    env_config_for(run.values["scenario"], scenario_overrides)
    cfg = run.build(TrainConfig, overrides=scenario_overrides, ppo=ppo.build(PPOConfig))
    cfg.env_config()  # validate the scenario before anything starts
    return cfg


def interrupted_line(saved_iteration: int | None, folder: Path) -> str:
    """What an interrupted run prints (Ctrl-C or SIGTERM): what was saved and, if something was, the
    command that continues it, one line to paste (the folder quoted for a shell)."""
    if saved_iteration is None:
        return "[yellow]interrupted[/] before the first iteration finished: nothing saved"
    return (f"[yellow]interrupted[/]: checkpoint of iteration {saved_iteration} saved; continue with: "
            f"{escape(f'uamp train --resume {shlex.quote(str(folder))}')}")


def _print_summary(trainer: Any, folder: Path, last: dict[str, Any]) -> None:
    """The end of a run: its held-out evaluation, actions and reference matches, UCVL's gap, the checkpoint."""
    # heavy (torch): imported when the command runs
    from uamp.algos.rule_based import REFERENCES
    from uamp.algos.ucvl import training_gap_summary
    from uamp.experiments.evaluate import DEGENERATE_SHARE
    from uamp.experiments.train import read_metrics

    method, scenario = trainer.config.method, trainer.config.scenario
    behaviour_keys = ("eval/degenerate", "eval/actions/", "eval/match/")
    summary = {k: v for k, v in last.items() if k.startswith("eval/") and not k.startswith(behaviour_keys)}
    table = Table(title=f"{method} on {scenario}: {trainer.agent_steps} agent steps, held-out evaluation")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for k, v in summary.items():
        table.add_row(k, f"{v:.3f}" if isinstance(v, float) else str(v))
    console.print(table)
    if "eval/degenerate" in last:
        histogram = {a: last[f"eval/actions/{a}"] for a in ACTIONS}
        console.print("held-out actions: " + ", ".join(
            f"{a} {cell}" for a, cell in zip(ACTIONS, histogram_cells(histogram))))
        console.print("matches the reference policies in " + ", ".join(
            f"{format_share(last[f'eval/match/{r}'])} ({r})" for r in REFERENCES) + " of its decisions: "
            + (f"[bold yellow]degenerate[/] (acts as {last['eval/degenerate']})" if last["eval/degenerate"]
               else f"not degenerate (below {DEGENERATE_SHARE:.0%} for every reference)"))
    gaps = training_gap_summary(read_metrics(folder))
    if gaps is not None:
        text = {k: "–" if gaps[k] is None else f"{gaps[k]:{'.2f' if k == 'gap_crash_auc' else '.4f'}}"
                for k in ("gap_rel_near", "gap_rel_far", "gap_crash_auc")}
        console.print(
            f"UCVL over the last half of training (iterations {gaps['first_iteration']:.0f}-"
            f"{gaps['last_iteration']:.0f}): gap / |V| {text['gap_rel_near']} at TTC < 5 s "
            f"({gaps['steps_near']:.0f} steps), {text['gap_rel_far']} otherwise ({gaps['steps_far']:.0f}); "
            f"crash-within-3-decisions AUC of the gap {text['gap_crash_auc']} (mean over iterations, "
            f"weighted by their {gaps['steps_before_crash']:.0f} steps before a crash)")
    console.print(escape(f"checkpoint: {folder / 'checkpoints' / 'final.pt'}"), soft_wrap=True, highlight=False)


def register(app: typer.Typer) -> None:
    app.command("scenario")(one_line_errors(with_settings(view=Group(ScenarioView), overrides=SCENARIO_OVERRIDES)(
        scenario)))
    app.command("eval")(one_line_errors(with_settings(evaluation=Group(EvalConfig), overrides=SCENARIO_OVERRIDES)(
        eval_cmd)))
    app.command("train")(one_line_errors(with_settings(run=TRAIN_FIELDS, ppo=PPO_FIELDS, overrides=SCENARIO_OVERRIDES,
                                                       env=ENV_OVERRIDES, config_file=True)(train)))

