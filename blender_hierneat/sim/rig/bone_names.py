"""What a bone is, guessed from its name: side, body part, joint kind.

Pure Python (no bpy) so it is unit-testable and usable by scripts. Handles
the common naming schemes: Rigify (``DEF-thigh.L``, ``DEF-spine.003``),
Mixamo (``mixamorig:LeftUpLeg``), Unreal (``thigh_l``, ``ball_r``), 3ds Max
Biped (``Bip01 L Thigh``), Character Creator / iClone (``CC_Base_L_Foot``), VRM
(``J_Bip_L_UpperLeg``), MMD's standard Japanese names (``左ひざ``), and plain
``.L/.R``, ``_l/_r``, ``Left/Right`` prefixes and suffixes. Helper bones (breasts,
heel markers, face, IK targets, corrective bones), twist/roll bones and segment
bones (``.001``) are recognised so the armature reader can merge them.

Guesses are only defaults: the panel shows the roles and the user can change
them; tasks read roles from the RigSpec, never from names.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Optional

PARTS = ("pelvis", "spine", "neck", "head", "shoulder", "upper_arm", "forearm", "hand", "finger",
         "thigh", "shin", "foot", "toes", "end", "helper", "other")

# Joint kind (a key of rig.build.GAIN_TABLE) per body part.
KIND_OF_PART = {
    "pelvis": "generic", "spine": "spine", "neck": "neck", "head": "neck",
    "shoulder": "shoulder", "upper_arm": "shoulder", "forearm": "elbow", "hand": "generic",
    "finger": "generic", "thigh": "hip", "shin": "knee", "foot": "ankle", "toes": "toes",
    "end": "generic", "helper": "generic", "other": "generic",
}

_PREFIX_RE = re.compile(r"^(?:DEF|ORG|MCH)[-_.]|^CC_Base_|^Bip0*1[ _]|^J_Bip_C_|^J_Bip_(?=[LR]_)|^b_|^bn_|^jnt_|^j_",
                        re.IGNORECASE)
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
        """The joint kind, a key of ``rig.build.GAIN_TABLE``."""
        return KIND_OF_PART[self.part]


# MMD (PMX) standard bone names, translated to words the keywords below know (longest first).
_MMD_WORDS = (
    ("上半身", "spine"), ("下半身", "pelvis"), ("足首", "foot"), ("足先EX", "toes"), ("つま先", "toe_end"),
    ("ひざ", "shin"), ("ひじ", "forearm"), ("手首", "hand"), ("腕捩", "upper_arm_twist"),
    ("手捩", "forearm_twist"), ("親指", "thumb"), ("人指", "index"), ("中指", "middle"), ("薬指", "ring"),
    ("小指", "pinky"), ("センター", "center"), ("グルーブ", "groove"), ("ＩＫ", "_ik"), ("IK", "_ik"),
    ("足", "thigh"), ("腕", "upper_arm"), ("肩", "shoulder"), ("首", "neck"), ("頭", "head"), ("目", "eye"),
    ("左", "Left_"), ("右", "Right_"),
)
# A bone whose name has one of these words (as a whole token) has no role of its own: breasts,
# heel markers, face bones, IK/pole targets, corrective and "share" bones, secondary/adjust bones
# (VRM J_Sec_/J_Adj_), MMD's centre and groove. Its vertices merge into its parent body.
_HELPER_TOKENS = frozenset((
    "breast", "bust", "heel", "jiggle", "hair", "skirt", "cape", "cloth", "eye", "eyes", "jaw", "teeth",
    "tooth", "tongue", "lip", "lips", "brow", "lid", "cheek", "chin", "nose", "ear", "weapon", "prop",
    "socket", "attach", "ik", "pole", "target", "sec", "adj", "facial", "corrective", "share", "bck", "fwd",
    "center", "groove", "interaction",
))
_TWIST_TOKENS = frozenset(("twist", "roll"))
_TOKEN_RE = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+")
_SEGMENT_RE = re.compile(r"^(.+)\.(\d{3})$")


def _translate_mmd(stem: str) -> str:
    if stem.isascii():
        return stem
    for jp, en in _MMD_WORDS:
        stem = stem.replace(jp, en)
    return stem


def name_tokens(name: str) -> list[str]:
    """The lower-case words of a bone name without prefixes: ``CC_Base_L_UpperarmTwist01`` ->
    ``["l", "upperarm", "twist", "01"]``."""
    return [t.lower() for t in _TOKEN_RE.findall(strip_prefixes(name))]


def is_twist_bone(name: str) -> bool:
    """A twist or roll bone (``upperarm_twist_01_l``, ``CC_Base_L_ForearmTwist01``, ``forearm_roll.L``)."""
    return any(t in _TWIST_TOKENS for t in name_tokens(name))


def segment_base(name: str, names) -> Optional[str]:
    """The main bone of a segment bone: ``DEF-thigh.L.001`` -> ``DEF-thigh.L`` when that bone is in
    ``names`` (Rigify's B-bone segments and Blender's ``.001`` duplicates), else None."""
    m = _SEGMENT_RE.match(name)
    return m.group(1) if m and m.group(1) in names else None


def strip_prefixes(name: str) -> str:
    """Drop namespaces (``mixamorig:``) and rig prefixes (``DEF-``, ``CC_Base_``...)."""
    stem = _translate_mmd(name.rsplit(":", 1)[-1].rsplit("|", 1)[-1])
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
    if any(w in low for w in _KEYWORDS[0][1]):
        return BoneClass("end", side)
    if _HELPER_TOKENS.intersection(name_tokens(name)) or ("pelvis" in low and side is not None):
        return BoneClass("helper", side)       # DEF-pelvis.L / DEF-breast.R / ik_foot_l / CC_Base_L_Eye
    for part, words in _KEYWORDS[1:]:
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
