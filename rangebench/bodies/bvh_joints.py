"""Which BVH joint is which SMPL-X joint: name tokens checked against the hierarchy.

A joint name is split into tokens (``mixamorig:LeftUpLeg`` -> left, up, leg;
``Shoulder_L`` -> shoulder, l; ``lShldr`` -> l, shldr; ``Bip01 L Forearm`` -> bip, l,
forearm). A side token (``l``/``left``/``r``/``right``, anywhere; or a ``left``/``l``
prefix glued to a bone word, as in ``lfemur``) gives the side, the longest run of the
other tokens that is a bone word gives the bone kind. Finger, twist/roll and end bones are
never limb joints.

Limbs are then read from the hierarchy, per side: the elbow is the shallowest
lower-arm joint with a hand/wrist below it and an arm joint above it; the wrist the
shallowest hand/wrist below that elbow; the upper arm the nearest arm joint above the
elbow (``Arm``, ``UpperArm``, ``Shoulder``, ``Shldr``...), the clavicle the nearest arm or
clavicle joint above that (so a CMU ``LeftShoulder`` is a clavicle, a Kinect
``ShoulderLeft`` an upper arm). Legs alike: knee below a thigh (``UpLeg``, ``Thigh``,
``Hip``...), ankle below the knee, toe below the ankle (else the ankle's end site). The
pelvis is the named hips joint above both thighs (else their common ancestor), the neck
the shallowest ``Neck`` (else the head's parent).

A joint map (``--joint-map FILE.json``: ``{"left_elbow": "LowerArm_L", ...}``, SMPL-X /
COCO joint names to BVH joint names) overrides the names for the joints it gives.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from rangebench.errors import file_error

__all__ = ["MAPPED_JOINTS", "REQUIRED_JOINTS", "map_joints", "missing_joints_message", "read_joint_map",
           "tokens_of"]

# the SMPL-X joints an import can drive (left_foot / right_foot: the toe joint)
MAPPED_JOINTS = ("pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
                 "left_foot", "right_foot", "neck", "head", "left_collar", "right_collar", "left_shoulder",
                 "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist")
REQUIRED_JOINTS = ("pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
                   "neck", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist",
                   "right_wrist")

# bone word (tokens glued, lower case) -> kind
_BONE_WORDS = {
    **dict.fromkeys(("collar", "clavicle", "clav"), "collar"),
    **dict.fromkeys(("shoulder", "arm", "shldr", "upperarm", "uparm", "humerus"), "upperarm"),
    **dict.fromkeys(("forearm", "lowerarm", "lowarm", "loarm", "elbow", "radius"), "forearm"),
    **dict.fromkeys(("hand", "wrist"), "hand"),
    **dict.fromkeys(("upleg", "upperleg", "thigh", "femur", "hip", "hipjoint"), "thigh"),
    **dict.fromkeys(("leg", "lowerleg", "lowleg", "loleg", "calf", "shin", "knee", "tibia"), "shin"),
    **dict.fromkeys(("foot", "ankle"), "foot"),
    **dict.fromkeys(("toe", "toes", "toebase", "ball"), "toe"),
    **dict.fromkeys(("hips", "pelvis"), "pelvis"),
    **dict.fromkeys(("neck", "lowerneck", "upperneck"), "neck"),
    "root": "root", "head": "head",
}
# a token that makes a joint no limb or trunk joint (fingers, helper bones, end sites)
_EXCLUDE = {"thumb", "index", "middle", "mid", "ring", "pinky", "pinkie", "little", "finger", "fingers", "twist",
            "roll", "end", "nub", "tip", "top", "ik", "pole", "target", "null", "dummy", "eye", "jaw", "carpal",
            "metacarpal", "buttock"}
_SIDES = {"l": "left", "left": "left", "r": "right", "right": "right"}
_ARM_KINDS = ("upperarm", "collar")


def tokens_of(name: str) -> list[str]:
    """Lower-case tokens of a joint name: namespace prefix dropped, split at separators,
    camelCase boundaries and digits (``mixamorig:LeftUpLeg`` -> left, up, leg)."""
    base = name.split(":")[-1]
    base = re.sub(r"(?<=[a-z])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])|(?<=\d)(?=\D)|(?<=\D)(?=\d)", " ", base)
    return [t.lower() for t in re.split(r"[^A-Za-z0-9]+", base) if t]


def _glued_side(token: str) -> tuple[str | None, str]:
    """(side, bone word) of one token with a side glued on (``lfemur``, ``leftarm``,
    ``handleft``), or (None, token)."""
    for pre, side in (("left", "left"), ("right", "right"), ("l", "left"), ("r", "right")):
        if token.startswith(pre) and token[len(pre):] in _BONE_WORDS:
            return side, token[len(pre):]
    for suf, side in (("left", "left"), ("right", "right")):
        if token.endswith(suf) and token[:-len(suf)] in _BONE_WORDS:
            return side, token[:-len(suf)]
    return None, token


def classify(name: str) -> tuple[str | None, str | None]:
    """(side or None, bone kind or None) of a joint name."""
    toks = tokens_of(name)
    if not toks or any(t in _EXCLUDE for t in toks):
        return None, None
    sides = {_SIDES[t] for t in toks if t in _SIDES}
    rest = [t for t in toks if t not in _SIDES and not t.isdigit()]
    if not sides and len(rest) == 1:
        side, word = _glued_side(rest[0])
        sides, rest = ({side} if side else set()), [word]
    kind = None
    for n in range(len(rest), 0, -1):  # the longest run of tokens that is a bone word
        words = ["".join(rest[i:i + n]) for i in range(len(rest) - n + 1)]
        hits = [w for w in words if w in _BONE_WORDS]
        if hits:
            kind = _BONE_WORDS[hits[0]]
            break
    side = sides.pop() if len(sides) == 1 else None
    if side is None and kind == "thigh":
        kind = "pelvis"  # a hip with no side is the pelvis (DAZ's ``hip``)
    return side, kind


class _Tree:
    """Parents and depths of a BVH hierarchy, with ancestor walks."""

    def __init__(self, parents: tuple[int, ...]):
        self.parents = parents
        self.depth = []
        for p in parents:
            self.depth.append(0 if p < 0 else self.depth[p] + 1)

    def ancestors(self, j: int) -> list[int]:
        """Ancestors of ``j``, nearest first."""
        out, p = [], self.parents[j]
        while p >= 0:
            out.append(p)
            p = self.parents[p]
        return out

    def below(self, j: int, anc: int) -> bool:
        return anc in self.ancestors(j)

    def lca(self, a: int, b: int) -> int:
        up = [a] + self.ancestors(a)
        return next((k for k in [b] + self.ancestors(b) if k in up), -1)


def _limb(tree: _Tree, kinds: dict[int, tuple[str | None, str | None]], side: str, upper: tuple[str, ...],
          middle: str, end: str) -> tuple[int, int, int] | None:
    """(upper, middle, end) joints of one limb on one side, hierarchy checked: the
    shallowest ``middle`` joint with an ``end`` below and an ``upper`` above."""
    of = lambda kind: [j for j, (s, k) in kinds.items() if s == side and k == kind]  # noqa: E731
    for mid in sorted(of(middle), key=lambda j: tree.depth[j]):
        ends = sorted((e for e in of(end) if tree.below(e, mid)), key=lambda j: tree.depth[j])
        ups = [a for a in tree.ancestors(mid) if kinds[a] in {(side, u) for u in upper}]
        if ends and ups:
            return ups[0], mid, ends[0]
    return None


def _center(tree: _Tree, kinds: dict, kind: str) -> int | None:
    js = [j for j, (s, k) in kinds.items() if s is None and k == kind]
    return min(js, key=lambda j: tree.depth[j]) if js else None


def _pelvis(tree: _Tree, kinds: dict, out: dict[str, int]) -> int | None:
    """The named hips/pelvis joint above both thighs (else a root-named one; else the
    thighs' nearest common ancestor)."""
    thighs = [out[k] for k in ("left_hip", "right_hip") if k in out]
    for kind in ("pelvis", "root"):
        js = sorted((j for j, (s, k) in kinds.items() if k == kind and s is None), key=lambda j: -tree.depth[j])
        js = [j for j in js if all(tree.below(t, j) for t in thighs)]
        if js:
            return js[0]
    if len(thighs) == 2:
        j = tree.lca(*thighs)
        return j if j >= 0 else None
    return None


def _arms_and_legs(tree: _Tree, kinds: dict, out: dict[str, int]) -> None:
    for side in ("left", "right"):
        arm = _limb(tree, kinds, side, ("upperarm",), "forearm", "hand")
        if arm:
            out[f"{side}_shoulder"], out[f"{side}_elbow"], out[f"{side}_wrist"] = arm
        leg = _limb(tree, kinds, side, ("thigh", "shin"), "shin", "foot")
        if leg:
            out[f"{side}_hip"], out[f"{side}_knee"], out[f"{side}_ankle"] = leg


def _collars_and_toes(tree: _Tree, kinds: dict, out: dict[str, int]) -> None:
    """Per side, from the shoulder and ankle found (or mapped): the clavicle, the nearest
    arm or clavicle joint above the upper arm; the toe, the shallowest toe joint below the
    ankle (else the ankle's first child: DAZ feet end in an end site)."""
    for side in ("left", "right"):
        if f"{side}_shoulder" in out and f"{side}_collar" not in out:
            collar = [a for a in tree.ancestors(out[f"{side}_shoulder"])
                      if kinds[a] in {(side, k) for k in _ARM_KINDS}]
            if collar:
                out[f"{side}_collar"] = collar[0]
        if f"{side}_ankle" in out and f"{side}_foot" not in out:
            ankle = out[f"{side}_ankle"]
            toes = sorted((j for j, (s, k) in kinds.items() if s == side and k == "toe" and tree.below(j, ankle)),
                          key=lambda j: tree.depth[j])
            kids = [k for k, p in enumerate(tree.parents) if p == ankle]
            if toes or kids:
                out[f"{side}_foot"] = toes[0] if toes else kids[0]


def map_joints(names: tuple[str, ...], parents: tuple[int, ...], joint_map: dict[str, str] | None = None,
               *, path: str = "") -> dict[str, int]:
    """SMPL-X joint name -> BVH joint index for the joints found (see the module
    docstring); ``joint_map`` (SMPL-X name -> BVH name) first."""
    tree = _Tree(parents)
    kinds = {j: classify(n) for j, n in enumerate(names)}
    out: dict[str, int] = {}
    _arms_and_legs(tree, kinds, out)
    for kind in ("neck", "head"):
        j = _center(tree, kinds, kind)
        if j is not None:
            out[kind] = j
    if "head" in out and "neck" in out and not tree.below(out["head"], out["neck"]):
        del out["head"]  # a head not below the neck is no head of this neck
    pelvis = _pelvis(tree, kinds, out)
    if pelvis is not None:
        out["pelvis"] = pelvis
    if "neck" not in out and "head" in out and tree.parents[out["head"]] not in (-1, out.get("pelvis")):
        out["neck"] = tree.parents[out["head"]]  # no neck bone: the head's parent (a chest) carries it
    for smplx, bvh_name in (joint_map or {}).items():
        if bvh_name not in names:
            raise file_error(path, f"joint map: {smplx} -> {bvh_name!r}: no such joint in the file (joints: "
                                   f"{', '.join(n for n in names if not n.endswith('_end'))})")
        out[smplx] = names.index(bvh_name)
    _collars_and_toes(tree, kinds, out)
    return out


_KIND_OF = {"pelvis": "pelvis", "hip": "thigh", "knee": "shin", "ankle": "foot", "foot": "toe", "neck": "neck",
            "head": "head", "collar": "collar", "shoulder": "upperarm", "elbow": "forearm", "wrist": "hand"}


def missing_joints_message(names: tuple[str, ...], missing: list[str]) -> str:
    """One line: the joints left unmapped, for each the file's joints whose names look like
    that bone (any side), and the way out (``--joint-map``)."""
    kinds = [classify(n) for n in names]
    parts = []
    for m in missing:
        kind = _KIND_OF[m.split("_", 1)[-1]]
        seen = [n for n, (_, k) in zip(names, kinds) if k == kind or (kind == "upperarm" and k == "collar")]
        parts.append(f"{m} (candidates: {', '.join(seen) if seen else 'none'})")
    shown = [n for n in names if not n.endswith("_end")]
    return (f"no joint found for {'; '.join(parts)}; joints in the file: {', '.join(shown[:40])}"
            f"{'...' if len(shown) > 40 else ''}; name them with --joint-map FILE.json "
            f'({{"left_elbow": "<BVH joint>", ...}})')


def read_joint_map(path: str | Path) -> dict[str, str]:
    """A joint map JSON file: ``{"<SMPL-X/COCO joint>": "<BVH joint name>"}``; keys from
    ``MAPPED_JOINTS``. Bad file -> ``RangebenchError`` naming it and the field."""
    path = Path(path)
    if not path.is_file():
        raise file_error(path, "joint map file not found")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise file_error(path, f"not a JSON joint map ({e})") from None
    if not isinstance(data, dict):
        raise file_error(path, 'expected an object {"left_elbow": "<BVH joint>", ...}')
    for k, v in data.items():
        if k not in MAPPED_JOINTS:
            raise file_error(path, f"{k}: not a joint the import drives; expected one of: {', '.join(MAPPED_JOINTS)}")
        if not isinstance(v, str) or not v:
            raise file_error(path, f"{k}: expected a BVH joint name, got {v!r}")
    return dict(data)
