"""User files as strict JSON: one error base, one validator set, bounded reads, atomic writes.

Every user file (rig, controller, trajectory, checkpoint, job) is read with
:func:`load_json_file` (size-bounded, the path in every message) and
:func:`strict_json_loads` (NaN/Infinity rejected, truncation named), and
written with :func:`atomic_write_text` (temp file in the same folder, then a
rename, so a crash never leaves half a file; :func:`atomic_path` does the same for
any writer: figures, Blender's exporters). Each file type has its own
error class derived from :class:`HierneatError`, so a caller can catch one
kind or all of them.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import json
import math
import os
from typing import Any, Callable, Iterator, Optional


class HierneatError(ValueError):
    """Bad user data (a file, a field, a setting); the message names where and what."""


#: What bad user data (HierneatError and any other ValueError) or the file system (OSError) raises:
#: its message is for the user. Anything else is a bug (a traceback for the console).
USER_ERRORS = (HierneatError, ValueError, OSError)


def is_int(value: Any) -> bool:
    """True for an int that is not a bool (JSON true/false are not numbers here)."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_finite(value: Any) -> bool:
    """True for an int or float that is finite and not a bool."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def finite(value: Any, what: str, error: type = HierneatError, *, positive: bool = False,
           nonneg: bool = False, allow_none: bool = False) -> Optional[float]:
    """``value`` as a finite float, or ``error`` naming ``what`` (and None if ``allow_none``)."""
    if allow_none and value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(f"{what} must be a number{' or null' if allow_none else ''}, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise error(f"{what} must be finite, got {value!r}")
    if positive and not v > 0:
        raise error(f"{what} must be positive, got {value!r}")
    if nonneg and v < 0:
        raise error(f"{what} must not be negative, got {value!r}")
    return v


def strict_json_loads(text: str, what: str = "file", error: type = HierneatError, *,
                      max_chars: Optional[int] = None) -> Any:
    """json.loads that rejects NaN/Infinity and texts over ``max_chars``, and names truncation."""
    if max_chars is not None and len(text) > max_chars:
        raise error(f"{what} is larger than {max_chars} bytes")

    def _reject(token: str) -> Any:
        raise ValueError(f"{token} is not allowed (numbers must be finite)")

    try:
        return json.loads(text, parse_constant=_reject)
    except json.JSONDecodeError as exc:
        if exc.pos >= len(text.rstrip()) - 1 or exc.msg.startswith("Unterminated string"):
            raise error(f"{what} JSON is truncated or incomplete (ends at line {exc.lineno})") from None
        raise error(f"{what} is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    except ValueError as exc:
        raise error(f"{what} JSON: {exc}") from None


def dumps_strict(obj: Any, **kw) -> str:
    """json.dumps that refuses NaN/Infinity (allow_nan=False)."""
    return json.dumps(obj, allow_nan=False, **kw)


def load_json_file(path: str, what: str, max_bytes: int, error: type, parse: Callable[[str], Any]) -> Any:
    """Read a user file of at most ``max_bytes`` and ``parse`` its text; every failure is an
    ``error`` whose message starts with the path (so nothing half-read is ever used)."""
    try:
        size = os.path.getsize(path)
    except OSError as exc:
        raise error(f"cannot read {what} {path!r}: {exc.strerror}") from None
    if size > max_bytes:
        raise error(f"{what} {path!r} is larger than {max_bytes} bytes")
    try:
        with open(path, "r", encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"cannot read {what} {path!r}: {exc}") from None
    try:
        return parse(text)
    except error as exc:
        raise error(f"{path}: {exc}") from None


@contextlib.contextmanager
def atomic_path(path: str, suffix: str = ".tmp") -> Iterator[str]:
    """A temporary path in ``path``'s folder (created) to write to: it replaces ``path`` by a
    rename when the block ends, and is removed if the block raises, so ``path`` is either the
    old file or the whole new one. ``suffix`` ends the temporary name (an exporter may want
    its extension)."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = os.path.join(folder, f".{os.path.basename(path)}.{os.getpid()}{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_text(path: str, text: str, durable: bool = True) -> None:
    """Write text to path via a temporary file in the same folder and a rename: a crash of this
    process leaves the whole new file or the old one. ``durable`` also flushes it to the disk
    before the rename (fsync), so that a power cut cannot leave it empty either; a file that is
    made again anyway can skip that (a new training job's inputs, written on Blender's main
    thread, where one fsync on a busy disk took 50 ms)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())


def check_format(data: Any, fmt: str, what: str, error: type = HierneatError) -> dict:
    """``data`` if it is a JSON object whose ``format`` is ``fmt``; else ``error``: "<what> must be a
    JSON object" or "unsupported <what> format 'x'; this version reads 'fmt'"."""
    if not isinstance(data, dict):
        raise error(f"{what} must be a JSON object")
    if data.get("format") != fmt:
        raise error(f"unsupported {what} format {data.get('format')!r}; this version reads {fmt!r}")
    return data


class JsonFile:
    """``from_dict`` / ``from_json`` / ``load`` / ``validate`` of a file type in one place.

    A subclass (a dataclass with ``to_dict``) sets ``_WHAT`` (its name in messages, e.g. "rig"),
    ``_MAX_BYTES``, ``_ERROR`` (its HierneatError subclass) and ``_parse`` (a staticmethod:
    validated dict -> instance, raising ``_ERROR`` naming the field and the problem)."""

    _WHAT: str = "file"
    _MAX_BYTES: int = 64 * 1024 * 1024
    _ERROR: type = HierneatError

    @staticmethod
    def _parse(data: Any):
        raise NotImplementedError

    @classmethod
    def from_dict(cls, data: Any):
        return cls._parse(data)

    @classmethod
    def from_json(cls, text: str):
        return cls._parse(strict_json_loads(text, cls._WHAT, cls._ERROR, max_chars=cls._MAX_BYTES))

    @classmethod
    def load(cls, path: str):
        return load_json_file(path, f"{cls._WHAT} file", cls._MAX_BYTES, cls._ERROR, cls.from_json)

    def validate(self):
        """Re-check an instance built in code; returns it."""
        self._parse(self.to_dict())
        return self


_SCALARS = (int, float, str, bool, type(None))


def plain(obj: Any) -> Any:
    """``dataclasses.asdict`` for the data written to JSON, without its per-value deep copies: a
    dataclass becomes a dict of its fields, lists and dicts are copied, a tuple of scalars (a
    vertex, a range) is kept as it is (immutable), and a dataclass's ``_JSON_ROWS`` fields (lists
    of rows of numbers, e.g. a mesh's vertices) are copied row by row unexamined. On a rig with a
    100 000-vertex mesh that is 0.1 s of Blender's main thread instead of 6 s."""
    t = type(obj)
    if t in _SCALARS:
        return obj
    if dataclasses.is_dataclass(t):
        rows = getattr(t, "_JSON_ROWS", ())        # fields that hold lists of rows of numbers (a mesh)
        return {f.name: [tuple(r) for r in getattr(obj, f.name)] if f.name in rows
                else plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if t is tuple:
        return obj if all(type(v) in _SCALARS for v in obj) else tuple(plain(v) for v in obj)
    if t is list:
        return [plain(v) for v in obj]
    if t is dict:
        return {plain(k): plain(v) for k, v in obj.items()}
    return copy.deepcopy(obj)


def rounded(obj: Any, digits: int) -> Any:
    """``obj`` (JSON-like) with every float rounded to ``digits`` decimals and -0.0 made 0.0."""
    if isinstance(obj, float):
        return round(obj, digits) + 0.0
    if isinstance(obj, dict):
        return {k: rounded(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [rounded(v, digits) for v in obj]
    return obj
