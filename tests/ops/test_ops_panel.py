"""The sidebar panel's draw functions only reference properties and operators that exist.

Background Blender has no UI to draw into, so a recording layout stands in for
UILayout and checks every ``prop``/``prop_search``/``operator`` call."""

import pytest

from ops_helpers import BPY_REASON, activate, make_armature

bpy = pytest.importorskip("bpy", reason=BPY_REASON)
from ops_helpers import addon, fresh_blender_file  # noqa: E402,F401 - fixtures

from blender_hierneat.ops import panel  # noqa: E402


@pytest.fixture(autouse=True)
def no_followed_job_history():
    """The module history belongs to the followed job; these tests set the panel state by hand."""
    from blender_hierneat.ops import training

    training._history.clear()
    yield
    training._history.clear()


class FakeOperatorProps:
    def __init__(self, idname):
        op = getattr(bpy.ops.hierneat, idname.split(".", 1)[1])
        object.__setattr__(self, "_props", set(op.get_rna_type().properties.keys()))

    def __setattr__(self, name, value):
        assert name in self._props, f"operator has no property {name!r}"


class RecordingLayout:
    def __init__(self, log):
        self.log = log

    def column(self, **kw):
        return self

    row = box = split = column

    def label(self, *, text="", icon="NONE"):
        # the default sidebar (229 px) holds this many characters: nothing may be cut
        assert len(text) <= panel.wrap_width(bpy.context), f"label too long for the sidebar: {text!r}"
        self.log.append(("label", text))

    def progress(self, *, factor=0.0, type="BAR", text=""):
        assert 0.0 <= factor <= 1.0
        self.log.append(("progress", text))

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties.keys(), f"{data} has no property {name!r}"
        self.log.append(("prop", name))

    def template_list(self, list_type, list_id, data, prop, active_data, active_prop, **kw):
        assert hasattr(bpy.types, list_type), list_type
        assert prop in data.bl_rna.properties.keys() and active_prop in active_data.bl_rna.properties.keys()
        self.log.append(("template_list", prop))

    def prop_search(self, data, name, search_data, search_name, **kw):
        assert name in data.bl_rna.properties.keys() and hasattr(search_data, search_name)
        self.log.append(("prop_search", name))

    def operator(self, idname, **kw):
        assert idname.startswith("hierneat.") and hasattr(bpy.types, "HIERNEAT_OT_" + idname.split(".")[1]), idname
        self.log.append(("operator", idname))
        return FakeOperatorProps(idname)


@pytest.mark.parametrize("with_armature", [False, True])
def test_sections_draw(with_armature):
    if with_armature:
        activate(make_armature())
    log = []
    layout = RecordingLayout(log)
    panel.draw_rig(layout, bpy.context)
    panel.draw_playback(layout, bpy.context)
    ops = [x[1] for x in log if x[0] == "operator"]
    assert ops == ["hierneat.add_humanoid", "hierneat.guess_roles", "hierneat.export_mjcf", "hierneat.push_add",
                   "hierneat.push_remove", "hierneat.bake", "hierneat.export_animation"]
    assert ("template_list", "scene_pushes") in log
    roles = [x[1] for x in log if x[0] == ("prop_search" if with_armature else "prop") and x[1].startswith("role_")]
    assert len(roles) == 8
    for cls in panel.CLASSES:
        assert cls.bl_category == "HierNEAT" and cls.bl_space_type == "VIEW_3D" and cls.bl_region_type == "UI"


@pytest.mark.parametrize("state", ["IDLE", "RUNNING", "DONE", "CANCELLED", "FAILED"])
def test_training_section_draws_in_every_state(state):
    job = bpy.context.window_manager.hierneat_job
    job.state, job.module, job.module_index, job.module_count = state, "standing", 1, 3
    job.generation, job.generations, job.best, job.fitness_max = 4, 25, 123.4, 600.0
    job.progress, job.elapsed, job.remaining = 0.3, 75.0, 190.0
    job.message = "training failed: boom" if state == "FAILED" else ""
    job.controller = "/x/controller.json" if state in ("DONE", "CANCELLED") else ""
    log = []
    panel.draw_training(RecordingLayout(log), bpy.context)
    ops = [x[1] for x in log if x[0] == "operator"]
    offered = ["hierneat.use_trained_controller"] if state in ("DONE", "CANCELLED") else []   # not set silently
    assert ops == (["hierneat.train_cancel"] if state == "RUNNING" else ["hierneat.train"]) + offered
    labels = [x[1] for x in log if x[0] == "label"]
    props = [x[1] for x in log if x[0] == "prop"]
    assert {"train_posing", "train_standing", "train_reaching", "mode", "population", "generations", "seed"} <= set(props)
    if state == "IDLE":
        assert not any(x[0] == "progress" for x in log)
        return
    assert ("progress", "30%") in log
    assert "standing (2/3)" in labels and "Generation 4/25" in labels and "Best 123.4 of 600" in labels
    assert "Elapsed 1:15" in labels and (("About 3:10 left" in labels) == (state == "RUNNING"))
    assert [x for x in log if x[0] == "progress"] == [("progress", "30%")]           # drawn once
    if state == "FAILED":
        assert "training failed: boom" in labels


def test_long_messages_wrap_whole_at_the_default_width():
    job = bpy.context.window_manager.hierneat_job
    job.state = "FAILED"
    job.message = ("training failed: ValueError: unknown train setting 'no_such_setting' in "
                   "/home/someone/projects/a_long_folder_name/settings.json (worker exit code 1)")
    log = []
    panel.draw_training(RecordingLayout(log), bpy.context)
    text = " ".join(x[1] for x in log if x[0] == "label")
    for word in job.message.split():
        assert word in text or word in text.replace(" ", ""), word


def test_finished_modules_each_from_their_own_events():
    """One poll with posing's last generation, module_done and standing's first: posing keeps its own numbers."""
    from blender_hierneat.ops import training

    training._history.clear()
    st = type("S", (), {})()
    st.events = [{"type": "generation", "module": "posing", "generation": 2, "generations": 3, "best": 410.5},
                 {"type": "module_done", "module": "posing", "generations_run": 3, "target_met": False,
                  "kept": {"generation": 2, "choice": "best check"}},
                 {"type": "generation", "module": "standing", "generation": 0, "generations": 3, "best": 90.0}]
    training._record(st)
    job = bpy.context.window_manager.hierneat_job
    job.state, job.module, job.module_index, job.module_count = "RUNNING", "standing", 1, 2
    job.generation, job.generations, job.best = 1, 3, 90.0
    log = []
    panel.draw_training(RecordingLayout(log), bpy.context)
    labels = [x[1] for x in log if x[0] == "label"]
    assert "posing: 3 gen, 410.5" in labels and "Generation 1/3" in labels and "Best 90.0" in labels
    # the module's verdict under it, whole at the default sidebar width (each label is checked to fit)
    assert "target missed in 3 generations; kept generation 2's choice" in " ".join(labels)
    training._history.clear()
    training._targets.clear()


def test_playback_section_shows_only_the_controllers_modules(tmp_path):
    from ops_helpers import train_controller_cli

    pb = bpy.context.scene.hierneat.playback
    pb.controller_path = train_controller_cli(tmp_path, modules="posing,standing")
    log = []
    panel.draw_playback(RecordingLayout(log), bpy.context)
    props = [x[1] for x in log if x[0] == "prop"]
    assert "use_posing" in props and "use_standing" in props and "use_reaching" not in props
    assert {"pushes", "reach", "reach_target", "seed", "controller_path"} <= set(props)
    pb.source = "TRAJECTORY"
    log = []
    panel.draw_playback(RecordingLayout(log), bpy.context)
    assert "trajectory_path" in [x[1] for x in log if x[0] == "prop"]


def test_format_seconds():
    assert [panel.format_seconds(s) for s in (0, 59.6, 61, 3600, 3725)] == ["0:00", "1:00", "1:01", "1:00:00",
                                                                         "1:02:05"]


def test_sparkline_is_the_fitness_curve_in_one_label():
    assert panel.sparkline([1.0, 2.0, 3.0, 3.0], 10) == "▁▅██"
    assert panel.sparkline([5.0] * 3, 10) == "▅▅▅" and panel.sparkline([], 10) == ""
    assert panel.sparkline(list(range(100)), 20) == panel.sparkline(list(range(80, 100)), 20)   # the last 20
    assert len(panel.sparkline(list(range(100)), 27)) <= 27


def test_a_running_bake_shows_its_bar_its_phase_and_cancel_then_its_outcome_whole():
    from blender_hierneat.ops import baking

    state = bpy.context.window_manager.hierneat_bake
    state.state, state.progress, state.message = "RUNNING", 0.4, "sampling target: 40%"
    log = []
    assert baking.draw_bake(RecordingLayout(log), bpy.context) is True
    assert ("label", "sampling target: 40%") in log and ("operator", "hierneat.bake_cancel") in log
    assert ("progress", "Baking 40%") in log or ("prop", "percent") in log      # Blender 4.0+ / 3.4
    state.state = "FAILED"
    state.message = ("bake failed: armature 'Armature' has no bone(s) pelvis, thigh_l that the controller "
                     "(trained on rig 'humanoid16') drives (2 of its 16 bones are missing: another rig?)")
    log = []
    assert baking.draw_bake(RecordingLayout(log), bpy.context) is False
    text = " ".join(x[1] for x in log if x[0] == "label")
    assert text == state.message                                  # wrapped into labels, none cut


def test_a_placed_push_row_fits_the_list_at_the_default_width():
    """A list row at the default sidebar width holds about 13 characters (screenshot: two labels
    cut "Frame 61" to "Fra…")."""
    from blender_hierneat.ops import pushes

    pb = bpy.context.scene.hierneat.playback
    item = pb.scene_pushes.add()
    item.frame, item.force = 1000, 1500.0
    assert pushes.push_row_text(item) == "1000: 1500 N" and len(pushes.push_row_text(item)) <= 13
