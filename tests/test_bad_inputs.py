"""The bad-input corpus, command-line half (Blender scenes: tests/ops/test_bad_scenes.py).

Each case runs the user's command (``python -m blender_hierneat.sim ...``, through ``cli.main``)
on one bad file or flag and asserts what the user must see: exit code 2, exactly one line
``error: ...`` on stderr naming the file (or flag, field, bone) and the problem, no traceback,
and nothing written: the output folder stays empty (no controller, events, checkpoint, model).
"""

import json
import os
import shutil

import pytest

from blender_hierneat.sim import cli
from blender_hierneat.sim.rig.files import default_controller, find_rig
from blender_hierneat.sim.rig.spec import RigSpec
from blender_hierneat.sim.training.settings import merge_settings
from blender_hierneat.sim.training.trainer import Trainer

RIG = find_rig()
CONTROLLER = default_controller()
BIG = 300 * 1024 * 1024          # the 300 MB file: sparse (truncate), so it costs no disk and no time
TINY = {"final_candidates": 1, "final_episodes": 1, "stop_at_targets": False}


@pytest.fixture(scope="module")
def checkpoint_dir(tmp_path_factory):
    """A real checkpoint: one posing generation, population 8, of the default rig."""
    d = tmp_path_factory.mktemp("ck")
    settings = merge_settings({"modules": ["posing"], "population": 8, "generations": {"posing": 1}, **TINY})
    Trainer(RigSpec.load(RIG), settings, workers=1, checkpoint_dir=str(d)).run()
    return d


def _json(path):
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def _edit(src, dst, fn):
    d = _json(src)
    fn(d)
    with open(dst, "w", encoding="utf-8") as fh:
        json.dump(d, fh)
    return str(dst)


def _text(dst, text):
    with open(dst, "w", encoding="utf-8") as fh:
        fh.write(text)
    return str(dst)


def _sparse(dst, head='{"format": '):
    with open(dst, "w", encoding="utf-8") as fh:
        fh.write(head)
    os.truncate(dst, BIG)
    return str(dst)


def _genome(d):
    return d["modules"][-1]["genome"]


def _cycle(d):
    g = _genome(d)
    g["nodes"] += [{**g["nodes"][0], "key": k, "activation": "tanh"} for k in (5000, 5001)]
    g["connections"] += [{"in": 5000, "out": 5001, "weight": 1.0, "enabled": True, "innovation": 90001},
                         {"in": 5001, "out": 5000, "weight": 1.0, "enabled": True, "innovation": 90002},
                         {"in": 5001, "out": 0, "weight": 1.0, "enabled": True, "innovation": 90003}]


def _rig_edit(fn):
    return lambda inp, ck: _edit(RIG, inp / "rig.json", fn)


def _ctl_edit(fn):
    return lambda inp, ck: _edit(CONTROLLER, inp / "controller.json", fn)


def _ck_copy(fn=None, text=None):
    def make(inp, ck):
        dst = inp / "ck"
        shutil.copytree(ck, dst)
        if text is not None:
            _text(dst / "checkpoint.json", text(open(ck / "checkpoint.json").read()))
        if fn is not None:
            _edit(ck / "checkpoint.json", dst / "checkpoint.json", fn)
        return str(dst)
    return make


def _train(*extra):
    """train on the default rig with the checkpoint fixture's settings (TINY, a later --settings wins);
    OUT is the output folder."""
    return ["train", "--modules", "posing", "--population", "8", "--generations", "1", "--workers", "1",
            "--settings", "TINY", "--out", "OUT/c.json", "--events", "OUT/ev.jsonl", "--quiet", *extra]


# case: (make input(inp folder, checkpoint fixture) -> path or None, argv with INPUT/OUT, [expected fragments])
CASES = {
    # ---- rigs
    "rig: truncated JSON": (lambda inp, ck: _text(inp / "rig.json", open(RIG).read()[:2000]),
                            ["mjcf", "--rig", "INPUT", "--out", "OUT/m.xml"], ["rig.json", "truncated"]),
    "rig: NaN": (lambda inp, ck: _text(inp / "rig.json", open(RIG).read().replace('"mass": 9.94',
                                                                                    '"mass": NaN', 1)),
                 ["mjcf", "--rig", "INPUT", "--out", "OUT/m.xml"], ["rig.json", "NaN is not allowed"]),
    "rig: another format version": (_rig_edit(lambda d: d.__setitem__("format", "hierneat-rig/2")),
                                    ["mjcf", "--rig", "INPUT", "--out", "OUT/m.xml"],
                                    ["rig.json", "unsupported rig format 'hierneat-rig/2'"]),
    "rig: unknown parent": (_rig_edit(lambda d: d["bodies"][3].__setitem__("parent", "tail")),
                            ["mjcf", "--rig", "INPUT", "--out", "OUT/m.xml"], ["rig.json", "unknown parent 'tail'"]),
    "rig: 300 MB": (lambda inp, ck: _sparse(inp / "rig.json"), ["train", "--rig", "INPUT", "--out", "OUT/c.json"],
                    ["rig.json", "larger than"]),
    "rig: missing file": (lambda inp, ck: str(inp / "nope.json"), ["mjcf", "--rig", "INPUT", "--out", "OUT/m.xml"],
                          ["nope.json"]),
    # ---- controllers
    "controller: another format version": (_ctl_edit(lambda d: d.__setitem__("format", "hierneat-controller/2")),
                                           ["evaluate", "--controller", "INPUT", "--out", "OUT/e.json"],
                                           ["controller.json", "unsupported controller format"]),
    "controller: NaN weight": (lambda inp, ck: _text(inp / "controller.json", open(CONTROLLER).read().replace(
                                   '"weight": ', '"weight": NaN, "w": ', 1)),
                               ["play", "--controller", "INPUT", "--out", "OUT/t.json"],
                               ["controller.json", "NaN is not allowed"]),
    "controller: truncated": (lambda inp, ck: _text(inp / "controller.json", open(CONTROLLER).read()[:5000]),
                              ["play", "--controller", "INPUT", "--out", "OUT/t.json"], ["controller.json", "JSON"]),
    "controller: cyclic genome": (_ctl_edit(_cycle), ["evaluate", "--controller", "INPUT"],
                                  ["controller.json", "cycle"]),
    "controller: unknown activation": (_ctl_edit(lambda d: _genome(d)["nodes"].append(
                                           {**_genome(d)["nodes"][0], "key": 9999, "activation": "wobble"})),
                                       ["evaluate", "--controller", "INPUT"], ["controller.json", "wobble"]),
    "controller: its rig edited (model hash)": (_ctl_edit(lambda d: d["rig"]["bodies"][2].__setitem__(
                                                    "mass", d["rig"]["bodies"][2].get("mass", 1.0) * 2)),
                                                ["play", "--controller", "INPUT", "--out", "OUT/t.json"],
                                                ["controller.json", "differs from the one it was trained on"]),
    "controller: 300 MB": (lambda inp, ck: _sparse(inp / "controller.json"),
                           ["evaluate", "--controller", "INPUT"], ["controller.json", "larger than"]),
    "controller: module not in it": (lambda inp, ck: CONTROLLER,
                                     ["evaluate", "--controller", "INPUT", "--modules", "posing,flying"],
                                     ["unknown module(s) ['flying']"]),
    # ---- checkpoints (train --resume DIR)
    "checkpoint: another format version": (_ck_copy(lambda d: d.__setitem__("format", "hierneat-checkpoint/0")),
                                           _train("--resume", "INPUT"),
                                           ["checkpoint.json", "not a hierneat-checkpoint/1 file", "checkpoint/0"]),
    "checkpoint: truncated": (_ck_copy(text=lambda t: t[: len(t) // 2]), _train("--resume", "INPUT"),
                              ["checkpoint.json", "JSON"]),
    "checkpoint: another rig": (_ck_copy(), _train("--resume", "INPUT", "--rig", find_rig("humanoid_large.json")),
                                ["checkpoint.json", "made with another rig than 'humanoid_large'"]),
    "checkpoint: part missing": (_ck_copy(lambda d: d.pop("frozen")), _train("--resume", "INPUT"),
                                 ["checkpoint.json", "damaged checkpoint", "frozen"]),
    "checkpoint: 300 MB": (lambda inp, ck: (os.makedirs(inp / "ck"), _sparse(inp / "ck" / "checkpoint.json"),
                                            str(inp / "ck"))[-1],
                           _train("--resume", "INPUT"), ["checkpoint.json", "larger than"]),
    "checkpoint: other population": (_ck_copy(), _train("--resume", "INPUT", "--population", "12"),
                                     ["checkpoint.json", "other settings", "population 8 vs 12"]),
    # ---- settings files
    "settings: NaN": (lambda inp, ck: _text(inp / "s.json", '{"tasks": {"posing": {"seconds": NaN}}}'),
                      _train("--settings", "INPUT"), ["s.json", "NaN is not allowed"]),
    "settings: unknown key": (lambda inp, ck: _text(inp / "s.json", '{"tasks": {"posing": {"wieghts": {}}}}'),
                              _train("--settings", "INPUT"), ["s.json", "tasks.posing.wieghts: unknown key"]),
    "settings: wrong type": (lambda inp, ck: _text(inp / "s.json", '{"generations": {"posing": "many"}}'),
                             _train("--settings", "INPUT"), ["s.json", "generations.posing", "whole number"]),
    "settings: not an object": (lambda inp, ck: _text(inp / "s.json", '[1, 2]'), _train("--settings", "INPUT"),
                                ["s.json", "must be a JSON object"]),
    "settings: 300 MB": (lambda inp, ck: _sparse(inp / "s.json"), _train("--settings", "INPUT"),
                         ["s.json", "larger than"]),
    # ---- flags
    "flag: --seed abc": (None, _train("--seed", "abc"), ["--seed", "seed must be a whole number, got 'abc'"]),
    "flag: --population 2": (None, _train("--population", "2"), ["argument --population", ">= 4, got 2"]),
    "flag: --modules posing,flying": (None, _train("--modules", "posing,flying"), ["unknown module 'flying'"]),
    "flag: --generations 0": (None, _train("--generations", "0"), ["--generations", "expected a number >= 1"]),
    "flag: --address without ray": (None, _train("--address", "10.0.0.1:6379"), ["--address needs --backend ray"]),
    "flag: --workers -3": (None, _train("--workers", "-3"), ["argument --workers", ">= 0, got -3"]),
    "flag: play --fps 0": (lambda inp, ck: CONTROLLER, ["play", "--controller", "INPUT", "--fps", "0",
                                                        "--out", "OUT/t.json"], ["--fps", "positive", "got '0'"]),
    "flag: play --seconds nan": (lambda inp, ck: CONTROLLER, ["play", "--controller", "INPUT", "--seconds", "nan",
                                                              "--out", "OUT/t.json"], ["--seconds", "positive"]),
    "flag: simulate --seconds -5": (None, ["simulate", "--seconds", "-5"], ["--seconds", "positive", "got '-5'"]),
    "flag: bench-raw --batch 0": (None, ["bench-raw", "--batch", "0"], ["--batch", "expected a number >= 1"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input(case, tmp_path, checkpoint_dir, capsys):
    make, argv, expected = CASES[case]
    inp, out = tmp_path / "in", tmp_path / "out"
    inp.mkdir()
    source = make(inp, checkpoint_dir) if make else None
    before = {p: os.stat(p).st_mtime_ns for p in map(str, inp.rglob("*"))}
    tiny = tmp_path / "tiny.json"
    tiny.write_text(json.dumps(TINY))
    args = [a.replace("INPUT", str(source)).replace("OUT", str(out)).replace("TINY", str(tiny)) for a in argv]
    try:
        code = cli.main(args)
    except SystemExit as exc:             # argparse's own refusal of a flag
        code = exc.code
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.strip()]
    assert code == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err and lines[0].count("error:") == 1
    for fragment in expected:
        assert fragment in lines[0], (fragment, lines[0])
    assert not out.exists() or not any(out.iterdir()), list(out.iterdir())     # nothing written
    assert {p: os.stat(p).st_mtime_ns for p in map(str, inp.rglob("*"))} == before   # inputs untouched
