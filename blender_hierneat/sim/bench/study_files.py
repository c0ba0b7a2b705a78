"""The raw-figures JSON of a study script (benchmarks/*.py): read for ``--from-json``, written
with the markdown it renders (paper_study.py folds that markdown into docs/paper.md)."""

from __future__ import annotations

import json
from typing import Callable

from ..util.jsonio import atomic_write_text


def load_raw(path: str) -> dict:
    """A study's saved raw figures."""
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def write_raw(path: str, raw: dict, markdown: Callable[[dict], list], *, echo: bool = True) -> None:
    """Render ``raw["markdown"]``, write ``raw`` to ``path`` (write then rename), print the markdown."""
    raw["markdown"] = markdown(raw)
    atomic_write_text(path, json.dumps(raw, indent=1) + "\n")
    if echo:
        print("\n".join(raw["markdown"]))
