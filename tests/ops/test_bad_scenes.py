"""The bad-input corpus, Blender half: scenes a user may have, through headless.py (the same
operators as the panel). Each case builds the scene with bpy (from PyPI), runs ``headless.main``
in this process and asserts: exit code 1, exactly one line ``headless: error: ...`` naming the
armature/bone/mesh/file and the problem, no traceback, nothing written to the output folder, and
no action baked (the CLI half: tests/test_bad_inputs.py)."""

import importlib.util
import json
import os
import subprocess
import sys

import pytest

from ops_helpers import BIPED, BPY_REASON, ROOT, make_armature, skin_mesh

bpy = pytest.importorskip("bpy", reason=BPY_REASON)
from ops_helpers import addon, fresh_blender_file  # noqa: E402,F401 - fixtures

from blender_hierneat.sim.rig.files import default_controller  # noqa: E402

_spec = importlib.util.spec_from_file_location("headless_corpus", os.path.join(ROOT, "blender_hierneat", "headless.py"))
headless = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(headless)


def _skinned(bones):
    def build(tmp):
        skin_mesh(make_armature(bones), bones)
    return build


def _biped(tmp):
    _skinned(BIPED)(tmp)


def _quadruped():
    bones = {"hips": (None, (0, 0.3, 0.6), (0, 0.1, 0.6)), "spine": ("hips", (0, 0.1, 0.6), (0, -0.3, 0.6)),
             "head": ("spine", (0, -0.3, 0.6), (0, -0.5, 0.8))}
    for side, x in (("L", 0.12), ("R", -0.12)):
        for end, y, parent in (("front", -0.3, "spine"), ("back", 0.3, "hips")):
            bones[f"thigh_{end}.{side}"] = (parent, (x, y, 0.6), (x, y, 0.3))
            bones[f"shin_{end}.{side}"] = (f"thigh_{end}.{side}", (x, y, 0.3), (x, y, 0.05))
            bones[f"foot_{end}.{side}"] = (f"shin_{end}.{side}", (x, y, 0.05), (x, y - 0.08, 0.0))
    return bones


def _with_tail(n):
    """The biped with a tail of ``n`` bones, each with geometry (so each would be a body)."""
    bones, parent = dict(BIPED), "hips"
    for i in range(n):
        bones[f"tail{i}"] = (parent, (0, 0.1 + 0.01 * i, 1.0), (0, 0.11 + 0.01 * i, 1.0))
        parent = f"tail{i}"
    return bones


def _edit_bone(name, fn):
    def build(tmp):
        arm = make_armature()
        skin_mesh(arm)
        bpy.context.view_layer.objects.active = arm
        bpy.ops.object.mode_set(mode="EDIT")
        fn(arm.data.edit_bones[name])
        bpy.ops.object.mode_set(mode="OBJECT")
    return build


def _zero_length(eb):
    eb.tail = eb.head.copy()           # Blender keeps it a few micrometres long


def _nan_head(eb):
    eb.head = (float("nan"), 0.0, 1.0)


def _nan_vertices(tmp):
    _biped(tmp)
    bpy.data.objects["Body"].data.vertices[5].co = (float("nan"), 0.0, 0.0)


def _mirrored(tmp):
    _biped(tmp)
    bpy.data.objects["Armature"].scale = (-1.0, 1.0, 1.0)


def _linked_humanoid(tmp):
    """The default humanoid linked (not appended, no override) from another .blend."""
    lib = str(tmp / "library.blend")
    code = ("import bpy, sys; sys.path.insert(0, sys.argv[2]); import blender_hierneat; "
            "bpy.ops.wm.read_homefile(use_empty=True); blender_hierneat.register(); "
            "bpy.ops.hierneat.add_humanoid(); bpy.ops.wm.save_as_mainfile(filepath=sys.argv[1])")
    subprocess.run([sys.executable, "-c", code, lib, ROOT], check=True, capture_output=True, timeout=120)
    with bpy.data.libraries.load(lib, link=True) as (src, dst):
        dst.objects = list(src.objects)
    for obj in dst.objects:
        bpy.context.scene.collection.objects.link(obj)


def _humanoid(tmp):
    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}


def _trajectory(tmp, edit=None):
    """A short trajectory of the shipped controller (``sim play``), optionally edited."""
    path = tmp / "in" / "trajectory.json"
    subprocess.run([sys.executable, "-m", "blender_hierneat.sim", "play", "--controller", default_controller(),
                    "--seconds", "0.3", "--out", str(path)], cwd=ROOT, check=True, capture_output=True, timeout=120)
    if edit:
        d = json.loads(path.read_text())
        edit(d)
        path.write_text(json.dumps(d))
    return str(path)


def _nonunit(d):
    d["rotations"]["pelvis"][3] = [2.0, 0.0, 0.0, 0.0]


def _trajectory_file(edit=None):
    return lambda tmp: _trajectory(tmp, edit)


RIG_OUT = ["--export-rig", "OUT/rig.json"]
BAKE = ["--bake", "--frames", "1", "10", "--save", "OUT/scene.blend"]

# case: (build the scene(tmp), make an input file(tmp) -> path or None, headless args, [fragments of the line])
SCENES = {
    "quadruped (roles missing)": (_skinned(_quadruped()), None, RIG_OUT,
                                  ["4 bones read as feet", "'foot_front.L'", "quadruped"]),
    "armature without legs": (_skinned({k: v for k, v in BIPED.items()
                                        if not k.startswith(("thigh", "shin", "foot", "toe"))}), None, RIG_OUT,
                              ["could not guess role(s) left_foot, right_foot", "no bone reads as a leg"]),
    "one-bone armature": (lambda tmp: make_armature({"root": (None, (0, 0, 1), (0, 0, 1.2))}), None, RIG_OUT,
                          ["armature 'Armature' has one bone ('root')"]),
    "armature without meshes": (lambda tmp: make_armature(), None, RIG_OUT,
                                ["armature 'Armature' has no geometry", "parent meshes to its bones"]),
    "300+ bones": (_skinned(_with_tail(310)), None, RIG_OUT,
                   ["armature 'Armature': 324 bones would become bodies, more than 100", "'tail86'"]),
    "zero-length bone": (_edit_bone("hand.R", _zero_length), None, RIG_OUT, ["bone 'hand.R' has zero length"]),
    "NaN bone": (_edit_bone("hand.R", _nan_head), None, RIG_OUT,
                 ["armature 'Armature', bone 'hand.R'", "not a finite number"]),
    "mesh with NaN vertices": (_nan_vertices, None, RIG_OUT, ["mesh 'Body': vertex 5 is not a finite number",
                                                              "weighted to bone"]),
    "mirrored armature": (_mirrored, None, RIG_OUT, ["armature 'Armature'", "mirrored (negative scale)"]),
    "linked (library) armature, bake": (_linked_humanoid, lambda tmp: default_controller(),
                                        ["--controller", "INPUT", *BAKE],
                                        ["armature 'humanoid16' is linked from", "library.blend",
                                         "would not be saved"]),
    "controller from another rig": (_biped, lambda tmp: default_controller(), ["--controller", "INPUT", *BAKE],
                                    ["armature 'Armature' has no bone(s) pelvis, abdomen", "controller",
                                     "'humanoid16'", "15 of its 16 bones are missing"]),
    "trajectory whose bones are not the armature's": (_biped, _trajectory_file(), ["--trajectory", "INPUT", *BAKE],
                                                      ["armature 'Armature' has no bone(s) pelvis",
                                                       "the trajectory"]),
    "trajectory with a non-unit quaternion": (_humanoid, _trajectory_file(_nonunit), ["--trajectory", "INPUT", *BAKE],
                                              ["trajectory.json", "rotations['pelvis'] frame 3",
                                               "not a unit quaternion"]),
    "trajectory of 300 MB": (_humanoid, lambda tmp: _sparse(tmp / "in" / "big.json"),
                             ["--trajectory", "INPUT", *BAKE], ["big.json", "larger than"]),
    "settings file with NaN (headless --train)": (_humanoid, lambda tmp: _text(tmp / "in" / "s.json",
                                                                             '{"population": NaN}'),
                                                  ["--train", "--settings", "INPUT", "--jobs-dir", "OUT/jobs"],
                                                  ["s.json", "NaN is not allowed"]),
    "rig file of another format (--add-humanoid --rig-file)": (
        lambda tmp: None, lambda tmp: _text(tmp / "in" / "rig.json", '{"format": "hierneat-rig/9", "bodies": []}'),
        ["--add-humanoid", "--rig-file", "INPUT", *RIG_OUT], ["rig.json", "unsupported rig format 'hierneat-rig/9'"]),
    "--export-rig to a .txt": (_humanoid, None, ["--export-rig", "OUT/rig.txt"], ["must end in .json", ".xml"]),
}


def _sparse(path):
    path.write_text('{"format": ')
    os.truncate(path, 300 * 1024 * 1024)
    return str(path)


def _text(path, text):
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("case", list(SCENES))
def test_bad_scene(case, tmp_path, capsys):
    build, make_input, argv, expected = SCENES[case]
    (tmp_path / "in").mkdir()
    out = tmp_path / "out"
    build(tmp_path)
    source = make_input(tmp_path) if make_input else None
    capsys.readouterr()
    args = [str(a).replace("INPUT", str(source)).replace("OUT", str(out)) for a in argv]
    code = headless.main(["headless.py", *args])
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.startswith("headless: error:")]
    assert code == 1, err[-2000:]
    assert len(lines) == 1 and "Traceback" not in err, err[-2000:]
    for fragment in expected:
        assert fragment in lines[0], (fragment, lines[0])
    assert not out.exists() or not any(out.rglob("*")), sorted(out.rglob("*"))       # nothing written
    assert not [a.name for a in bpy.data.actions if a.name.endswith("_hierneat")]        # nothing baked


def test_a_linked_armature_is_read_but_not_baked(tmp_path, capsys):
    """Reading a linked armature is fine (its rig exports); only baking onto it is refused (above)."""
    (tmp_path / "in").mkdir()
    _linked_humanoid(tmp_path)
    code = headless.main(["headless.py", "--armature", "humanoid16", "--export-rig", str(tmp_path / "rig.json")])
    assert code == 0, capsys.readouterr().err[-2000:]
    from blender_hierneat.sim.rig.spec import RigSpec

    assert len(RigSpec.load(str(tmp_path / "rig.json")).bodies) == 16
