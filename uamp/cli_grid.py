"""``uamp grid run | status``: the paper's studies as resumable grids (:mod:`uamp.experiments.grid`)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.console import Console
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
            progress.update(cell_task, description=f"  {c.label()}", total=max(c.steps, 1), completed=0,
                            visible=c.learned)

        def iteration(c: Any, row: dict[str, Any]) -> None:
            progress.update(cell_task, completed=min(row["agent_steps"], c.steps))

        def finished(c: Any, status: str) -> None:
            if status != "skipped":
                progress.advance(grid_task)
                progress.console.print(f"{c.label()}: {status}")

        report = run_grid(cells, store, workers=workers, backend=backend, address=address, on_cell=finished,
                          on_start=start, on_iteration=iteration)
    console.print(f"{len(report.done)} cells run, {len(report.skipped)} skipped (done before), "
                  f"{len(report.failed)} failed; tables: {store / 'cells.csv'}, {store / 'episodes.csv'}")
    for c, error in report.failed:
        err_console.print(f"[red]failed[/] {c.label()}: {error}")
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
            table.add_row(c.label(), key, "yes" if is_done(store, c) else "no")
        console.print(table)
    _friendly_errors(show)()
