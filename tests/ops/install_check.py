"""Run in a fresh Python with bpy (see test_ops_install.py): install the extension zip into the
user repository of a temporary BLENDER_USER_RESOURCES, enable it, use it, disable it.

usage: python install_check.py <zip> <out-dir>; prints one JSON line "RESULT {...}" at the end.
"""

import importlib
import json
import os
import sys

import bpy

zip_path, out_dir = sys.argv[1], sys.argv[2]
result = {}
bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
# Install first, enable second: the add-on imports mujoco and neat when it registers, and the
# wheels Blender installed for the extension (bundled mujoco with Blender's numpy) must be the
# ones it gets, not this test interpreter's own. One copy of mujoco per process: a second one
# cannot register its plugins.
# Blender writes the wheels into this folder when the extension is enabled; it goes first on
# sys.path (made now, so the import system watches it from the start).
site = os.path.join(bpy.utils.user_resource("EXTENSIONS"), ".local", "lib",
                    f"python{sys.version_info.major}.{sys.version_info.minor}", "site-packages")
os.makedirs(site, exist_ok=True)
sys.path.insert(0, site)
result["mujoco_loaded_before_enable"] = "mujoco" in sys.modules
result["install"] = sorted(bpy.ops.extensions.package_install_files(
    filepath=zip_path, repo="user_default", enable_on_install=True))
result["site_packages"] = sorted(os.listdir(site))
module = importlib.import_module("bl_ext.user_default.blender_hierneat")
result["module_file"] = module.__file__
result["package"] = module.__package__
import mujoco  # noqa: E402
import neat  # noqa: E402

result["mujoco_file"] = mujoco.__file__
result["neat_file"] = neat.__file__

result["add_humanoid"] = sorted(bpy.ops.hierneat.add_humanoid())
rig_files = importlib.import_module("bl_ext.user_default.blender_hierneat.sim.rig.files")
result["rig_path"] = rig_files.find_rig()
xml = os.path.join(out_dir, "installed.xml")
result["export_mjcf"] = sorted(bpy.ops.hierneat.export_mjcf(filepath=xml))
model = mujoco.MjModel.from_xml_path(xml)
result["nbody"] = model.nbody
result["panel"] = bpy.types.Panel.bl_rna_get_subclass_py("HIERNEAT_PT_main") is not None

# training from the installed extension: the worker imports the installed copy and its wheels
import time  # noqa: E402

training = importlib.import_module("bl_ext.user_default.blender_hierneat.ops.training")
jobs = importlib.import_module("bl_ext.user_default.blender_hierneat.sim.training.jobs")
tr = bpy.context.scene.hierneat.training
tr.train_standing = tr.train_reaching = False
tr.population, tr.generations = 12, 1
result["train"] = sorted(bpy.ops.hierneat.train(workers=1, folder=out_dir))
job = training.active_job()
result["worker_module"] = job.command[job.command.index("-m") + 1]
result["worker_paths"] = jobs.import_paths()
deadline = time.monotonic() + 120
while not job.status.finished and time.monotonic() < deadline:
    training.check_active_job()
    time.sleep(0.2)
result["train_state"] = job.status.state
result["train_message"] = job.status.message
with open(job.log_path, encoding="utf-8") as fh:
    result["worker_log"] = fh.read()[-2000:]

import addon_utils  # noqa: E402

addon_utils.disable("bl_ext.user_default.blender_hierneat", default_set=True)
result["after_disable"] = hasattr(bpy.types.Scene, "hierneat") or hasattr(bpy.ops.hierneat, "add_humanoid") \
    and bpy.types.Operator.bl_rna_get_subclass_py("HIERNEAT_OT_add_humanoid") is not None
print("RESULT " + json.dumps(result))
sys.stdout.flush()
# bpy 4.2 as a module can crash while the interpreter tears down after an extension was
# enabled; everything has been checked and printed, so leave without the teardown.
os._exit(0)
