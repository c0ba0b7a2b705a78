"""Scene settings: one PropertyGroup per concern under ``scene.hierneat``.

``scene.hierneat.rig``      reading and exporting the rig (roles, options, paths)
``scene.hierneat.training`` what to evolve (modules, hierarchical or baseline, budget, seed)
``scene.hierneat.playback`` baking a controller or a trajectory, exporting the animation

Transient job state (progress of a running training) lives on the
WindowManager (``window_manager.hierneat_job``, see :mod:`.training`), not in
the file.

Add a concern (e.g. training) by defining its PropertyGroup here, adding it to
CLASSES before ``HIERNEAT_PG_scene`` and a PointerProperty to that class.
The operators turn these into plain ``sim`` dataclasses (:func:`import_options`).
"""

# No `from __future__ import annotations`: Blender reads the property annotations as objects.
import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty,
                       PointerProperty, StringProperty)

from ..sim.control.playback import PlaybackRequest
from ..sim.physics.tasks import TASKS
from ..sim.rig.armature import ImportOptions
from ..sim.rig.spec import ROLE_NAMES

# Blender 5.0 warns when a '//' path is stored in a path property without this option (older ones lack it).
BLEND_RELATIVE = {"PATH_SUPPORTS_BLEND_RELATIVE"} if bpy.app.version >= (5, 0, 0) else set()

ROLE_LABELS = {
    "pelvis": "Pelvis (root)",
    "head": "Head",
    "left_foot": "Left Foot",
    "right_foot": "Right Foot",
    "left_toes": "Left Toes",
    "right_toes": "Right Toes",
    "right_hand": "Right Hand",
    "right_shoulder": "Right Shoulder",
}


def _role_property(role: str) -> StringProperty:
    return StringProperty(
        name=ROLE_LABELS[role],
        description=f"Bone that plays the {ROLE_LABELS[role].lower()} role; empty: guessed from the bone names",
        default="",
    )


class HIERNEAT_PG_rig(bpy.types.PropertyGroup):
    """How an armature becomes a RigSpec and where it is written."""

    __annotations__ = {f"role_{r}": _role_property(r) for r in ROLE_NAMES}

    rig_file: StringProperty(
        name="Rig File",
        description="RigSpec JSON for Add Humanoid; empty: the default 16-body humanoid",
        subtype="FILE_PATH", options=BLEND_RELATIVE,
        default="",
    )
    deform_only: BoolProperty(
        name="Deform Bones Only",
        description="Only deform bones become bodies; the others merge into their parent",
        default=True,
    )
    merge_fingers: BoolProperty(
        name="Merge Fingers",
        description="Finger bones merge into the hand instead of becoming bodies",
        default=True,
    )
    keep_twist_bones: BoolProperty(
        name="Keep Twist Bones",
        description="Twist/roll and segment (.001) bones become bodies of their own instead of merging "
                    "into their main segment",
        default=False,
    )
    visual_meshes: BoolProperty(
        name="Visual Meshes",
        description="Store each body's piece of mesh in the RigSpec (for MuJoCo visuals)",
        default=True,
    )
    total_mass: FloatProperty(
        name="Total Mass",
        description="Mass shared out over the bodies (kg), as Masses says; "
                    "masses stored by Add Humanoid take precedence",
        default=70.0, min=1.0, max=10000.0, unit="MASS",
    )
    masses: EnumProperty(
        name="Masses",
        description="How Total Mass is shared out over the bodies",
        items=[("human", "Human", "Winter's segment table (pelvis, trunk, head, arms, legs, feet) for a humanoid; "
                                  "a rig that is no humanoid falls back to collider volume, and the report says why"),
               ("volume", "Volume", "In proportion to each body's collider volume (creatures)")],
        default="human",
    )
    mjcf_path: StringProperty(
        name="MJCF File",
        description="Where Export MJCF writes (.xml: MuJoCo model, .json: RigSpec)",
        subtype="FILE_PATH", options=BLEND_RELATIVE,
        default="//character.xml",
    )

    def roles_dict(self) -> dict[str, str]:
        return {r: getattr(self, f"role_{r}").strip() for r in ROLE_NAMES if getattr(self, f"role_{r}").strip()}


MODULES = TASKS          # the one list of modules (sim/physics/tasks.py), in training order


class HIERNEAT_PG_training(bpy.types.PropertyGroup):
    """What ``hierneat.train`` evolves (the training CLI's options)."""

    train_posing: BoolProperty(name="Posing", default=True, description="Evolve the posing module")
    train_standing: BoolProperty(name="Standing", default=True, description="Evolve the standing module")
    train_reaching: BoolProperty(name="Reaching", default=True, description="Evolve the reaching module")
    mode: EnumProperty(
        name="Mode",
        items=(("HIERARCHICAL", "Hierarchical", "One module after another, earlier modules frozen and kept on"),
               ("BASELINE", "Baseline", "The last module's task from scratch in one network (for comparison)")),
        default="HIERARCHICAL",
    )
    population: IntProperty(name="Population", default=100, min=4, soft_max=500,
                            description="Genomes per generation")
    generations: IntProperty(name="Generations", default=0, min=0, soft_max=500,
                             description="Generations per module; 0: the trainer's per-module budgets")
    seed: IntProperty(name="Seed", default=1, min=0, description="Same seed and settings: same controller")
    preview: BoolProperty(name="Live Preview", default=False,
                          description="While training, a ghost copy of the armature plays the best genome of the "
                                      "module being trained on a 3 s episode from the first frame, refreshed "
                                      "each generation")

    def modules(self) -> list[str]:
        return [m for m in MODULES if getattr(self, f"train_{m}")]


class HIERNEAT_PG_push(bpy.types.PropertyGroup):
    """A push the user places: at a frame, a force in a world direction at the pelvis, for a while."""

    frame: IntProperty(name="Frame", default=1, description="Scene frame at which the push begins")
    direction: FloatVectorProperty(name="Direction", size=3, default=(1.0, 0.0, 0.0), subtype="XYZ",
                                   description="World direction of the push (normalised when baked)")
    force: FloatProperty(name="Force", default=120.0, min=0.0, soft_max=1000.0, unit="NONE",
                         description="Force at the pelvis, newtons (training's pushes: 50-150 N)")
    duration: FloatProperty(name="Duration", default=0.15, min=0.01, soft_max=1.0, unit="TIME_ABSOLUTE",
                            description="How long the push lasts, seconds")


class HIERNEAT_PG_playback(bpy.types.PropertyGroup):
    """Baking a controller (or a trajectory) onto the armature and exporting the animation."""

    source: EnumProperty(
        name="Source",
        items=(("CONTROLLER", "Controller", "Simulate a controller over the scene's frame range"),
               ("TRAJECTORY", "Trajectory", "Bake a trajectory file as it is")),
        default="CONTROLLER",
    )
    controller_path: StringProperty(
        name="Controller",
        description="Controller JSON to play; set by training when it ends",
        subtype="FILE_PATH", options=BLEND_RELATIVE,
        default="",
    )
    use_posing: BoolProperty(name="Posing", default=True, description="Posing module on during playback")
    use_standing: BoolProperty(name="Standing", default=True, description="Standing module on during playback")
    use_reaching: BoolProperty(name="Reaching", default=True, description="Reaching module on during playback")
    pushes: BoolProperty(name="Pushes", default=False,
                         description="Random pushes at the pelvis (the standing task's: 50-150 N every 2 s)")
    reach: BoolProperty(name="Reach", default=False,
                        description="Run the reach cycle (reach, return, reach...) towards the target")
    reach_target: PointerProperty(
        name="Target", type=bpy.types.Object,
        description="Object whose world position is the reach target (may be animated); "
                    "empty: random targets from the seed",
    )
    seed: IntProperty(name="Seed", default=0, min=0, description="Seed of the pushes and random targets")
    scene_pushes: CollectionProperty(type=HIERNEAT_PG_push, name="Placed Pushes",
                                     description="Pushes at chosen frames, applied by Bake Controller")
    push_index: IntProperty(name="Active Push", default=0, min=0)
    show_pushes: BoolProperty(name="Show Pushes", default=True,
                              description="Draw the placed pushes as arrows in the viewport at their frames")
    trajectory_path: StringProperty(
        name="Trajectory",
        description="Trajectory JSON (hierneat-trajectory/1) to bake",
        subtype="FILE_PATH", options=BLEND_RELATIVE,
        default="",
    )
    export_format: EnumProperty(
        name="Format",
        items=(("GLB", "glTF Binary (.glb)", "Khronos glTF, one binary file"),
               ("FBX", "FBX (.fbx)", "Autodesk FBX")),
        default="GLB",
    )
    export_path: StringProperty(
        name="Export File",
        description="Where Export Animation writes",
        subtype="FILE_PATH", options=BLEND_RELATIVE,
        default="//character.glb",
    )


class HIERNEAT_PG_scene(bpy.types.PropertyGroup):
    """Everything HierNEAT keeps on a scene."""

    rig: PointerProperty(type=HIERNEAT_PG_rig)
    training: PointerProperty(type=HIERNEAT_PG_training)
    playback: PointerProperty(type=HIERNEAT_PG_playback)


def import_options(rig: HIERNEAT_PG_rig) -> ImportOptions:
    """The rig settings as the plain dataclass ``sim`` reads."""
    return ImportOptions(deform_only=rig.deform_only, merge_fingers=rig.merge_fingers,
                         keep_twist_bones=rig.keep_twist_bones, visual_meshes=rig.visual_meshes, total_mass=rig.total_mass,
                         masses=rig.masses, roles=rig.roles_dict())


def playback_request(playback: HIERNEAT_PG_playback) -> PlaybackRequest:
    """The panel's playback settings as the one request ``sim`` resolves: the modules by task
    (a baseline's reaching module follows Reaching), pushes, the reach cycle, the seed. The
    scene-dependent parts (frame range, fps, a target object's path) are added by
    :func:`.playback.play_for_scene`."""
    return PlaybackRequest(modules=tuple(m for m in TASKS if getattr(playback, f"use_{m}")),
                           pushes=playback.pushes, reach=playback.reach, seed=playback.seed)


CLASSES = (HIERNEAT_PG_rig, HIERNEAT_PG_training, HIERNEAT_PG_push, HIERNEAT_PG_playback, HIERNEAT_PG_scene)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register() -> None:
    _register_classes()
    bpy.types.Scene.hierneat = PointerProperty(type=HIERNEAT_PG_scene)


def unregister() -> None:
    del bpy.types.Scene.hierneat
    _unregister_classes()
