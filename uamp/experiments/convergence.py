"""When a held-out curve has flattened: the budget rule of the grid's cells (docs/design.md,
"Budgets that converge").

A curve is the held-out success rate of a training run's checks, in order. It has **flattened**
when the mean of its last third of points is within :data:`FLAT_TOLERANCE` of the mean of the
third before. With fewer than :data:`FLAT_MIN_POINTS` points nothing can be told (None): at the
studies' 20 held-out episodes per check (200 AV trips), a point's standard error is about 0.021
at a success of 0.9, so the difference of two means of three points has one of about 0.017, below
the tolerance; with two points per third it would be about the tolerance itself, and a flat curve
would be called rising as often as not.

``uamp train --until-flat`` (``TrainConfig.until_flat``) stops a run the first time its curve has
flattened, its ``--steps`` then being a cap; every cell's result records whether its curve
flattened, and the reports say so per seed.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

FLAT_TOLERANCE = 0.02
"""largest change [success rate] between the last third's mean and the third before's"""
FLAT_MIN_POINTS = 9
"""fewest held-out points whose thirds can tell a flat curve from a rising one (module docstring)"""


def flattening_means(values: Sequence[float | None], min_points: int = FLAT_MIN_POINTS
                     ) -> tuple[float, float] | None:
    """The two means :func:`flattened` compares, of the third before the last and of the last
    (``len // 3`` points each, points that are None left out); None with fewer than
    ``min_points`` points."""
    ys = [float(y) for y in values if y is not None]
    if len(ys) < max(min_points, 2):
        return None
    k = len(ys) // 3
    return sum(ys[-2 * k:-k]) / k, sum(ys[-k:]) / k


def flattened(values: Sequence[float | None], tolerance: float = FLAT_TOLERANCE,
              min_points: int = FLAT_MIN_POINTS) -> bool | None:
    """Has the curve flattened (module docstring)? None: too few points to tell."""
    means = flattening_means(values, min_points)
    return None if means is None else abs(means[1] - means[0]) <= tolerance


def curve_values(curve: Sequence[Mapping[str, Any]]) -> list[float | None]:
    """The success rates of a stored held-out curve (a cell's ``train.curve``)."""
    return [p.get("eval_success") for p in curve]
