"""sim/util: the one strict-JSON reader and error base, and the geometry every layer shares."""

import numpy as np
import pytest

from blender_hierneat.sim.control.trajectory import TrajectoryError
from blender_hierneat.sim.neat.genome import ControllerError
from blender_hierneat.sim.rig.spec import RigError, RigSpec
from blender_hierneat.sim.util.geometry import (cross_rows, forward_kinematics, from_heading, heading, quat_mul,
                                                 quat_mul_rows, quat_to_mat, rotate, rotate_inverse, to_heading)
from blender_hierneat.sim.util.jsonio import (HierneatError, atomic_write_text, finite, is_int, load_json_file,
                                              strict_json_loads)


def test_every_file_error_is_one_kind():
    for cls in (RigError, ControllerError, TrajectoryError):
        assert issubclass(cls, HierneatError) and issubclass(cls, ValueError)


def test_strict_json_names_the_problem(tmp_path):
    with pytest.raises(RigError, match="rig JSON: NaN is not allowed"):
        strict_json_loads('{"a": NaN}', "rig", RigError)
    with pytest.raises(ControllerError, match="truncated"):
        strict_json_loads('{"a": [1, 2', "controller", ControllerError)
    with pytest.raises(HierneatError, match="larger than 4 bytes"):
        strict_json_loads("[1, 2, 3]", "file", max_chars=4)
    path = tmp_path / "x.json"
    atomic_write_text(str(path), '{"a": Infinity}')
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]      # no temp file left behind
    with pytest.raises(TrajectoryError, match=r"x\.json: t JSON: Infinity"):
        load_json_file(str(path), "t", 100, TrajectoryError, lambda s: strict_json_loads(s, "t", TrajectoryError))


def test_one_validator_set():
    assert is_int(3) and not is_int(True) and not is_int(3.0)
    assert finite(2, "w") == 2.0 and finite(None, "w", allow_none=True) is None
    for bad, msg in ((True, "w must be a number"), ("1", "w must be a number"), (float("nan"), "w must be finite")):
        with pytest.raises(HierneatError, match=msg):
            finite(bad, "w")
    with pytest.raises(RigError, match="w must be positive"):
        finite(0.0, "w", RigError, positive=True)


def test_rotations_agree():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = rng.normal(size=(5, 3))
    assert np.allclose(rotate(q, v), [quat_to_mat(qi) @ vi for qi, vi in zip(q, v)])
    assert np.allclose(rotate_inverse(q, rotate(q, v)), v)
    assert np.array_equal(quat_mul_rows(q, q[::-1]), np.array([quat_mul(a, b) for a, b in zip(q, q[::-1])]))
    c, s = heading(q, np.array([0.0, -1.0, 0.0]))
    assert np.allclose(c * c + s * s, 1.0)
    assert np.allclose(from_heading(c, s, to_heading(c, s, v)), v)


def test_cross_rows_gives_np_cross_bit_for_bit():
    """The episode loop's rotations use cross_rows; a trained controller replays only if it gives np.cross's
    bits (views of quaternion rows, broadcast constant vectors, one row and many, any magnitude)."""
    rng = np.random.default_rng(1)
    for b in (1, 2, 7, 100):
        a = rng.normal(size=(b, 3)) * rng.uniform(1e-3, 1e3, size=(b, 1))
        u = rng.normal(size=(b, 4))[:, 1:]
        for v in (rng.normal(size=(b, 3)), np.broadcast_to(np.array([0.0, -1.0, 0.3]), (b, 3))):
            assert np.array_equal(cross_rows(a, v), np.cross(a, v))
            assert np.array_equal(cross_rows(u, v), np.cross(u, v))


def test_forward_kinematics_of_a_chain():
    from types import SimpleNamespace as B

    turn = (np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5))          # 90 degrees about z
    bodies = [B(name="a", parent=None, pos=(0.0, 0.0, 1.0), quat=turn),
              B(name="b", parent="a", pos=(0.0, 1.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0))]
    xpos, xquat = forward_kinematics(bodies)
    assert np.allclose(xpos, [[0, 0, 1], [-1, 0, 1]])       # b's offset turned from +y to -x
    xpos, xquat = forward_kinematics(bodies, pose=[(1.0, 0.0, 0.0, 0.0), turn], root_offset=(1.0, 0.0, 0.0))
    assert np.allclose(xpos, [[1, 0, 1], [0, 0, 1]])
    assert np.allclose(quat_to_mat(xquat[1]) @ [1.0, 0, 0], [-1, 0, 0])   # two quarter turns


def test_plain_writes_what_asdict_writes_without_sharing_what_can_change():
    import dataclasses
    import json

    from blender_hierneat.sim.rig.spec import Mesh
    from blender_hierneat.sim.training.settings import TrainSettings
    from blender_hierneat.sim.util.jsonio import plain
    from conftest import DEFAULT_RIG

    spec = RigSpec.load(DEFAULT_RIG)
    spec.bodies[0].mesh = Mesh(vertices=[(0.0, 1.0, 2.0), (1.5, -2.0, 0.25)], faces=[(0, 1, 1)])
    for obj in (spec, TrainSettings()):
        assert json.dumps(plain(obj), sort_keys=True) == json.dumps(dataclasses.asdict(obj), sort_keys=True)
    d = plain(spec)
    d["bodies"][1]["dofs"].clear()
    d["bodies"][0]["mesh"]["vertices"].append((9.0, 9.0, 9.0))
    assert spec.bodies[1].dofs and len(spec.bodies[0].mesh.vertices) == 2     # lists were copied
    nested = {"a": [(1, (2.0, [3])), {"b": [4]}]}
    out = plain(nested)
    out["a"][0][1][1].append(5)
    out["a"][1]["b"].append(6)
    assert nested == {"a": [(1, (2.0, [3])), {"b": [4]}]}                      # a tuple holding a list too
