"""``uamp intent record | train | eval``: the command line of the intent predictor.

The work is done by :mod:`uamp.experiments.intent`; this module only parses,
reports progress and prints tables. :mod:`uamp.cli` mounts ``intent_app``.
"""

from __future__ import annotations

import functools
import math
import time
from pathlib import Path
from typing import Annotated, Any, Callable, Optional

import numpy as np
import typer

from uamp.config import ACTIONS, ConfigError
from uamp.experiments.intent import (IntentDataError, IntentDataset, IntentTrainConfig, concat_datasets,
                                     evaluate_predictor, load_dataset, plot_reliability, record_dataset,
                                     train_predictor)
from uamp.models.intent import PredictorError, load_predictor, save_predictor

# == command line: uamp intent record | train | eval ==========================================
intent_app = typer.Typer(no_args_is_help=True,
                         help="Intent predictor (paper eqs. 2-4): record labelled data, train, evaluate calibration.")


def _one_line_errors(fn: Callable) -> Callable:
    """Bad input ends with ``error: ...`` on stderr and exit code 2, as in :mod:`uamp.cli`."""
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from rich.console import Console

        try:
            return fn(*args, **kwargs)
        except (ConfigError, IntentDataError, PredictorError) as exc:
            Console(stderr=True).print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            Console(stderr=True).print("[yellow]interrupted[/]")
            raise typer.Exit(130) from None
    return wrapper


def _cli() -> Any:
    """uamp.cli, imported when a command runs (it mounts this app, so not at import time)."""
    import uamp.cli

    return uamp.cli


_Mix = Annotated[Optional[str], typer.Option("--style-mix", help="balanced, aggressive, cautious, or shares 'a,n,c'")]
JsonOpt = Annotated[Optional[Path], typer.Option("--json", help="also write the figures to this JSON file")]


@intent_app.command("record")
@_one_line_errors
def record_cmd(
    out: Annotated[Path, typer.Option("--out", "-o", help="dataset file to write (.npz)")],
    scenario: Annotated[str, typer.Option("--scenario", "-s", help="preset: 2lane, 3lane or 4lane")] = "3lane",
    episodes: Annotated[int, typer.Option(help="episodes to record")] = 30,
    seed: Annotated[int, typer.Option(help="traffic seed sequence (use another one for held-out data)")] = 0,
    policy: Annotated[str, typer.Option(help="rule-based policy driving the AVs: mvcm, idm or random")] = "mvcm",
    style_mix: _Mix = None,
    lanes: Annotated[Optional[int], typer.Option(help="number of lanes (overrides the preset)")] = None,
    length_m: Annotated[Optional[float], typer.Option("--length-m", help="road length [m]")] = None,
    density: Annotated[Optional[str], typer.Option(help="veh/h, or low, medium, high")] = None,
    num_avs: Annotated[Optional[int], typer.Option("--num-avs", help="number of AVs")] = None,
) -> None:
    """Record HDV intent labels from env episodes (one row per ego AV and decision)."""
    cli = _cli()
    if episodes < 1:
        raise IntentDataError(f"invalid --episodes={episodes}: at least 1")
    cfg = cli._env_config(scenario, cli._overrides(lanes, length_m, None, density, num_avs, style_mix))
    started = time.perf_counter()
    with cli._progress() as progress:
        task = progress.add_task(f"record {scenario}", total=episodes)
        path = record_dataset(cfg, episodes, seed, out, policy=policy, progress=lambda: progress.advance(task))
    ds = load_dataset(path)
    lab = ds.labels[ds.labelled].astype(np.int64)
    shares = np.bincount(lab, minlength=len(ACTIONS)) / max(len(lab), 1)
    cli.console.print(f"{path}: {ds.rows} rows, {int(ds.hdv_mask.sum())} HDV slots, {len(lab)} labelled "
                      f"({', '.join(f'{a} {s:.3f}' for a, s in zip(ACTIONS, shares))}) "
                      f"in {time.perf_counter() - started:.1f} s")


@intent_app.command("train")
@_one_line_errors
def train_cmd(
    data: Annotated[list[Path], typer.Argument(help="dataset(s) from 'uamp intent record', pooled")],
    out: Annotated[Path, typer.Option("--out", "-o", help="predictor file to write (.pt)")],
    epochs: Annotated[int, typer.Option(help="passes over the ego sequences")] = 30,
    seed: Annotated[int, typer.Option(help="root seed (initialisation, sequence order)")] = 0,
    hidden: Annotated[int, typer.Option(help="LSTM / attention width")] = 32,
    lr: Annotated[float, typer.Option(help="Adam learning rate")] = 3e-3,
    chunk_steps: Annotated[int, typer.Option(help="truncated BPTT length [decisions]")] = 20,
    batch_sequences: Annotated[int, typer.Option(help="ego sequences per update")] = 32,
    json_path: JsonOpt = None,
) -> None:
    """Train the intent predictor by truncated BPTT over the recorded ego sequences."""
    cli = _cli()
    cfg = _train_config(epochs=epochs, seed=seed, hidden=hidden, lr=lr, chunk_steps=chunk_steps,
                        batch_sequences=batch_sequences)
    ds = concat_datasets([load_dataset(path) for path in data]) if len(data) > 1 else load_dataset(data[0])
    with cli._progress() as progress:
        task = progress.add_task("train intent predictor", total=cfg.epochs)
        model, pcfg, summary = train_predictor(ds, cfg, progress=lambda e, loss: progress.update(task, completed=e))
    summary["dataset_meta"]["source"] = [str(p) for p in data]
    save_predictor(out, model, pcfg, extra=summary)
    losses = summary["loss_per_epoch"]
    cli.console.print(f"{out}: {summary['train_labels']} labelled slots in {summary['train_sequences']} ego "
                      f"sequences, cross-entropy {losses[0]:.4f} -> {losses[-1]:.4f} nats after {cfg.epochs} "
                      f"epoch(s), {summary['train_wall_s']:.1f} s")
    if json_path:
        cli._write_json(json_path, {"predictor": str(out), **summary})


def _train_config(**fields: Any) -> IntentTrainConfig:
    try:
        return IntentTrainConfig(**fields)
    except IntentDataError as exc:  # name the option as typed on the command line
        name = str(exc).split("=", 1)[0].removeprefix("invalid ")
        raise IntentDataError(str(exc).replace(f"invalid {name}=", f"invalid --{name.replace('_', '-')}=")) from None


@intent_app.command("eval")
@_one_line_errors
def eval_cmd(
    predictor: Annotated[Path, typer.Argument(help="predictor from 'uamp intent train'")],
    data: Annotated[list[Path], typer.Option("--data", "-d", help="held-out dataset; repeat for several style mixes")],
    json_path: JsonOpt = None,
    plot: Annotated[Optional[Path], typer.Option(help="reliability diagram (PNG, plus a PDF beside it)")] = None,
    alpha_per_m: Annotated[float, typer.Option("--alpha-per-m", help="ε proximity decay α [1/m]")] = 0.05,
) -> None:
    """Accuracy, NLL, Brier and ECE of a predictor on held-out data, overall and per driving style."""
    from rich.table import Table

    cli = _cli()
    if not (math.isfinite(alpha_per_m) and alpha_per_m > 0):
        raise IntentDataError(f"invalid --alpha-per-m={alpha_per_m}: a positive decay rate in 1/m")
    model, _, extra = load_predictor(predictor)
    datasets: dict[str, IntentDataset] = {}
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
    cli.console.print(table)
    mixes = Table(title="per dataset (style mix): uncertainty of the predictions")
    for col in ("dataset", "style mix a/n/c", "labelled", "accuracy", "mean H/ln5", f"mean ε (α={alpha_per_m:g}/m)"):
        mixes.add_column(col, justify="left" if col == "dataset" else "right")
    for row in result["datasets"]:
        mix = "/".join(f"{x:g}" for x in row["style_mix"]) if row["style_mix"] else "?"
        eps = fmt(row["mean_epsilon"]) if result["epsilon_available"] else "n/a (no uamp.uncertainty)"
        mixes.add_row(Path(row["name"]).name, mix, str(row["labelled"]), fmt(row["accuracy"]),
                      fmt(row["mean_normalized_entropy"]), eps)
    cli.console.print(mixes)
    if plot is not None:
        written = plot_reliability(evaluation.probs, evaluation.labels, evaluation.styles, plot,
                                   title=f"reliability: {predictor.name}")
        result["plots"] = [str(w) for w in written]
        cli.console.print(f"reliability diagram: {', '.join(map(str, written))}")
    if json_path:
        cli._write_json(json_path, {"predictor": str(predictor), **result})
