"""``uamp bench env | train | infer | learn``: speed benchmarks, as ratios measured in one run, and the
learning benchmark (a resumable grid of cells in a results store).

Each command's settings are a dataclass of :mod:`uamp.experiments.settings`; the
options are derived from it (:mod:`uamp.cli.options`). The benchmarks themselves
(:mod:`uamp.experiments.bench`: torch, SUMO) are imported when a command runs.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import typer
from rich.markup import escape
from rich.table import Table

from uamp.cli.common import JsonOpt, cell_progress, console, exit_if_failed, one_line_errors, progress_bar, save_json
from uamp.cli.options import Group, Settings, with_settings
from uamp.config import ScenarioConfig
from uamp.experiments.settings import EnvBench, InferBench, LearnBench, TrainBench, TrainConfig
from uamp.scenarios import env_config_for

bench_app = typer.Typer(no_args_is_help=True, help="Speed benchmarks (ratios measured in one run) and the learning benchmark.")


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
    from uamp.experiments.bench import bench_env  # heavy (torch, SUMO): imported when the command runs
    from uamp.experiments.env_phases import PHASE_TITLES, env_phases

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
         ("ratio env / bare in CPU time", f"{result['cpu_ratio']:.2f}"),
         ("agent decisions/s", f"{result['agent_decisions_per_s']:.0f}"),
         ("mean live AVs per decision", f"{result['mean_active_avs']:.2f}"),
         ("decisions timed", str(result["decisions"]))]))
    if b.phases:
        result["phases"] = env_phases(cfg, episodes=episodes, seed=b.seed)
        per = result["phases"]["ms_per_decision"]
        console.print(_figures(f"where the env's time goes: CPU ms per decision over the same {episodes} episodes",
                               ("phase", "ms"), [(PHASE_TITLES[k], f"{v:.3f}") for k, v in per.items()]
                               + [("all of reset and step", f"{result['phases']['total_ms_per_decision']:.3f}")]))
    if json_path:
        save_json(json_path, {"scenario": scenario, **result})




def bench_train_cmd(settings: Settings, overrides: Settings, json_path: JsonOpt = None) -> None:
    """Agent-steps/s of training with 1 and 2 rollout workers, where the time goes, and the training
    efficiency: those over bare libsumo's agent decisions/s on the same scenario."""
    from uamp.experiments.bench import bench_train  # heavy (torch, SUMO): imported when the command runs

    b = settings.build(TrainBench)
    method, scenario, iterations, episodes_per_iteration = b.method, b.scenario, b.iterations, b.episodes_per_iteration
    scenario_overrides = overrides.overrides()
    TrainConfig(method=method, scenario=scenario, overrides=scenario_overrides).env_config()  # refused before any run
    with progress_bar() as progress:
        task = progress.add_task("bench train", total=None)
        result = bench_train(method, scenario, iterations=iterations, episodes_per_iteration=episodes_per_iteration,
                             seed=b.seed, overrides=scenario_overrides, bare_episodes=b.bare_episodes,
                             bare_repeats=b.bare_repeats,
                             progress=lambda done, total: progress.update(task, completed=done, total=total))
    table = Table(title=f"training speed: {method} on {scenario}, {episodes_per_iteration} episodes per iteration")
    table.add_column("measure")
    table.add_column("1 worker", justify="right")
    table.add_column("2 workers", justify="right")
    table.add_row("agent steps/s", f"{result['agent_steps_per_s_1']:.0f}", f"{result['agent_steps_per_s_2']:.0f}")
    for k in ("sim", "inference", "update"):
        table.add_row(f"share of time: {k}", f"{result['shares_1'][k]:.2f}", f"{result['shares_2'][k]:.2f}")
    table.add_row("collection s per iteration", f"{result['collect_s_1']:.2f}", f"{result['collect_s_2']:.2f}")
    table.add_row("update s per iteration", f"{result['update_s_1']:.2f}", f"{result['update_s_2']:.2f}")
    table.add_row("efficiency: agent steps/s over bare libsumo's", f"{result['efficiency_1']:.3f}",
                  f"{result['efficiency_2']:.3f}")
    table.add_row("the same, collection alone", f"{result['collect_efficiency_1']:.3f}",
                  f"{result['collect_efficiency_2']:.3f}")
    table.add_row("agent steps per training episode", f"{result['agent_steps_per_episode_1']:.0f}",
                  f"{result['agent_steps_per_episode_2']:.0f}")
    console.print(table)
    bare = result["bare"]
    console.print(f"bare libsumo on the same scenario: {result['bare_agent_decisions_per_s']:.0f} agent decisions/s "
                  f"({bare['bare_decisions_per_s']:.0f} decisions/s x {bare['mean_active_avs']:.2f} live AVs per "
                  f"decision, {bare['episodes']} episodes, best of {len(bare['bare_seconds'])}; "
                  f"{result['bare_agent_decisions_per_episode']:.0f} agent decisions per episode)")
    console.print(f"scaling 2 workers / 1 worker: {result['scaling']:.2f}x (collection alone "
                  f"{result['collect_scaling']:.2f}x; with the update serial, a collection exactly twice as "
                  f"fast would give {result['scaling_bound']:.2f}x)")
    console.print(f"two 1-worker runs side by side (a grid's two cells at once): "
                  f"{result['agent_steps_per_s_side_by_side']:.0f} agent steps/s, "
                  f"{result['side_by_side_scaling']:.2f}x one 1-worker run")
    if json_path:
        save_json(json_path, result)


def bench_infer_cmd(settings: Settings, json_path: JsonOpt = None) -> None:
    """UAMP's inference per decision (intent predictor + policy) beside simulating one decision."""
    from uamp.experiments.bench import bench_inference  # heavy (torch, SUMO): imported when the command runs

    b = settings.build(InferBench)
    cfg = b.env_config()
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


def _ci(e: dict[str, Any] | None, fmt: str = "{:+.3f}") -> str:
    """``mean [low, high]`` of an interval entry (``–`` if there is none)."""
    if not e or e.get("mean") is None or e["mean"] != e["mean"]:
        return "–"
    text = fmt.format(e["mean"])
    if e.get("low") is not None and e.get("high") is not None and e["low"] != e["high"]:
        text += f" [{fmt.format(e['low'])}, {fmt.format(e['high'])}]"
    return text


def _learn_tables(summary: dict[str, Any]) -> list[Table]:
    """One table per layout: each method's figures and its paired differences in R_success."""
    s = summary["settings"]
    tables = []
    for layout, entries in summary["layouts"].items():
        info = summary["layout_info"][layout]
        best = info["best_fixed"]
        title = (f"{layout}: {info['episodes']} held-out episodes of traffic seed "
                 f"{', '.join(map(str, info['eval_seeds']))}; best fixed reference: {best or '–'}")
        if s["overrides"]:
            title += f"; overrides {s['overrides']}"
        table = Table(title=escape(title))
        for col in ("method", "R_success [95%]", "V_avg", "J_acc", "collided", "degenerate", "train min",
                    "agent steps", f"Δ vs {best or 'best fixed'} [95%]", "Δ vs MVCM [95%]"):
            table.add_column(escape(col), justify="left" if col in ("method", "degenerate") else "right")
        for method, e in entries.items():
            name = method + (f" ({len(e['seeds'])} seeds)" if e["learned"] else " (1 run)")
            degenerate = e["degenerate"] or "–"  # over all the method's decisions; then seed by seed
            flagged = [f for f in e["degenerate_per_seed"] if f]
            if flagged:
                degenerate += f" ({len(flagged)}/{len(e['degenerate_per_seed'])} seeds: {', '.join(sorted(set(flagged)))})"
            table.add_row(escape(name), _ci(e["R_success"], "{:.3f}"), _ci(e["V_avg"], "{:.2f}"),
                          _ci(e["J_acc"], "{:.2f}"), f"{e['collisions']}/{e['av_trips']}", escape(degenerate),
                          "–" if e["train_wall_s"] is None else f"{e['train_wall_s'] / 60:.1f}",
                          f"{e['agent_steps']:,.0f}" if e["learned"] else "–",
                          _ci(e["vs_best_fixed"]), _ci(e["vs_mvcm"]))
        tables.append(table)
    return tables


def bench_learn_cmd(settings: Settings, overrides: Settings, json_path: JsonOpt = None) -> None:
    """Learning benchmark: rMAPPO and IPPO (several training seeds) beside keep, max-speed, safe-follow and
    MVCM on each calibrated layout, all on the same held-out episodes; R_success over seeds and the paired
    difference from the best fixed reference and from MVCM. The cells go to --store: a stopped run resumes."""
    # heavy (torch, SUMO): imported when the command runs, not for --help or a refused option
    from uamp.experiments.bench import LEARN_REFERENCES, bench_learn, learn_cells
    from uamp.experiments.grid import is_done

    b = settings.build(LearnBench)
    scenario = overrides.overrides()
    _, _, cells = learn_cells(b, scenario)  # bad input is refused before anything runs
    unique = {c.key(): c for c in cells}
    todo = [c for c in unique.values() if not is_done(b.store, c)]
    done_before = len(unique) - len(todo)
    os.environ["UAMP_COMMAND"] = " ".join(["uamp", *sys.argv[1:]])
    console.print(f"bench learn: {len(unique)} cells ({', '.join(b.layouts)} x {', '.join(LEARN_REFERENCES)}, "
                  f"{', '.join(b.methods)} x seeds {', '.join(map(str, b.seeds))}), {done_before} already done, "
                  f"store {b.store}", soft_wrap=True)
    with cell_progress(todo, done_before) as hooks:
        summary, report = bench_learn(b, scenario, **hooks)
    for table in _learn_tables(summary):
        console.print(table)
    console.print("R_success: a learned method's mean and 95% t-interval over its training seeds, a reference's "
                  "(one run) with a bootstrap interval over the episodes. Δ: mean over the episodes of the "
                  "method's success share (averaged over its seeds) minus the reference's on the same episode, "
                  f"95% paired bootstrap ({summary['settings']['bootstrap']['resamples']} resamples of the episodes). "
                  "train min: the iterations' wall time per training run.")
    if json_path:
        save_json(json_path, summary)
    exit_if_failed(report)


bench_app.command("env")(one_line_errors(with_settings(settings=Group(EnvBench),
                                                      overrides=Group(ScenarioConfig, override=True))(bench_env_cmd)))
bench_app.command("train")(one_line_errors(with_settings(settings=Group(TrainBench),
                                                        overrides=Group(ScenarioConfig, override=True))(bench_train_cmd)))
bench_app.command("infer")(one_line_errors(with_settings(settings=Group(InferBench))(bench_infer_cmd)))
bench_app.command("learn")(one_line_errors(with_settings(
    settings=Group(LearnBench), overrides=Group(ScenarioConfig, override=True, exclude=("lanes",)))(bench_learn_cmd)))
