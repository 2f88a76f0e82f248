"""What every ``uamp`` command shares: the consoles, one-line errors, progress (bars on a terminal, plain
lines in a log), JSON output, tables.

Bad input ends with ``error: ...`` on stderr and exit code 2, never a
traceback (a config field's name in the message is the option the user typed:
:mod:`uamp.cli.options`). So does a file the command cannot write, in one place
for every command (:func:`os_error_line`): ``error: cannot write PATH: reason``,
with exit code 2 when PATH names the wrong kind of thing (a file where a folder
belongs) and 1 when the file system refuses (read-only, full).
"""

from __future__ import annotations

import contextlib
import errno
import functools
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Callable, Iterator, Optional, Sequence

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, ProgressColumn, Task, TextColumn
from rich.table import Column
from rich.text import Text

from uamp.atomic import write_json
from uamp.cli.options import OUTPUT_FILE


def _console(stderr: bool = False) -> Console:
    """A console whose lines (a path, a command to paste) are printed whole, never broken at its width
    (soft wrap), and whose tables keep to the width of the moment: the terminal's, or COLUMNS as it is when
    it prints (rich reads COLUMNS once, when the console is made, and keeps it; forgetting it lets rich
    look again at every print)."""
    made = Console(stderr=stderr, soft_wrap=True)
    made._width = None  # noqa: SLF001 (rich keeps an explicit width there; None: measure at print time)
    return made


console = _console()
err_console = _console(stderr=True)

JsonOpt = Annotated[Optional[Path], typer.Option("--json", help="also write the figures to this JSON file"),
                    OUTPUT_FILE]


class UsageError(Exception):
    """Bad input from the command line."""


USER_ERRORS: tuple[tuple[str, str], ...] = (
    ("uamp.config", "ConfigError"), ("uamp.algos.registry", "MethodError"), ("uamp.algos.checkpoint", "CheckpointError"),
    ("uamp.experiments.settings", "IntentDataError"), ("uamp.models.intent", "PredictorError"),
    ("uamp.cli.common", "UsageError"), ("uamp.experiments.workers", "WorkerError"), ("uamp.render", "RenderError"),
    ("uamp.experiments.ray_backend", "RayNotInstalled"), ("uamp.atomic", "OutputPathError"),
    ("uamp.experiments.train", "RunFolderBusy"), ("uamp.experiments.tune", "TuneError"),
    ("uamp.cli.options", "SettingsFileError"))
"""errors that are the user's input, not a bug (printed as one line), by module and class name. They
are looked up among the modules already imported, never imported here: an error of a module not
imported cannot have been raised, and the command line starts without torch (:func:`is_user_error`)."""


def is_user_error(exc: BaseException) -> bool:
    """``exc`` is one of :data:`USER_ERRORS`."""
    return any(isinstance(exc, getattr(sys.modules[module], name)) for module, name in USER_ERRORS
               if module in sys.modules)


WRONG_KIND_ERRNOS = frozenset({errno.EEXIST, errno.ENOTDIR, errno.EISDIR})
"""OSErrors that say the path given names the wrong kind of thing: bad input (exit code 2)"""
WRITE_ERRNOS = WRONG_KIND_ERRNOS | {errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EACCES, errno.EPERM}
"""OSErrors of writing (the others, such as a file that is not there, say "cannot use")"""


def os_error_line(exc: OSError) -> str:
    """One line for an OSError that reached the command line: the path and the system's reason.

    The path is the one the user gave: :mod:`uamp.atomic` names the target, not its temporary
    file, and of a rename's two paths the destination (``filename2``) is the one written."""
    if exc.strerror is None:  # raised with a sentence of its own, not by the system
        return str(exc)
    path = exc.filename2 if exc.filename2 is not None else exc.filename
    reason = exc.strerror
    if exc.errno == errno.EEXIST:
        reason += " and is not a folder; a folder is needed there"
    verb = "write" if exc.errno in WRITE_ERRNOS else "use"
    return f"cannot {verb} {path}: {reason}" if path is not None else f"cannot {verb} a file: {reason}"


def one_line_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Run a command; a :data:`USER_ERRORS` exception ends it with one line and exit code 2, an
    OSError (a file that cannot be written) with one line (:func:`os_error_line`) and exit code
    2 or 1."""
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            if is_user_error(exc):
                err_console.print(f"[bold red]error:[/] {escape(str(exc))}", soft_wrap=True)
                raise typer.Exit(2) from None
            if isinstance(exc, OSError):
                err_console.print(f"[bold red]error:[/] {escape(os_error_line(exc))}", soft_wrap=True)
                raise typer.Exit(2 if exc.errno in WRONG_KIND_ERRNOS else 1) from None
            raise
        except KeyboardInterrupt:
            err_console.print("[yellow]interrupted[/]")
            raise typer.Exit(130) from None
    return wrapper


def save_json(path: Path, data: Any) -> None:
    write_json(path, data)


@dataclass
class Interruption:
    """Which signal ended a block run under :func:`sigterm_as_interrupt` (SIGINT unless SIGTERM did)."""

    signum: int = signal.SIGINT

    @property
    def exit_code(self) -> int:
        """128 + the signal's number, as a shell reports it: 130 for Ctrl-C, 143 for SIGTERM."""
        return 128 + int(self.signum)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[Interruption]:
    """SIGTERM (``kill``, a scheduler or a container stopping the job) ends the block as Ctrl-C
    does: a KeyboardInterrupt in the main thread, so that the same code saves what is done and
    prints the same line. The previous handler is back once the block ends. Yields which signal
    came (for the exit code); off the main thread, where no handler can be set, SIGTERM keeps its own."""
    stop = Interruption()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum: int, _frame: Any) -> None:
        stop.signum = signum
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGTERM, previous)


# -- progress ------------------------------------------------------------------------------
# A live bar only where someone watches it. In a pipe, a log file or CI, rich draws nothing until
# the bar ends and then one line cut at 80 columns, so commands print plain lines there instead:
# one per PPO iteration and per finished cell, on stdout, flushed as each is printed.

BAR_WIDTH = 10
"""characters of every bar: with the other columns a line fits 80 columns"""


def live_output() -> bool:
    """Draw live bars: stdout and stderr are both interactive terminals (else plain lines)."""
    return console.is_interactive and err_console.is_interactive


def human_count(n: float) -> str:
    """A count in at most 7 characters: 950, 9999, 12.3k, 999.9k, 1.50M."""
    n = float(n)
    if n < 10_000:
        return f"{n:.0f}"
    if n < 999_950:
        return f"{n / 1e3:.1f}k"
    return f"{n / 1e6:.2f}M"


def clock(seconds: float | None) -> str:
    """A duration in at most 7 characters: 0:01:23 up to 9:59:59, then whole hours (12h)."""
    if seconds is None or not math.isfinite(seconds):
        return "-:--:--"
    s = max(int(round(seconds)), 0)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s < 36_000 else f"{s // 3600}h"


def eta_s(left: float, done: float, elapsed_s: float) -> float | None:
    """Seconds still needed for ``left`` units of work at this session's pace (``done`` units in
    ``elapsed_s``); None before any unit is done."""
    if done <= 0 or elapsed_s <= 0:
        return None
    return max(left, 0.0) * elapsed_s / done


class CountColumn(ProgressColumn):
    """completed/total as short counts: 12.3k/200.0k."""

    def render(self, task: Task) -> Text:
        return Text("" if task.total is None else f"{human_count(task.completed)}/{human_count(task.total)}")


class ClockColumn(ProgressColumn):
    """Elapsed time and the ETA at this session's pace: the task's fields ``done`` (work done since
    it started) and ``left`` (work still to do), by default its own steps."""

    def render(self, task: Task) -> Text:
        elapsed = task.elapsed or 0.0
        if task.total is None:  # no end known: no ETA
            return Text(clock(elapsed))
        left = task.fields.get("left", task.total - task.completed)
        done = task.fields.get("done", task.completed)
        return Text(f"{clock(elapsed)} eta {clock(eta_s(left, done, elapsed))}")


def _description(max_width: int) -> TextColumn:
    return TextColumn("{task.description}", table_column=Column(max_width=max_width, no_wrap=True,
                                                                overflow="ellipsis"))


def progress_bar(out: Console | None = None) -> Progress:
    """A transient bar of episodes (evaluations, recordings), within 80 columns; drawn only on a
    terminal (:func:`live_output`)."""
    return Progress(_description(30), BarColumn(bar_width=BAR_WIDTH), CountColumn(), ClockColumn(),
                    console=out or err_console, transient=True, disable=out is None and not live_output())


def train_bar(out: Console) -> Progress:
    """The bar of a training run: method, steps, steps/s, success, elapsed and ETA, within 80 columns."""
    return Progress(_description(14), BarColumn(bar_width=BAR_WIDTH), CountColumn(),
                    TextColumn("{task.fields[rate]}"), TextColumn("{task.fields[success]}"), ClockColumn(),
                    console=out)


def success_text(row: dict[str, Any]) -> str:
    """The latest success of a metrics row: held-out if the iteration evaluated, else the rollouts'."""
    if "eval/R_success" in row:
        return f"held-out {row['eval/R_success']:.2f}"
    return f"success {row['rollout/success']:.2f}"


def iteration_line(label: str, row: dict[str, Any], total: int) -> str:
    """The plain line of one PPO iteration."""
    return (f"{label} iteration {row['iteration']}: {human_count(row['agent_steps'])}/{human_count(total)} agent "
            f"steps, {human_count(row['time/steps_per_s'])} steps/s, {success_text(row)}")


class TrainProgress:
    """Progress of one training run: on a terminal a bar that moves as each episode arrives (so
    the ETA is there within the first iteration), elsewhere one plain line per PPO iteration."""

    def __init__(self, method: str, scenario: str, total: int, start: int, *, live: bool | None = None,
                 out: Console | None = None) -> None:
        """``start``: the run's agent steps before this session (a resumed run's)."""
        self.label, self.total, self.start, self.steps = f"{method} on {scenario}", total, start, start
        self.live = live_output() if live is None else live
        self.t0 = time.monotonic()
        self.bar = train_bar(out or err_console) if self.live else None
        self.out = out or console
        if self.bar is not None:
            self.task = self.bar.add_task(escape(method), total=total, completed=min(start, total), done=0,
                                          left=total - start, rate="-/s", success="success -")

    def __enter__(self) -> "TrainProgress":
        if self.bar is not None:
            self.bar.start()
        self.t0 = time.monotonic()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()

    def episode(self, agent_steps: int) -> None:
        """A training episode arrived from a worker, mid-iteration."""
        self._moved(self.steps + agent_steps)

    def iteration(self, row: dict[str, Any]) -> None:
        """An iteration ended with this metrics row."""
        # A row with a held-out check arrives once the check ended, beside the next collection,
        # whose episodes already moved the bar on: it never moves back.
        self._moved(max(self.steps, row["agent_steps"]))
        if self.bar is not None:
            self.bar.update(self.task, rate=f"{human_count(row['time/steps_per_s'])}/s", success=success_text(row))
        else:
            elapsed = time.monotonic() - self.t0
            eta = eta_s(self.total - self.steps, self.steps - self.start, elapsed)
            self.out.print(f"{escape(iteration_line(self.label, row, self.total))}, {clock(elapsed)} elapsed, "
                           f"eta {clock(eta)}", soft_wrap=True, highlight=False)

    def _moved(self, steps: int) -> None:
        self.steps = steps
        if self.bar is not None:
            self.bar.update(self.task, completed=min(steps, self.total), done=steps - self.start,
                            left=self.total - steps)


class GridEta:
    """How long a grid has left: the training budget its unfinished cells still have to run, at
    the agent steps per second this session has trained so far (evaluations and rule-based cells
    count as time, not work). A grid of rule-based cells only counts each cell as one unit."""

    def __init__(self, cells: Sequence[Any]) -> None:
        """``cells``: those still to run (with ``key()``, ``learned``, ``steps``)."""
        learned = {c.key(): c.steps for c in cells if c.learned}
        self.work: dict[str, int] = learned or {c.key(): 1 for c in cells}
        """each unfinished cell's work: its training budget [agent steps]"""
        self.progress: dict[str, int] = dict.fromkeys(self.work, 0)
        """the part of it known to be done (a resumed cell's earlier steps included)"""
        self.session = 0
        """work done in this session"""

    def steps(self, key: str, n: int) -> None:
        """``n`` agent steps of cell ``key`` were trained now."""
        if key in self.work:
            add = min(n, self.work[key] - self.progress[key])
            self.progress[key] += add
            self.session += add

    def reached(self, key: str, agent_steps: int) -> None:
        """Cell ``key`` has ``agent_steps`` in all (a resumed cell also those of earlier sessions)."""
        if key in self.work:
            self.progress[key] = min(max(self.progress[key], agent_steps), self.work[key])

    def finished(self, key: str, ran: bool) -> None:
        """Cell ``key`` ended; ``ran``: it did its work now (a failed or busy cell did not)."""
        if key in self.work:
            if ran:
                self.session += self.work[key] - self.progress[key]
            self.progress[key] = self.work[key]

    @property
    def left(self) -> int:
        return sum(self.work[k] - self.progress[k] for k in self.work)

    def eta_s(self, elapsed_s: float) -> float | None:
        return eta_s(self.left, self.session, elapsed_s)


@contextlib.contextmanager
def cell_progress(todo: Sequence[Any], done_before: int, *, live: bool | None = None,
                  out: Console | None = None) -> Iterator[dict[str, Callable[..., None]]]:
    """Progress of a grid: ``todo`` are the cells still to run, ``done_before`` those already in
    the store. On a terminal a bar of cells with the grid's ETA (:class:`GridEta`) and one of each
    running cell's training steps, moving as each episode arrives; elsewhere one plain line per
    PPO iteration. Either way a line per cell that ran. Yields the ``on_start``, ``on_episode``,
    ``on_iteration`` and ``on_cell`` hooks of :func:`uamp.experiments.grid.run_grid` (and of what
    runs a grid through it)."""
    live = live_output() if live is None else live
    total = len(todo) + done_before
    eta = GridEta(todo)
    t0 = time.monotonic()
    ended = done_before
    running: dict[str, dict[str, Any]] = {}  # per running cell (several with --cells-at-once): its bar, and its
    # agent steps in all and trained in this session
    bar = Progress(_description(30), BarColumn(bar_width=BAR_WIDTH), CountColumn(), ClockColumn(),
                   console=out or err_console, disable=not live)
    printer = bar.console if live else (out or console)
    with bar:
        grid_task = bar.add_task("cells", total=total, completed=done_before, done=0, left=eta.left)
        idle: list[Any] = []  # bars of cells that ended, for the next cell to start

        def moved() -> None:
            bar.update(grid_task, done=eta.session, left=eta.left)

        def of(c: Any) -> dict[str, Any]:
            if c.key() not in running:
                task = idle.pop() if idle else bar.add_task("", total=1, visible=False)
                running[c.key()] = {"task": task, "steps": 0, "done": 0}
            return running[c.key()]

        def on_start(c: Any) -> None:
            cell = of(c)
            bar.reset(cell["task"], description=f"  {escape(c.label())}", total=max(c.steps, 1), completed=0,
                      visible=c.learned, done=0, left=c.steps)

        def on_episode(c: Any, agent_steps: int) -> None:
            eta.steps(c.key(), agent_steps)
            cell = of(c)
            cell.update(steps=cell["steps"] + agent_steps, done=cell["done"] + agent_steps)
            bar.update(cell["task"], completed=min(cell["steps"], c.steps), done=cell["done"],
                       left=c.steps - cell["steps"])
            moved()

        def on_iteration(c: Any, row: dict[str, Any]) -> None:
            eta.reached(c.key(), row["agent_steps"])
            cell = of(c)
            cell["steps"] = max(cell["steps"], row["agent_steps"])  # a checked row comes after the next episodes
            bar.update(cell["task"], completed=min(row["agent_steps"], c.steps), left=c.steps - row["agent_steps"])
            moved()
            if not live:
                printer.print(escape(f"  {iteration_line(c.label(), row, c.steps)}"), soft_wrap=True,
                              highlight=False)

        def on_cell(c: Any, status: str) -> None:
            nonlocal ended
            if status == "skipped":
                return
            ended += 1
            eta.finished(c.key(), ran=status == "done")
            cell = running.pop(c.key(), None)
            if cell is not None:
                bar.update(cell["task"], visible=False)
                idle.append(cell["task"])
            bar.update(grid_task, completed=ended)
            moved()
            elapsed = time.monotonic() - t0
            printer.print(escape(f"[{ended}/{total}] {c.label()}: {status} ({clock(elapsed)} elapsed, eta "
                                 f"{clock(eta.eta_s(elapsed)) if ended < total else '0:00:00'})"),
                          soft_wrap=True, highlight=False)

        yield {"on_start": on_start, "on_episode": on_episode, "on_iteration": on_iteration, "on_cell": on_cell}


def exit_if_failed(report: Any) -> None:
    """Print each failed cell of a grid's report and exit with 1 if there is one."""
    for c, error in report.failed:
        err_console.print(f"[red]failed[/] {escape(c.label())}: {escape(error)}")
    if report.failed:
        raise typer.Exit(1)


METRIC_COLUMNS = (("V_avg", "V_avg ↑", "{:.3f}"), ("T_travel", "T_travel ↓", "{:.3f}"),
                  ("J_acc", "J_acc ↓", "{:.3f}"), ("R_success", "R_success ↑", "{:.3f}"),
                  ("Return", "Return ↑", "{:.2f}"))
"""the paper's metric columns and the return per AV trip (the objective): key, header, format"""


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
