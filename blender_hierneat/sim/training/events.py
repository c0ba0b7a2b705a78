"""Job events: one JSON object a line, the one stream the panel, the CLI progress bar and the plots read.

Types: start, generation (module, generation, best, mean, species, evaluations,
seconds, elapsed), target_check (module, generation, met, figures, target,
generations_run, and choice "adds nothing" for the check of the module with every weight 0
at a cap whose target was missed), checkpoint (path), module_done (module, best, generations_run and,
when targets are checked, target_met, target (the bars; for survival also margin_se and trials),
figures, and kept when a missed target shipped an earlier check's choice or a module that adds
nothing), seed_weights (module, kind
"kinematic", connections set, and the reach prior's fit: fit_median_m, fit_max_m, targets),
done (controller), error (message), cancelled.
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import IO, Iterator, Optional

from neat.reporting import BaseReporter

EVENT_TYPES = ("start", "progress", "generation", "target_check", "checkpoint", "module_done", "done", "error", "cancelled",
               "evaluate", "seed_weights")


class EventLog:
    """Appends events to a JSON-lines file (flushed per line) and optionally draws a progress bar."""

    def __init__(self, path: Optional[str] = None, progress: Optional[bool] = None, stream: IO = sys.stderr):
        self.path = path
        self.fh = open(path, "a", encoding="utf-8") if path else None
        self.stream = stream
        self.progress = stream.isatty() if progress is None else progress
        self.t0 = time.monotonic()
        self.total_generations: dict[str, int] = {}

    def emit(self, type_: str, **fields) -> dict:
        if type_ not in EVENT_TYPES:
            raise ValueError(f"unknown event type {type_!r}")
        ev = {"type": type_, "time": round(time.time(), 3), "elapsed": round(time.monotonic() - self.t0, 3), **fields}
        line = json.dumps(ev, allow_nan=False, default=float)
        if self.fh:
            try:
                self.fh.write(line + "\n")
                self.fh.flush()
                os.fsync(self.fh.fileno())
            except OSError as exc:
                raise OSError(f"cannot write job events to {self.path}: {exc.strerror or exc}") from None
        self._show(ev)
        return ev

    def _show(self, ev: dict) -> None:
        if ev["type"] == "generation":
            total = ev.get("generations") or 0
            done = ev["generation"] + 1
            frac = done / total if total else 0.0
            bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
            text = (f"\r{ev['module']:>9} [{bar}] gen {done}/{total} best {ev['best']:.2f} "
                    f"mean {ev['mean']:.2f} species {ev['species']} {ev['elapsed']:.0f}s")
            if self.progress:
                self.stream.write(text)
                self.stream.flush()
        elif ev["type"] in ("module_done", "done", "error", "cancelled", "checkpoint") and self.progress:
            self.stream.write("\n" if ev["type"] == "module_done" else "")
            self.stream.flush()
        if ev["type"] == "module_done" and "target_met" in ev:
            self.stream.write(target_line(ev) + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.fh:
            self.fh.close()
            self.fh = None


class JobReporter(BaseReporter):
    """The one owner of a training job's events, from start to done (neat-python's reporter pattern).

    The Trainer attaches it to each module's evolution loop (``Evolution.add_reporter``), where
    neat's ``start_generation`` hook starts the generation's clock, and reports through the hooks
    below; ``Trainer.run_job`` ends the stream with done, cancelled or error. Nothing else writes
    job events: the CLI only prints."""

    def __init__(self, log: EventLog):
        self.log = log
        self._generation_t0: Optional[float] = None

    # neat's hook: called by the evolution loop before a generation is evaluated
    def start_generation(self, generation: int) -> None:
        self._generation_t0 = time.monotonic()

    def job_started(self, **fields) -> None:
        self.log.emit("start", **fields)

    def generation_done(self, row: dict, **fields) -> None:
        """``row``: the module's history row (module, generation, best, mean, species, ...)."""
        t0 = self._generation_t0
        self.log.emit("generation", **fields, seconds=round(time.monotonic() - t0, 3) if t0 else 0.0, **row)

    def target_checked(self, module: str, generation: int, check: dict, seconds: float = 0.0) -> None:
        """``seconds``: choosing the module's genome and validating it (training time, plotted)."""
        self.log.emit("target_check", module=module, generation=generation, seconds=round(seconds, 3), **check)

    def seed_weights_set(self, module: str, **fields) -> None:
        """A module's seed connections started from a prior (``TaskSettings.seed_weights``)."""
        self.log.emit("seed_weights", module=module, **fields)

    def checkpoint_written(self, path: str, module: str) -> None:
        self.log.emit("checkpoint", path=path, module=module)

    def module_done(self, **fields) -> None:
        self.log.emit("module_done", **fields)

    def job_done(self, controller: str, modules: list) -> None:
        self.log.emit("done", controller=controller, modules=modules)

    def job_cancelled(self, controller: Optional[str], modules: list) -> None:
        self.log.emit("cancelled", controller=controller, modules=modules)

    def job_failed(self, error) -> None:
        """An ``error`` event for a message or an exception (an OSError or ValueError is the user's
        one line; any other exception is named), if the stream can still be written."""
        if isinstance(error, BaseException):
            error = str(error) if isinstance(error, (OSError, ValueError)) else f"{type(error).__name__}: {error}"
        try:
            self.log.emit("error", message=error)
        except OSError:
            pass


def target_line(ev: dict) -> str:
    """One line for a module_done event: "standing: target met at generation 17 (standing_survival 0.95 >= 0.9)"."""
    from ..control.playback import reaching_standing_floor

    figs, target = ev.get("figures") or {}, ev.get("target") or {}
    parts = []
    for k, v in target.items():
        if k in ("margin_se", "trials"):
            continue
        op = ">=" if k == "standing_survival" else "<="
        spare = ""
        # a reaching target's "still stands" has no margin (standing's own check had it)
        if k in ("standing_survival", "reach_error_m") and target.get("margin_se") and not (
                k == "standing_survival" and "reach_error_m" in target):
            spare = f" {'+' if k == 'standing_survival' else '-'} {target['margin_se']:g} s.e."
        if k not in figs:      # e.g. reaching's standing episodes, skipped while the reach misses
            parts.append(f"{k} not measured (target {op} {v}{spare})")
        elif k == "standing_survival" and "reach_error_m" in target and "trials" in target:
            # reaching, where the modules below stand under the target plus one episode (playback.target_met)
            floor = reaching_standing_floor(v, figs.get("below_only_standing_survival"), target["trials"])
            parts.append(f"{k} {figs[k]} {op} {floor:g}" + ("" if floor == v else
                         " (no worse than the modules before it alone, less one episode)"))
        elif (k == "standing_survival" and "reach_error_m" in target
              and figs.get("below_only_standing_survival", v) < v):
            # the same, from an event written before events carried the trials: the floor is not known
            parts.append(f"{k} {figs[k]} {op} {v} or no worse than the modules before it alone, less one episode")
        else:
            parts.append(f"{k} {figs[k]} {op} {v}{spare}")
    if "standing_survival" in target and "pd_only_standing_survival" in figs:
        parts.append(f"PD alone {figs['pd_only_standing_survival']}")
    if "standing_survival" in target and "below_only_standing_survival" in figs:
        parts.append(f"modules before it alone {figs['below_only_standing_survival']}")
    verdict = "target met at generation" if ev.get("target_met") else "target NOT met in"
    n = ev.get("generations_run")
    kept = ev.get("kept") or {}
    if kept.get("choice") == "best check":
        parts.append(f"kept generation {kept.get('generation')}'s choice, the best of its checks")
    elif kept.get("choice") == "adds nothing":
        parts.append("its trained choices did worse than the modules before it alone: it ships adding nothing")
    return f"{ev['module']}: {verdict} {n}{'' if ev.get('target_met') else ' generations'} ({', '.join(parts)})"


def target_summary(ev: dict) -> str:
    """A module_done event's verdict in a few words, for the panel: "target met at generation 10",
    "target missed in 50 generations; kept generation 35's choice" or "...; adds nothing"."""
    n = ev.get("generations_run")
    if ev.get("target_met"):
        text = f"target met at generation {n}"
    else:
        text = f"target missed in {n} generations"
    kept = ev.get("kept") or {}
    if kept.get("choice") == "best check":
        text += f"; kept generation {kept.get('generation')}'s choice"
    elif kept.get("choice") == "adds nothing":
        text += "; it adds nothing (the modules before it did better alone)"
    return text


def read_events(path: str, offset: int = 0) -> tuple[list[dict], int]:
    """Events from byte ``offset`` on, and the offset after the last complete line
    (a half-written last line is left for the next call)."""
    events = []
    with open(path, "rb") as fh:
        fh.seek(offset)
        data = fh.read()
    end = data.rfind(b"\n")
    if end < 0:
        return [], offset
    for raw in data[: end + 1].splitlines():
        if raw.strip():
            try:
                events.append(json.loads(raw))
            except json.JSONDecodeError:
                continue
    return events, offset + end + 1


def iter_events(path: str) -> Iterator[dict]:
    events, _ = read_events(path)
    yield from events
