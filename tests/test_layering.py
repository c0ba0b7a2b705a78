"""The sub-packages of blender_hierneat.sim depend on each other one way only.

    util  <-  rig  <-  physics  <-  control  <-  training  <-  bench, cli
    util  <-  neat  <-  control

A module may import from its own sub-package and from those listed as below it;
an import that runs upward (or sideways between physics and neat) fails here,
naming the file and the line."""

import ast
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIM = os.path.join(ROOT, "blender_hierneat", "sim")

ALLOWED = {
    "util": set(),
    "rig": {"util"},
    "physics": {"util", "rig"},
    "neat": {"util"},
    "control": {"util", "rig", "physics", "neat"},
    "training": {"util", "rig", "physics", "neat", "control"},
    "bench": {"util", "rig", "physics", "neat", "control", "training"},
    "cli": {"util", "rig", "physics", "neat", "control", "training", "bench"},
    "__main__": {"cli"},
    "__init__": set(),
}


def _sim_modules():
    for folder, dirs, files in os.walk(SIM):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        for name in files:
            if name.endswith(".py"):
                yield os.path.join(folder, name)


def _layer(path: str) -> str:
    rel = os.path.relpath(path, SIM).split(os.sep)
    return rel[0] if len(rel) > 1 else rel[0][:-3]


def _imported_layers(path: str):
    """(line, layer) for every import of another part of blender_hierneat.sim in the file."""
    rel = os.path.relpath(path, SIM).split(os.sep)
    here = rel[:-1]                      # the sub-package path of this module, within sim
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - (node.level - 1)] if node.level - 1 <= len(here) else None
                if base is None:
                    yield node.lineno, "<above sim>"
                    continue
                target = base + (node.module.split(".") if node.module else [])
                names = [a.name for a in node.names] if not node.module else []
            elif node.module and node.module.startswith("blender_hierneat.sim"):
                target = node.module.split(".")[2:]
                names = []
            elif node.module and node.module.startswith("blender_hierneat"):
                yield node.lineno, node.module
                continue
            else:
                continue
            if target:
                yield node.lineno, target[0]
            else:                        # "from . import x" at sim's top
                for n in names:
                    yield node.lineno, n
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("blender_hierneat"):
                    parts = a.name.split(".")
                    yield node.lineno, parts[2] if len(parts) > 2 and parts[1] == "sim" else a.name


def test_every_module_has_a_layer():
    layers = {_layer(p) for p in _sim_modules()}
    assert layers <= set(ALLOWED), sorted(layers - set(ALLOWED))
    assert {"rig", "physics", "neat", "control", "training"} <= layers


@pytest.mark.parametrize("path", sorted(_sim_modules()), ids=lambda p: os.path.relpath(p, SIM))
def test_imports_run_one_way(path):
    mine = _layer(path)
    bad = []
    for line, layer in _imported_layers(path):
        if layer == mine:
            continue
        if layer not in ALLOWED[mine]:
            bad.append(f"{os.path.relpath(path, ROOT)}:{line} ({mine}) imports {layer}")
    assert not bad, "\n".join(bad)
