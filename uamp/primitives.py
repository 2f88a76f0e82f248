"""The five motion primitives an AV chooses from, and HDV intents are labelled with.

This module owns their indices: the action space, the action mask, the intent
labels and the predictor's outputs all use this order. It imports nothing from
``uamp``, so every layer can read it.
"""

from __future__ import annotations

from enum import IntEnum


class Primitive(IntEnum):
    """A motion primitive, applied for one decision interval, in the paper's order
    (docs/design.md, 'Actions').

    ``LEFT`` moves to SUMO lane index + 1 and ``RIGHT`` to lane index - 1: SUMO's
    lane 0 is the rightmost. A lane change with no lane to go to is a no-op that
    the env reports and masks.
    """

    KEEP = 0
    """hold the current speed (capped at the limit)"""
    ACCELERATE = 1
    """accelerate at the env's ``accel_mps2``"""
    DECELERATE = 2
    """decelerate at the env's ``decel_mps2``"""
    LEFT = 3
    """change to the lane on the left (lane index + 1)"""
    RIGHT = 4
    """change to the lane on the right (lane index - 1)"""


N_PRIMITIVES = len(Primitive)
"""size of the action space and of every intent distribution"""

ACTIONS: tuple[str, ...] = tuple(p.name.lower() for p in Primitive)
"""the primitives' names by index: ("keep", "accelerate", "decelerate", "left", "right")"""
