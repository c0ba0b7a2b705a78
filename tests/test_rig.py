"""RigSpec: the default rig, JSON round trip, and every kind of bad input."""

import copy
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from blender_hierneat.sim.rig.spec import RigError, RigSpec, colliders_from_vertices
from conftest import DEFAULT_RIG, GENERATORS, RIGS, ROOT


@pytest.fixture(scope="module")
def rig_dict():
    with open(DEFAULT_RIG) as fh:
        return json.load(fh)


def test_default_rig_is_the_papers_character():
    spec = RigSpec.load(DEFAULT_RIG)
    assert len(spec.bodies) == 16
    joints = [b for b in spec.bodies if b.parent is not None]
    assert len(joints) == 15
    assert 68.0 < spec.total_mass < 72.0
    for b in spec.bodies:
        assert b.mesh is not None and len(b.mesh.faces) > 0, b.name
    kinds = {b.name: b.colliders[0].type for b in spec.bodies}
    for foot in ("foot_l", "foot_r", "toes_l", "toes_r"):
        assert kinds[foot] == "box"
    assert sum(t == "capsule" for t in kinds.values()) == 12
    toes = spec.body("toes_l").dofs[0]
    assert toes.stiffness == 30.0 and toes.damping > 0
    for _, d in spec.dofs:
        assert d.torque_limit == 200.0
        assert d.kv_value == pytest.approx(2 * math.sqrt(d.kp))
    assert "dm_control" in spec.gains_source


def _same_json(a, b, path="", tol=1e-9):
    """Differences between two JSON values: structure exactly, numbers to ``tol``."""
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return [f"{path}: keys {sorted(a.keys() ^ b.keys())}"]
        return [d for k in a for d in _same_json(a[k], b[k], f"{path}.{k}", tol)]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _same_json(x, y, f"{path}[{i}]", tol)]
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return [] if abs(a - b) <= tol else [f"{path}: {a!r} != {b!r}"]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


@pytest.mark.parametrize("generator,committed", [("make_default_rig.py", "humanoid16.json"),
                                                 ("make_large_rig.py", "humanoid_large.json")])
def test_rig_file_is_what_its_generator_makes(tmp_path, generator, committed):
    """Regenerating gives the committed file: exactly in structure, to 1e-9 in every number (the
    generator rounds what it writes to 10 decimals, so the CPU's SIMD path does not show)."""
    out = tmp_path / "rig.json"
    subprocess.run([sys.executable, os.path.join(GENERATORS, generator), "--out", str(out)],
                   check=True, capture_output=True)
    text = open(os.path.join(RIGS, committed)).read()
    diffs = _same_json(json.loads(out.read_text()), json.loads(text))
    assert not diffs, diffs[:10]
    assert "e-1" not in text.replace("e-10", ""), "committed rig file holds unrounded noise"


def test_rounded_rig_json_has_no_noise_and_no_negative_zero():
    spec = RigSpec.load(DEFAULT_RIG)
    spec.bodies[1].pos = (-1.7397959106355114e-17, spec.bodies[1].pos[1], 0.1 + 0.2)
    d = json.loads(spec.to_json(digits=10))
    assert d["bodies"][1]["pos"][0] == 0.0 and str(d["bodies"][1]["pos"][0]) == "0.0"
    assert d["bodies"][1]["pos"][2] == 0.3


def test_round_trip(rig_dict):
    spec = RigSpec.from_dict(rig_dict)
    again = RigSpec.from_json(spec.to_json())
    assert again == spec
    assert again.content_hash() == spec.content_hash()


def test_colliders_come_from_the_mesh_bounding_box():
    spec = RigSpec.load(DEFAULT_RIG)
    for b in spec.bodies:
        v = np.asarray(b.mesh.vertices)
        c = b.colliders[0]
        if c.type == "capsule":
            lo, hi = v.min(0), v.max(0)
            ext = hi - lo
            axis = int(np.argmax(ext))
            assert c.size[0] == pytest.approx(max(np.delete(ext, axis)) / 2, abs=1e-6), b.name
            assert 2 * (c.size[0] + c.size[1]) == pytest.approx(max(ext[axis], 2 * c.size[0]), abs=1e-6)
            assert np.allclose(c.pos, (lo + hi) / 2, atol=1e-6)


def test_capsule_from_box_along_longest_axis():
    c = colliders_from_vertices([[0, 0, 0], [0.1, 0.5, 0.06]], "capsule")
    assert c.type == "capsule"
    assert c.size == pytest.approx((0.05, 0.2))
    assert c.pos == pytest.approx((0.05, 0.25, 0.03))
    with pytest.raises(RigError, match="zero size"):
        colliders_from_vertices([[1, 1, 1], [1, 1, 1]], "capsule")


def _mutate(rig_dict, fn):
    d = copy.deepcopy(rig_dict)
    fn(d)
    return d


def _body(d, name):
    return next(b for b in d["bodies"] if b["name"] == name)


BAD = {
    "missing parent": (lambda d: _body(d, "shin_l").__setitem__("parent", "nope"), r"shin_l.*unknown parent 'nope'"),
    "no parent key means root": (lambda d: _body(d, "shin_l").__setitem__("parent", None), "exactly one root"),
    "cycle": (lambda d: (_body(d, "thigh_l").__setitem__("parent", "shin_l")), "cycle"),
    "own parent": (lambda d: _body(d, "chest").__setitem__("parent", "chest"), "chest.*own parent"),
    "duplicate": (lambda d: _body(d, "shin_r").__setitem__("name", "shin_l"), "shin_l.*duplicate"),
    "nan mass": (lambda d: _body(d, "head").__setitem__("mass", float("nan")), "head.*mass must be finite"),
    "negative mass": (lambda d: _body(d, "head").__setitem__("mass", -1.0), "head.*mass must be positive"),
    "negative size": (lambda d: _body(d, "head")["colliders"][0].__setitem__("size", [-0.1, 0.1]),
                      "head.*size must not be negative"),
    "nan size": (lambda d: _body(d, "foot_l")["colliders"][0].__setitem__("size", [0.1, float("nan"), 0.1]),
                 "foot_l.*size must be finite"),
    "zero length bone": (lambda d: _body(d, "forearm_r").__setitem__("length", 0.0), "forearm_r.*zero"),
    "unknown role": (lambda d: d["roles"].__setitem__("tail", "pelvis"), "unknown role.*tail"),
    "role names unknown body": (lambda d: d["roles"].__setitem__("head", "skull"), "role 'head'.*unknown body 'skull'"),
    "missing role": (lambda d: d["roles"].pop("right_hand"), "roles missing: right_hand"),
    "inverted range": (lambda d: _body(d, "shin_l")["dofs"][0].__setitem__("range", [0.5, -0.5]),
                       r"shin_l.*knee_l.*range is inverted"),
    "wrong format": (lambda d: d.__setitem__("format", "hierneat-rig/0"), "unsupported rig format"),
    "zero axis": (lambda d: _body(d, "shin_l")["dofs"][0].__setitem__("axis", [0, 0, 0]), "shin_l.*axis must not be zero"),
    "child before parent": (lambda d: d["bodies"].insert(1, d["bodies"].pop(9)), "parent-first"),
    "no collider": (lambda d: _body(d, "head").__setitem__("colliders", []), "head.*no collider"),
    "duplicate dof": (lambda d: _body(d, "shin_r")["dofs"][0].__setitem__("name", "knee_l"), "knee_l.*already used"),
    "string mass": (lambda d: _body(d, "head").__setitem__("mass", "5"), "head.*mass must be a number"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_rig_gives_clear_error(rig_dict, case):
    fn, pattern = BAD[case]
    with pytest.raises(RigError, match=pattern):
        RigSpec.from_dict(_mutate(rig_dict, fn))


def test_truncated_json_and_nan_literals(tmp_path):
    text = open(DEFAULT_RIG).read()
    with pytest.raises(RigError, match="truncated"):
        RigSpec.from_json(text[: len(text) // 2])
    with pytest.raises(RigError, match="NaN is not allowed"):
        RigSpec.from_json(text.replace('"mass": 5.67', '"mass": NaN', 1))
    p = tmp_path / "bad.json"
    p.write_text(text[:1000])
    with pytest.raises(RigError, match="bad.json.*truncated"):
        RigSpec.load(str(p))
    with pytest.raises(RigError, match="cannot read"):
        RigSpec.load(str(tmp_path / "missing.json"))


def test_save_is_atomic_and_leaves_no_temp(tmp_path):
    spec = RigSpec.load(DEFAULT_RIG)
    out = tmp_path / "r.json"
    spec.save(str(out))
    assert RigSpec.load(str(out)) == spec
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_sim_imports_without_bpy():
    code = ("import sys; sys.modules['bpy'] = None; sys.modules['mathutils'] = None; sys.modules['bmesh'] = None\n"
            "import blender_hierneat, blender_hierneat.sim\n"
            "import blender_hierneat.sim.rig.spec, blender_hierneat.sim.rig.build, blender_hierneat.sim.physics.mjcf\n"
            "import blender_hierneat.sim.physics.layout, blender_hierneat.sim.cli\n"
            "import pkgutil, importlib, blender_hierneat.sim as s\n"
            "for m in pkgutil.walk_packages(s.__path__, 'blender_hierneat.sim.'):\n"
            "    if not m.name.endswith('__main__'): importlib.import_module(m.name)\n"
            "print('ok')")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "ok"


def test_capsule_ignores_flesh_far_from_the_bone():
    """A thigh skinned with the buttock's vertices (automatic weights): the capsule fits the thigh,
    not the buttock; a plain limb keeps every vertex."""
    from blender_hierneat.sim.rig.build import trim_flesh

    rng = np.random.default_rng(3)
    a = rng.uniform(0, 2 * math.pi, 800)
    y = rng.uniform(0.0, 0.5, 800)
    limb = np.stack([0.08 * np.cos(a), y, 0.08 * np.sin(a)], axis=1)          # a cylinder of radius 8 cm
    b = rng.uniform(0, 1, 40)
    buttock = np.stack([rng.uniform(-0.06, 0.06, 40), 0.1 * b, 0.12 + 0.06 * b], axis=1)   # 12-18 cm behind
    assert len(trim_flesh(limb)) == len(limb)
    fat = colliders_from_vertices(np.vstack([limb, buttock]), "capsule")
    fit = colliders_from_vertices(trim_flesh(np.vstack([limb, buttock])), "capsule")
    assert fat.size[0] > 0.12 and fat.pos[2] > 0.04
    assert fit.size[0] == pytest.approx(0.08, abs=0.003) and abs(fit.pos[2]) < 0.003
