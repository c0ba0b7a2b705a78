"""Lock-stepped episodes of a whole population (or one controller) in ``mujoco.batch.Batch``.

One code path for training and playback: the population's networks are
evaluated in one numpy pass per control step, MuJoCo steps every live
simulation ``substeps`` times in C across threads, and an individual stops
the moment it fails (early termination). Playback runs the same code with
one simulation, so a saved controller reproduces its training episode bit
for bit.

Guards: the loop counts control steps (never reads ``data.time``, which
jumps back when MuJoCo auto-resets a diverged state); after each control
step every live simulation is checked for non-finite state, MuJoCo warnings
and MuJoCo errors, and any such simulation fails with fitness 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..util.geometry import from_heading, heading
from .layout import InputBuilder, Layout, targets_from_outputs
from .mjcf import CompiledModel
from .tasks import (OBJECTIVES, PHASE_REACH, TaskSettings, fallen, fitness_fw, match_dofs, resolve_target_pose,
                    task_scale)

class Cancelled(Exception):
    """The episode (and so the job) was asked to stop (SIGTERM, Ctrl-C, cancel, parent gone)."""


# Control steps between looks at the cancel flag: every one (a population's control step takes ~30-50 ms
# of wall time under load, so the earlier 25 kept Cancel waiting 0.7 s; a look is one Event.is_set, ~0.1 us)
CANCEL_CHECK_STEPS = 1
PROGRESS_STEPS = 25       # control steps between progress calls (0.5 s simulated; a bake writes an event each)

FAIL_NONE, FAIL_FELL, FAIL_COM, FAIL_POSE, FAIL_DIVERGED = 0, 1, 2, 3, 4
FAIL_NAMES = {FAIL_NONE: "none", FAIL_FELL: "fell", FAIL_COM: "com", FAIL_POSE: "pose",
              FAIL_DIVERGED: "diverged"}


@dataclass
class EpisodeResult:
    """Per individual (B,): fitness (eq. 6), control steps survived, why it stopped,
    each objective's error, and the reach error at the end of each reach phase."""

    fitness: np.ndarray
    survived: np.ndarray
    failure: np.ndarray
    errors: dict
    reach_end_errors: list = field(default_factory=list)   # per individual: list of m
    pose_rms_end: Optional[np.ndarray] = None               # rad, over J, at the last step
    record: Optional[dict] = None                           # playback: arrays per control step
    fall_step: Optional[np.ndarray] = None                  # (B,) first control step ending fallen, -1: none


def row_sums(a: np.ndarray) -> np.ndarray:
    """Sum of each row of (B, n), added left to right: the same bits whatever B is
    (numpy's ``sum(axis=1)`` is pairwise for B = 1 and sequential for B > 1)."""
    out = a[:, 0].copy()
    for j in range(1, a.shape[1]):
        out += a[:, j]
    return out


class EpisodeRunner:
    """Runs episodes of B individuals on one compiled model, reusing a Batch per B."""

    def __init__(self, cm: CompiledModel, layout: Layout, nthread: int = 0):
        self.cm = cm
        self.layout = layout
        self.nthread = nthread
        self._batches: dict[int, object] = {}
        s = cm.sensor
        rest = cm.rest_sensor
        self.rest_head_z = float(rest[s["head_pos"]][2])
        self.rest_com_z = float(rest[s["com"]][2])
        self.rest_feet_z = np.array([rest[s["left_foot_pos"]][2], rest[s["right_foot_pos"]][2]])
        self._hand_rel: dict = {}
        self._poses: dict = {}
        self.substeps = cm.settings.substeps
        self.control_hz = cm.settings.control_hz
        self.scale = task_scale(cm.spec, self.rest_head_z)     # this rig's size: see TaskScale
        self.inputs = InputBuilder(cm, layout, reach_scale=self.scale.reach)
        self.physics_steps = 0      # physics steps stepped so far, over all episodes (for benchmarks)

    def target_pose(self, task: TaskSettings) -> dict:
        """The task's target pose in this rig's DoF names (see tasks.resolve_target_pose)."""
        key = tuple(sorted(task.target_pose.items()))
        if key not in self._poses:
            self._poses[key] = resolve_target_pose(self.cm.spec, task.target_pose)
        return self._poses[key]

    def rest_hand_rel(self, task: TaskSettings) -> np.ndarray:
        """Hand minus right shoulder (world, m) in the task's target pose: where "return" goes."""
        import mujoco

        key = tuple(sorted(task.target_pose.items()))
        if key not in self._hand_rel:
            m = self.cm.model
            d = mujoco.MjData(m)
            mujoco.mj_resetDataKeyframe(m, d, 0)
            pose = self.target_pose(task)
            for i, name in enumerate(self.cm.spec.dof_names):
                d.qpos[self.cm.dof_qpos[i]] = pose.get(name, 0.0)
            mujoco.mj_forward(m, d)
            s = self.cm.sensor
            self._hand_rel[key] = (d.sensordata[s["hand_pos"]] - d.sensordata[s["shoulder_pos"]]).copy()
        return self._hand_rel[key]

    def _batch(self, n: int, record: bool = False):
        """A Batch of n simulations. Every bound derived field is copied out after every
        call, so body poses (xpos, xquat) are bound only in the batches that record."""
        import mujoco.batch

        b = self._batches.get((n, record))
        if b is None:
            b = mujoco.batch.Batch(self.cm.model, n, nthread=self.nthread)
            fields = ["qpos", "qvel", "ctrl", "xfrc_applied", "sensordata", "actuator_force"]
            for name in fields + (["xpos", "xquat"] if record else []):
                b.bind(name)
            self._batches[(n, record)] = b
        return b

    def run(self, net, n: int, task: TaskSettings, schedule, *, record: bool = False,
            terminate: bool = True, cancel=None, progress=None) -> EpisodeResult:
        """Run one episode of ``n`` individuals; ``net.activate(x (n, n_in)) -> (n, n_out)``.

        ``schedule``: one Schedule for all, or a list of n (one per individual, same length), in
        the default humanoid's numbers: the runner scales them to this rig (``self.scale``), and
        the task's fall thresholds and error scales too (``TaskScale.task``).
        ``cancel``: a threading.Event; when set, the episode stops within CANCEL_CHECK_STEPS
        control steps by raising Cancelled (a partial episode is never scored).
        ``progress``: called as ``progress(steps done, steps)`` every PROGRESS_STEPS (a bake's progress bar).
        """
        task = self.scale.task(task)        # thresholds and error scales for this rig's size
        schedules = schedule if isinstance(schedule, (list, tuple)) else [schedule]
        K, phases, targets_rel, forces, given_world = _stack_schedules(
            [sc.scaled(self.scale) for sc in schedules], n)
        ep = _Episode(self, n, task, record)
        for k in range(K):
            if k % CANCEL_CHECK_STEPS == 0 and cancel is not None and cancel.is_set():
                raise Cancelled()
            if k % PROGRESS_STEPS == 0 and progress is not None:
                progress(k, K)
            reach = phases[:, k] == PHASE_REACH                                # (n,)
            ep.control(net, reach, targets_rel[:, k], None if given_world is None else given_world[:, k])
            f = forces[:, k]
            ep.xfrc[:, ep.pelvis, :3] = f
            if not ep.step():
                break
            leaving = (phases[:, k + 1] != PHASE_REACH) if k + 1 < K else True   # a reach phase ends here
            hand_goal = ep.score(k, reach, leaving, terminate)
            if record:
                ep.record_step(reach, hand_goal, f)
            ep.prev_reach = reach
        return ep.result(K)


class _Episode:
    """One :meth:`EpisodeRunner.run`: the batch's bound arrays, who is alive and why not, the
    objectives' per-step sums, the reach targets, what is recorded. ``run`` drives it a control
    step at a time: :meth:`control`, :meth:`step`, :meth:`score`, :meth:`record_step`, then :meth:`result`."""

    def __init__(self, runner: EpisodeRunner, n: int, task: TaskSettings, record: bool):
        cm = runner.cm
        self.runner, self.cm, self.s, self.n, self.task = runner, cm, cm.sensor, n, task
        b = self.b = runner._batch(n, record)
        b.reset(keyframe=0)
        self.qpos, self.qvel, self.ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self.xfrc, self.sens, self.force = b.bind("xfrc_applied"), b.bind("sensordata"), b.bind("actuator_force")
        self.xfrc[...] = 0.0
        self.alive = np.ones(n, bool)
        self.survived = np.zeros(n, np.int64)
        self.failure = np.zeros(n, np.int8)
        self.sums = {k: np.zeros(n) for k in OBJECTIVES}
        self.warn0 = b.warning[:, :, 1].sum(axis=1).copy()

        dof_names = cm.spec.dof_names
        J = match_dofs(cm.spec, task.pose_dofs) if task.pose_dofs is not None else dof_names
        self.jmask = np.array([d in J for d in dof_names])
        pose = runner.target_pose(task)
        self.pose_target = np.array([pose.get(d, 0.0) for d in dof_names])
        self.pelvis = cm.pelvis_body
        self.hand_rel = runner.rest_hand_rel(task)

        self.reach_world = np.zeros((n, 3))
        self.error_sum = np.zeros((n, 3))          # the hand_error_sum inputs' state
        self.reach_end: list[list[float]] = [[] for _ in range(n)]
        self.prev_reach = np.zeros(n, bool)
        self.recorded = {"xpos": [], "xquat": [], "qpos": [], "phase": [], "target": [], "force": []} \
            if record else None
        self.pose_sq = np.zeros(n)
        self.fall_step = np.full(n, -1, np.int64)
        self.cos_a = self.sin_a = None      # the pelvis heading at the start of this control step

    def control(self, net, reach: np.ndarray, target_rel: np.ndarray, given_world: Optional[np.ndarray]) -> None:
        """This step's controls: a reach that starts gets its target (``target_rel`` in the pelvis'
        heading frame, from the shoulder; or ``given_world``), then the network sets the PD targets."""
        s, sens = self.s, self.sens
        pq = sens[:, s["pelvis_quat"]]
        self.cos_a, self.sin_a = heading(pq, self.runner.inputs.pelvis_forward)
        shoulder = sens[:, s["shoulder_pos"]]
        start = reach & ~self.prev_reach
        if start.any():
            new_world = shoulder + from_heading(self.cos_a, self.sin_a, target_rel)
            self.reach_world[start] = new_world[start]
        if given_world is not None:
            self.reach_world[:] = given_world
        x = self.runner.inputs(self.qpos, self.qvel, sens, reach.astype(float), self.reach_world,
                               self.error_sum, pelvis_heading=(self.cos_a, self.sin_a))
        self.ctrl[...] = targets_from_outputs(self.cm, net.activate(x))

    def step(self) -> bool:
        """Step every live simulation ``substeps`` times; False (nothing stepped) when none is alive.
        A MuJoCo error, a new MuJoCo warning or a non-finite state fails the simulation as diverged."""
        import mujoco.batch

        alive, failure, runner = self.alive, self.failure, self.runner
        ids = np.flatnonzero(alive)
        if len(ids) == 0:
            return False
        runner.physics_steps += len(ids) * runner.substeps
        try:
            self.b.step(ids=ids, nstep=runner.substeps)
        except mujoco.batch.SimulationError as exc:
            bad = np.asarray(exc.ids)
            alive[bad] = False
            failure[bad] = FAIL_DIVERGED
        warn = self.b.warning[:, :, 1].sum(axis=1)
        finite = np.all(np.isfinite(self.qpos), axis=1) & np.all(np.isfinite(self.qvel), axis=1)
        diverged = alive & ((warn > self.warn0) | ~finite)
        failure[diverged] = FAIL_DIVERGED
        alive &= ~diverged
        return True

    def score(self, k: int, reach: np.ndarray, leaving, terminate: bool) -> np.ndarray:
        """Add this step's errors to the live individuals' sums, note reach-phase ends (``leaving``:
        the next step is not a reach) and falls; with ``terminate``, stop the ones that fell or left
        the task's bounds. Returns the hand's goal (n, 3)."""
        s, sens, n, task, alive, failure = self.s, self.sens, self.n, self.task, self.alive, self.failure
        theta = self.qpos[:, self.cm.dof_qpos]
        d = (theta - self.pose_target) * self.jmask
        pose_sq = self.pose_sq = row_sums(d * d)
        com = sens[:, s["com"]]
        feet_mid = 0.5 * (sens[:, s["left_foot_pos"]] + sens[:, s["right_foot_pos"]])
        com_target = np.concatenate([feet_mid[:, :2], np.full((n, 1), self.runner.rest_com_z)], axis=1)
        com_sq = row_sums((com - com_target) ** 2)
        feet_z = np.stack([sens[:, s["left_foot_pos"]][:, 2], sens[:, s["right_foot_pos"]][:, 2]], axis=1)
        feet_sq = row_sums((feet_z - self.runner.rest_feet_z) ** 2)
        hand = sens[:, s["hand_pos"]]
        rest_goal = sens[:, s["shoulder_pos"]] + from_heading(self.cos_a, self.sin_a,
                                                               np.broadcast_to(self.hand_rel, (n, 3)))
        hand_goal = np.where(reach[:, None], self.reach_world, rest_goal)
        reach_dist = np.linalg.norm(hand - hand_goal, axis=1)
        torque_sq = row_sums(self.force * self.force)
        ending = reach & leaving & alive
        for i in np.flatnonzero(ending):
            self.reach_end[i].append(float(reach_dist[i]))

        live = alive.copy()
        sums = self.sums
        sums["rest_pose"][live] += pose_sq[live]
        sums["com"][live] += com_sq[live]
        sums["feet"][live] += feet_sq[live]
        sums["reach"][live] += reach_dist[live]
        sums["torque"][live] += torque_sq[live]
        sums["rest_pose_end"][live] = pose_sq[live]

        fell = live & fallen(sens[:, s["head_pos"]][:, 2], self.runner.rest_head_z, task.fall_head_drop)
        self.fall_step[fell & (self.fall_step < 0)] = k
        if terminate:
            failure[fell & (failure == 0)] = FAIL_FELL
            bad_com = np.zeros(n, bool)
            if task.max_com_error is not None:
                bad_com = live & (np.linalg.norm((com - com_target)[:, :2], axis=1) > task.max_com_error)
                failure[bad_com & (failure == 0)] = FAIL_COM
            bad_pose = np.zeros(n, bool)
            if task.max_pose_rms is not None:
                bad_pose = live & (np.sqrt(pose_sq / max(self.jmask.sum(), 1)) > task.max_pose_rms)
                failure[bad_pose & (failure == 0)] = FAIL_POSE
            alive &= ~(fell | bad_com | bad_pose)
        self.survived[alive] += 1
        return hand_goal

    def record_step(self, reach: np.ndarray, hand_goal: np.ndarray, force: np.ndarray) -> None:
        """Keep this step's body poses, joint angles, phase, hand goal and push (playback)."""
        r = self.recorded
        r["xpos"].append(np.array(self.b.bind("xpos")))
        r["xquat"].append(np.array(self.b.bind("xquat")))
        r["qpos"].append(self.qpos.copy())
        r["phase"].append(reach.astype(np.int8))
        r["target"].append(hand_goal.copy())
        r["force"].append(np.array(force))

    def result(self, K: int) -> EpisodeResult:
        """The episode's fitness (eq. 6; 0 for a diverged simulation), errors and what was recorded."""
        errors = _mean_errors(self.sums, self.survived)
        fitness = fitness_fw(errors, self.task, self.survived, K)
        fitness[self.failure == FAIL_DIVERGED] = 0.0
        rms = np.sqrt(self.pose_sq / max(int(self.jmask.sum()), 1))
        result = EpisodeResult(fitness=fitness, survived=self.survived, failure=self.failure, errors=errors,
                               reach_end_errors=self.reach_end, pose_rms_end=rms, fall_step=self.fall_step)
        if self.recorded is not None:
            result.record = {k: np.array(v) for k, v in self.recorded.items()}
        return result


def _stack_schedules(schedules: list, n: int):
    """One episode's schedules (1, or n: one per individual) as arrays over the n individuals:
    (K, phases (n, K), targets_rel (n, K, 3), forces (n, K, 3), given_world (n, K, 3) or None)."""
    if len(schedules) not in (1, n):
        raise ValueError(f"need 1 or {n} schedules, got {len(schedules)}")
    K = schedules[0].control_steps
    if any(sc.control_steps != K for sc in schedules):
        raise ValueError("schedules differ in length")
    phases = np.stack([sc.phase for sc in schedules])                   # (S, K)
    targets_rel = np.stack([sc.target_rel for sc in schedules])         # (S, K, 3)
    forces = np.stack([[sc.force_at(k) for k in range(K)] for sc in schedules])  # (S, K, 3)
    given_world = None
    if any(sc.target_world is not None for sc in schedules):
        given_world = np.stack([sc.target_world if sc.target_world is not None else np.zeros((K, 3))
                                for sc in schedules])
        if len(schedules) == 1:
            given_world = np.broadcast_to(given_world, (n, K, 3))
    if len(schedules) == 1:
        phases = np.broadcast_to(phases, (n, K))
        targets_rel = np.broadcast_to(targets_rel, (n, K, 3))
        forces = np.broadcast_to(forces, (n, K, 3))
    return K, phases, targets_rel, forces, given_world


def _mean_errors(sums: dict, survived: np.ndarray) -> dict:
    """Each objective's error (B,): the per-step sums averaged over the steps survived
    (rest_pose_end: the last step's), infinite for an individual that survived no step."""
    steps = np.maximum(survived, 1)
    errors = {key: sums[key] / steps for key in ("rest_pose", "com", "feet", "reach", "torque")}
    errors["rest_pose_end"] = sums["rest_pose_end"].copy()
    for key in errors:
        errors[key] = np.where(survived > 0, errors[key], np.inf)
    return errors
