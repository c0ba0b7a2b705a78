"""The ``hierneat.*`` operators: the public API for scripts and the panel.

Every operator turns its failure into ``self.report({'ERROR'}, message)`` and
returns ``{'CANCELLED'}``; warnings (fallback colliders, renamed bodies...) are
reported as ``{'WARNING'}``. An unexpected exception is reported too (with the
traceback on the console), never left to break the UI.
"""

# No `from __future__ import annotations`: Blender reads the property annotations as objects.
import os
import traceback
from typing import Callable

import bpy
from bpy.props import EnumProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from ..sim.rig.spec import ROLE_NAMES, RigError, RigSpec
from ..sim.util.jsonio import USER_ERRORS, atomic_write_text
from ..sim.rig.files import DEFAULT_RIG, find_rig
from ..sim.control.trajectory import Trajectory
from . import bake as bake_mod
from . import baking
from ..sim.control import playback as sim_playback
from . import export as export_mod
from . import playback as playback_mod
from . import report_panel
from .props import BLEND_RELATIVE, import_options, playback_request
from .rig_create import build_armature
from .rig_extract import extract_rigspec, find_armature



def _run(op: bpy.types.Operator, fn: Callable[[], set[str]]) -> set[str]:
    try:
        return fn()
    except USER_ERRORS as exc:
        op.report({"ERROR"}, str(exc))
    except Exception as exc:  # a bug: tell the user, keep Blender running
        traceback.print_exc()
        op.report({"ERROR"}, f"HierNEAT internal error ({type(exc).__name__}: {exc}); see the console")
    return {"CANCELLED"}


def _warn(op: bpy.types.Operator, warnings: list[str]) -> None:
    for w in warnings:
        op.report({"WARNING"}, w)


def resolve_path(path: str, what: str) -> str:
    """An absolute path from a Blender path (``//`` = next to the .blend); RigError if it cannot be."""
    if not path:
        raise RigError(f"no {what} given")
    if path.startswith("//") and not bpy.data.filepath:
        raise RigError(f"the {what} {path!r} is relative to the .blend file, which is not saved yet; "
                       f"save it first or choose an absolute path")
    return os.path.abspath(bpy.path.abspath(path))


def build_mjcf_text(spec: RigSpec) -> str:
    """``sim.physics.mjcf.build_mjcf``; a missing MuJoCo becomes a clear error."""
    try:
        from ..sim.physics.mjcf import build_mjcf

        return build_mjcf(spec)
    except ImportError as exc:
        raise RigError(f"cannot build the MuJoCo model: {exc} (the extension bundles mujoco-core; "
                       f"reinstall it, or export a .json RigSpec)") from None


class HIERNEAT_OT_add_humanoid(bpy.types.Operator):
    """Add a character from a RigSpec: an armature with one mesh per body"""

    bl_idname = "hierneat.add_humanoid"
    bl_label = "Add Humanoid"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="Rig File", subtype="FILE_PATH", default="", options=BLEND_RELATIVE,
                             description="RigSpec JSON; empty: the scene's rig file, else the default humanoid")

    def execute(self, context: bpy.types.Context) -> set[str]:
        def go() -> set[str]:
            name = self.filepath or context.scene.hierneat.rig.rig_file
            path = find_rig(resolve_path(name, "rig file") if name else DEFAULT_RIG)
            spec = RigSpec.load(path)
            obj = build_armature(context, spec)
            rig = context.scene.hierneat.rig
            for role in ROLE_NAMES:
                setattr(rig, f"role_{role}", spec.body(getattr(spec.roles, role)).bone)
            self.report({"INFO"}, f"added {obj.name!r}: {len(spec.bodies)} bodies, {len(spec.dofs)} DoFs")
            return {"FINISHED"}

        return _run(self, go)


class HIERNEAT_OT_guess_roles(bpy.types.Operator):
    """Fill the role fields from the active armature's bone names"""

    bl_idname = "hierneat.guess_roles"
    bl_label = "Guess Roles"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context: bpy.types.Context) -> set[str]:
        def go() -> set[str]:
            rig = context.scene.hierneat.rig
            options = import_options(rig)
            options.roles = {}
            spec, warnings = extract_rigspec(context, find_armature(context), options)
            _warn(self, warnings)
            for role in ROLE_NAMES:
                setattr(rig, f"role_{role}", spec.body(getattr(spec.roles, role)).bone)
            self.report({"INFO"}, "roles guessed from the bone names; check them in the panel")
            return {"FINISHED"}

        return _run(self, go)


class HIERNEAT_OT_export_mjcf(bpy.types.Operator, ExportHelper):
    """Export the active armature as a MuJoCo model (.xml) or a RigSpec (.json)"""

    bl_idname = "hierneat.export_mjcf"
    bl_label = "Export MJCF"
    bl_options = {"REGISTER"}

    filename_ext = ".xml"
    filter_glob: StringProperty(default="*.xml;*.json", options={"HIDDEN"})

    def execute(self, context: bpy.types.Context) -> set[str]:
        def go() -> set[str]:
            path = resolve_path(self.filepath or context.scene.hierneat.rig.mjcf_path, "MJCF file path")
            spec, warnings = extract_rigspec(context, find_armature(context),
                                             import_options(context.scene.hierneat.rig))
            _warn(self, warnings)
            xml = None if path.lower().endswith(".json") else build_mjcf_text(spec)
            from ..sim.physics.report import export_report

            report = export_report(spec, warnings)     # compiles and simulates: fails before anything is written
            if xml is None:
                spec.save(path)
                what = "RigSpec"
            else:
                atomic_write_text(path, xml)
                what = "MJCF"
            report_panel.store_report(context, report)
            self.report({"INFO"}, f"wrote {what} {path}: {report.headline()}; PD alone: {report.pd_line()}")
            return {"FINISHED"}

        return _run(self, go)


class HIERNEAT_OT_bake(bpy.types.Operator):
    """Bake onto the active armature over the scene's frame range: a controller simulated with the
    panel's modules, pushes and reach target, or a trajectory file"""

    bl_idname = "hierneat.bake"
    bl_label = "Bake"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="Trajectory", subtype="FILE_PATH", default="", options=BLEND_RELATIVE,
                             description="Trajectory JSON to bake as it is; empty: the panel's source")
    controller: StringProperty(name="Controller", subtype="FILE_PATH", default="", options=BLEND_RELATIVE,
                               description="Controller JSON to simulate; empty: the panel's controller")
    save_trajectory: StringProperty(name="Save Trajectory", subtype="FILE_PATH", default="",
                                    options={"SKIP_SAVE"} | BLEND_RELATIVE,
                                    description="Also write the simulated trajectory here (JSON)")
    worker: EnumProperty(name="Simulate In", default="AUTO", options={"SKIP_SAVE"},
                         items=(("AUTO", "Auto", "A worker process with a window (Blender stays responsive), "
                                                 "this process in background mode"),
                                ("WORKER", "Worker", "A worker process; the keys are written when it is done"),
                                ("HERE", "Here", "This process; the keys are written before the operator returns")),
                         description="Where a controller is simulated")

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if baking.running():
            cls.poll_message_set("a bake is running; cancel it first")
            return False
        return True

    def execute(self, context: bpy.types.Context) -> set[str]:
        def go() -> set[str]:
            scene = context.scene
            pb = scene.hierneat.playback
            arm = find_armature(context)
            use_trajectory = bool(self.filepath) or (not self.controller and pb.source == "TRAJECTORY")
            if use_trajectory:
                traj = Trajectory.load(resolve_path(self.filepath or pb.trajectory_path, "trajectory file"))
                what = "the trajectory"
            else:
                path = self.controller or pb.controller_path or context.window_manager.hierneat_job.controller
                if not path:
                    raise RigError("no controller: train one, or choose a controller file in the panel")
                request = playback_request(pb)
                target = pb.reach_target if request.reach else None
                save = resolve_path(self.save_trajectory, "trajectory output path") if self.save_trajectory else ""
                if self.worker == "WORKER" or (self.worker == "AUTO" and not bpy.app.background):
                    # the controller is read, the target sampled and the motion simulated off the
                    # main thread or a few frames a timer tick (.baking); the keys come when it is done
                    baking.start(context, arm, resolve_path(path, "controller file"), request, target, save)
                    self.report({"INFO"}, "baking in the background: the keys are written when the "
                                          "simulation is done")
                    return {"FINISHED"}
                ctl = playback_mod.load_controller(resolve_path(path, "controller file"))
                bake_mod.check_bake_target(arm, [b.bone for b in ctl.spec.bodies],   # before simulating
                                           f"the controller (trained on rig {ctl.spec.name!r})")
                full = playback_mod.scene_request(scene, arm, ctl, request, target=target)
                traj, result = sim_playback.play(ctl, full)
                what = f"{playback_mod.describe_request(ctl, request, target)}: " \
                       f"{playback_mod.describe(ctl, traj, result, full)}"
            if self.save_trajectory:
                traj.save(resolve_path(self.save_trajectory, "trajectory output path"))
            action = bake_mod.bake_trajectory(arm, traj, scene=scene)
            frames, _ = bake_mod.sample_frames(traj, scene.frame_start, scene.frame_end, bake_mod.scene_fps(scene))
            if frames[-1] < scene.frame_end:
                self.report({"WARNING"}, f"the trajectory ends at frame {int(frames[-1])}, before the scene's "
                                         f"end frame {scene.frame_end}")
            self.report({"INFO"}, f"baked {len(frames)} frames of {len(traj.bodies)} bones into {action.name!r} "
                                  f"({what})")
            return {"FINISHED"}

        return _run(self, go)


class HIERNEAT_OT_export_animation(bpy.types.Operator, ExportHelper):
    """Export the active armature, its meshes and its action as glTF binary or FBX"""

    bl_idname = "hierneat.export_animation"
    bl_label = "Export Animation"
    bl_options = {"REGISTER"}

    filename_ext = ".glb"
    filter_glob: StringProperty(default="*.glb;*.fbx", options={"HIDDEN"})
    format: EnumProperty(name="Format", items=(("GLB", "glTF Binary", ""), ("FBX", "FBX", "")), default="GLB")

    def check(self, context: bpy.types.Context) -> bool:
        self.filename_ext = export_mod.FORMATS[self.format]
        return super().check(context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        def go() -> set[str]:
            path = resolve_path(self.filepath or context.scene.hierneat.playback.export_path, "export file path")
            written = export_mod.export_animation(context, find_armature(context), path, self.format)
            self.report({"INFO"}, f"wrote {written} ({os.path.getsize(written)} bytes)")
            return {"FINISHED"}

        return _run(self, go)


CLASSES = (HIERNEAT_OT_add_humanoid, HIERNEAT_OT_guess_roles, HIERNEAT_OT_export_mjcf, HIERNEAT_OT_bake,
           HIERNEAT_OT_export_animation)
register, unregister = bpy.utils.register_classes_factory(CLASSES)
