"""Live preview while training: after each generation the job's preview worker (one process for the
whole job, :mod:`..sim.training.preview`) plays the best controller of the latest checkpoint (the
module being trained, on its own task: posing settles, standing under pushes, reaching for targets)
for a few seconds, and a ghost copy of the armature (``<armature>_preview``, drawn as sticks in
front) is keyed with it from the scene's first frame. Switched on and off with *Live Preview* in the
Training section; the training timer drives it (:func:`follow`) and keeps ticking while an answer
is due (:func:`busy`).
"""

from __future__ import annotations

import os
from typing import Optional

import bpy

from ..sim.training import jobs
from ..sim.training import preview as sim_preview
from .bake import scene_fps

PREVIEW_SECONDS = 3.0
_worker: Optional[sim_preview.PreviewWorker] = None
_shown: dict = {}          # what the ghost plays: {"module", "generations", "description", "frames", "request"}
_wanted = False            # a generation finished while the worker was busy: preview again when it answers
started_workers = 0        # preview worker processes started this session (one per training job)


def ghost_name(armature: str) -> str:
    return f"{armature}_preview"


def shown() -> dict:
    return _shown


def busy() -> bool:
    """A preview was asked and not yet answered (the training timer keeps polling for it)."""
    return _worker is not None and _worker.busy


def follow(context: bpy.types.Context, train_job: jobs.Job, status: jobs.JobStatus, armature: str) -> None:
    """Called by the training timer after each poll: key the ghost when the worker has answered, and
    ask for the next preview when a generation has finished (one request at a time). The worker
    ends with the job (after its last answer) or when Live Preview is switched off."""
    global _worker, _wanted
    scene = context.scene
    if scene is None or not hasattr(scene, "hierneat") or not scene.hierneat.training.preview:
        stop()
        return
    if _worker is not None and _worker.job_folder != train_job.folder:
        stop()                                   # another job: its own worker
    if _worker is not None:
        answer = sim_preview.poll_preview(_worker)
        if answer is not None and answer.state == sim_preview.DONE:
            _key_ghost(scene, armature, answer.trajectory_path, {**answer.summary, "request": answer.request})
        elif answer is not None:
            print(f"HierNEAT: live preview failed: {answer.message}", flush=True)
            if not _worker.alive:
                _worker = None
    # the checkpoint the worker reads is written after the generation's event: ask on its event
    trained = status.generation >= 1 or status.module_index > 0
    _wanted = _wanted or (trained and any(ev.get("type") == "checkpoint" for ev in status.events))
    if busy():
        return
    has_checkpoint = os.path.isfile(os.path.join(train_job.checkpoint_dir, "checkpoint.json"))
    if _wanted and has_checkpoint:
        _ask(context, train_job)
    elif status.finished:
        stop()


def _ask(context: bpy.types.Context, train_job: jobs.Job) -> None:
    global _worker, _wanted, started_workers
    from .training import job_preferences

    scene = context.scene
    fps = scene_fps(scene)
    try:
        if _worker is None or not _worker.alive:
            interpreter, _ = job_preferences(context)
            _worker = sim_preview.start_preview_worker(os.path.join(train_job.folder, "preview"), train_job.folder,
                                                       interpreter)
            started_workers += 1
        sim_preview.request_preview(_worker, seconds=PREVIEW_SECONDS, fps=fps)
        _wanted = False
    except (OSError, ValueError) as exc:
        print(f"HierNEAT: live preview not started: {exc}", flush=True)
        stop()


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
    fps = scene_fps(scene)
    bake_trajectory(ghost, traj, frame_start=scene.frame_start, frame_end=scene.frame_start + traj.frame_count - 1,
                    fps=fps, scene=scene)
    _shown.clear()
    _shown.update(summary)


def stop() -> None:
    """End the preview worker (it exits when its stdin closes); does not wait."""
    global _worker, _wanted
    if _worker is not None:
        sim_preview.stop_preview_worker(_worker)
    _worker, _wanted = None, False
