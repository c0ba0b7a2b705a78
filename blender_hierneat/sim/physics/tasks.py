"""The motor tasks of the paper: objectives (eq. 1-5), fitness (eq. 6), pushes, reach FSM.

Every quantity is a named setting with a documented default. Errors are
accumulated per control step (50 Hz) and averaged over the steps survived, so
their size does not depend on the episode length; each error ``E`` enters
equation 6 as ``x = E / scale`` so that one unit of ``x`` means "clearly off"
for every objective:

    f_W = 100 * (dt / T) * prod over (x, w) in W of (1 + w / (1 + x))

Objectives (all >= 0):
  rest_pose       mean over steps of sum_j (theta_j - target_j)^2 over the task's DoFs (rad^2)   eq. 1
  rest_pose_end   the same sum at the last step                                                  eq. 1 (end)
  com             mean of |c - c_target|^2, c_target over the feet's midpoint at rest COM height  eq. 2
  feet            mean of the squared heights of both feet above their rest height (m^2)          eq. 3
  reach           mean hand distance to the target (reach phase) or rest hand (return phase) (m)  eq. 4
  torque          mean of sum_j tau_j^2 (N^2 m^2)                                                 eq. 5
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Optional

import numpy as np

OBJECTIVES = ("rest_pose", "rest_pose_end", "com", "feet", "reach", "torque")
TASKS = ("posing", "standing", "reaching")

# reach FSM phases
PHASE_REACH = 1
PHASE_RETURN = 0

FALL_HEAD_DROP = 0.35       # m: fallen once the head is this far below its rest height


def fallen(head_z, rest_head_z: float, head_drop: float = FALL_HEAD_DROP):
    """The one fall rule (training, playback, the PD-alone check): the head (scalar or array,
    world z in m) more than ``head_drop`` below its height in the rest pose."""
    return head_z < rest_head_z - head_drop


@dataclass
class PushSettings:
    """Random horizontal pushes at the pelvis's centre of mass."""

    force_min: float = 50.0      # N
    force_max: float = 150.0     # N
    duration_min: float = 0.1    # s
    duration_max: float = 0.2    # s
    interval: float = 2.0        # s between push starts
    first: float = 1.0           # s, first push start


@dataclass
class ReachSettings:
    """The reach FSM and where its targets come from (relative to the right shoulder,
    heading frame: x left, y back, z up; the character faces -y)."""

    reach_seconds: float = 2.0
    return_seconds: float = 2.0
    first_phase_seconds: float = 0.5    # settle in "return" before the first reach
    distance_min: float = 0.35           # m from the shoulder
    distance_max: float = 0.55
    azimuth_deg: tuple[float, float] = (-40.0, 20.0)    # 0 = straight ahead, + = towards the body's centre
    elevation_deg: tuple[float, float] = (-40.0, 20.0)  # 0 = shoulder height


SEED_WEIGHTS = ("zero", "kinematic")


@dataclass
class TaskSettings:
    """One module's task: episode length, objectives with weights and scales, failure thresholds."""

    name: str
    seconds: float
    weights: dict = field(default_factory=dict)          # objective -> w
    scales: dict = field(default_factory=dict)           # objective -> error that counts as x = 1
    pose_dofs: Optional[list] = None                     # the set J: DoF names/patterns/@groups (None: all)
    target_pose: dict = field(default_factory=dict)      # dof -> target angle (rad); others 0 (rest)
    fall_head_drop: float = FALL_HEAD_DROP               # m below the rest head height: failed (see fallen)
    max_com_error: float = 0.30                          # m from the COM target: failed (None: off)
    max_pose_rms: Optional[float] = None                 # rad, per-step RMS over J: failed
    pushes: Optional[PushSettings] = None
    reach: Optional[ReachSettings] = None
    # Connections every new genome of this module starts with, weight 0 (so a new module
    # starts as "change nothing"): pairs of [input name patterns (fnmatch on the layout's
    # input names), DoF patterns (see match_dofs)]. Evolution tunes and extends them.
    seed_connections: list = field(default_factory=list)
    # What weights the seed connections start with: "zero" (the module starts as "change nothing"),
    # or "kinematic" (a task with reach settings: reach_prior's linear inverse kinematics and
    # proportional-integral correction of the hand error for this rig's right arm, on the seed
    # connections it covers; the rest stay 0).
    seed_weights: str = "zero"
    # The inputs the module reads: input name patterns (fnmatch on the layout's names). None:
    # every input except the reach control inputs (all of them for a reaching task).
    inputs: Optional[list] = None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TaskSettings":
        if not isinstance(d, dict):
            raise ValueError("task settings must be an object")
        _known(d, cls, "task")
        d = dict(d)
        if d.get("pushes") is not None:
            _known(d["pushes"], PushSettings, "pushes")
            d["pushes"] = PushSettings(**d["pushes"])
        if d.get("reach") is not None:
            _known(d["reach"], ReachSettings, "reach")
            r = dict(d["reach"])
            r["azimuth_deg"] = tuple(r["azimuth_deg"])
            r["elevation_deg"] = tuple(r["elevation_deg"])
            d["reach"] = ReachSettings(**r)
        t = cls(**d)
        t.validate()
        return t

    def validate(self) -> None:
        if self.name not in TASKS:
            raise ValueError(f"unknown task {self.name!r}; tasks are {', '.join(TASKS)}")
        if self.seed_weights not in SEED_WEIGHTS:
            raise ValueError(f"task {self.name}: seed_weights must be one of {', '.join(SEED_WEIGHTS)}, "
                             f"got {self.seed_weights!r}")
        if self.seed_weights == "kinematic" and self.reach is None:
            raise ValueError(f"task {self.name}: seed_weights \"kinematic\" needs reach settings (a reaching task)")
        if not (self.seconds > 0 and math.isfinite(self.seconds)):
            raise ValueError(f"task {self.name}: seconds must be positive")
        for k, w in self.weights.items():
            if k not in OBJECTIVES:
                raise ValueError(f"task {self.name}: unknown objective {k!r}")
            if not (w >= 0 and math.isfinite(w)):
                raise ValueError(f"task {self.name}: weight of {k} must be >= 0")
            if not (self.scales.get(k, 0) > 0):
                raise ValueError(f"task {self.name}: objective {k} needs a positive scale")


def _known(d, cls, what: str) -> None:
    if not isinstance(d, dict):
        raise ValueError(f"{what} settings must be an object")
    extra = sorted(set(d) - set(cls.__dataclass_fields__))
    if extra:
        raise ValueError(f"unknown {what} setting(s): {', '.join(extra)}")


# The posing target: arms lowered towards the body, elbows and neck a little bent.
DEFAULT_TARGET_POSE = {
    "shoulder_r_z": 0.5, "shoulder_l_z": -0.5,
    "elbow_r": 0.35, "elbow_l": 0.35,
    "neck_x": 0.15,
}
DEFAULT_SCALES = {
    "rest_pose": 0.02,        # rad^2 summed over J: an RMS of ~0.025 rad over 31 DoFs
    "rest_pose_end": 0.02,
    "com": 0.0025,            # (5 cm)^2
    "feet": 0.0004,           # (2 cm)^2
    "reach": 0.05,            # 5 cm
    "torque": 3.0e4,          # (~30 Nm)^2 summed over 31 DoFs
}


BALANCE_INPUTS = ["up:*", "pelvis_angvel:*", "com:*", "com_vel:*"]
LEG_AND_TRUNK_OUTPUTS = ["@legs", "@trunk", "!@toes"]
REACH_INPUTS = ["reach", "target:?", "hand_error:*", "hand_error_sum:*"]
RIGHT_ARM_OUTPUTS = ["@right_arm"]


def _trunk(pelvis_to_head: list, shoulder_to_root: list, head: str) -> list:
    """The trunk's bodies: those between the pelvis and the head (``pelvis_to_head``, head first)
    from the chest down, the chest being the first of them the right shoulder hangs from; all of
    them but the head if the arm does not branch off that chain."""
    on_arm = set(shoulder_to_root)
    for i, b in enumerate(pelvis_to_head):
        if b != head and b in on_arm:
            return pelvis_to_head[i:]
    return [b for b in pelvis_to_head if b != head]


def dof_groups(spec) -> dict:
    """Named DoF groups from the rig's roles, so tasks work on any rig:
    @right_arm (right shoulder down to the right hand), @legs (below the pelvis to
    the toes), @trunk (above the pelvis up to the chest, the body the right arm branches off
    from on the way to the head: a neck of its own is not trunk; the default humanoid's head
    sits on its chest), @toes."""
    parent = {b.name: b.parent for b in spec.bodies}

    def chain(top, bottom, include_top=True):
        names, cur = [], bottom
        while cur is not None and cur != top:
            names.append(cur)
            cur = parent[cur]
        if cur == top and include_top:
            names.append(top)
        return names if cur == top else []

    r = spec.roles
    bodies = {
        "right_arm": chain(r.right_shoulder, r.right_hand),
        "legs": chain(r.pelvis, r.left_toes, False) + chain(r.pelvis, r.right_toes, False)
        + chain(r.pelvis, r.left_foot, False) + chain(r.pelvis, r.right_foot, False),
        "trunk": _trunk(chain(r.pelvis, r.head, False), chain(None, r.right_shoulder), r.head),
        "toes": [r.left_toes, r.right_toes],
    }
    return {f"@{k}": sorted({d.name for b in spec.bodies if b.name in set(v) for d in b.dofs})
            for k, v in bodies.items()}


# The default humanoid's DoFs a target pose may name, for rigs that name their joints otherwise:
# the body that has the DoF (by role) and its rotation axis in the world at rest (the default
# humanoid's; tests check them against rigs/humanoid16.json). x: the character's left, -y: forward.
_R2 = 0.7071
REFERENCE_POSE_DOFS = {
    "shoulder_r_x": ("right_shoulder", (-_R2, 0.0, _R2)), "shoulder_r_y": ("right_shoulder", (-_R2, 0.0, -_R2)),
    "shoulder_r_z": ("right_shoulder", (0.0, -1.0, 0.0)), "elbow_r": ("right_elbow", (-_R2, 0.0, _R2)),
    "shoulder_l_x": ("left_shoulder", (-_R2, 0.0, -_R2)), "shoulder_l_y": ("left_shoulder", (_R2, 0.0, -_R2)),
    "shoulder_l_z": ("left_shoulder", (0.0, -1.0, 0.0)), "elbow_l": ("left_elbow", (-_R2, 0.0, -_R2)),
    "neck_x": ("head", (1.0, 0.0, 0.0)), "neck_y": ("head", (0.0, 0.0, 1.0)), "neck_z": ("head", (0.0, -1.0, 0.0)),
}
MIN_AXIS_COS = 0.7      # a rig's DoF stands for a reference DoF if their world axes are this close (|cos|)


def _pose_bodies(spec) -> dict:
    """Role name -> body for REFERENCE_POSE_DOFS: right_shoulder, head, right_elbow (the body after
    the right shoulder on the way to the right hand) and the left ones as the bodies nearest to the
    right ones mirrored (x -> -x) at rest."""
    from ..util.geometry import forward_kinematics

    xpos, _ = forward_kinematics(spec.bodies)
    index = {b.name: i for i, b in enumerate(spec.bodies)}
    parent = {b.name: b.parent for b in spec.bodies}
    r = spec.roles
    path, cur = [], r.right_hand
    while cur is not None and cur != r.right_shoulder:
        path.append(cur)
        cur = parent[cur]
    out = {"right_shoulder": r.right_shoulder, "head": r.head}
    if cur == r.right_shoulder and path:
        out["right_elbow"] = path[-1]
    for right, left in (("right_shoulder", "left_shoulder"), ("right_elbow", "left_elbow")):
        if right in out:
            mirror = xpos[index[out[right]]] * np.array([-1.0, 1.0, 1.0])
            dist = np.linalg.norm(xpos - mirror, axis=1)
            out[left] = spec.bodies[int(np.argmin(dist))].name
    return out


def resolve_target_pose(spec, target_pose: dict) -> dict:
    """A task's target pose (DoF name -> angle, rad) in the rig's own DoF names. Names the rig has
    are kept; a name of the default humanoid's (REFERENCE_POSE_DOFS) that the rig lacks is given to
    the DoF of the same body (by role) whose rest world axis is within MIN_AXIS_COS of the
    reference axis, with the angle's sign following the axes' (so "arms lowered" lowers the arms
    of a Rigify or Mixamo rig too); other names are ignored, as before. On the default humanoid
    every name is its own: the pose is ``target_pose`` unchanged."""
    names = set(spec.dof_names)
    if all(k in names for k in target_pose):
        return dict(target_pose)
    from ..util.geometry import forward_kinematics, quat_to_mat

    _, xquat = forward_kinematics(spec.bodies)
    rot = {b.name: quat_to_mat(q) for b, q in zip(spec.bodies, xquat)}
    by_name = {b.name: b for b in spec.bodies}
    bodies = _pose_bodies(spec)
    out = {k: v for k, v in target_pose.items() if k in names}
    for name, value in target_pose.items():
        if name in names or name not in REFERENCE_POSE_DOFS:
            continue
        part, axis = REFERENCE_POSE_DOFS[name]
        body = by_name.get(bodies.get(part, ""))
        if body is None or not body.dofs:
            continue
        cos = [float(np.dot(rot[body.name] @ np.asarray(d.axis, float), axis)) for d in body.dofs]
        j = int(np.argmax(np.abs(cos)))
        dof = body.dofs[j].name
        if abs(cos[j]) >= MIN_AXIS_COS and dof not in out:
            out[dof] = value if cos[j] > 0 else -value
    return out


def match_dofs(spec, patterns) -> list:
    """DoF names matching ``patterns`` (fnmatch on names, or @groups; a leading ! removes
    what it matches), in model order."""
    from fnmatch import fnmatch

    groups = dof_groups(spec)

    def one(p):
        if p.startswith("@"):
            if p not in groups:
                raise ValueError(f"unknown DoF group {p!r}; groups are {', '.join(groups)}")
            return set(groups[p])
        return {d for d in spec.dof_names if fnmatch(d, p)}

    chosen = set()
    for p in patterns:
        if not p.startswith("!"):
            chosen |= one(p)
    for p in patterns:
        if p.startswith("!"):
            chosen -= one(p[1:])
    return [d for d in spec.dof_names if d in chosen]


def default_task(name: str) -> TaskSettings:
    """The defaults for one module: posing < standing < reaching, each adding objectives.

    Seed connections (weight 0): posing, the bias to every joint; standing, the bias to every
    joint and the balance sensors to the legs and trunk; reaching, the reach inputs to the right arm
    only (not the balance seeds again: mutating them made most reaching offspring fall; nor
    the bias to every joint: with them its first generations re-tuned the posture of the
    modules below instead of moving the arm: seed 1 stayed 0.6-0.7 m from its targets for
    35 generations, 0.31 m after 10 without them; measured, docs/training.md).

    Posing reads the bias only (``inputs``): it is a learned constant offset of every PD target,
    what holds the pose against gravity. Trained without pushes, a posing module that read the
    sensors fed back noise under them: alone it survived the pushes 27.5-97.5 % of the time
    across rigs and seeds, reading the bias 82.5-97.5 %, never below PD alone (bench_rigs,
    README "Any character"); the default rig's posing met its target as soon (generation 10).

    Reaching's seed connections start from the kinematic reach prior (``seed_weights``,
    physics/reach_prior.py): a linear inverse-kinematics map of the rig's right arm with a
    proportional-integral correction of the hand error, computed from the compiled model. Alone, on
    the default humanoid's shipped posing and standing, it brings the hand to 0.3 cm of its targets
    (20 unseen trials, no falls). From weight 0, seed 1's reach error at its checks of generations
    5 / 10 / 15 / 20 was 34.6 / 17.1 / 3.3 / 1.9 cm, and reaching needed 20, 20 and 50 generations to
    its target on seeds 1-3; from the prior it meets it at the first check, generation 5, on all three
    (docs/training.md). ``"seed_weights": "zero"`` is the paper's start (the paper study uses it).

    Reaching reads the reach inputs only (``inputs``): outside a reach phase they are all 0, so
    its module adds nothing to standing (its hidden nodes have no bias: training.settings'
    MODULE_NEAT) and cannot undo standing's balance under pushes (seed 2, the same 40 pushed episodes at its checks: 82.5 %
    and 75 % standing with a reaching module that read every input, 92.5 % with one that reads
    the reach inputs; measured, docs/training.md)."""
    if name == "posing":
        return TaskSettings(name="posing", seconds=3.0, weights={"rest_pose": 1.0, "rest_pose_end": 2.0},
                            scales=dict(DEFAULT_SCALES), target_pose=dict(DEFAULT_TARGET_POSE),
                            seed_connections=[[["bias"], ["*"]]], inputs=["bias"])
    if name == "standing":
        return TaskSettings(name="standing", seconds=6.0,
                            weights={"rest_pose": 1.0, "rest_pose_end": 1.0, "com": 1.0, "feet": 1.0},
                            scales=dict(DEFAULT_SCALES), target_pose=dict(DEFAULT_TARGET_POSE),
                            pushes=PushSettings(),
                            seed_connections=[[["bias"], ["*"]], [BALANCE_INPUTS, LEG_AND_TRUNK_OUTPUTS]])
    if name == "reaching":
        return TaskSettings(name="reaching", seconds=8.5,
                            weights={"rest_pose": 0.5, "rest_pose_end": 0.5, "com": 1.0, "feet": 1.0,
                                     "reach": 3.0, "torque": 0.5},
                            scales=dict(DEFAULT_SCALES), target_pose=dict(DEFAULT_TARGET_POSE),
                            pose_dofs=["*", "!@right_arm"], reach=ReachSettings(),
                            seed_connections=[[REACH_INPUTS, RIGHT_ARM_OUTPUTS]], inputs=list(REACH_INPUTS),
                            seed_weights="kinematic")
    # the reaching arm is free: J (the posed DoFs) leaves it out, as the paper chooses J by task
    raise ValueError(f"unknown task {name!r}; tasks are {', '.join(TASKS)}")


def fitness_fw(errors: dict, task: TaskSettings, survived_steps, total_steps: int) -> np.ndarray:
    """Equation 6 for a batch: errors[objective] (B,), survived_steps (B,) -> fitness (B,).

    A non-finite error earns its objective no bonus (factor 1); a non-finite result is 0. (A
    simulation that goes non-finite fails as diverged, fitness 0, in the episode runner.)"""
    steps = np.asarray(survived_steps, float)
    f = 100.0 * steps / float(total_steps)
    for name, w in task.weights.items():
        x = np.asarray(errors[name], float) / task.scales[name]
        x = np.where(np.isfinite(x), np.maximum(x, 0.0), np.inf)
        f = f * (1.0 + w / (1.0 + x))
    return np.where(np.isfinite(f), f, 0.0)


def fitness_max(task: TaskSettings) -> float:
    """The fitness of a perfect individual (all errors 0, whole episode)."""
    return float(100.0 * np.prod([1.0 + w for w in task.weights.values()]))


# ---------------------------------------------------------------- the rig's size
REFERENCE_ARM_M = 0.66       # the default humanoid: right shoulder to the hand site at rest (m)
REFERENCE_MASS_KG = 70.0     # the default humanoid's total mass
REFERENCE_HEAD_M = 1.45      # the default humanoid's head (body origin) above the floor at rest (m)
REFERENCE_DOFS = 31          # the default humanoid's DoFs


def size_of(head_height: float) -> float:
    """A rig's size: its head's rest height above the floor / REFERENCE_HEAD_M, rounded to 4
    decimals (exactly 1 for the default humanoid, whose head is at 1.4500000000000002 m)."""
    return round(float(head_height) / REFERENCE_HEAD_M, 4)


@dataclass(frozen=True)
class TaskScale:
    """How a rig's episodes scale the task's numbers, which are the default humanoid's: reach
    distances (targets relative to the shoulder) by arm length, push forces by total mass, the
    fall thresholds and the COM and feet error scales by the rig's size (head height), and the
    error scales summed over joints (rest pose, torque) by the number of DoFs."""

    reach: float = 1.0
    push: float = 1.0
    size: float = 1.0
    dofs: float = 1.0

    def task(self, task: "TaskSettings") -> "TaskSettings":
        """``task`` for this rig: fall_head_drop and max_com_error x size (a lean, not a distance,
        is a fall), the com and feet scales (squared distances) x size^2, rest_pose(_end) (summed
        squared angles) x dofs, torque (summed squared torques) x dofs x (push x size)^2. Every
        factor 1 (the default humanoid) leaves every number as it is."""
        if self == TaskScale():
            return task
        scales = dict(task.scales)
        factor = {"com": self.size ** 2, "feet": self.size ** 2, "rest_pose": self.dofs, "rest_pose_end": self.dofs,
                  "torque": self.dofs * (self.push * self.size) ** 2}
        for k in scales:
            scales[k] = scales[k] * factor.get(k, 1.0)
        return replace(task, scales=scales, fall_head_drop=task.fall_head_drop * self.size,
                       max_com_error=None if task.max_com_error is None else task.max_com_error * self.size)


def task_scale(spec, head_height: float) -> TaskScale:
    """The rig's TaskScale: arm length (right shoulder to hand site at rest) / REFERENCE_ARM_M,
    total mass / REFERENCE_MASS_KG, ``size_of(head_height)`` (the head body's rest height above
    the floor, m, as the compiled model has it) and DoFs / REFERENCE_DOFS, rounded to 4 decimals
    (so the default humanoid's are exactly 1 and its episodes are bit for bit what they were, and
    the last bits of a float sum on another CPU cannot change a rig's episodes)."""
    from ..util.geometry import forward_kinematics, quat_to_mat

    xpos, xquat = forward_kinematics(spec.bodies)
    index = {b.name: i for i, b in enumerate(spec.bodies)}
    h = index[spec.roles.right_hand]
    hand = xpos[h] + quat_to_mat(xquat[h]) @ np.asarray(spec.hand_site, float)
    arm = float(np.linalg.norm(hand - xpos[index[spec.roles.right_shoulder]]))
    return TaskScale(reach=round(arm / REFERENCE_ARM_M, 4), push=round(spec.total_mass / REFERENCE_MASS_KG, 4),
                     size=size_of(head_height), dofs=round(len(spec.dof_names) / REFERENCE_DOFS, 4))


# ---------------------------------------------------------------- schedules
@dataclass
class Push:
    start_step: int      # control step at which it starts
    steps: int           # control steps it lasts
    force: tuple         # world (fx, fy, 0), N


@dataclass
class Schedule:
    """What happens to the character in one episode: pushes and reach targets, per control step."""

    control_steps: int
    pushes: list
    phase: np.ndarray            # (control_steps,) PHASE_REACH or PHASE_RETURN
    target_rel: np.ndarray       # (control_steps, 3) target relative to the shoulder, heading frame at rest
    target_world: Optional[np.ndarray] = None   # (control_steps, 3): a given (moving) target, world (m)

    def force_at(self, k: int) -> np.ndarray:
        f = np.zeros(3)
        for p in self.pushes:
            if p.start_step <= k < p.start_step + p.steps:
                f += p.force
        return f

    def scaled(self, scale: TaskScale) -> "Schedule":
        """This episode for a rig of another size: push forces x ``scale.push``, reach targets
        (relative to the shoulder) x ``scale.reach``; a given world target stays as it is.
        (x 1.0 changes no bit.)"""
        pushes = [Push(p.start_step, p.steps, tuple(float(f) * scale.push for f in p.force)) for p in self.pushes]
        return Schedule(control_steps=self.control_steps, pushes=pushes, phase=self.phase,
                        target_rel=self.target_rel * scale.reach, target_world=self.target_world)

    def to_events(self, control_hz: float) -> list:
        events = [{"time": p.start_step / control_hz, "type": "push", "force": list(map(float, p.force)),
                   "duration": p.steps / control_hz} for p in self.pushes]
        prev = None
        for k, ph in enumerate(self.phase):
            if ph != prev:
                events.append({"time": k / control_hz, "type": "fsm",
                               "state": "reach" if ph == PHASE_REACH else "return",
                               "target_rel_shoulder": [float(v) for v in self.target_rel[k]]})
                prev = ph
        return sorted(events, key=lambda e: e["time"])


def sample_push_list(rng: np.random.Generator, p: PushSettings, seconds: float, control_hz: float) -> list:
    pushes = []
    t = p.first
    while t < seconds:
        mag = rng.uniform(p.force_min, p.force_max)
        dur = rng.uniform(p.duration_min, p.duration_max)
        ang = rng.uniform(0, 2 * math.pi)
        pushes.append(Push(start_step=int(round(t * control_hz)), steps=max(1, int(round(dur * control_hz))),
                           force=(mag * math.cos(ang), mag * math.sin(ang), 0.0)))
        t += p.interval
    return pushes


def reach_offset(distance: float, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """A target relative to the right shoulder (heading frame) at a distance, azimuth and elevation."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    # forward is -y; positive azimuth turns towards the body's centre (+x for the right arm)
    return np.array([distance * math.cos(el) * math.sin(az), -distance * math.cos(el) * math.cos(az),
                     distance * math.sin(el)])


def sample_reach_target(rng: np.random.Generator, r: ReachSettings) -> np.ndarray:
    """A target relative to the right shoulder, in front of the character (heading frame)."""
    d = rng.uniform(r.distance_min, r.distance_max)
    az = rng.uniform(*r.azimuth_deg)
    el = rng.uniform(*r.elevation_deg)
    return reach_offset(d, az, el)


def make_schedule(task: TaskSettings, control_hz: float, seed: int, *, seconds: Optional[float] = None,
                  pushes: Optional[bool] = None) -> Schedule:
    """The pushes and reach phases of one episode, from a seed (the same seed, the same episode)."""
    seconds = task.seconds if seconds is None else seconds
    n = int(round(seconds * control_hz))
    rng = np.random.default_rng(seed)
    push_list = []
    if task.pushes is not None and (pushes is None or pushes):
        push_list = sample_push_list(rng, task.pushes, seconds, control_hz)
    elif pushes and task.pushes is None:
        push_list = sample_push_list(rng, PushSettings(), seconds, control_hz)
    phase = np.full(n, PHASE_RETURN, dtype=np.int8)
    target = np.zeros((n, 3))
    if task.reach is not None:
        tgt = np.zeros(3)
        for k in range(n):
            phase[k] = fsm_phase(k, control_hz, task.reach)
            if phase[k] == PHASE_REACH:
                if k == 0 or phase[k - 1] != PHASE_REACH:
                    tgt = sample_reach_target(rng, task.reach)
                target[k] = tgt
    return Schedule(control_steps=n, pushes=push_list, phase=phase, target_rel=target)


def fsm_phase(step: int, control_hz: float, r: ReachSettings) -> int:
    """The reach FSM at a control step: "return" for ``first_phase_seconds``, then
    "reach" and "return" alternating (``reach_seconds``, ``return_seconds``)."""
    first = int(round(r.first_phase_seconds * control_hz))
    reach = int(round(r.reach_seconds * control_hz))
    back = int(round(r.return_seconds * control_hz))
    if step < first:
        return PHASE_RETURN
    return PHASE_REACH if (step - first) % (reach + back) < reach else PHASE_RETURN
