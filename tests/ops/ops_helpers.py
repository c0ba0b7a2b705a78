"""Shared paths, fixtures and small builders for the tests in tests/ops (imported as a plain module).

Modules that need Blender start with ``bpy = pytest.importorskip("bpy", reason=BPY_REASON)``
(so they skip, with that reason, only where bpy cannot be imported; CI installs
bpy==5.0.1) and then ``from ops_helpers import addon, fresh_blender_file``:
every test starts from an empty factory-startup file with the add-on registered.
(No conftest.py here: tests/conftest.py is imported as ``conftest`` by other tests.)
"""

from __future__ import annotations

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
DEFAULT_RIG = os.path.join(ROOT, "blender_hierneat", "rigs", "humanoid16.json")
BPY_REASON = "bpy is not importable here (install it: pip install bpy==5.0.1)"


@pytest.fixture(scope="session")
def addon():
    """The add-on, registered for the session (idempotent: several modules import this fixture)."""
    bpy = pytest.importorskip("bpy", reason=BPY_REASON)
    import blender_hierneat

    if not hasattr(bpy.types.Scene, "hierneat"):
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        blender_hierneat.register()
    yield blender_hierneat
    if hasattr(bpy.types.Scene, "hierneat"):
        blender_hierneat.unregister()


@pytest.fixture(autouse=True)
def fresh_blender_file(addon):
    """An empty factory-startup file before each test, with the add-on registered."""
    import bpy

    if not hasattr(bpy.types.Scene, "hierneat"):
        addon.register()
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    yield


# ---------------------------------------------------------------- a small rig
if os.path.join(ROOT, "tests") not in sys.path:
    sys.path.insert(0, os.path.join(ROOT, "tests"))
from biped import BIPED  # noqa: E402  (tests/biped.py: the one copy)


def bone_rot(head, tail):
    """The bone frame used for BIPED bones (roll: Z forward for vertical bones, up otherwise)."""
    import numpy as np

    from blender_hierneat.sim.rig.build import bone_frame

    d = np.subtract(tail, head)
    up = (0, -1, 0) if abs(d[2]) > 0.5 * np.linalg.norm(d) else (0, 0, 1)
    return bone_frame(head, tail, up)


def box_around(head, tail, rot, r=0.04):
    """8 corners of a box around a bone, world space, and its 12 triangles."""
    import numpy as np

    length = float(np.linalg.norm(np.subtract(tail, head)))
    local = np.array([(x, y, z) for x in (-r, r) for y in (0.0, length) for z in (-r, r)])
    faces = np.array([(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
                      (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)])
    return np.asarray(head, float) + local @ rot.T, faces


def small_spec(meshless=("head",)):
    """A RigSpec of BIPED through rig.build.build_rigspec (the one path every rig takes); ``meshless`` bodies
    have no mesh and get its fallback capsule."""
    import numpy as np

    from blender_hierneat.sim.rig.spec import Roles
    from blender_hierneat.sim.rig.build import BoneInput, DofInput, build_rigspec

    bones = []
    for name, (parent, head, tail) in BIPED.items():
        rot = bone_rot(head, tail)
        verts, faces = box_around(head, tail, rot)
        if name in meshless:
            verts, faces = np.zeros((0, 3)), None
        one = name.startswith(("shin", "forearm", "toe"))
        dofs = [] if parent is None else (
            [DofInput(f"{name}_x", (1, 0, 0), (-1.0, 0.5))] if one else
            [DofInput(f"{name}_{a}", ax, (-0.5, 0.5)) for a, ax in (("x", (1, 0, 0)), ("y", (0, 1, 0)),
                                                                   ("z", (0, 0, 1)))])
        bones.append(BoneInput(name=name, parent=parent, pos=tuple(head), rot=rot,
                               length=float(np.linalg.norm(np.subtract(tail, head))), vertices=verts,
                               faces=faces, dofs=dofs, kind="generic"))
    roles = Roles(pelvis="hips", head="head", left_foot="foot.L", right_foot="foot.R", left_toes="toe.L",
                  right_toes="toe.R", right_hand="hand.R", right_shoulder="upper_arm.R")
    return build_rigspec(bones, roles, name="small", total_mass=60.0, hand_site=(0, 0.05, 0))


def assert_same_spec(a, b, tol=1e-5):
    """Two RigSpecs describe the same character (frames, DoFs, colliders, masses, meshes) to ``tol``."""
    import numpy as np

    def same_quat(p, q):
        return min(np.abs(np.subtract(p, q)).max(), np.abs(np.add(p, q)).max()) < tol

    assert a.name == b.name and a.roles == b.roles
    assert np.allclose(a.hand_site, b.hand_site, atol=tol)
    assert [x.name for x in a.bodies] == [x.name for x in b.bodies]
    for x, y in zip(a.bodies, b.bodies):
        assert (x.parent, x.bone) == (y.parent, y.bone), x.name
        assert np.allclose(x.pos, y.pos, atol=tol), (x.name, x.pos, y.pos)
        assert same_quat(x.quat, y.quat), (x.name, x.quat, y.quat)
        assert abs(x.length - y.length) < tol and abs(x.mass - y.mass) < tol * max(1.0, x.mass), x.name
        assert [(d.name, d.kp, d.stiffness, d.damping, d.armature, d.torque_limit) for d in x.dofs] == \
            [(d.name, d.kp, d.stiffness, d.damping, d.armature, d.torque_limit) for d in y.dofs], x.name
        for d, e in zip(x.dofs, y.dofs):
            assert np.allclose(d.axis, e.axis, atol=tol) and np.allclose(d.range, e.range, atol=tol), d.name
        assert len(x.colliders) == len(y.colliders)
        for c, e in zip(x.colliders, y.colliders):
            assert c.type == e.type, x.name
            assert np.allclose(c.size, e.size, atol=tol), (x.name, c.size, e.size)
            assert np.allclose(c.pos, e.pos, atol=tol), (x.name, c.pos, e.pos)
            assert same_quat(c.quat, e.quat), (x.name, c.quat, e.quat)
        assert (x.mesh is None) == (y.mesh is None), x.name
        if x.mesh is not None:
            assert np.allclose(x.mesh.vertices, y.mesh.vertices, atol=tol), x.name
            assert [tuple(f) for f in x.mesh.faces] == [tuple(f) for f in y.mesh.faces], x.name


def make_armature(bones=None, *, name="Armature", scale=1.0, rot_z=0.0, rot_x=0.0, location=(0.0, 0.0, 0.0)):
    """An armature object with BIPED-style bones given in WORLD metres; the object gets
    ``scale``/``rot_z``/``location`` and the bones are placed so their world frames are as given."""
    import bpy
    import numpy as np
    from mathutils import Matrix

    bones = bones or BIPED
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(obj)
    obj.scale = (scale, scale, scale)
    obj.rotation_euler = (rot_x, 0.0, rot_z)
    obj.location = location
    bpy.context.view_layer.update()
    inv = np.linalg.inv(np.array(obj.matrix_world))
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    for bname, (parent, head, tail) in bones.items():
        rot = bone_rot(head, tail)
        world = np.eye(4)
        world[:3, :3], world[:3, 3] = rot, head
        local = inv @ world                      # armature space (scaled by 1/scale)
        eb = arm.edit_bones.new(bname)
        length = float(np.linalg.norm(np.subtract(tail, head))) / scale
        eb.head, eb.tail = (0, 0, 0), (0, length, 0)
        m = local.copy()
        m[:3, :3] /= np.linalg.norm(m[:3, :3], axis=0)
        eb.matrix = Matrix(m.tolist())
        if parent:
            eb.parent = arm.edit_bones[parent]
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def skin_mesh(arm_obj, bones=None, *, skip=(), empty_groups=(), zero_weight=()):
    """One mesh skinned to ``arm_obj``: a box per bone (world space), vertex group per bone, weight 1.
    ``skip``: no box, no group; ``empty_groups``: a group but no box; ``zero_weight``: box with weight 0."""
    import bpy

    bones = bones or BIPED
    verts, faces, owner = [], [], []
    for bname, (parent, head, tail) in bones.items():
        if bname in skip or bname in empty_groups:
            continue
        v, f = box_around(head, tail, bone_rot(head, tail))
        faces += (f + len(verts)).tolist()
        verts += v.tolist()
        owner += [bname] * len(v)
    me = bpy.data.meshes.new("Body")
    me.from_pydata(verts, [], faces)
    me.update()
    obj = bpy.data.objects.new("Body", me)
    bpy.context.scene.collection.objects.link(obj)
    for bname in bones:
        if bname in skip:
            continue
        g = obj.vertex_groups.new(name=bname)
        idx = [i for i, o in enumerate(owner) if o == bname]
        if idx:
            g.add(idx, 0.0 if bname in zero_weight else 1.0, "REPLACE")
    obj.parent = arm_obj
    obj.matrix_parent_inverse = arm_obj.matrix_world.inverted()
    mod = obj.modifiers.new("Armature", "ARMATURE")
    mod.object = arm_obj
    bpy.context.view_layer.update()
    return obj


def parent_meshes_to_bones(arm_obj, bones=None, *, skip=()):
    """One box mesh object per bone, parented to the bone (parent type BONE), in world space."""
    import bpy

    bones = bones or BIPED
    out = []
    for bname, (parent, head, tail) in bones.items():
        if bname in skip:
            continue
        v, f = box_around(head, tail, bone_rot(head, tail))
        me = bpy.data.meshes.new(bname)
        me.from_pydata(v.tolist(), [], f.tolist())
        me.update()
        obj = bpy.data.objects.new(f"{bname}_box", me)
        bpy.context.scene.collection.objects.link(obj)
        bpy.context.view_layer.update()
        world = obj.matrix_world.copy()
        obj.parent = arm_obj
        obj.parent_type = "BONE"
        obj.parent_bone = bname
        bpy.context.view_layer.update()
        obj.matrix_world = world                 # keep the vertices where they were
        out.append(obj)
    bpy.context.view_layer.update()
    return out


def activate(obj):
    import bpy

    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    if obj is not None:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


# ---------------------------------------------------------------- training and files
TINY_SETTINGS = {"final_candidates": 2, "final_episodes": 2}


# A module trained for a generation or two from its weight-0 seed connections alone (standing's
# default) may still be exactly "change nothing", and a missed target may ship one that adds
# nothing: tests of what a module does at playback (toggles, bakes) get a controller whose
# standing starts with random connections and whose targets are not checked.
ACTING = {"stop_at_targets": False, "module_neat": {"standing": {"initial_connection": "partial_direct 0.02"}}}


def tiny_settings_file(folder, acting: bool = False) -> str:
    """A --settings JSON for tiny, fast runs: a 2 s standing task, 2 final candidates x 2 episodes
    (``acting``: and ACTING)."""
    import json

    from blender_hierneat.sim.physics.tasks import default_task

    path = os.path.join(str(folder), "tiny_settings_acting.json" if acting else "tiny_settings.json")
    data = {**TINY_SETTINGS, **(ACTING if acting else {}),
            "tasks": {"standing": {**default_task("standing").to_dict(), "seconds": 2.0}}}
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(data, fh)
    return path


def train_controller_cli(folder, modules="posing,standing,reaching", generations=1, population=12) -> str:
    """A controller made by the training CLI (plain Python, this interpreter) on the default rig,
    every module of which acts (tiny_settings_file's ``acting``)."""
    import subprocess

    out = os.path.join(str(folder), "controller.json")
    cmd = [sys.executable, "-m", "blender_hierneat.sim", "train", "--rig", DEFAULT_RIG, "--modules", modules,
           "--population", str(population), "--generations", str(generations), "--workers", "1",
           "--settings", tiny_settings_file(folder, acting=True), "--out", out, "--quiet"]
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": ROOT})
    assert run.returncode == 0 and os.path.isfile(out), run.stderr[-3000:]
    return out


def process_gone(pid: int) -> bool:
    """True when no process ``pid`` runs (a zombie waiting for a reaper counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    try:
        with open(f"/proc/{pid}/stat", encoding="utf-8") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except (OSError, IndexError):
        return not os.path.exists(f"/proc/{pid}")


GLTF_VALIDATOR = "gltf-validator@2.0.0-dev.3.10"
NODE_DIR = os.environ.get("HIERNEAT_NODE_DIR", os.path.expanduser("~/.cache/blender_hierneat/node"))
GLTF_SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "gltf_validate.js")


def validate_glb(path) -> dict:
    """The Khronos glTF validator's report on ``path`` (npm gltf-validator, installed into NODE_DIR if missing)."""
    import json
    import shutil
    import subprocess

    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.fail("node and npm are needed for the glTF validator (Debian: apt-get install nodejs npm)")
    modules = os.path.join(NODE_DIR, "node_modules")
    if not os.path.isfile(os.path.join(modules, "gltf-validator", "package.json")):
        os.makedirs(NODE_DIR, exist_ok=True)
        subprocess.run(["npm", "install", "--no-audit", "--no-fund", "--prefix", NODE_DIR, GLTF_VALIDATOR],
                       check=True, capture_output=True, text=True, timeout=300)
    out = subprocess.run(["node", GLTF_SCRIPT, str(path)], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "NODE_PATH": modules})
    assert out.returncode in (0, 1), out.stderr
    return json.loads(out.stdout)


def glb_animation(path) -> dict:
    """From a GLB's JSON chunk: {"animations": n, "channels": n, "keys": sorted set of sampler input counts}."""
    import json
    import struct

    data = open(path, "rb").read()
    assert data[:4] == b"glTF", "not a GLB file"
    length, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    doc = json.loads(data[20:20 + length])
    anims = doc.get("animations", [])
    keys = sorted({doc["accessors"][s["input"]]["count"] for a in anims for s in a["samplers"]})
    return {"animations": len(anims), "channels": sum(len(a["channels"]) for a in anims), "keys": keys}
