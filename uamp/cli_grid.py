"""``uamp grid run | status``: the paper's studies as resumable grids (:mod:`uamp.experiments.grid`)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from uamp.experiments.grid import PROFILES, STUDIES, is_done, profile, run_grid, study

grid_app = typer.Typer(no_args_is_help=True, help="Run the paper's studies as grids of cells (resumable).")
console = Console()
err_console = Console(stderr=True)

StudyArg = Annotated[str, typer.Argument(help=f"study: {', '.join(STUDIES)}")]
ProfileOpt = Annotated[str, typer.Option(help=f"budget profile: {', '.join(PROFILES)}")]
StoreOpt = Annotated[Path, typer.Option(help="results store (cells/, cells.csv, episodes.csv)")]


@grid_app.command("run")
def grid_run(
    name: StudyArg,
    profile_name: Annotated[str, typer.Option("--profile", help=f"budget profile: {', '.join(PROFILES)}")] = "smoke",
    store: StoreOpt = Path("results"),
    workers: Annotated[int, typer.Option(help="rollout workers per training run")] = 2,
    backend: Annotated[str, typer.Option(help="local (worker processes) or ray")] = "local",
    address: Annotated[Optional[str], typer.Option(help="Ray cluster address (default: start a local Ray)")] = None,
) -> None:
    """Run every cell of STUDY not yet in the store; a killed grid resumes where it stopped."""
    from uamp.cli import _friendly_errors

    _friendly_errors(_grid_run)(name, profile_name, store, workers, backend, address)


def _grid_run(name: str, profile_name: str, store: Path, workers: int, backend: str, address: str | None) -> None:
    from uamp.config import ConfigError

    st, pr = study(name), profile(profile_name)
    if backend not in ("local", "ray"):
        raise ConfigError("backend", backend, "local or ray")
    if not 1 <= workers <= 64:
        raise ConfigError("workers", workers, "1 to 64")
    if address is not None and backend != "ray":
        raise ConfigError("address", address, "only with --backend ray")
    cells = st.cells(pr)
    for c in cells:  # every scenario must be valid before anything runs
        _validate(c)
    os.environ["UAMP_COMMAND"] = " ".join(["uamp", *sys.argv[1:]])
    unique = {c.key(): c for c in cells}
    done_before = sum(is_done(store, c) for c in unique.values())
    console.print(f"study {name} ({st.title}), profile {pr.name}: {len(unique)} cells, {done_before} already "
                  f"done, store {store}")
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=err_console) as progress:
        grid_task = progress.add_task("cells", total=len(unique), completed=done_before)
        cell_task = progress.add_task("", total=1, visible=False)

        def start(c: Any) -> None:
            progress.update(cell_task, description=f"  {escape(c.label())}", total=max(c.steps, 1), completed=0,
                            visible=c.learned)

        def iteration(c: Any, row: dict[str, Any]) -> None:
            progress.update(cell_task, completed=min(row["agent_steps"], c.steps))

        def finished(c: Any, status: str) -> None:
            if status != "skipped":
                progress.advance(grid_task)
                progress.console.print(f"{escape(c.label())}: {escape(status)}")

        report = run_grid(cells, store, workers=workers, backend=backend, address=address, on_cell=finished,
                          on_start=start, on_iteration=iteration)
    console.print(f"{len(report.done)} cells run, {len(report.skipped)} skipped (done before), "
                  f"{len(report.failed)} failed; tables: {store / 'cells.csv'}, {store / 'episodes.csv'}")
    for c, error in report.failed:
        err_console.print(f"[red]failed[/] {escape(c.label())}: {escape(error)}")
    if report.failed:
        raise typer.Exit(1)


def _validate(cell: Any) -> None:
    from uamp.config import build_env_config
    from uamp.scenarios import load_preset

    build_env_config(None, {**load_preset(cell.scenario), **cell.overrides})


@grid_app.command("status")
def grid_status(name: StudyArg, profile_name: Annotated[str, typer.Option("--profile")] = "smoke",
                store: StoreOpt = Path("results")) -> None:
    """Which cells of STUDY are done."""
    from uamp.cli import _friendly_errors

    def show() -> None:
        st, pr = study(name), profile(profile_name)
        table = Table(title=f"{name} / {profile_name} in {store}")
        for col in ("cell", "key", "done"):
            table.add_column(col)
        cells = {c.key(): c for c in st.cells(pr)}
        for key, c in cells.items():
            table.add_row(escape(c.label()), key, "yes" if is_done(store, c) else "no")
        console.print(table)
    _friendly_errors(show)()


def report_cmd(
    name: StudyArg,
    profile_name: Annotated[str, typer.Option("--profile", help=f"budget profile: {', '.join(PROFILES)}")] = "smoke",
    store: StoreOpt = Path("results"),
    out: Annotated[Optional[Path], typer.Option(help="output folder (default docs/results/STUDY-PROFILE)")] = None,
) -> None:
    """Write the study's report (Markdown, HTML, figures) from the results store."""
    from uamp.cli import _friendly_errors

    def write() -> None:
        from uamp.config import ConfigError
        from uamp.report import write_report

        st = study(name)
        profile(profile_name)
        if not (store / "cells").is_dir():
            raise ConfigError("store", str(store), f"a results store with finished cells (run `uamp grid run {name} "
                                                   f"--profile {profile_name} --store {store}` first)")
        folder = out or Path("docs") / "results" / f"{name}-{profile_name}"
        data = write_report(st, store, folder, profile=profile_name,
                            command=f"uamp grid run {name} --profile {profile_name} --store {store}")
        _print_table(st, data)
        console.print(f"report: {folder / 'report.md'} and {folder / 'report.html'}"
                      + (f" ({len(data['missing'])} entries not yet in the store)" if data["missing"] else ""))
    _friendly_errors(write)()


def render_cmd(
    method: Annotated[str, typer.Option("--method", "-m", help="method (learned ones need --checkpoint)")] = "uamp",
    checkpoint: Annotated[Optional[Path], typer.Option(help="trained policy of a learning method")] = None,
    scenario: Annotated[str, typer.Option("--scenario", "-s", help="preset: 2lane, 3lane or 4lane")] = "3lane",
    seed: Annotated[int, typer.Option(help="traffic seed of the episode")] = 0,
    out: Annotated[Path, typer.Option(help="output folder")] = Path("render"),
    fmt: Annotated[str, typer.Option("--format", help="animation format: gif or mp4 (needs ffmpeg)")] = "gif",
    fps: Annotated[int, typer.Option(help="animation frames (decisions) per second")] = 4,
    gui: Annotated[bool, typer.Option(help="also watch the episode in sumo-gui (needs a display)")] = False,
    density: Annotated[Optional[str], typer.Option(help="veh/h, or low, medium, high")] = None,
    num_avs: Annotated[Optional[int], typer.Option("--num-avs", help="number of AVs")] = None,
    style_mix: Annotated[Optional[str], typer.Option("--style-mix", help="balanced, aggressive, cautious")] = None,
    length_m: Annotated[Optional[float], typer.Option("--length-m", help="road length [m]")] = None,
) -> None:
    """Render one episode: an animation (top view, ε per AV, collisions) and a time-space diagram."""
    from uamp.cli import _friendly_errors

    def render() -> None:
        from uamp.algos.registry import PAPER_NAMES, check_method, make_policy
        from uamp.cli import _env_config, _overrides
        from uamp.config import ConfigError, build_env_config
        from uamp.render import RenderError, record_episode, write_animation, write_time_space, write_trace

        check_method(method)
        if fmt not in ("gif", "mp4"):
            raise ConfigError("format", fmt, "gif or mp4")
        if fps < 1:
            raise ConfigError("fps", fps, "at least 1")
        if gui and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            raise ConfigError("gui", True, "a display (DISPLAY is not set); render to files without --gui")
        cfg = _env_config(scenario, _overrides(None, length_m, None, density, num_avs, style_mix))
        policy = make_policy(method, cfg, checkpoint)
        if gui:
            cfg = build_env_config(cfg, {"backend": "traci", "gui": True})
        if fmt == "mp4":
            from matplotlib import animation

            if not animation.writers.is_available("ffmpeg"):
                raise RenderError("an .mp4 needs ffmpeg on the PATH; use --format gif")
        with Progress(TextColumn("{task.description}"), console=err_console) as progress:
            progress.add_task(f"playing {method} on {scenario}, seed {seed}", total=None)
            trace = record_episode(policy, cfg, seed=seed, method=PAPER_NAMES.get(method, method))
        anim = write_animation(trace, out / f"episode.{fmt}", fps=fps)
        ts = write_time_space(trace, out / "time_space.png")
        write_time_space(trace, out / "time_space.pdf")
        write_trace(trace, out / "trace.json")
        console.print(f"{len(trace.frames)} frames, {len(trace.collisions)} collision(s): {anim}, {ts}, "
                      f"{out / 'trace.json'}")

    from uamp.render import RenderError

    try:
        _friendly_errors(render)()
    except RenderError as exc:
        err_console.print(f"[bold red]error:[/] {escape(str(exc))}")
        raise typer.Exit(2) from None


def _print_table(st: Any, data: dict[str, Any]) -> None:
    """The report's table on the terminal, one block per condition: mean ± 95% interval over seeds."""
    from uamp.report import FORMATS, HEADERS, paper_name

    for label, _, _ in st.conditions:
        table = Table(title=f"{st.title}: {label}" if len(st.conditions) > 1 else st.title)
        table.add_column("Method")
        for m in HEADERS:
            table.add_column(HEADERS[m], justify="right")
        for method in st.methods:
            e = data["table"].get(f"{label}|{method}")
            row = [paper_name(method, st)]
            for m in HEADERS:
                if e is None or e["mean"][m] != e["mean"][m]:
                    row.append("–")
                    continue
                text = FORMATS[m].format(e["mean"][m])
                if e["seeds"] > 1 and e["high"][m] == e["high"][m]:
                    text += " ± " + FORMATS[m].format((e["high"][m] - e["low"][m]) / 2)
                row.append(text)
            table.add_row(*row)
        console.print(table)
