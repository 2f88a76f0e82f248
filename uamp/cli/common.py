"""What every ``uamp`` command shares: the consoles, one-line errors, progress bars, JSON output, tables.

Bad input ends with ``error: ...`` on stderr and exit code 2, never a
traceback (a config field's name in the message is the option the user typed:
:mod:`uamp.cli.options`).
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Annotated, Any, Callable, Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from uamp.algos.checkpoint import CheckpointError
from uamp.algos.registry import MethodError
from uamp.atomic import write_json
from uamp.config import ConfigError
from uamp.experiments.intent import IntentDataError
from uamp.experiments.workers import WorkerError
from uamp.models.intent import PredictorError
from uamp.render import RenderError

console = Console()
err_console = Console(stderr=True)

JsonOpt = Annotated[Optional[Path], typer.Option("--json", help="also write the figures to this JSON file")]


class UsageError(Exception):
    """Bad input from the command line."""


USER_ERRORS = (ConfigError, MethodError, CheckpointError, IntentDataError, PredictorError, UsageError, WorkerError,
               RenderError)
"""errors that are the user's input, not a bug: printed as one line"""


def one_line_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Run a command; a :data:`USER_ERRORS` exception ends it with one line and exit code 2."""
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except USER_ERRORS as exc:
            err_console.print(f"[bold red]error:[/] {escape(str(exc))}", soft_wrap=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            err_console.print("[yellow]interrupted[/]")
            raise typer.Exit(130) from None
    return wrapper


def save_json(path: Path, data: Any) -> None:
    write_json(path, data)


def progress_bar() -> Progress:
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TextColumn("eta"), TimeRemainingColumn(), console=err_console, transient=True)


METRIC_COLUMNS = (("V_avg", "V_avg ↑", "{:.3f}"), ("T_travel", "T_travel ↓", "{:.3f}"),
                  ("J_acc", "J_acc ↓", "{:.3f}"), ("R_success", "R_success ↑", "{:.3f}"))
"""the paper's metric columns: key, header, format"""


def format_metric(summary: dict[str, Any], key: str, fmt: str) -> str:
    """A metric as ``mean ± half-width`` over seeds when there are several, else its value."""
    value = summary[key]
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    text = fmt.format(value)
    ci = summary.get("ci95_over_seeds", {}).get(key)
    if ci and len(summary.get("seeds", [])) > 1 and not math.isnan(ci["mean"]):
        text = f"{fmt.format(ci['mean'])} ± {fmt.format((ci['high'] - ci['low']) / 2)}"
    return text
