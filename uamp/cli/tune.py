"""``uamp tune``: a hyper-parameter search of the shared PPO recipe for one learning method
(:mod:`uamp.experiments.tune`; docs/design.md, "Tuning").

Settings are :class:`uamp.experiments.tune.TuneConfig`'s fields and the scenario's (which override
the preset for every trial). The best trial's settings come back as a ``uamp train`` command line,
its options derived from the same dataclasses as ``uamp train``'s (:mod:`uamp.cli.options`).
"""

from __future__ import annotations

import json
import math
import os
import sys
from typing import Any, Mapping

from rich.markup import escape
from rich.table import Table

from uamp.cli.common import JsonOpt, console, err_console, human_count, one_line_errors, save_json
from uamp.cli.options import Group, Settings, derive_options, with_settings
from uamp.cli.run import PPO_FIELDS, SCENARIO_OVERRIDES, TRAIN_FIELDS
from uamp.experiments.settings import TuneConfig


def _number(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return "–" if math.isnan(value) else f"{value:.4g}"
    return "–" if value is None else str(value)


def train_command(best: Mapping[str, Any]) -> tuple[str, dict[str, Any]]:
    """The ``uamp train`` command line of a search's best settings (:func:`best_settings`), and the
    settings it cannot carry (env overrides that are no scenario field, such as a reward weight:
    ``uamp train`` has no option for them)."""
    flags: dict[tuple[str, str], str] = {}
    for group, spec in (("train", TRAIN_FIELDS), ("ppo", PPO_FIELDS), ("overrides", SCENARIO_OVERRIDES)):
        for _, derived in derive_options(group, spec):
            flags[(group, derived.field)] = derived.flags[0]
    parts = ["uamp", "train", "-m", best["method"], "-s", best["scenario"], "--steps", str(best["total_steps"])]

    def put(flag: str, value: Any) -> None:
        if "/" in flag:  # --name/--no-name
            on, off = flag.split("/")
            parts.append(on if value else off)
        elif isinstance(value, (list, tuple)):
            for v in value:
                parts.extend([flag, str(v)])
        else:
            parts.extend([flag, str(value)])

    for name, value in best.get("ppo", {}).items():
        put(flags[("ppo", name)], value)
    for name, value in best.items():
        if ("train", name) in flags and name not in ("method", "scenario", "total_steps"):
            put(flags[("train", name)], value)
    left = {}
    for name, value in best.get("overrides", {}).items():
        if ("overrides", name) in flags:
            put(flags[("overrides", name)], value)
        else:
            left[name] = value
    return " ".join(parts), left


def tune_cmd(settings: Settings, overrides: Settings, json_path: JsonOpt = None) -> None:
    """Search the shared PPO recipe (learning rate and its annealing, entropy, gamma, GAE lambda, clip,
    epochs, minibatches, episodes per iteration, widths, the collision weight) for one method with Optuna's
    TPE, pruning on the held-out curve; every trial is scored by its held-out return per AV trip under the
    scenario's standard reward. Resumable: run the same command again."""
    # heavy (Optuna, torch, SUMO): imported when the command runs, not for --help or a refused option
    from uamp.experiments.tune import SEARCH_SPACE, best_settings, run_search, trial_rows

    cfg = settings.build(TuneConfig, overrides=overrides.overrides())
    os.environ["UAMP_COMMAND"] = " ".join(["uamp", *sys.argv[1:]])  # each trial's config.json records it

    def on_event(kind: str, data: Mapping[str, Any]) -> None:
        if kind == "open":
            rerun = f"; trials {', '.join(map(str, data['rerun']))} were stopped and run again" if data["rerun"] else ""
            console.print(escape(f"search folder: {cfg.out} (study {cfg.out / 'tune.db'}): {data['finished']} of "
                                 f"{data['trials']} trials finished{rerun}"), soft_wrap=True, highlight=False)
        elif kind == "trial":
            text = ", ".join(f"{k}={_number(v) if not isinstance(v, tuple) else 'x'.join(map(str, v))}"
                             for k, v in data["params"].items())
            console.print(escape(f"trial {data['number']}: {text}"), soft_wrap=True, highlight=False)
        elif kind == "check":
            s = data["score"]
            console.print(escape(f"  trial {data['number']} seed {data['seed']}: {human_count(data['agent_steps'])}/"
                                 f"{human_count(data['total_steps'])} agent steps, held-out return "
                                 f"{_number(s['Return'])}, R_success {_number(s['R_success'])} (mean of the last "
                                 f"{cfg.last_checks} checks)"), soft_wrap=True, highlight=False)
        elif kind == "done":
            t = data["trial"]
            figures = t.user_attrs.get("figures", {})
            what = (f"value {_number(t.value)}" if t.value is not None
                    else f"held-out return {_number(figures.get('Return'))}")
            console.print(escape(f"trial {t.number} {t.state.name.lower()}: {what} ({data['finished']}/"
                                 f"{data['trials']} trials finished)"), soft_wrap=True, highlight=False)

    try:
        result = run_search(cfg, on_event=on_event)
    except KeyboardInterrupt:
        err_console.print(f"[yellow]interrupted[/]: the finished trials are kept in {escape(str(cfg.out))}; run the "
                          f"same command again to continue (the interrupted trial runs again)", soft_wrap=True)
        raise
    rows = trial_rows(result.trials, SEARCH_SPACE)
    finished = [r for r in rows if r["state"] in ("complete", "pruned")]
    table = Table(title=f"uamp tune {cfg.method} on {cfg.scenario}: {len(finished)} of {cfg.trials} trials finished, "
                        f"best first (all in {cfg.out / 'tune.md'})")
    for header in ("trial", "state", "value", "R_success", "V_avg", "J_acc", "T_travel", "wall [s]"):
        table.add_column(header, justify="left" if header == "state" else "right")
    ranked = sorted(rows, key=lambda r: (r["state"] != "complete", -(r["value"] if r["value"] is not None
                                                                      and math.isfinite(r["value"]) else -math.inf)))
    for r in ranked[:15]:
        table.add_row(str(r["trial"]), r["state"], _number(r["value"]), _number(r["R_success"]), _number(r["V_avg"]),
                      _number(r["J_acc"]), _number(r["T_travel"]),
                      "–" if r["wall_s"] is None else f"{r['wall_s']:.0f}")
    console.print(table)
    total = sum(r["wall_s"] or 0.0 for r in rows)
    console.print(f"{len(result.trials)} trials in the study ({result.ran} this session, {result.wall_s:.0f} s); "
                  f"{total / 3600:.2f} h of trials in all", soft_wrap=True)
    if result.best is None:
        console.print("no trial has finished unpruned yet: no best settings")
    else:
        best = best_settings(cfg, result.best, SEARCH_SPACE)
        command, left = train_command(best)
        console.print(f"best: trial {result.best.number}, value {_number(result.best.value)}; settings in "
                      f"{cfg.out / 'best.yaml'}", soft_wrap=True)
        console.print(escape(command), soft_wrap=True, highlight=False)
        if left:
            console.print(escape(f"  uamp train has no option for {', '.join(left)}: train with uamp.train(..., "
                                 f"overrides={left!r}), or put them in a study condition's overrides"),
                          soft_wrap=True, highlight=False)
    if json_path:
        save_json(json_path, json.loads((cfg.out / "tune.json").read_text()))  # the same figures as tune.json


def register(app: Any) -> None:
    app.command("tune")(one_line_errors(with_settings(settings=Group(TuneConfig), overrides=SCENARIO_OVERRIDES)(
        tune_cmd)))
