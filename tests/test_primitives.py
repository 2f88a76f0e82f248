"""The motion primitives (uamp/primitives.py; docs/design.md, 'Actions'): one enum, in
the paper's order, that every layer can import."""

from __future__ import annotations

import ast
from pathlib import Path

import uamp.primitives
from uamp.config import ACTIONS as CONFIG_ACTIONS
from uamp.primitives import ACTIONS, N_PRIMITIVES, Primitive


def test_primitives_are_the_papers_five_in_order() -> None:
    assert [(p.name, int(p)) for p in Primitive] == [
        ("KEEP", 0), ("ACCELERATE", 1), ("DECELERATE", 2), ("LEFT", 3), ("RIGHT", 4)]
    assert N_PRIMITIVES == 5
    assert ACTIONS == ("keep", "accelerate", "decelerate", "left", "right")
    assert all(ACTIONS[p] == p.name.lower() for p in Primitive)


def test_config_actions_are_the_enums() -> None:
    assert CONFIG_ACTIONS == ACTIONS


def test_primitives_import_nothing_from_uamp() -> None:
    tree = ast.parse(Path(uamp.primitives.__file__).read_text())
    imported = [alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names]
    imported += [node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
    assert not [name for name in imported if name.split(".")[0] == "uamp"], imported
