"""Trajectory -> Blender action on the armature (``hierneat.bake``).

F-curves are filled with ``keyframe_points.add`` + ``foreach_set`` (linear
interpolation; two orders of magnitude faster than ``keyframe_insert``).
Blender 4.4+ stores F-curves in a channelbag of an action slot
(``bpy_extras.anim_utils.action_ensure_channelbag_for_slot``; 5.0 has no
``Action.fcurves``); older versions use the legacy ``action.fcurves``.

Keys land on the scene's frames ``frame_start..frame_end`` at the scene's fps:
frame ``frame_start + k`` shows the trajectory at time ``k / fps``
(linear / normalised-linear interpolation between trajectory frames when the
rates differ). Frames past the end of the trajectory are not keyed.
"""

from __future__ import annotations

from typing import Iterator, Optional

import bpy
import numpy as np

from ..sim.control.trajectory import Trajectory, TrajectoryError, make_continuous, resample

BAKED_MARK = "hierneat_baked"
_LEGACY = not (bpy.app.version >= (4, 4, 0))


def scene_fps(scene: bpy.types.Scene) -> float:
    return scene.render.fps / scene.render.fps_base


def sample_frames(traj: Trajectory, frame_start: int, frame_end: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """``(scene frame numbers, their times in the trajectory (s))`` for the frames the trajectory covers."""
    if frame_end < frame_start:
        raise TrajectoryError(f"the frame range {frame_start}..{frame_end} is empty")
    frames = np.arange(frame_start, frame_end + 1, dtype=np.float64)
    pos = (frames - frame_start) * (traj.fps / fps)
    keep = pos <= traj.frame_count - 1 + 1e-9
    return frames[keep], (frames[keep] - frame_start) / fps


def _fcurve_factory(obj: bpy.types.Object, action: bpy.types.Action):
    """A function ``new(data_path, index, group) -> FCurve`` for this Blender version."""
    if _LEGACY:
        obj.animation_data.action = action

        def new_legacy(path: str, index: int, group: str):
            return action.fcurves.new(path, index=index, action_group=group)

        return new_legacy

    from bpy_extras import anim_utils

    slot = action.slots.new(id_type="OBJECT", name=obj.name)
    obj.animation_data.action = action
    obj.animation_data.action_slot = slot
    channelbag = anim_utils.action_ensure_channelbag_for_slot(action, slot)
    groups: dict[str, bpy.types.ActionGroup] = {}

    def new_slotted(path: str, index: int, group: str):
        fc = channelbag.fcurves.new(path, index=index)
        if group not in groups:
            groups[group] = channelbag.groups.get(group) or channelbag.groups.new(group)
        fc.group = groups[group]
        return fc

    return new_slotted


def object_fcurves(obj: bpy.types.Object) -> list:
    """The F-curves of ``obj``'s active action that animate ``obj`` (its slot's channelbag on
    Blender 4.4+, the action's F-curves before); [] without an action (or slot)."""
    ad = obj.animation_data
    action = ad.action if ad is not None else None
    if action is None:
        return []
    if _LEGACY:
        return list(action.fcurves)
    from bpy_extras import anim_utils

    slot = ad.action_slot
    bag = anim_utils.action_get_channelbag_for_slot(action, slot) if slot is not None else None
    return list(bag.fcurves) if bag is not None else []


_LINEAR = None


def _fill(fc, frames: np.ndarray, values: np.ndarray) -> None:
    global _LINEAR
    if _LINEAR is None:
        _LINEAR = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value
    n = len(frames)
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2] = frames
    co[1::2] = values
    kp = fc.keyframe_points
    kp.add(n)
    kp.foreach_set("co", co)
    kp.foreach_set("interpolation", np.full(n, _LINEAR, dtype=np.int32))
    fc.update()


def check_bake_target(armature_obj: Optional[bpy.types.Object], bones, what: str) -> None:
    """Raise TrajectoryError unless ``what`` (driving ``bones``) can be baked onto ``armature_obj``:
    an armature of this file (a linked one would not keep the action on save) with all those bones."""
    if armature_obj is None or armature_obj.type != "ARMATURE":
        raise TrajectoryError("bake needs an armature object")
    if armature_obj.library is not None:
        raise TrajectoryError(f"armature {armature_obj.name!r} is linked from {armature_obj.library.filepath!r}: "
                              f"a bake on it would not be saved; make it local (Object > Relations > Make Local) "
                              f"or add a library override (Object > Library Override > Make) first")
    missing = [b for b in bones if b not in armature_obj.pose.bones]
    if missing:
        shown = ", ".join(missing[:8]) + (f" and {len(missing) - 8} more" if len(missing) > 8 else "")
        raise TrajectoryError(f"armature {armature_obj.name!r} has no bone(s) {shown} that {what} drives "
                              f"({len(missing)} of its {len(bones)} bones are missing: another rig?)")


def bake_trajectory(armature_obj: bpy.types.Object, traj: Trajectory, *, frame_start: Optional[int] = None,
                    frame_end: Optional[int] = None, fps: Optional[float] = None,
                    scene: Optional[bpy.types.Scene] = None) -> bpy.types.Action:
    """Key ``traj`` onto ``armature_obj`` as a new action (assigned to it) and return the action
    (:func:`bake_steps` run to the end)."""
    steps = bake_steps(armature_obj, traj, frame_start=frame_start, frame_end=frame_end, fps=fps, scene=scene)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def bake_steps(armature_obj: bpy.types.Object, traj: Trajectory, *, frame_start: Optional[int] = None,
               frame_end: Optional[int] = None, fps: Optional[float] = None,
               scene: Optional[bpy.types.Scene] = None) -> Iterator[None]:
    """The bake as a generator: each ``next()`` keys one F-curve (a timer can spread a long bake
    over its ticks); the action is its return value (``StopIteration.value``). Nothing is checked
    or changed before the first ``next()``.

    Defaults: the scene's frame range and fps (``scene`` default: the context
    scene). Bones driven by the trajectory get quaternion rotation mode; the
    root bone also gets location keys (the world displacement taken into the
    armature's and the bone's rest frame, so scaled and rotated armature
    objects work). Other pose bones are reset to rest so they do not add to it.
    Raises TrajectoryError when a bone is missing or nothing is left to key.
    """
    check_bake_target(armature_obj, [b.bone for b in traj.bodies], "the trajectory")
    scene = scene or bpy.context.scene
    frame_start = scene.frame_start if frame_start is None else int(frame_start)
    frame_end = scene.frame_end if frame_end is None else int(frame_end)
    fps = scene_fps(scene) if fps is None else float(fps)
    pose = armature_obj.pose
    if traj.frame_count == 0:
        raise TrajectoryError("the trajectory has no frames")
    frames, times = sample_frames(traj, frame_start, frame_end, fps)
    if not len(frames):
        raise TrajectoryError("no frame of the scene range falls inside the trajectory")

    driven = {b.bone for b in traj.bodies}
    for pb in pose.bones:
        pb.rotation_mode = "QUATERNION" if pb.name in driven else pb.rotation_mode
        if pb.name not in driven:
            pb.location = (0.0, 0.0, 0.0)
            pb.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
            pb.rotation_euler = (0.0, 0.0, 0.0)
            pb.scale = (1.0, 1.0, 1.0)

    # Root displacement: world -> armature space (undo object rotation and scale) -> bone rest frame.
    root_bone = armature_obj.data.bones[traj.root_bone]
    world_to_arm = np.linalg.inv(np.array(armature_obj.matrix_world, dtype=np.float64)[:3, :3])
    rest = np.array(root_bone.matrix_local, dtype=np.float64)[:3, :3]
    delta_arm = resample(traj.root_translation, traj.fps, times) @ world_to_arm.T
    # Local location: in the bone's rest frame; otherwise in its parent's (the armature's for a
    # top bone). Any parent of the root body is a merged bone and stays at rest. Row-wise rest.T @ d.
    if root_bone.use_local_location:
        location = delta_arm @ rest
    elif root_bone.parent is not None:
        location = delta_arm @ np.array(root_bone.parent.matrix_local, dtype=np.float64)[:3, :3]
    else:
        location = delta_arm

    anim = armature_obj.animation_data_create()
    previous = anim.action
    action = bpy.data.actions.new(f"{armature_obj.name}_hierneat")
    action[BAKED_MARK] = True
    new_fcurve = _fcurve_factory(armature_obj, action)
    if previous is not None and previous.get(BAKED_MARK) and previous.users == 0:
        bpy.data.actions.remove(previous)   # an earlier bake nobody else uses: replace, do not pile up
    root_name = traj.root_bone
    for k in range(3):
        _fill(new_fcurve(f'pose.bones["{_escape(root_name)}"].location', k, root_name), frames, location[:, k])
        yield
    for body in traj.bodies:
        q = make_continuous(resample(traj.rotations[body.bone], traj.fps, times, quaternion=True))
        path = f'pose.bones["{_escape(body.bone)}"].rotation_quaternion'
        for k in range(4):
            _fill(new_fcurve(path, k, body.bone), frames, q[:, k])
            yield
    return action


def _escape(name: str) -> str:
    return bpy.utils.escape_identifier(name)
