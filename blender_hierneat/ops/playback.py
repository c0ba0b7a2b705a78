"""Playing a controller for the scene (``hierneat.bake`` with a controller).

What is simulated comes from :func:`..sim.control.playback.play`; this module only
completes the panel's :class:`..sim.control.playback.PlaybackRequest` (built by
``props.playback_request``) with the scene: the duration from the frame range and
fps, and the reach target from a scene object's world position, sampled on the
scene frames and resampled to the controller's control steps (50 Hz).
"""

from __future__ import annotations

import math
import os
from dataclasses import replace
from typing import Optional

import bpy
import numpy as np

from ..sim.control import playback as sim_playback
from ..sim.control.controller import Controller
from ..sim.control.playback import PlaybackRequest, describe, fall_time  # noqa: F401 - the bake report
from ..sim.control.trajectory import Trajectory
from .bake import scene_fps

_CONTROLLERS: dict[str, tuple[tuple, Controller]] = {}


def load_controller(path: str) -> Controller:
    """``Controller.load``, cached by path, size and modification time (the panel asks on every redraw)."""
    try:
        st = os.stat(path)
    except OSError:
        return Controller.load(path)          # raises the loader's own clear error
    key = (st.st_size, st.st_mtime_ns)
    hit = _CONTROLLERS.get(path)
    if hit is not None and hit[0] == key:
        return hit[1]
    ctl = Controller.load(path)
    _CONTROLLERS.clear()            # one file at a time is all the panel needs
    _CONTROLLERS[path] = (key, ctl)
    return ctl


def control_steps(frame_count: int, fps: float, control_hz: float) -> tuple[float, int]:
    """(seconds, control steps) covering ``frame_count`` frames at ``fps``: every frame gets a pose."""
    steps = int(math.ceil(frame_count * control_hz / fps - 1e-9))
    return steps / control_hz, steps


def _animated(obj: bpy.types.Object) -> bool:
    o = obj
    while o is not None:
        ad = o.animation_data
        if ad is not None and (ad.action is not None or len(ad.drivers) or len(ad.nla_tracks)):
            return True
        if len(o.constraints):
            return True
        o = o.parent
    return False


# Object properties that make up its matrix_basis (Blender's BKE_object_to_mat4)
_TRANSFORM = ("location", "rotation_euler", "rotation_quaternion", "rotation_axis_angle", "scale",
              "delta_location", "delta_rotation_euler", "delta_rotation_quaternion", "delta_scale")


def _fcurve_channels(obj: bpy.types.Object, frames: np.ndarray) -> Optional[dict]:
    """``obj``'s transform properties on ``frames`` (``{name: (F, n)}``) from its own action's
    F-curves (``FCurve.evaluate``: keys, interpolation, modifiers), the others as they are now; or
    None when something else can move it on a frame change (drivers, NLA, constraints, rigid body,
    a parent that is not a plain object, an animated rotation mode, a blended action)."""
    from .bake import object_fcurves

    if len(obj.constraints) or obj.rigid_body is not None:
        return None
    if obj.parent is not None and (obj.parent_type != "OBJECT" or obj.parent.type == "CURVE"):
        return None                                  # bone / vertex parents, curve paths: only frame_set knows
    values = {p: np.tile(np.array(getattr(obj, p), dtype=np.float64), (len(frames), 1)) for p in _TRANSFORM}
    ad = obj.animation_data
    if ad is None:
        return values
    if len(ad.drivers) or len(ad.nla_tracks):
        return None
    if ad.action is not None and (ad.action_influence != 1.0 or ad.action_blend_type != "REPLACE"):
        return None
    for fc in object_fcurves(obj):
        if fc.mute or (fc.group is not None and fc.group.mute):
            continue
        if fc.data_path == "rotation_mode":
            return None
        arr = values.get(fc.data_path)
        if arr is not None and 0 <= fc.array_index < arr.shape[1]:
            arr[:, fc.array_index] = [fc.evaluate(float(f)) for f in frames]
    return values


def _axis_matrices(axis: str, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros((len(angle), 3, 3))
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    m[:, i, i] = 1.0
    m[:, j, j], m[:, j, k], m[:, k, j], m[:, k, k] = c, -s, s, c
    return m


def _euler_matrices(euler: np.ndarray, order: str) -> np.ndarray:
    """Blender's Euler rotation in ``order`` (``"XYZ"``: X applied first), shape (F, 3, 3)."""
    m = np.broadcast_to(np.eye(3), (len(euler), 3, 3)).copy()
    for axis in order:
        m = _axis_matrices(axis, euler[:, "XYZ".index(axis)]) @ m
    return m


def _quat_matrices(q: np.ndarray) -> np.ndarray:
    from ..sim.util.geometry import quat_to_mat

    n = np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(n > 1e-12, q / np.where(n > 1e-12, n, 1.0), np.array([1.0, 0.0, 0.0, 0.0]))
    return np.array([quat_to_mat(x) for x in q])


def _axis_angle_matrices(aa: np.ndarray) -> np.ndarray:
    angle, axis = aa[:, 0], aa[:, 1:]
    n = np.linalg.norm(axis, axis=1)
    ok = n > 1e-12
    q = np.tile([1.0, 0.0, 0.0, 0.0], (len(aa), 1))
    q[ok, 0] = np.cos(angle[ok] / 2)
    q[ok, 1:] = axis[ok] / n[ok, None] * np.sin(angle[ok] / 2)[:, None]
    return _quat_matrices(q)


def fcurve_world_matrices(obj: bpy.types.Object, frames: np.ndarray) -> Optional[np.ndarray]:
    """``obj.matrix_world`` on each of ``frames`` (shape (F, 4, 4)) computed from the F-curves of it
    and its parents, without changing the scene's frame; None when only ``frame_set`` can tell
    (see :func:`_fcurve_channels`)."""
    ch = _fcurve_channels(obj, frames)
    if ch is None:
        return None
    mode = obj.rotation_mode
    if mode == "QUATERNION":
        rot = _quat_matrices(ch["delta_rotation_quaternion"]) @ _quat_matrices(ch["rotation_quaternion"])
    elif mode == "AXIS_ANGLE":                        # the delta rotation of this mode is not in the API: none
        rot = _axis_angle_matrices(ch["rotation_axis_angle"])
    else:
        rot = _euler_matrices(ch["delta_rotation_euler"], mode) @ _euler_matrices(ch["rotation_euler"], mode)
    basis = np.zeros((len(frames), 4, 4))
    basis[:, :3, :3] = rot * (ch["scale"] * ch["delta_scale"])[:, None, :]
    basis[:, :3, 3] = ch["location"] + ch["delta_location"]
    basis[:, 3, 3] = 1.0
    if obj.parent is None:
        return basis
    parent = fcurve_world_matrices(obj.parent, frames)
    if parent is None:
        return None
    return parent @ np.array(obj.matrix_parent_inverse, dtype=np.float64) @ basis


class TargetSampler:
    """An object's world position on scene frames, in steps a timer can take (:meth:`step`).

    A static object is read once; one moved only by F-curves (its own and its parents') is
    computed from them (:func:`fcurve_world_matrices`, no frame change); anything else
    (constraints, drivers, NLA, bone parents) is sampled with ``frame_set`` (so everything counts),
    a few frames a step, the scene's current frame restored after each step. Between steps it
    holds names, not Blender objects (an undo in between invalidates those)."""

    def __init__(self, scene: bpy.types.Scene, obj: bpy.types.Object, frames: np.ndarray):
        self.scene_name, self.obj_name = scene.name, obj.name
        self.frames = np.asarray(frames)
        self.positions = np.empty((len(self.frames), 3))
        self.done_count = 0
        self.method = "frame_set"
        if scene.render.frame_map_old != scene.render.frame_map_new:
            return                                     # time remapping: the evaluated time is not the frame
        if not _animated(obj):
            self.positions[:] = np.array(obj.matrix_world.translation, dtype=np.float64)
            self.done_count, self.method = len(self.frames), "static"
            return
        world = fcurve_world_matrices(obj, self.frames)
        if world is not None:
            self.positions[:] = world[:, :3, 3]
            self.done_count, self.method = len(self.frames), "fcurves"

    @property
    def done(self) -> bool:
        return self.done_count >= len(self.frames)

    @property
    def progress(self) -> float:
        return self.done_count / max(1, len(self.frames))

    def step(self, budget_s: float = float("inf")) -> bool:
        """Sample frames with ``frame_set`` for about ``budget_s`` seconds (at least one frame), then
        restore the scene's frame. Returns whether every frame is sampled."""
        import time

        if self.done:
            return True
        scene, obj = bpy.data.scenes.get(self.scene_name), bpy.data.objects.get(self.obj_name)
        if scene is None or obj is None:
            raise ValueError(f"the reach target {self.obj_name!r} or the scene {self.scene_name!r} is gone")
        t0 = time.monotonic()
        current, sub = scene.frame_current, scene.frame_subframe
        try:
            while not self.done:
                scene.frame_set(int(self.frames[self.done_count]))
                self.positions[self.done_count] = obj.matrix_world.translation
                self.done_count += 1
                if time.monotonic() - t0 >= budget_s:
                    break
        finally:
            scene.frame_set(current, subframe=sub)
        return self.done


def target_frames(frame_start: int, fps: float, steps: int, control_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(the time of each control step as a scene frame (fractional), the whole scene frames around them)."""
    at = frame_start + np.arange(steps) * (fps / control_hz)
    return at, np.arange(int(math.floor(at[0])), int(math.ceil(at[-1])) + 1)


def positions_at(at: np.ndarray, frames: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Positions sampled on whole ``frames`` linearly interpolated to the fractional frames ``at``."""
    return np.column_stack([np.interp(at, frames, positions[:, k]) for k in range(3)])


def sample_world_positions(scene: bpy.types.Scene, obj: bpy.types.Object, frame_start: int, fps: float,
                           steps: int, control_hz: float) -> np.ndarray:
    """``obj``'s world position at each control step, shape ``(steps, 3)``, metres.

    Control step ``k`` starts at ``k / control_hz`` seconds, i.e. at scene frame
    ``frame_start + k * fps / control_hz``: the object is sampled on the whole
    scene frames around those times (:class:`TargetSampler`: from its F-curves, or with
    ``frame_set`` so keys, constraints, parents and drivers all count) and linearly
    interpolated. The scene's current frame is restored."""
    at, frames = target_frames(frame_start, fps, steps, control_hz)
    sampler = TargetSampler(scene, obj, frames)
    sampler.step()
    return positions_at(at, frames, sampler.positions)


def world_to_sim_offset(arm_obj: bpy.types.Object, ctl: Controller) -> np.ndarray:
    """What to add to a Blender world position to get the simulation's: the controller's rig
    was read where the armature stood then; if it has been moved since, targets move with it."""
    root = ctl.spec.bodies[0]
    bone = arm_obj.data.bones.get(root.bone)
    if bone is None:
        return np.zeros(3)
    head = np.array(arm_obj.matrix_world @ bone.head_local, dtype=np.float64)
    return np.asarray(root.pos, float) - head


def scene_timing(scene: bpy.types.Scene, ctl: Controller, frame_start: Optional[int] = None,
                 frame_end: Optional[int] = None, fps: Optional[float] = None) -> tuple[int, float, float, int]:
    """(first frame, fps, seconds, control steps) of a bake of ``ctl`` over the frame range (the
    scene's unless given); ValueError for an empty range."""
    frame_start = scene.frame_start if frame_start is None else int(frame_start)
    frame_end = scene.frame_end if frame_end is None else int(frame_end)
    fps = scene_fps(scene) if fps is None else float(fps)
    if frame_end < frame_start:
        raise ValueError(f"the frame range {frame_start}..{frame_end} is empty")
    seconds, steps = control_steps(frame_end - frame_start + 1, fps, ctl.sim.control_hz)
    return frame_start, fps, seconds, steps


def scene_request(scene: bpy.types.Scene, arm_obj: bpy.types.Object, ctl: Controller,
                  request: PlaybackRequest, *, target: Optional[bpy.types.Object] = None,
                  target_positions: Optional[np.ndarray] = None, frame_start: Optional[int] = None,
                  frame_end: Optional[int] = None, fps: Optional[float] = None) -> PlaybackRequest:
    """``request`` completed by the scene: its length and frame rate become the frame range's and
    the scene's; with ``request.reach`` and a ``target`` object, the target's world position per
    control step (``target_world``; None: random targets). ``target_positions``: those positions
    already sampled (shape (steps, 3), Blender world; :class:`TargetSampler`)."""
    frame_start, fps, seconds, steps = scene_timing(scene, ctl, frame_start, frame_end, fps)
    target_world = None
    if request.reach and (target is not None or target_positions is not None):
        if target_positions is None:
            target_positions = sample_world_positions(scene, target, frame_start, fps, steps, ctl.sim.control_hz)
        target_world = np.asarray(target_positions, dtype=np.float64) + world_to_sim_offset(arm_obj, ctl)
    return replace(request, seconds=seconds, fps=fps, target_world=target_world,
                   scene_pushes=scene_pushes(scene, frame_start, fps))


def describe_request(ctl: Controller, request: PlaybackRequest, target: Optional[bpy.types.Object]) -> str:
    """What a bake of ``ctl`` as ``request`` plays, for its report: modules on, pushes, reach target."""
    on = [m.name for m, f in zip(ctl.modules, ctl.enabled_flags(request.modules)) if f]
    return (f"modules {', '.join(on) or 'none (PD only)'}"
            f"{'; pushes' if request.pushes else ''}"
            f"{'; reach target ' + (repr(target.name) if target else 'random') if request.reach else ''}")


def scene_pushes(scene: bpy.types.Scene, frame_start: int, fps: float) -> tuple:
    """The panel's placed pushes as :class:`..sim.control.playback.ScenePush` (time from ``frame_start``)."""
    from ..sim.control.playback import ScenePush

    out = []
    for i, p in enumerate(scene.hierneat.playback.scene_pushes):
        d = np.asarray(p.direction, float)
        norm = float(np.linalg.norm(d))
        if not norm > 1e-9:
            raise ValueError(f"placed push {i + 1} (frame {p.frame}) has no direction")
        if p.frame < frame_start:
            raise ValueError(f"placed push {i + 1} is at frame {p.frame}, before the bake's first frame {frame_start}")
        out.append(ScenePush(time=(p.frame - frame_start) / fps, force=tuple(d / norm * p.force),
                             duration=p.duration))
    return tuple(out)


def play_for_scene(scene: bpy.types.Scene, arm_obj: bpy.types.Object, ctl: Controller,
                   request: PlaybackRequest, *, target: Optional[bpy.types.Object] = None,
                   frame_start: Optional[int] = None, frame_end: Optional[int] = None,
                   fps: Optional[float] = None):
    """Simulate ``ctl`` as ``request`` says over the scene's frame range at its fps, in this
    process (:func:`scene_request`); returns ``(Trajectory, episode result)``."""
    return sim_playback.play(ctl, scene_request(scene, arm_obj, ctl, request, target=target,
                                                frame_start=frame_start, frame_end=frame_end, fps=fps))
