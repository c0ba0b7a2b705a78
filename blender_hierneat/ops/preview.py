"""Live preview while training: after each generation a worker (``sim preview``) plays the best
controller of the job's latest checkpoint (the module being trained, on its own task: posing
settles, standing under pushes, reaching for targets) for a few seconds, and a ghost copy of the
armature (``<armature>_preview``, drawn as sticks in front) is keyed with it from the scene's first
frame. Switched on and off with *Live Preview* in the Training section; the training timer drives it.
"""

from __future__ import annotations

import os
from typing import Optional

import bpy

from ..sim.training import jobs

PREVIEW_SECONDS = 3.0
_job: Optional[jobs.PlayJob] = None
_shown: dict = {}          # what the ghost plays now: {"module", "generations", "description"}


def ghost_name(armature: str) -> str:
    return f"{armature}_preview"


def shown() -> dict:
    return _shown


def follow(context: bpy.types.Context, train_job: jobs.Job, status: jobs.JobStatus, armature: str) -> None:
    """Called by the training timer after each poll: start a preview when a generation has finished
    (one at a time), key the ghost when one is done."""
    global _job
    scene = context.scene
    if scene is None or not hasattr(scene, "hierneat") or not scene.hierneat.training.preview:
        return
    if _job is not None:
        st = jobs.poll_play_job(_job)
        if not st.finished:
            return
        if st.state == jobs.DONE:
            _key_ghost(scene, armature, _job.trajectory_path, st.summary)
        _job = None
        jobs.forget_finished()
    new_generation = any(ev.get("type") == "generation" for ev in status.events)
    if new_generation and not status.finished and os.path.isfile(os.path.join(train_job.checkpoint_dir,
                                                                              "checkpoint.json")):
        from .training import job_preferences

        interpreter, _ = job_preferences(context)
        fps = scene.render.fps / scene.render.fps_base
        try:
            _job = jobs.start_preview_job(os.path.join(train_job.folder, "preview"), train_job.folder, interpreter,
                                          seconds=PREVIEW_SECONDS, fps=fps)
        except (OSError, ValueError) as exc:
            print(f"HierNEAT: live preview not started: {exc}", flush=True)


def _key_ghost(scene: bpy.types.Scene, armature: str, path: str, summary: dict) -> None:
    from ..sim.control.trajectory import Trajectory
    from .bake import bake_trajectory

    arm = bpy.data.objects.get(armature)
    if arm is None or arm.type != "ARMATURE":
        return
    ghost = bpy.data.objects.get(ghost_name(armature))
    if ghost is None:
        ghost = arm.copy()
        ghost.data = arm.data.copy()
        ghost.name = ghost_name(armature)
        ghost.animation_data_clear()
        scene.collection.objects.link(ghost)
        ghost.show_in_front = True
        ghost.data.display_type = "STICK"
    traj = Trajectory.load(path)
    fps = scene.render.fps / scene.render.fps_base
    bake_trajectory(ghost, traj, frame_start=scene.frame_start, frame_end=scene.frame_start + traj.frame_count - 1,
                    fps=fps, scene=scene)
    _shown.clear()
    _shown.update(summary)


def stop() -> None:
    global _job
    if _job is not None:
        jobs.cancel_job(_job)
    _job = None
