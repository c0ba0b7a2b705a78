"""What a bone is, guessed from its name: side, body part, joint kind.

Pure Python (no bpy) so it is unit-testable and usable by scripts. Handles
the common naming schemes: Rigify (``DEF-thigh.L``, ``DEF-spine.003``),
Mixamo (``mixamorig:LeftUpLeg``), Unreal (``thigh_l``, ``ball_r``), 3ds Max
Biped (``Bip01 L Thigh``), Character Creator (``CC_Base_L_Foot``), and plain
``.L/.R``, ``_l/_r``, ``Left/Right`` prefixes and suffixes.

Guesses are only defaults: the panel shows the roles and the user can change
them; tasks read roles from the RigSpec, never from names.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Optional

PARTS = ("pelvis", "spine", "neck", "head", "shoulder", "upper_arm", "forearm", "hand", "finger",
         "thigh", "shin", "foot", "toes", "end", "other")

# Joint kind (a key of rig_build.GAIN_TABLE) per body part.
KIND_OF_PART = {
    "pelvis": "generic", "spine": "spine", "neck": "neck", "head": "neck",
    "shoulder": "shoulder", "upper_arm": "shoulder", "forearm": "elbow", "hand": "generic",
    "finger": "generic", "thigh": "hip", "shin": "knee", "foot": "ankle", "toes": "toes",
    "end": "generic", "other": "generic",
}

_PREFIX_RE = re.compile(r"^(?:DEF|ORG|MCH)[-_.]|^CC_Base_|^Bip0*1[ _]|^b_|^bn_|^jnt_|^j_", re.IGNORECASE)
_SIDE_SUFFIX_RE = re.compile(r"(?:[._\- ])(l|r|left|right)((?:[._]\d+)*)$", re.IGNORECASE)
_SIDE_PREFIX_RE = re.compile(r"^(l|r|left|right)[._\- ]", re.IGNORECASE)
_SIDE_CAMEL_PREFIX_RE = re.compile(r"^(Left|Right)(?=[A-Z0-9_])")
_SIDE_CAMEL_SUFFIX_RE = re.compile(r"(?<=[a-z0-9])(Left|Right)$")
_RIGIFY_SPINE_RE = re.compile(r"^spine(?:[._](\d+))?$", re.IGNORECASE)
_SANITISE_RE = re.compile(r"[^A-Za-z0-9_.\-]+")

# Checked in order: the first keyword found in the name decides.
_KEYWORDS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("end", ("_end", ".end", "end_", "headtop", "top_end", "nub")),
    ("toes", ("toe", "ball")),
    ("finger", ("thumb", "index", "middle", "ring", "pinky", "little", "finger", "palm", "f_", "metacarpal")),
    ("foot", ("foot", "ankle")),
    ("forearm", ("forearm", "lowerarm", "lower_arm", "elbow", "radius", "ulna")),
    ("upper_arm", ("upperarm", "upper_arm", "humerus", "uparm")),
    ("hand", ("hand", "wrist")),
    ("shoulder", ("shoulder", "clavicle", "collar", "clav")),
    ("shin", ("shin", "calf", "lowerleg", "lower_leg", "knee", "tibia", "crus")),
    ("thigh", ("thigh", "upleg", "upperleg", "upper_leg", "femur")),
    ("pelvis", ("hips", "pelvis")),
    ("head", ("head",)),
    ("neck", ("neck",)),
    ("spine", ("spine", "chest", "torso", "abdomen", "abdom", "back", "waist", "belly", "ribs", "stomach")),
)


@dataclass(frozen=True)
class BoneClass:
    """A bone's guessed body part (one of PARTS) and side ("L", "R" or None)."""

    part: str
    side: Optional[str]

    @property
    def kind(self) -> str:
        """The joint kind, a key of ``rig_build.GAIN_TABLE``."""
        return KIND_OF_PART[self.part]


def strip_prefixes(name: str) -> str:
    """Drop namespaces (``mixamorig:``) and rig prefixes (``DEF-``, ``CC_Base_``...)."""
    stem = name.rsplit(":", 1)[-1].rsplit("|", 1)[-1]
    prev = None
    while prev != stem:
        prev = stem
        stem = _PREFIX_RE.sub("", stem)
    return stem


def split_side(name: str) -> tuple[Optional[str], str]:
    """``("L" | "R" | None, the name without the side marker and prefixes)``."""
    stem = strip_prefixes(name)
    for regex in (_SIDE_SUFFIX_RE, _SIDE_PREFIX_RE, _SIDE_CAMEL_PREFIX_RE, _SIDE_CAMEL_SUFFIX_RE):
        m = regex.search(stem)
        if m:
            side = "L" if m.group(1)[0] in "lL" else "R"
            rest = (stem[:m.start()] + stem[m.end():]) if regex is not _SIDE_SUFFIX_RE else \
                stem[:m.start()] + (m.group(2) or "")
            return side, rest.strip("._- ") or stem
    return None, stem


def classify_bone(name: str) -> BoneClass:
    """Guess the body part and side of a bone from its name alone."""
    side, stem = split_side(name)
    low = stem.lower()
    m = _RIGIFY_SPINE_RE.match(low)
    rigify = m is not None and (m.group(1) is not None or _PREFIX_RE.match(name.rsplit(":", 1)[-1]) is not None)
    if rigify and side is None:
        # Rigify's human spine: (DEF-)spine (hips), .001-.003 (spine, chest), .004-.005 (neck), .006 (head).
        # A plain "spine" without Rigify's prefix or numbering is a spine bone (Mixamo, most rigs).
        n = int(m.group(1)) if m.group(1) else 0
        part = "pelvis" if n == 0 else "spine" if n <= 3 else "neck" if n <= 5 else "head"
        return BoneClass(part, None)
    for part, words in _KEYWORDS:
        if any(w in low for w in words):
            return BoneClass(part, side)
    if "leg" in low:  # Mixamo LeftLeg is the shin; UpLeg was caught above
        return BoneClass("shin", side)
    if "arm" in low:  # Mixamo LeftArm is the upper arm; ForeArm was caught above
        return BoneClass("upper_arm", side)
    if "hip" in low:
        return BoneClass("thigh" if side else "pelvis", side)
    return BoneClass("other", side)


def sanitise_name(name: str) -> str:
    """A name safe for MJCF and file names: namespaces dropped, other characters ``_``.

    ``mixamorig:LeftFoot`` -> ``LeftFoot``; ``Left Foot`` -> ``Left_Foot``.
    """
    stem = name.rsplit(":", 1)[-1] or name
    clean = _SANITISE_RE.sub("_", stem).strip("_")
    return clean or "bone"


def unique_names(names: list[str]) -> tuple[list[str], list[str]]:
    """Sanitise names and make them unique by adding ``_2``, ``_3``...

    Returns ``(unique, warnings)``; a warning names every renamed collision.
    """
    out: list[str] = []
    used: set[str] = set()
    warnings: list[str] = []
    first_owner: dict[str, str] = {}
    for raw in names:
        base = sanitise_name(raw)
        cand, k = base, 2
        while cand in used:
            cand = f"{base}_{k}"
            k += 1
        if cand != base:
            warnings.append(f"bones {first_owner[base]!r} and {raw!r} both sanitise to {base!r}; "
                            f"the body of {raw!r} is named {cand!r}")
        first_owner.setdefault(base, raw)
        used.add(cand)
        out.append(cand)
    return out, warnings
