"""``uamp intent record | train | eval``: the command line of the intent predictor.

The work is done by :mod:`uamp.experiments.intent` (torch, SUMO), imported when a
command runs; this module only parses, reports progress and prints tables. Options come
from the config dataclasses (:class:`RecordSettings`,
:class:`uamp.experiments.settings.IntentTrainConfig`, :class:`EvalSettings`, the
scenario's fields).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Callable, Optional

import typer
from rich.table import Table

from uamp.cli.common import JsonOpt, console, one_line_errors, progress_bar, save_json
from uamp.cli.options import OUTPUT_FILE, Group, Settings, with_settings
from uamp.config import DEFAULT_ALPHA_PER_M, ConfigError, ScenarioConfig, check_seed, is_integer
from uamp.experiments.settings import RECORD_POLICY, IntentDataError, IntentTrainConfig
from uamp.primitives import ACTIONS, N_PRIMITIVES
from uamp.scenarios import DEFAULT_PRESET, env_config_for

intent_app = typer.Typer(no_args_is_help=True,
                         help="Intent predictor (paper eqs. 2-4): record labelled data, train, evaluate calibration.")


@dataclass(frozen=True)
class RecordSettings:
    """What ``uamp intent record`` plays."""

    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    episodes: int = 30
    """episodes to record"""
    seed: int = 0
    """traffic seed sequence (use another one for held-out data)"""
    policy: str = RECORD_POLICY
    """rule-based policy driving the AVs (a rule-based method: mvcm, idm, random, ...)"""

    def __post_init__(self) -> None:
        if not (is_integer(self.episodes) and self.episodes >= 1):
            raise ConfigError("episodes", self.episodes, "at least 1")
        check_seed("seed", self.seed)
        from uamp.algos.registry import RULE_BASED_METHODS  # heavy (torch): only once the settings are checked

        if self.policy not in RULE_BASED_METHODS:
            raise ConfigError("policy", self.policy, f"a rule-based method: {', '.join(RULE_BASED_METHODS)}")


@dataclass(frozen=True)
class EvalSettings:
    """How ``uamp intent eval`` measures the predictions' uncertainty."""

    alpha_per_m: float = DEFAULT_ALPHA_PER_M
    """ε proximity decay α [1/m]"""

    def __post_init__(self) -> None:
        if not (isinstance(self.alpha_per_m, (int, float)) and not isinstance(self.alpha_per_m, bool)
                and math.isfinite(self.alpha_per_m)
                and self.alpha_per_m > 0):
            raise ConfigError("alpha_per_m", self.alpha_per_m, "a positive decay rate in 1/m")


SCENARIO_OVERRIDES = Group(ScenarioConfig, override=True)


def record_cmd(
    settings: Settings, overrides: Settings,
    out: Annotated[Path, typer.Option("--out", "-o", help="dataset file to write (.npz)"), OUTPUT_FILE],
) -> None:
    """Record HDV intent labels from env episodes (one row per ego AV and decision)."""
    import numpy as np  # heavy, with the recorder (torch, SUMO): imported when the command runs

    from uamp.experiments.intent import load_dataset, record_dataset

    rec = settings.build(RecordSettings)
    cfg = env_config_for(rec.scenario, overrides.overrides())
    started = time.perf_counter()
    with progress_bar() as progress:
        task = progress.add_task(f"record {rec.scenario}", total=rec.episodes)
        path = record_dataset(cfg, rec.episodes, rec.seed, out, policy=rec.policy,
                              progress=lambda: progress.advance(task))
    ds = load_dataset(path)
    lab = ds.labels[ds.labelled].astype(np.int64)
    shares = np.bincount(lab, minlength=N_PRIMITIVES) / max(len(lab), 1)
    console.print(f"{path}: {ds.rows} rows, {int(ds.hdv_mask.sum())} HDV slots, {len(lab)} labelled "
                      f"({', '.join(f'{a} {s:.3f}' for a, s in zip(ACTIONS, shares))}) "
                      f"in {time.perf_counter() - started:.1f} s", soft_wrap=True)


def train_cmd(
    training: Settings,
    data: Annotated[list[Path], typer.Argument(help="dataset(s) from 'uamp intent record', pooled")],
    out: Annotated[Path, typer.Option("--out", "-o", help="predictor file to write (.pt)"), OUTPUT_FILE],
    json_path: JsonOpt = None,
) -> None:
    """Train the intent predictor by truncated BPTT over the recorded ego sequences."""
    # heavy (torch): imported when the command runs, not for --help or a refused option
    from uamp.experiments.intent import concat_datasets, load_dataset, train_predictor
    from uamp.models.intent import save_predictor

    cfg = _train_config(training)
    ds = concat_datasets([load_dataset(path) for path in data]) if len(data) > 1 else load_dataset(data[0])
    with progress_bar() as progress:
        task = progress.add_task("train intent predictor", total=cfg.epochs)
        model, pcfg, summary = train_predictor(ds, cfg, progress=lambda e, loss: progress.update(task, completed=e))
    summary["dataset_meta"]["source"] = [str(p) for p in data]
    save_predictor(out, model, pcfg, extra=summary)
    losses = summary["loss_per_epoch"]
    console.print(f"{out}: {summary['train_labels']} labelled slots in {summary['train_sequences']} ego "
                      f"sequences, cross-entropy {losses[0]:.4f} -> {losses[-1]:.4f} nats after {cfg.epochs} "
                      f"epoch(s), {summary['train_wall_s']:.1f} s", soft_wrap=True)
    if json_path:
        save_json(json_path, {"predictor": str(out), **summary})


def _train_config(training: Settings) -> IntentTrainConfig:
    try:
        return training.build(IntentTrainConfig)
    except IntentDataError as exc:  # name the option as typed on the command line
        name = str(exc).split("=", 1)[0].removeprefix("invalid ")
        raise IntentDataError(str(exc).replace(f"invalid {name}=", f"invalid --{name.replace('_', '-')}=")) from None


def eval_cmd(
    settings: Settings,
    predictor: Annotated[Path, typer.Argument(help="predictor from 'uamp intent train'")],
    data: Annotated[list[Path], typer.Option("--data", "-d", help="held-out dataset; repeat for several style mixes")],
    json_path: JsonOpt = None,
    plot: Annotated[Optional[Path], typer.Option(help="reliability diagram (PNG, plus a PDF beside it)"),
                    OUTPUT_FILE] = None,
) -> None:
    """Accuracy, NLL, Brier and ECE of a predictor on held-out data, overall and per driving style."""
    # heavy (torch, matplotlib): imported when the command runs, not for --help or a refused option
    from uamp.experiments.intent import TARGET_PRECISION, evaluate_predictor, load_dataset, plot_reliability
    from uamp.models.intent import load_predictor

    alpha_per_m = settings.build(EvalSettings).alpha_per_m
    model, _, extra = load_predictor(predictor)
    datasets: dict[str, Any] = {}  # name -> IntentDataset
    for path in data:
        datasets[str(path) if str(path) not in datasets else f"{path}#{len(datasets)}"] = load_dataset(path)
    evaluation = evaluate_predictor(model, datasets, label_prior=extra.get("label_prior"), alpha_per_m=alpha_per_m)
    result = evaluation.summary
    table = Table(title=f"intent predictor {predictor.name} on {', '.join(Path(n).name for n in datasets)}")
    for col in ("slots", "samples", "accuracy ↑", "NLL ↓", "Brier ↓", "ECE ↓", "majority acc", "keep acc"):
        table.add_column(col, justify="right" if col != "slots" else "left")

    def fmt(x: Any) -> str:
        return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"

    for name, m in (("all HDVs", result["overall"]), *result["per_style"].items()):
        table.add_row(name, str(m["samples"]), fmt(m["accuracy"]), fmt(m["nll"]), fmt(m["brier"]), fmt(m["ece"]),
                      f"{fmt(m['majority_accuracy'])} ({m['majority_class']})", fmt(m["keep_accuracy"]))
    if "train_prior" in result:
        tp = result["train_prior"]
        table.add_row("train prior (constant)", str(result["overall"]["samples"]), fmt(tp["accuracy"]),
                      fmt(tp["nll"]), fmt(tp["brier"]), fmt(tp["ece"]), "", "")
    console.print(table)
    changes = Table(title="lane changes in the next interval, scored by P(left) + P(right) (keep and the "
                          "majority class never predict one: recall 0)")
    for col in ("slots", "share", "recall @ 0.5 ↑", "precision @ 0.5 ↑", f"recall @ precision {TARGET_PRECISION:g} ↑",
                "AUC ↑"):
        changes.add_column(col, justify="right" if col != "slots" else "left")
    for name, m in (("all HDVs", result["overall"]), *result["per_style"].items()):
        changes.add_row(name, fmt(m["lane_change_share"]), fmt(m["lane_change_recall"]),
                        fmt(m["lane_change_precision"]), fmt(m["lane_change_recall_at_precision"]),
                        fmt(m["lane_change_auc"]))
    console.print(changes)
    if result["lane_change_by_lead_s"] is not None:
        console.print(_lead_table(result["lane_change_by_lead_s"], fmt))
    mixes = Table(title="per dataset (style mix): uncertainty of the predictions")
    for col in ("dataset", "style mix a/n/c", "labelled", "accuracy", "mean H/ln5", f"mean ε (α={alpha_per_m:g}/m)"):
        mixes.add_column(col, justify="left" if col == "dataset" else "right")
    for row in result["datasets"]:
        mix = "/".join(f"{x:g}" for x in row["style_mix"]) if row["style_mix"] else "?"
        eps = fmt(row["mean_epsilon"])
        mixes.add_row(Path(row["name"]).name, mix, str(row["labelled"]), fmt(row["accuracy"]),
                      fmt(row["mean_normalized_entropy"]), eps)
    console.print(mixes)
    if plot is not None:
        written = plot_reliability(evaluation.probs, evaluation.labels, evaluation.styles, plot,
                                   title=f"reliability: {predictor.name}")
        result["plots"] = [str(w) for w in written]
        console.print(f"reliability diagram: {', '.join(map(str, written))}", soft_wrap=True)
    if json_path:
        save_json(json_path, {"predictor": str(predictor), **result})


def _lead_table(by_lead: dict[str, Any], fmt: Callable[[Any], str]) -> Table:
    """``lane_change_by_lead_s`` as a table: one row per slots and lead time, the counts that every
    lead of a group shares (manoeuvres under way when tracked, false alarms) in the caption."""
    groups = (("all HDVs", by_lead["overall"]), *by_lead["per_style"].items())
    table = Table(title="lane changes by lead time before their lateral motion (0 s: the first decision that "
                        "shows it), called at P(left) + P(right) >= 0.5",
                  caption="not counted, already under way when tracked: "
                          + ", ".join(f"{name} {m['start_unseen']}" for name, m in groups)
                          + "; precision against the false alarms at quiet decisions: "
                          + ", ".join(f"{name} {m['false_alarms']} of {m['quiet_decisions']}" for name, m in groups))
    for col in ("slots", "lead", "counted", "left out", "recall ↑", "precision ↑", "blinker on"):
        table.add_column(col, justify="right" if col != "slots" else "left")
    for name, m in groups:
        for i, (lead, f) in enumerate(m["leads"].items()):
            table.add_row(name if i == 0 else "", f"{lead} s", str(f["manoeuvres"]), str(f["left_out"]),
                          fmt(f["recall"]), fmt(f["precision"]), fmt(f["blinker_share"]))
    return table


intent_app.command("record")(one_line_errors(with_settings(settings=Group(RecordSettings),
                                                           overrides=SCENARIO_OVERRIDES)(record_cmd)))
intent_app.command("train")(one_line_errors(with_settings(training=Group(IntentTrainConfig))(train_cmd)))
intent_app.command("eval")(one_line_errors(with_settings(settings=Group(EvalSettings))(eval_cmd)))
