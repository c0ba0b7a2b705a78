"""The sidebar panel's draw functions only reference properties and operators that exist.

Background Blender has no UI to draw into, so a recording layout stands in for
UILayout and checks every ``prop``/``prop_search``/``operator`` call."""

import pytest

from ops_helpers import BPY_REASON, activate, make_armature

bpy = pytest.importorskip("bpy", reason=BPY_REASON)
from ops_helpers import addon, fresh_blender_file  # noqa: E402,F401 - fixtures

from blender_hierneat.ops import panel  # noqa: E402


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

    row = box = column

    def label(self, *, text="", icon="NONE"):
        self.log.append(("label", text))

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties.keys(), f"{data} has no property {name!r}"
        self.log.append(("prop", name))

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
    assert ops == ["hierneat.add_humanoid", "hierneat.guess_roles", "hierneat.export_mjcf", "hierneat.bake",
                   "hierneat.export_animation"]
    roles = [x[1] for x in log if x[0] == ("prop_search" if with_armature else "prop") and x[1].startswith("role_")]
    assert len(roles) == 8
    for cls in panel.CLASSES:
        assert cls.bl_category == "HierNEAT" and cls.bl_space_type == "VIEW_3D" and cls.bl_region_type == "UI"
