"""A picture of a baked motion: a filmstrip of a few frames rendered with Workbench.

Workbench renders without a GPU in background mode (software EGL), in Blender
3.4 as in 5.0; Cycles on the CPU is the fallback. A temporary orthographic
camera frames the character over all chosen frames (so the strip shows how it
moves over the floor), with a floor, a marker on the reach target, and
per-side body colours. Everything the render changes is restored afterwards.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from typing import Iterator, Optional

import bpy
import numpy as np
from mathutils import Vector

from .export import character_objects

TRUNK, LEFT, RIGHT = (0.80, 0.80, 0.78, 1.0), (0.25, 0.48, 0.85, 1.0), (0.92, 0.50, 0.18, 1.0)
FLOOR, TARGET, BACKGROUND = (0.88, 0.88, 0.86, 1.0), (0.85, 0.1, 0.1, 1.0), (0.96, 0.96, 0.97)


def _side(name: str) -> tuple:
    n = name.lower()
    if n.endswith(("_l", ".l", "-l", "left")) or "_l_" in n or "left" in n:
        return LEFT
    if n.endswith(("_r", ".r", "-r", "right")) or "_r_" in n or "right" in n:
        return RIGHT
    return TRUNK


def _bounds(scene, arm, frames) -> tuple[np.ndarray, np.ndarray]:
    mw = arm.matrix_world
    pts = []
    for f in frames:
        scene.frame_set(int(f))
        for pb in arm.pose.bones:
            pts.append(tuple(mw @ pb.head))
            pts.append(tuple(mw @ pb.tail))
    pts = np.array(pts)
    return pts.min(axis=0), pts.max(axis=0)


@contextlib.contextmanager
def _temporary_scene_setup(scene, arm, frames, size, target) -> Iterator[None]:
    lo, hi = _bounds(scene, arm, frames)
    lo[2] = min(lo[2], 0.0)
    made = []
    saved = _render_state(scene)
    colors = {}
    try:
        w, h = size
        cam = _add(scene, made, _camera(lo, hi, w / h))
        _add(scene, made, _floor(lo, hi))
        if target is not None:
            _add(scene, made, _target_marker(target))
        for o in character_objects(bpy.context, arm):
            if o.type == "MESH":
                colors[o.name] = tuple(o.color)
                o.color = _side(o.parent_bone or o.name)
        world = bpy.data.worlds.new("hierneat_render_world")
        world.color = BACKGROUND
        scene.world = world
        scene.camera = cam
        scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = w, h, 100
        scene.render.image_settings.file_format = "PNG"
        scene.render.film_transparent = False
        shading = scene.display.shading
        shading.light, shading.color_type = "STUDIO", "OBJECT"
        shading.show_shadows, shading.show_cavity = True, True
        yield
    finally:
        _remove(made)
        for name, c in colors.items():
            if name in bpy.data.objects:
                bpy.data.objects[name].color = c
        _restore_render_state(scene, saved)


def _render_state(scene) -> dict:
    """What the render setup changes in the scene, to restore afterwards."""
    return {"engine": scene.render.engine, "res": (scene.render.resolution_x, scene.render.resolution_y,
                                                  scene.render.resolution_percentage),
            "camera": scene.camera, "filepath": scene.render.filepath, "world": scene.world,
            "format": scene.render.image_settings.file_format, "frame": scene.frame_current,
            "transparent": scene.render.film_transparent}


def _restore_render_state(scene, saved: dict) -> None:
    """Put back what :func:`_render_state` saved; the temporary world is removed if nothing else uses it."""
    temp_world = scene.world
    scene.world = saved["world"]
    if temp_world is not None and temp_world is not saved["world"] and temp_world.users == 0:
        bpy.data.worlds.remove(temp_world)
    scene.render.engine = saved["engine"]
    (scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage) = saved["res"]
    scene.camera = saved["camera"]
    scene.render.filepath = saved["filepath"]
    scene.render.image_settings.file_format = saved["format"]
    scene.render.film_transparent = saved["transparent"]
    scene.frame_set(saved["frame"])


def _add(scene, made: list, obj):
    """Link a temporary object into the scene (and note it in ``made`` to remove it afterwards)."""
    scene.collection.objects.link(obj)
    made.append(obj)
    return obj


def _remove(made: list) -> None:
    """Remove the temporary objects and their camera or mesh data."""
    for o in made:
        data = o.data
        bpy.data.objects.remove(o, do_unlink=True)
        if isinstance(data, bpy.types.Camera):
            bpy.data.cameras.remove(data)
        elif isinstance(data, bpy.types.Mesh):
            bpy.data.meshes.remove(data)


def _camera(lo: np.ndarray, hi: np.ndarray, aspect: float):
    """An orthographic camera, front-right and a little above, framing the box lo..hi."""
    center = (lo + hi) / 2
    extent = hi - lo
    cam_data = bpy.data.cameras.new("hierneat_render_camera")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = float(max(extent[2] * 1.25, max(extent[0], extent[1]) * 1.25 / aspect) *
                                 max(1.0, aspect))
    cam_data.clip_end = 100.0
    cam = bpy.data.objects.new("hierneat_render_camera", cam_data)
    direction = Vector((0.55, -1.0, 0.28)).normalized()     # front-right, a little above
    cam.location = Vector(center.tolist()) + direction * 12.0
    cam.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
    return cam


def _floor(lo: np.ndarray, hi: np.ndarray):
    """A floor square under the box lo..hi, 20 m wider on each side."""
    center = (lo + hi) / 2
    extent = hi - lo
    half = float(max(extent[0], extent[1]) + 20.0)
    cx, cy = float(center[0]), float(center[1])
    me = bpy.data.meshes.new("hierneat_render_floor")
    me.from_pydata([(cx - half, cy - half, 0), (cx + half, cy - half, 0), (cx + half, cy + half, 0),
                    (cx - half, cy + half, 0)], [], [(0, 1, 2, 3)])
    floor = bpy.data.objects.new("hierneat_render_floor", me)
    floor.color = FLOOR
    return floor


def _target_marker(target):
    """A small red ball that follows ``target`` (a Copy Location constraint)."""
    sm = bpy.data.meshes.new("hierneat_render_target")
    verts, faces = _ico(0.04)
    sm.from_pydata(verts, [], faces)
    marker = bpy.data.objects.new("hierneat_render_target", sm)
    marker.color = TARGET
    con = marker.constraints.new("COPY_LOCATION")
    con.target = target
    return marker


def _ico(r: float):
    t = (1 + 5 ** 0.5) / 2
    v = np.array([(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
                  (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)], float)
    v = v / np.linalg.norm(v, axis=1, keepdims=True) * r
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6),
         (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
         (8, 6, 7), (9, 8, 1)]
    return v.tolist(), f


def _render_to(scene, path: str) -> None:
    scene.render.filepath = path
    errors = []
    for engine in ("BLENDER_WORKBENCH", "CYCLES"):
        scene.render.engine = engine
        if engine == "CYCLES":
            scene.cycles.samples, scene.cycles.device = 16, "CPU"
            scene.cycles.use_denoising = False
        try:
            bpy.ops.render.render(write_still=True)
        except RuntimeError as exc:
            errors.append(f"{engine}: {exc}")
            continue
        if os.path.isfile(path):
            return
        errors.append(f"{engine}: no image written")
    raise RuntimeError("could not render: " + "; ".join(errors))


def _pixels(path: str) -> np.ndarray:
    img = bpy.data.images.load(path)
    try:
        w, h = img.size
        buf = np.empty(w * h * 4, dtype=np.float32)
        img.pixels.foreach_get(buf)
        return buf.reshape(h, w, 4)
    finally:
        bpy.data.images.remove(img)


def render_filmstrip(context: bpy.types.Context, arm: bpy.types.Object, path: str, *, frames: int = 5,
                     size: tuple = (300, 480), target: Optional[bpy.types.Object] = None) -> str:
    """Render ``frames`` evenly spaced frames of the scene range side by side into one PNG at ``path``.

    ``size``: (width, height) pixels of each frame. Returns the absolute path."""
    scene = context.scene
    if frames < 1:
        raise ValueError("the filmstrip needs at least one frame")
    picks = sorted({int(round(f)) for f in np.linspace(scene.frame_start, scene.frame_end, frames)})
    path = os.path.abspath(path)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tiles = []
    with tempfile.TemporaryDirectory(prefix="hierneat_render_") as tmp, \
            _temporary_scene_setup(scene, arm, picks, size, target):
        for f in picks:
            scene.frame_set(f)
            out = os.path.join(tmp, f"frame_{f:05d}.png")
            _render_to(scene, out)
            tiles.append(_pixels(out))
    h = tiles[0].shape[0]
    gap = np.ones((h, 4, 4), np.float32)
    strip = np.concatenate([x for t in tiles for x in (t, gap)][:-1], axis=1)
    img = bpy.data.images.new("hierneat_filmstrip", strip.shape[1], h, alpha=False)
    try:
        img.pixels.foreach_set(strip.ravel())
        img.filepath_raw = path
        img.file_format = "PNG"
        img.save()
    finally:
        bpy.data.images.remove(img)
    return path
