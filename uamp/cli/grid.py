"""``uamp grid run | status | plan``, ``uamp report``, ``uamp claims``, ``uamp render``: studies as resumable grids,
their reports, the paper's claims measured on a store, and episodes drawn.

A study is a built-in name or a user's YAML file (:mod:`uamp.experiments.studies`);
its cells run as resumable grids (:mod:`uamp.experiments.grid`). Options are
derived from :class:`GridSettings`, :class:`RunSettings`, :class:`BackendSettings`,
:class:`RenderSettings` and the scenario's fields (:mod:`uamp.cli.options`). The
modules that do the work (the store, the report, SUMO, torch) are imported by the
commands when they run, so that ``--help`` and a refused option need none of them.
"""

from __future__ import annotations

import dataclasses
import os
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Optional

import typer
from rich.markup import escape
from rich.progress import Progress, TextColumn
from rich.table import Table

from uamp.claims.settings import ClaimsSettings
from uamp.cli.common import JsonOpt, cell_progress, console, err_console, exit_if_failed, one_line_errors, save_json
from uamp.cli.options import OUTPUT_FILE, OUTPUT_FOLDER, Group, Settings, check_output, with_settings
from uamp.config import ConfigError, ScenarioConfig, build_env_config, check_seed, is_integer
from uamp.experiments.settings import BackendSettings
from uamp.scenarios import DEFAULT_PRESET, env_config_for

if TYPE_CHECKING:
    from uamp.experiments.grid import Cell

grid_app = typer.Typer(no_args_is_help=True, help="Run the paper's studies as grids of cells (resumable).")


@dataclass(frozen=True)
class GridSettings:
    """Which study, at which profile, in which store."""

    study: str = field(metadata={"cli_argument": True})
    """study: a built-in name (main, ablation, density, penetration, styles, demo, ucvl, ucvl-target) or the
    path of a study's YAML file"""
    profile: str = "smoke"
    """budget profile: smoke, demo, paper, or one the study file defines"""
    store: Path = Path("results")
    """results store (cells/, cells.csv, episodes.csv)"""


@dataclass(frozen=True)
class RunSettings:
    """Which studies ``uamp grid run`` runs, at which profile, in which store."""

    studies: tuple[str, ...] = field(metadata={"cli_argument": True})
    """studies: built-in names (main, ablation, density, penetration, styles, demo, ucvl, ucvl-target) or
    paths of study YAML files, run one after another as one grid (a cell two of them share runs once)"""
    profile: str = "smoke"
    """budget profile: smoke, demo, paper, or one the study files define"""
    store: Path = field(default=Path("results"), metadata={"output": "folder"})
    """results store (cells/, cells.csv, episodes.csv)"""


@dataclass(frozen=True)
class ReuseSettings:
    """Stores whose finished cells a grid takes instead of running them again."""

    reuse: tuple[Path, ...] = ()
    """a results store whose finished cells of the study are copied into --store before anything runs
    (the same key is the same result); repeat for several"""

    def __post_init__(self) -> None:
        for source in self.reuse:
            if not (Path(source) / "cells").is_dir():
                raise ConfigError("reuse", str(source), "a results store (a folder with cells/)")


@dataclass(frozen=True)
class RenderSettings:
    """What ``uamp render`` plays and how it draws it."""

    method: str = field(default="uamp", metadata={"cli_short": "-m"})
    """method (learned ones need --checkpoint)"""
    scenario: str = field(default=DEFAULT_PRESET, metadata={"cli_short": "-s"})
    """scenario preset: 2lane, 3lane or 4lane"""
    seed: int = 0
    """traffic seed of the episode"""
    out: Path = field(default=Path("render"), metadata={"output": "folder"})
    """output folder"""
    format: str = "gif"
    """animation format: gif or mp4 (H.264, through the imageio-ffmpeg package)"""
    fps: int = 4
    """animation frames (decisions) per second (uamp.render's FPS, which needs matplotlib to import;
    tests/cli/test_fast_start.py holds the two equal)"""
    gui: bool = False
    """also watch the episode in sumo-gui (needs a display)"""

    def __post_init__(self) -> None:
        from uamp.algos.registry import check_method  # heavy (torch): only once the settings are checked

        check_method(self.method)
        if self.format not in ("gif", "mp4"):
            raise ConfigError("format", self.format, "gif or mp4")
        if not (is_integer(self.fps) and self.fps >= 1):
            raise ConfigError("fps", self.fps, "at least 1")
        check_seed("seed", self.seed)


def grid_run(where: Settings, backend: Settings, reuse: Settings) -> None:
    """Run every cell of the STUDIES not yet in the store, one study after another; a killed grid
    resumes where it stopped."""
    g, b, r = where.build(RunSettings), backend.build(BackendSettings), reuse.build(ReuseSettings)
    _grid_run(g.studies, g.profile, g.store, b, r.reuse)


def _grid_run(names: tuple[str, ...], profile_name: str, store: Path, b: BackendSettings,
              reuse: tuple[Path, ...] = ()) -> None:
    # heavy (torch, SUMO): imported when the command runs, not for --help or a refused option
    from uamp.experiments.grid import check_backend, copy_done_cells, is_done, run_grid
    from uamp.experiments.studies import check_study, known_cells, study

    studies = []
    for name in names:  # every study and every scenario valid before anything runs
        st = study(name)
        pr = st.profile(profile_name)
        check_study(st, pr)
        studies.append((st, pr))
    check_backend(b.backend, b.address)  # and the backend installed, its cluster reachable
    os.environ["UAMP_COMMAND"] = " ".join(["uamp", *sys.argv[1:]])
    # one grid: each study's cells seed-major, the studies in the order given, a cell an earlier
    # study holds left where it is; lanes go on into the next study as the last one's cells end
    order: dict[str, Cell] = {}
    done: dict[str, bool] = {}  # each cell's result read once, whichever studies hold it
    for st, pr in studies:
        cells = st.cells(pr)
        for source in reuse:
            console.print(f"{len(copy_done_cells(cells, store, [source]))} finished cells copied from {source}",
                          soft_wrap=True)
        unique = {c.key(): c for c in cells}
        for k, c in unique.items():
            if k not in done:
                done[k] = is_done(store, c)
        done_before = sum(done[k] for k in unique)
        shared = sum(k in order for k in unique)
        console.print(f"study {st.name} ({st.title}), profile {pr.name}: {len(unique)} cells, {done_before} already "
                      f"done{f', {shared} shared with a study before it' if shared else ''}, store {store}",
                      soft_wrap=True)
        for c in sorted(unique.values(), key=lambda c: c.train.seed):
            order.setdefault(c.key(), c)
    cells = list(order.values())
    todo = [c for c in cells if not done[c.key()]]
    known = known_cells(st for st, _ in studies)
    with cell_progress(todo, len(cells) - len(todo)) as hooks:
        report = run_grid(cells, store, workers=b.workers, cells_at_once=b.cells_at_once, backend=b.backend,
                          address=b.address, seed_major=False, known=known, **hooks)
    busy = f", {len(report.busy)} left to another grid running them" if report.busy else ""
    console.print(f"{len(report.done)} cells run, {len(report.skipped)} skipped (done before){busy}, "
                  f"{len(report.failed)} failed; tables: {store / 'cells.csv'}, {store / 'episodes.csv'}",
                  soft_wrap=True)
    exit_if_failed(report)


def grid_status(where: Settings) -> None:
    """Which cells of STUDY are done."""
    from uamp.experiments.grid import is_done, result_problem  # heavy (torch): when the command runs
    from uamp.experiments.studies import check_study, study

    g = where.build(GridSettings)
    st = study(g.study)
    pr = st.profile(g.profile)
    check_study(st, pr)
    table = Table(title=f"{st.name} / {g.profile} in {g.store}")
    for col in ("cell", "key", "done"):
        table.add_column(col)
    cells = {c.key(): c for c in st.cells(pr)}
    problems = {key: result_problem(g.store, c) for key, c in cells.items()}
    for key, c in cells.items():
        table.add_row(escape(c.label()), key, "yes" if is_done(g.store, c) else "no: unreadable" if problems[key]
                      else "no")
    console.print(table)
    _print_unreadable(cells.values(), problems,
                      f"`uamp grid run {g.study} --profile {g.profile} --store {g.store}` runs it again")


def _print_unreadable(cells: Any, problems: dict[str, str | None], then: str) -> None:
    """One line per cell whose result.json does not read: the cell, why, and what happens to it."""
    for c in cells:
        problem = problems.get(c.key())
        if problem:
            err_console.print(f"[yellow]not done[/] {escape(c.label())}: {escape(problem)}; {escape(then)}",
                              soft_wrap=True)


@dataclass(frozen=True)
class TablesSettings:
    """Which store ``uamp grid tables`` rewrites the tables of."""

    studies: tuple[str, ...] = field(default=(), metadata={"cli_argument": True})
    """study files (or built-in names) whose cells the store may hold from before results recorded their key
    data, so that the tables tell those cells' settings (the built-in studies' are always known)"""
    store: Path = field(default=Path("results"), metadata={"output": "folder"})
    """results store (cells/, cells.csv, episodes.csv)"""


def grid_tables(where: Settings) -> None:
    """Rewrite the store's cells.csv and episodes.csv from its result.json files (atomically); nothing runs."""
    from uamp.experiments.grid import UNVERIFIED, read_csv, write_tables  # heavy (torch): when the command runs
    from uamp.experiments.studies import known_cells, study

    t = where.build(TablesSettings)
    if not (t.store / "cells").is_dir():
        raise ConfigError("store", str(t.store), "a results store (a folder with cells/)")
    cells_csv, episodes_csv = write_tables(t.store, known_cells(study(name) for name in t.studies))
    rows = read_csv(cells_csv)
    unverified = sum(r["settings"].startswith(UNVERIFIED) for r in rows)
    console.print(f"{len(rows)} cells: {cells_csv}, {episodes_csv}"
                  + (f"; {unverified} cells' settings {UNVERIFIED} (stored before results recorded their key data, "
                     "and of no study given: name their study files)" if unverified else ""), soft_wrap=True)


def grid_compare(
    store_a: Annotated[Path, typer.Argument(help="a results store")],
    store_b: Annotated[Path, typer.Argument(help="the store to compare it with")],
    subset: Annotated[bool, typer.Option(
        help="STORE_A may hold cells STORE_B does not (a grid checked against a larger committed store)")] = False,
    json_path: JsonOpt = None,
) -> None:
    """Are two stores' results the same? Every cell both hold, metrics and episodes compared exactly
    (for example a grid before and after a change of code, or on Ray and locally); exit code 1 if not."""
    from uamp.experiments.grid import compare_stores  # heavy (torch): when the command runs

    for store in (store_a, store_b):
        if not (store / "cells").is_dir():
            raise ConfigError("store", str(store), "a results store (a folder with cells/)")
    cmp = compare_stores(store_a, store_b)
    table = Table(title=f"{store_a} vs {store_b}")
    for col in ("cell", "result"):
        table.add_column(col)
    for label in cmp.same:
        table.add_row(escape(label), "identical")
    for label, parts in cmp.different:
        table.add_row(escape(label), "[red]differs:[/] " + escape(", ".join(parts)))
    for label in cmp.only_a:
        table.add_row(escape(label), f"only in {escape(str(store_a))}")
    for label in cmp.only_b:
        table.add_row(escape(label), f"only in {escape(str(store_b))}")
    console.print(table)
    console.print(f"{len(cmp.same)} identical, {len(cmp.different)} different, {len(cmp.only_a)} only in "
                  f"{store_a}, {len(cmp.only_b)} only in {store_b}", soft_wrap=True)
    if json_path:
        save_json(json_path, {"identical": cmp.identical, "same": cmp.same,
                              "different": [{"cell": c, "parts": p} for c, p in cmp.different],
                              "only_a": cmp.only_a, "only_b": cmp.only_b})
    if not cmp.same and not cmp.different:
        err_console.print("no cell is in both stores: nothing was compared")
        raise typer.Exit(1)
    if cmp.different or cmp.only_b or (cmp.only_a and not subset):
        raise typer.Exit(1)


PAPER_STUDIES = ("main", "ablation", "density", "penetration", "styles")
"""the paper's five studies, in its order: ``uamp grid plan``'s default"""


@dataclass(frozen=True)
class PlanSettings:
    """Which studies ``uamp grid plan`` costs, at which profile, with whose rates."""

    studies: tuple[str, ...] = field(default=PAPER_STUDIES, metadata={"cli_argument": True})
    """studies, built-in names or YAML files (default the paper's five); a cell two of them share is
    counted under the first"""
    profile: str = "paper"
    """budget profile"""
    store: Path = Path("results")
    """results store the studies run into"""
    rates_from: tuple[Path, ...] = ()
    """stores whose finished cells give each method's seconds per agent step (default --store); repeat
    for several"""
    cells_at_once: int = 1
    """lanes the grid will run (uamp grid run --cells-at-once): the wall time to do is the cell time over
    this, when the rates were measured so many at a time"""

    def __post_init__(self) -> None:
        if not (is_integer(self.cells_at_once) and self.cells_at_once >= 1):
            raise ConfigError("cells_at_once", self.cells_at_once, "an integer >= 1")


def grid_plan(where: Settings, json_path: JsonOpt = None) -> None:
    """What the studies cost: cells, measured hours of those done, estimated hours of the rest."""
    from uamp.experiments.compute import plan, rates_from as rates_from_stores  # heavy (torch): when it runs
    from uamp.experiments.studies import check_study, study

    p = where.build(PlanSettings)
    names, profile, store = list(p.studies), p.profile, p.store
    plans = []
    for name in names:
        st = study(name)
        pr = st.profile(profile)
        check_study(st, pr)
        plans.append((st.name, st.cells(pr)))
    sources = list(p.rates_from or [store])
    for s in sources:
        if not (s / "cells").is_dir():
            raise ConfigError("rates_from" if p.rates_from else "store", str(s),
                              "a results store (a folder with cells/) with finished cells"
                              + ("" if p.rates_from else ", or --rates-from such a store"))
    rates = rates_from_stores(sources)
    rows = plan(plans, store, rates)
    table = Table(title=f"compute of {', '.join(names)} at profile {profile}, store {store}")
    for col in ("study", "cells (learned)", "new (learned)", "done", "done [h]", "to do [h]", "note"):
        table.add_column(col, justify="left" if col in ("study", "note") else "right")
    for r in rows:
        note = []
        if r.unrated:
            note.append(f"no rate for {', '.join(r.unrated)}")
        if r.rough:
            note.append(f"{r.rough} from another AV count")
        table.add_row(r.study, f"{r.cells} ({r.learned})", f"{r.new} ({r.new_learned})", f"{r.done}/{r.new}",
                      f"{r.done_s / 3600:.2f}", f"{r.todo_s / 3600:.2f}", escape("; ".join(note)))
    console.print(table)
    total_new, total_done = sum(r.new for r in rows), sum(r.done for r in rows)
    done_h, todo_h = sum(r.done_s for r in rows) / 3600, sum(r.todo_s for r in rows) / 3600
    k = p.cells_at_once
    console.print(f"{total_new} distinct cells ({sum(r.new_learned for r in rows)} learned), {total_done} done in "
                  f"{done_h:.2f} h; {total_new - total_done} to do, about {todo_h:.2f} h more, one cell after "
                  f"another at the rates of {', '.join(map(str, sources))}"
                  + (f"; with {k} cells at once about {todo_h / k:.2f} h of wall time, if those rates were "
                     f"measured {k} at a time (a cell records its own wall time, longer beside others)" if k > 1 else ""))
    unrated = sorted({m for r in rows for m in r.unrated})
    if unrated:
        console.print(f"no rate for {', '.join(unrated)}: no finished cell of theirs in the rate stores, so their "
                      "cells are left out of the hours to do")
    if json_path:
        save_json(json_path, {"profile": profile, "store": str(store), "rates_from": [str(s) for s in sources],
                              "studies": [dataclasses.asdict(r) for r in rows],
                              "rates": {m: dataclasses.asdict(v) for m, v in sorted(rates.by_method.items())},
                              "total": {"cells": total_new, "done": total_done, "done_h": done_h, "todo_h": todo_h,
                                        "cells_at_once": k, "todo_wall_h": todo_h / k}})


def report_cmd(
    where: Settings,
    out: Annotated[Optional[Path], typer.Option(
        help="output folder (default: a built-in study's docs/results/STUDY-PROFILE, a study file's "
             "STORE/reports/STUDY-PROFILE)"), OUTPUT_FOLDER] = None,
) -> None:
    """Write the study's report (Markdown, HTML, figures) from the results store: a built-in study's under
    docs/results/, a study file's in the store (STORE/reports/STUDY-PROFILE) unless --out says where."""
    # heavy (the store's readers, the statistics, matplotlib): imported when the command runs
    from uamp.experiments.grid import result_problem
    from uamp.experiments.studies import STUDIES, check_study, study
    from uamp.report import write_report

    g = where.build(GridSettings)
    name, profile_name, store = g.study, g.profile, g.store
    st = study(name)
    pr = st.profile(profile_name)
    check_study(st, pr)
    grid_command = f"uamp grid run {shlex.quote(name)} --profile {profile_name} --store {shlex.quote(str(store))}"
    if not (store / "cells").is_dir():
        raise ConfigError("store", str(store), f"a results store with finished cells (run `{grid_command}` first)")
    folder = out or report_folder(st.name, profile_name, store, builtin=name in STUDIES)
    check_output(folder, "--out", folder=True)
    cells = {c.key(): c for c in st.cells(pr)}
    _print_unreadable(cells.values(), {key: result_problem(store, c) for key, c in cells.items()},
                      f"left out of the report; `{grid_command}` runs it again")
    again = f"uamp report {shlex.quote(name)} --profile {profile_name} --store {shlex.quote(str(store))}" + (
        f" --out {shlex.quote(str(out))}" if out is not None else "")
    data = write_report(st, store, folder, profile=pr, command=grid_command, report_command=again)
    _print_table(st, data)
    console.print(escape(f"report: {folder / 'report.md'} and {folder / 'report.html'}"
                         + _not_yet(len(data["missing"]), sum(len(s) for _, _, s in data["missing_seeds"]))),
                  soft_wrap=True, highlight=False)


def report_folder(name: str, profile: str, store: Path, *, builtin: bool) -> Path:
    """Where ``uamp report`` writes unless told: a built-in study's report beside the committed ones
    (``docs/results/STUDY-PROFILE``), a study file's in its store (``STORE/reports/STUDY-PROFILE``),
    never into the working folder's docs/."""
    return (Path("docs") / "results" if builtin else store / "reports") / f"{name}-{profile}"


def _not_yet(entries: int, seeds: int) -> str:
    """What a partly run study's report still misses, for the line that names the report."""
    parts = ([f"{entries} entr{'y' if entries == 1 else 'ies'}"] if entries else []) + (
        [f"{seeds} training seed{'' if seeds == 1 else 's'}{' of the others' if entries else ''}"] if seeds else [])
    return f" ({' and '.join(parts)} not yet in the store)" if parts else ""


def claims_cmd(
    where: Settings,
    out: Annotated[Optional[Path], typer.Option(
        help="the Markdown file, claims.json beside it (default docs/results/claims.md, with --traffic freeflow "
             "docs/results/freeflow/claims.md)"), OUTPUT_FILE] = None,
    claims: Annotated[Optional[Path], typer.Option(
        help="a claims file of the form of uamp/experiments/claims.yaml (default that file)")] = None,
    previous: Annotated[Optional[Path], typer.Option(
        help="an earlier claims.json: the table ends with how its verdicts moved")] = None,
) -> None:
    """Measure the paper's claims on the results store: one row per claim (the paper's number, ours with
    a 95% interval over training runs, the test's raw and Holm-adjusted verdicts) and what the paper's own
    tables contradict."""
    from uamp.claims import write_claims  # heavy (the store's readers, the statistics): when the command runs

    c = where.build(ClaimsSettings)
    target = out or Path("docs") / "results" / ("claims.md" if c.traffic == "calibrated" else f"{c.traffic}/claims.md")
    check_output(target, "--out")
    check_output(target.with_suffix(".json"), "--out")
    data = write_claims(c.store, target, claims_path=claims, traffic=c.traffic, profile=c.profile, previous=previous)
    for kind, title in (("raw", "raw"), ("holm", "Holm")):
        console.print(f"{title}: " + ", ".join(f"{n} {v}" for v, n in data["counts"][kind].items() if n))
    console.print(escape(f"({len(data['claims'])} claims, {len(data['inconsistencies'])} checks of the paper "
                         f"against itself): {target} and {target.with_suffix('.json')}"),
                  soft_wrap=True, highlight=False)


def render_cmd(
    settings: Settings, overrides: Settings,
    checkpoint: Annotated[Optional[Path], typer.Option(help="trained policy of a learning method")] = None,
) -> None:
    """Render one episode: an animation (top view, ε per AV, collisions) and a time-space diagram."""
    # heavy (torch, SUMO, matplotlib): imported when the command runs, not for --help or a refused option
    from uamp.algos.registry import PAPER_NAMES, make_policy
    from uamp.render import record_episode, write_animation, write_time_space, write_trace

    r = settings.build(RenderSettings)
    if r.gui and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise ConfigError("gui", True, "a display (DISPLAY is not set); render to files without --gui")
    cfg = env_config_for(r.scenario, overrides.overrides())
    policy = make_policy(r.method, cfg, checkpoint)
    if r.gui:
        cfg = build_env_config(cfg, {"backend": "traci", "gui": True})
    with Progress(TextColumn("{task.description}"), console=err_console) as progress:
        progress.add_task(f"playing {r.method} on {r.scenario}, seed {r.seed}", total=None)
        trace = record_episode(policy, cfg, seed=r.seed, method=PAPER_NAMES.get(r.method, r.method))
    out = r.out
    anim = write_animation(trace, out / f"episode.{r.format}", fps=r.fps)
    ts = write_time_space(trace, out / "time_space.png")
    write_time_space(trace, out / "time_space.pdf")
    write_trace(trace, out / "trace.json")
    console.print(f"{len(trace.frames)} frames, {len(trace.collisions)} collision(s): {anim}, {ts}, "
                  f"{out / 'trace.json'}", soft_wrap=True)


def _print_table(st: Any, data: dict[str, Any]) -> None:
    """The report's table on the terminal, one block per condition: mean and 95% interval over seeds
    of the paper's four metrics and the return per AV trip."""
    from uamp.report import HEADERS, figure_text, paper_name  # heavy (the statistics): when the command runs

    for label, _, _ in st.conditions:
        table = Table(title=f"{st.title}: {label}" if len(st.conditions) > 1 else st.title)
        table.add_column("Method")
        for m in HEADERS:
            table.add_column(escape(HEADERS[m]), justify="right")  # "[m/s]" is no markup
        for method in st.methods:
            e = data["table"].get(f"{label}|{method}")
            row = [paper_name(method, st)]
            for m in HEADERS:
                row.append("–" if e is None else escape(figure_text(m, e["mean"][m], e["low"][m], e["high"][m],
                                                                    e["seeds"], e["return_seeds"])))
            table.add_row(*row)
        console.print(table)


GRID = Group(GridSettings)
grid_app.command("run")(one_line_errors(with_settings(where=Group(RunSettings), backend=Group(BackendSettings),
                                                      reuse=Group(ReuseSettings))(grid_run)))
grid_app.command("status")(one_line_errors(with_settings(where=GRID)(grid_status)))
grid_app.command("compare")(one_line_errors(with_settings()(grid_compare)))
grid_app.command("tables")(one_line_errors(with_settings(where=Group(TablesSettings))(grid_tables)))
grid_app.command("plan")(one_line_errors(with_settings(where=Group(PlanSettings))(grid_plan)))


def register(app: typer.Typer) -> None:
    app.add_typer(grid_app, name="grid", help="The paper's studies as resumable grids of cells.")
    app.command("report")(one_line_errors(with_settings(where=GRID)(report_cmd)))
    app.command("claims")(one_line_errors(with_settings(where=Group(ClaimsSettings))(claims_cmd)))
    app.command("render")(one_line_errors(with_settings(settings=Group(RenderSettings),
                                                        overrides=Group(ScenarioConfig, override=True))(render_cmd)))
