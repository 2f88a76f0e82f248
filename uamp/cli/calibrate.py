"""``uamp calibrate``: MVCM on each preset beside the paper's Table 1, with the traffic it meets.

Settings are :class:`uamp.experiments.settings.CalibrationConfig`; scenario
fields (except ``lanes``) and the primitives' magnitudes (``--accel-mps2``,
``--decel-mps2``) override every preset, to try a candidate operating point.
"""

from __future__ import annotations

import math

import typer
from rich import box
from rich.table import Table

from uamp.cli.common import JsonOpt, console, one_line_errors, progress_bar, save_json
from uamp.cli.options import Group, Settings, with_settings
from uamp.config import EnvConfig, ScenarioConfig
from uamp.experiments.settings import CalibrationConfig


def _num(value: float, fmt: str) -> str:
    return "–" if value is None or math.isnan(value) else fmt.format(value)


def calibrate_cmd(settings: Settings, overrides: Settings, primitives: Settings, json_path: JsonOpt = None) -> None:
    """MVCM's V_avg and T_travel on each preset beside the paper's (Table 1), the relative
    deviation, the HDVs' lane changes per vehicle-km and the share of AV decisions with an HDV
    within 20 m (docs/design.md, "Operating point")."""
    from uamp.experiments.calibration import PROXIMITY_M, calibrate  # heavy (SUMO, scipy): when the command runs

    cal = settings.build(CalibrationConfig)
    given = {**overrides.overrides(), **primitives.overrides()}
    with progress_bar() as progress:
        task = progress.add_task("MVCM on " + ", ".join(cal.presets), total=2 * cal.episodes * len(cal.presets))
        result = calibrate(cal, given, progress=lambda: progress.advance(task))
    title = f"MVCM beside the paper's Table 1: {cal.episodes} episode(s) of seed {cal.seed}"
    table = Table(title=title + (f", overrides {given}" if given else ""), box=box.SIMPLE_HEAD, pad_edge=False,
                  collapse_padding=True)
    for header in ("preset", "V_avg", "paper", "Δ", "T_travel", "paper", "Δ", "LC/veh-km", f"HDV≤{PROXIMITY_M:g}m"):
        table.add_column(header, justify="left" if header == "preset" else "right")
    for r in result["presets"]:
        table.add_row(r["preset"], _num(r["V_avg"], "{:.3f}"), _num(r["paper_V_avg"], "{:.3f}"),
                      _num(r["V_avg_deviation"], "{:+.1%}"), _num(r["T_travel"], "{:.2f}"),
                      _num(r["paper_T_travel"], "{:.2f}"), _num(r["T_travel_deviation"], "{:+.1%}"),
                      _num(r["hdv_lane_changes_per_veh_km"], "{:.3f}"),
                      _num(r["share_decisions_hdv_within_20m"], "{:.1%}"))
    console.print(table)
    comfort = Table(title="J_acc [m/s²] beside the paper's, with the primitives' magnitudes", box=box.SIMPLE_HEAD,
                    pad_edge=False, collapse_padding=True)
    for header in ("preset", "J_acc", "paper", "Δ", "accelerate", "decelerate"):
        comfort.add_column(header, justify="left" if header == "preset" else "right")
    for r in result["presets"]:
        comfort.add_row(r["preset"], _num(r["J_acc"], "{:.3f}"), _num(r["paper_J_acc"], "{:.3f}"),
                        _num(r["J_acc_deviation"], "{:+.1%}"), f"+{r['primitives_mps2']['accel']:g}",
                        f"-{r['primitives_mps2']['decel']:g}")
    console.print(comfort)
    console.print(f"Δ = ours / paper - 1; LC/veh-km: HDV lane changes per vehicle-km; HDV≤{PROXIMITY_M:g}m: share "
                  f"of AV decisions with an HDV within {PROXIMITY_M:g} m; largest |Δ| of V_avg and T_travel: "
                  f"{_num(result['worst_deviation'], '{:.1%}')}")
    for r in result["presets"]:
        if r["R_success"] < 1.0:  # T_travel counts successful trips only
            console.print(f"{r['preset']}: R_success {r['R_success']:.3f} ({r['collisions']} collided of "
                          f"{r['av_trips']} AV trips)")
    if json_path:
        save_json(json_path, result)


def register(app: typer.Typer) -> None:
    app.command("calibrate")(one_line_errors(with_settings(
        settings=Group(CalibrationConfig), overrides=Group(ScenarioConfig, override=True, exclude=("lanes",)),
        primitives=Group(EnvConfig, override=True, only=("accel_mps2", "decel_mps2")))(
        calibrate_cmd)))
