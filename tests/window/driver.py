"""Runs inside a real Blender window (see test_window.py): enables the add-on as the README says,
installs its dependencies with the panel's button, then drives the panel's operators from a timer
sequence and records what the user would see. Writes RESULTS (JSON) and screenshots to OUT.

Environment: HIERNEAT_WINDOW_OUT (folder), HIERNEAT_WINDOW_SETTINGS (a tiny --settings JSON),
HIERNEAT_WINDOW_BAKE_FRAMES (frames to bake, default 1000).
"""

import json
import os
import subprocess
import time
import traceback

import bpy

OUT = os.environ["HIERNEAT_WINDOW_OUT"]
SETTINGS = os.environ["HIERNEAT_WINDOW_SETTINGS"]
BAKE_FRAMES = int(os.environ.get("HIERNEAT_WINDOW_BAKE_FRAMES", "1000"))
R = {"steps": [], "gaps": {}, "progress": [], "pids": [], "errors": []}
_phase = ["start"]
_last = [time.monotonic()]
_draws = [0]
R["big_gaps"] = []
R["slowest"] = {}


def untimed(fn, *args, **kw):
    """Run a driver action that blocks (a screenshot, xdotool) without charging it to the add-on."""
    try:
        return fn(*args, **kw)
    finally:
        _last[0] = time.monotonic()


def timed(name, fn, into="slowest"):
    """``fn`` wrapped to record its slowest call (seconds) under ``name`` in ``R[into]``."""
    R.setdefault(into, {})

    def wrapper(*args, **kw):
        t = time.monotonic()
        try:
            return fn(*args, **kw)
        finally:
            d = time.monotonic() - t
            if d > R[into].get(name, 0.0):
                R[into][name] = round(d, 4)
    return wrapper


def start_training(**kw) -> list:
    """Click Start Training (``hierneat.train`` with ``kw``); its seconds to return and the load
    average are appended to R["starts"]."""
    load = os.getloadavg()[0]
    t = time.monotonic()
    with override():
        out = sorted(bpy.ops.hierneat.train(**kw))
    R.setdefault("starts", []).append({"seconds": round(time.monotonic() - t, 3), "load": load})
    return out


def cpu_probe() -> float:
    """Seconds for a fixed pure-Python workload of the kind Start Training does on the main thread
    (dicts, lists, floats, JSON), best of 5: how fast this machine runs Python right now."""
    import copy

    data = [{"name": f"b{i}", "pos": [i * 0.1, i * 0.2, i * 0.3],
             "dofs": [{"k": j, "range": [-1.0 - j, 1.0 + j]} for j in range(3)]} for i in range(2000)]
    best = float("inf")
    for _ in range(5):
        t = time.perf_counter()
        json.loads(json.dumps(data))
        copy.deepcopy(data)
        best = min(best, time.perf_counter() - t)
    return round(best, 4)


def gap_meter():
    """Called as often as the event loop allows (every 5 ms when idle): the largest gap per phase is
    how long the UI was blocked."""
    now = time.monotonic()
    gap = now - _last[0]
    _last[0] = now
    key = _phase[0]
    R["gaps"][key] = max(R["gaps"].get(key, 0.0), gap)
    if gap > 0.1:
        R["big_gaps"].append((round(now - T0, 2), key, round(gap, 3)))
    return 0.005


def phase(name):
    _phase[0] = name
    _last[0] = time.monotonic()
    R["steps"].append((round(time.monotonic() - T0, 2), name))


def window():
    return bpy.context.window_manager.windows[0]


def area_of(kind):
    return next(a for a in window().screen.areas if a.type == kind)


def region_of(area, kind):
    return next(r for r in area.regions if r.type == kind)


def override(kind="VIEW_3D", region="WINDOW"):
    win = window()
    area = area_of(kind)
    return bpy.context.temp_override(window=win, screen=win.screen, area=area, region=region_of(area, region))


def screenshot(name):
    untimed(_screenshot, name)


def _screenshot(name):
    with override():
        bpy.ops.screen.screenshot(filepath=os.path.join(OUT, name))
    R.setdefault("screenshots", []).append(name)


def info_log():
    return untimed(_info_log)


def _info_log():
    """The Info editor's reports, as text (select all, copy)."""
    with override("INFO"):
        bpy.ops.info.select_all(action="SELECT")
        bpy.ops.info.report_copy()
        bpy.ops.info.select_all(action="DESELECT")
    return bpy.context.window_manager.clipboard


def xdotool(*args):
    untimed(subprocess.run, ["xdotool", *map(str, args)], check=True, timeout=10)


def job_state():
    return bpy.context.window_manager.hierneat_job


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:                                   # a zombie nobody reaped yet counts as gone
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except OSError:
        return False


def wait(cond, timeout, what):
    t = time.monotonic()
    while not cond():
        if time.monotonic() - t > timeout:
            raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
        yield


def sample_progress():
    s = job_state()
    R["progress"].append((round(time.monotonic() - T0, 2), s.state, s.module, s.generation, s.generations,
                          round(s.progress, 4), s.cancelling))


def script():
    # 1. the add-on as the README says: in scripts/addons (the test copied it), enabled in Preferences
    phase("enable")
    R["enable"] = sorted(bpy.ops.preferences.addon_enable(module="blender_hierneat"))
    from blender_hierneat.ops import deps

    R["missing_before"] = sorted(deps.missing_modules())
    area_of("VIEW_3D").spaces.active.show_region_ui = True
    area_of("PROPERTIES").type = "INFO"          # the Info log, on screen and readable
    yield
    # the sidebar's HierNEAT tab, as a user gets there: Ctrl+wheel over the sidebar (Item, Tool, View, HierNEAT)
    win, ui = window(), region_of(area_of("VIEW_3D"), "UI")
    R["sidebar_width"] = ui.width
    xdotool("mousemove", ui.x + ui.width // 2, win.height - (ui.y + ui.height // 2))
    for _ in range(3):
        xdotool("keydown", "ctrl", "click", "5", "keyup", "ctrl")
    xdotool("mousemove", 400, 250)                 # off the sidebar and the status bar: no tooltips in the screenshots
    for _ in range(10):
        yield
    screenshot("1_dependencies_missing.png")

    # 2. Install Dependencies (pip --target into the Module Folder, in the background)
    phase("install")
    t = time.monotonic()
    R["install"] = sorted(bpy.ops.hierneat.install_dependencies())
    yield from wait(lambda: hasattr(bpy.types.Scene, "hierneat"), 600, "the add-on to register after the install")
    R["install_seconds"] = round(time.monotonic() - t, 1)
    R["missing_after"] = sorted(deps.missing_modules())
    from blender_hierneat.ops import panel

    drawn = panel.draw_training

    def counting(layout, context):
        _draws[0] += 1
        drawn(layout, context)

    panel.draw_training = timed("draw_training", counting)
    panel.draw_rig = timed("draw_rig", panel.draw_rig)
    panel.draw_playback = timed("draw_playback", panel.draw_playback)
    from blender_hierneat.ops import training as training_mod

    from blender_hierneat.ops import baking as baking_mod

    training_mod._tick = timed("training timer", training_mod._tick)      # registered when a job starts
    baking_mod._tick = timed("bake timer", baking_mod._tick)
    deps.report = timed("report", deps.report)
    # where Start Training's main-thread time goes (recorded apart: these are parts of one call)
    from blender_hierneat.sim.rig.spec import RigSpec
    from blender_hierneat.sim.training import jobs as jobs_mod

    training_mod.extract_rigspec = timed("extract_rigspec", training_mod.extract_rigspec, "train_parts")
    RigSpec.save = timed("RigSpec.save", RigSpec.save, "train_parts")
    jobs_mod.check_interpreter = timed("check_interpreter", jobs_mod.check_interpreter, "train_parts")
    jobs_mod._spawn = timed("spawn worker", jobs_mod._spawn, "train_parts")
    jobs_mod.start_job = timed("start_job", jobs_mod.start_job, "train_parts")
    for _ in range(5):
        yield

    # 3. a character and a short training run: posing then standing, 3 generations each
    phase("setup")
    cube = bpy.data.objects.get("Cube")
    if cube is not None:
        bpy.data.objects.remove(cube)
    with override():
        R["add_humanoid"] = sorted(bpy.ops.hierneat.add_humanoid())
        bpy.ops.view3d.view_selected()
    # scroll the sidebar down to the Training section, as a user would (mouse wheel over it)
    win, ui = window(), region_of(area_of("VIEW_3D"), "UI")
    xdotool("mousemove", ui.x + ui.width // 2, win.height - (ui.y + ui.height // 2))
    for _ in range(12):
        xdotool("click", "5")
    xdotool("mousemove", 400, 250)
    # What Blender's own drawing costs on this machine, for comparison: idle, sidebar redraws, a report
    phase("idle")
    for _ in range(40):
        yield
    phase("redraw_sidebar")
    for i in range(40):
        if i % 5 == 0:
            region_of(area_of("VIEW_3D"), "UI").tag_redraw()
        yield
    phase("report")
    deps.report("INFO", "window test: one report")
    for _ in range(60):
        yield
    phase("redraw_viewport")
    for i in range(40):
        if i % 5 == 0:
            region_of(area_of("VIEW_3D"), "WINDOW").tag_redraw()
        yield
    tr = bpy.context.scene.hierneat.training
    tr.train_reaching = False
    tr.population, tr.generations = 12, 2
    tr.preview = True                              # Live Preview: a ghost plays each generation's best
    phase("train")
    R["cpu_probe_s"] = untimed(cpu_probe)
    R["train"] = start_training(settings_path=SETTINGS, workers=1)
    from blender_hierneat.ops import training

    job = training.active_job()
    R["pids"].append(job.pid)
    shot = False
    while job_state().state == "RUNNING":
        sample_progress()
        if not shot and job_state().module == "standing" and job_state().generation >= 1:
            screenshot("2_training.png")
            shot = True
        yield
    sample_progress()
    R["train_state"], R["train_message"] = job_state().state, job_state().message
    R["draws_during_training"] = _draws[0]
    from blender_hierneat.ops import preview

    t = time.monotonic()
    while preview.busy() and time.monotonic() - t < 60:              # the last generation's preview
        training._tick()
        yield
    ghost = bpy.data.objects.get(preview.ghost_name("humanoid16"))
    R["preview"] = dict(preview.shown())
    R["preview_workers_started"] = preview.started_workers
    R["preview_ghost_keyed"] = bool(ghost and ghost.animation_data and ghost.animation_data.action)
    tr.preview = False
    for _ in range(10):
        yield
    screenshot("3_trained.png")

    # 4. cancel: a long posing run, cancelled after its first generation; resume; cancel again
    phase("cancel")
    tr.train_standing = False
    tr.generations = 200
    start_training(settings_path=SETTINGS, workers=1)
    job = training.active_job()
    R["pids"].append(job.pid)
    yield from wait(lambda: job_state().generation >= 1, 120, "a first generation")
    with override():
        bpy.ops.hierneat.train_cancel()
    t = time.monotonic()
    seen_cancelling = []
    R["load_at_cancel"] = os.getloadavg()[0]
    while alive(job.pid):
        seen_cancelling.append(job_state().cancelling)
        if len(seen_cancelling) == 2:
            screenshot("4_cancelling.png")
        if time.monotonic() - t > 30:
            break
        yield
    R["cancel_seconds"] = round(time.monotonic() - t, 2)
    if len(seen_cancelling) < 2:
        screenshot("4_cancelling.png")
    R["cancelling_shown"] = bool(seen_cancelling) and all(seen_cancelling)
    yield from wait(lambda: job_state().state != "RUNNING", 10, "the panel to see the cancel")
    R["cancel_state"] = job_state().state
    phase("resume")
    folder = job.folder
    R["resume"] = start_training(resume=folder)
    job = training.active_job()
    R["pids"].append(job.pid)
    yield from wait(lambda: job_state().generation >= 2, 120, "a generation after the resume")
    with override():
        bpy.ops.hierneat.train_cancel()
    yield from wait(lambda: job_state().state != "RUNNING", 60, "the resumed job to stop")

    # 5. a failing job (an unknown setting): the error reaches the Info log and the panel whole
    phase("fail")
    fake = os.path.join(OUT, "python_that_dies")       # passes the version check, then dies at import
    with open(fake, "w") as fh:
        fh.write('#!/bin/sh\ncase "$*" in *version_info*) echo 3.11; exit 0;; esac\n'
                 'echo "ImportError: libmujoco.so: cannot open shared object file" >&2\nexit 3\n')
    os.chmod(fake, 0o755)
    start_training(settings_path=SETTINGS, workers=1, interpreter=fake)
    R["pids"].append(training.active_job().pid)
    yield from wait(lambda: job_state().state != "RUNNING", 120, "the failing job")
    R["fail_state"], R["fail_message"] = job_state().state, job_state().message
    for _ in range(10):
        yield
    screenshot("5_failed.png")

    # 6. bake the trained two-module controller over BAKE_FRAMES frames
    phase("bake")
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, BAKE_FRAMES
    scene.render.fps, scene.render.fps_base = 30, 1.0
    pb = scene.hierneat.playback
    R["playback_controller"] = pb.controller_path
    pb.pushes = True
    scene.frame_set(61)                       # a push placed in the panel: frame 61 = 2 s at 30 fps
    with override():
        bpy.ops.hierneat.push_add()
    item = pb.scene_pushes[pb.push_index]
    item.direction, item.force, item.duration = (0.0, 1.0, 0.0), 120.0, 0.2
    # a reach target only frame_set can place (a constraint copying a keyed Empty): sampled a few
    # frames a timer tick
    path = bpy.data.objects.new("ReachPath", None)
    target = bpy.data.objects.new("ReachTarget", None)
    for o in (path, target):
        scene.collection.objects.link(o)
    for frame, loc in ((1, (0.3, -0.45, 1.3)), (BAKE_FRAMES, (0.45, -0.3, 1.45))):
        path.location = loc
        path.keyframe_insert("location", frame=frame)
    target.constraints.new("COPY_LOCATION").target = path
    pb.reach, pb.reach_target = True, target
    scene.frame_set(1)
    # scroll the sidebar to its end (the Playback section, the bake's progress and outcome), as a user would
    win, ui = window(), region_of(area_of("VIEW_3D"), "UI")
    xdotool("mousemove", ui.x + ui.width // 2, win.height - (ui.y + ui.height // 2))
    for _ in range(25):
        xdotool("click", "5")
    xdotool("mousemove", 400, 250)
    R["load_at_bake"] = os.getloadavg()[0]
    t = time.monotonic()
    with override():
        R["bake"] = sorted(bpy.ops.hierneat.bake())
    R["bake_returned_s"] = round(time.monotonic() - t, 3)
    bake_state = getattr(bpy.context.window_manager, "hierneat_bake", None)
    if bake_state is not None:
        shot = False
        from blender_hierneat.ops import baking

        phases = set()
        while bake_state.state == "RUNNING":
            pending = baking._pending
            if pending is not None:
                phases.add(pending.phase)
                if pending.sampler is not None:
                    R["bake_sampler"] = pending.sampler.method
            if not shot and bake_state.progress >= 0.2:
                screenshot("6_baking.png")
                shot = True
            yield
        R["bake_state"], R["bake_message"] = bake_state.state, bake_state.message
        R["bake_phases"] = sorted(phases)
        R["bake_frame_after"] = scene.frame_current          # the sampling restored it
    R["bake_seconds"] = round(time.monotonic() - t, 2)
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    ad = arm.animation_data
    R["baked_action"] = ad.action.name if ad and ad.action else None
    for _ in range(10):
        yield
    screenshot("6_baked.png")
    scene.frame_set(63)                       # the placed push acts: its arrow at the pelvis
    for _ in range(10):
        yield
    screenshot("7_push_arrow.png")
    phase("end")
    R["info_log"] = info_log()


def main():
    global T0
    T0 = time.monotonic()
    steps = script()

    def tick():
        try:
            next(steps)
            return 0.05
        except StopIteration:
            pass
        except Exception:
            R["errors"].append(traceback.format_exc())
        finish()
        return None

    bpy.app.timers.register(gap_meter, first_interval=0.5)
    bpy.app.timers.register(tick, first_interval=1.0)


def finish():
    R["total_seconds"] = round(time.monotonic() - T0, 1)
    with open(os.path.join(OUT, "results.json"), "w") as fh:
        json.dump(R, fh, indent=1)
    with bpy.context.temp_override(window=window()):
        bpy.ops.wm.quit_blender()


main()
