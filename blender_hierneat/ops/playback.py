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


def sample_world_positions(scene: bpy.types.Scene, obj: bpy.types.Object, frame_start: int, fps: float,
                           steps: int, control_hz: float) -> np.ndarray:
    """``obj``'s world position at each control step, shape ``(steps, 3)``, metres.

    Control step ``k`` starts at ``k / control_hz`` seconds, i.e. at scene frame
    ``frame_start + k * fps / control_hz``: the object is sampled on the whole
    scene frames around those times (``frame_set``, so keys, constraints,
    parents and drivers all count) and linearly interpolated. A static object is
    read once. The scene's current frame is restored."""
    if not _animated(obj):
        return np.tile(np.array(obj.matrix_world.translation, dtype=np.float64), (steps, 1))
    at = frame_start + np.arange(steps) * (fps / control_hz)
    frames = np.arange(int(math.floor(at[0])), int(math.ceil(at[-1])) + 1)
    current, sub = scene.frame_current, scene.frame_subframe
    pos = np.empty((len(frames), 3))
    try:
        for i, f in enumerate(frames):
            scene.frame_set(int(f))
            pos[i] = obj.matrix_world.translation
    finally:
        scene.frame_set(current, subframe=sub)
    return np.column_stack([np.interp(at, frames, pos[:, k]) for k in range(3)])


def world_to_sim_offset(arm_obj: bpy.types.Object, ctl: Controller) -> np.ndarray:
    """What to add to a Blender world position to get the simulation's: the controller's rig
    was read where the armature stood then; if it has been moved since, targets move with it."""
    root = ctl.spec.bodies[0]
    bone = arm_obj.data.bones.get(root.bone)
    if bone is None:
        return np.zeros(3)
    head = np.array(arm_obj.matrix_world @ bone.head_local, dtype=np.float64)
    return np.asarray(root.pos, float) - head


def scene_request(scene: bpy.types.Scene, arm_obj: bpy.types.Object, ctl: Controller,
                  request: PlaybackRequest, *, target: Optional[bpy.types.Object] = None,
                  frame_start: Optional[int] = None, frame_end: Optional[int] = None,
                  fps: Optional[float] = None) -> PlaybackRequest:
    """``request`` completed by the scene: its length and frame rate become the frame range's and
    the scene's; with ``request.reach`` and a ``target`` object, the target's world position per
    control step (``target_world``; None: random targets)."""
    frame_start = scene.frame_start if frame_start is None else int(frame_start)
    frame_end = scene.frame_end if frame_end is None else int(frame_end)
    fps = scene_fps(scene) if fps is None else float(fps)
    if frame_end < frame_start:
        raise ValueError(f"the frame range {frame_start}..{frame_end} is empty")
    hz = ctl.sim.control_hz
    seconds, steps = control_steps(frame_end - frame_start + 1, fps, hz)
    target_world = None
    if request.reach and target is not None:
        target_world = sample_world_positions(scene, target, frame_start, fps, steps, hz) + \
            world_to_sim_offset(arm_obj, ctl)
    return replace(request, seconds=seconds, fps=fps, target_world=target_world,
                   scene_pushes=scene_pushes(scene, frame_start, fps))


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
