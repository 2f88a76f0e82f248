"""How every figure draws a method: one colour, line style and marker per method, in every figure and study.

The report's figures (:mod:`uamp.report`: learning curves and bars) and the performance profiles
(:mod:`uamp.stats`) take a row's look from :func:`method_style` by its name, never from its place in a study,
so that UAMP is the same colour in the main study as in the ablation. The learned methods, their ablations
and the built-in studies' variants draw solid lines, each in a colour and with a marker of its own; the
rule-based rows (MVCM and the references) draw dashed or dotted levels, each with a colour and dash pattern
of its own, the thinner above the wider, so that two of them at the same level (MVCM and Safe-follow at a
success of 1) both show. A row not listed here (a variant of a user's study) gets a colour of
:data:`FALLBACK_COLORS`, which no listed row uses, and a marker, both picked by a hash of its name.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any, Union

LineStyle = Union[str, tuple[float, tuple[float, ...]]]
"""a matplotlib line style: a name ("-") or (offset, (on, off, ...)) in points"""
SOLID: LineStyle = "-"


@dataclass(frozen=True)
class MethodStyle:
    """How figures draw one method: the colour of its lines, bars and bands, its line style, the marker of
    the points on its lines, and its line width and draw order."""

    color: str
    linestyle: LineStyle
    marker: str
    linewidth: float = 2.0
    zorder: float = 2.0
    """draw order: of two rule-based levels the thinner lies above the wider, so both show where they meet"""

    def line(self) -> dict[str, Any]:
        """matplotlib's keyword arguments of a line in this style (markers apart: a figure that marks the
        points of a line adds ``marker``)."""
        return {"color": self.color, "linestyle": self.linestyle, "linewidth": self.linewidth, "zorder": self.zorder}


METHOD_STYLES: dict[str, MethodStyle] = {
    # the learned methods (matplotlib's tab10), their ablations and the built-in studies' variants: solid lines
    "uamp": MethodStyle("#d62728", SOLID, "o"),
    "rmappo": MethodStyle("#1f77b4", SOLID, "s"),
    "ippo": MethodStyle("#ff7f0e", SOLID, "^"),
    "pdrl": MethodStyle("#2ca02c", SOLID, "D"),
    "mappo-pis": MethodStyle("#9467bd", SOLID, "v"),
    "uamp-no-intent": MethodStyle("#8c564b", SOLID, "P"),
    "uamp-no-ucvl": MethodStyle("#e377c2", SOLID, "X"),
    "uamp-centred": MethodStyle("#bcbd22", SOLID, "<"),
    "uamp-literal": MethodStyle("#17becf", SOLID, ">"),
    "uamp-no-ucvl-short": MethodStyle("#7b4173", SOLID, "h"),
    # the rule-based rows: levels with a dash pattern each (in line widths: matplotlib scales dashes by the
    # width), the wider drawn first
    "mvcm": MethodStyle("#000000", (0, (3, 1.5)), "*", linewidth=2.6, zorder=2.1),
    "idm": MethodStyle("#1b9e77", (0, (5, 2)), "p", linewidth=2.2, zorder=2.2),
    "keep": MethodStyle("#7f7f7f", (0, (4, 1.5, 1, 1.5)), "1", linewidth=1.9, zorder=2.3),
    "max-speed": MethodStyle("#8c6d31", (0, (4, 1.5, 1, 1.5, 1, 1.5)), "2", linewidth=1.7, zorder=2.4),
    "primitive-ref": MethodStyle("#393b79", (0, (2, 1, 2, 1, 1, 1)), "3", linewidth=1.5, zorder=2.5),
    "safe-follow": MethodStyle("#e6ab02", (0, (1, 1.5)), "d", linewidth=1.3, zorder=2.6),
    "random": MethodStyle("#bdbdbd", (0, (1, 4)), "4", linewidth=1.1, zorder=2.7),
}
"""every method of the registry and every variant of the built-in studies, by row name"""
FALLBACK_COLORS: tuple[str, ...] = ("#637939", "#843c39", "#d6616b", "#ce6dbd", "#3182bd", "#e6550d", "#31a354",
                                    "#756bb1", "#636363", "#bd9e39")
"""the colours of rows not in :data:`METHOD_STYLES` (tab20b's and tab20c's darker shades): none of its"""
FALLBACK_MARKERS: tuple[str, ...] = ("o", "s", "^", "D", "v", "P", "X", "h")


def method_style(row: str) -> MethodStyle:
    """The style of a study's row: its entry in :data:`METHOD_STYLES`, else a solid line in a colour of
    :data:`FALLBACK_COLORS` and a marker of :data:`FALLBACK_MARKERS` picked by a hash of the name (the same
    in every process, unlike Python's ``hash``)."""
    if row in METHOD_STYLES:
        return METHOD_STYLES[row]
    digest = hashlib.sha256(row.encode()).digest()
    return MethodStyle(FALLBACK_COLORS[digest[0] % len(FALLBACK_COLORS)], SOLID,
                       FALLBACK_MARKERS[digest[1] % len(FALLBACK_MARKERS)])
