"""Name maps for retargeting (docs/interchange.md, "Retargeting"): which BVH bone each segment follows.

A bone is a pair of points, from one joint to another (or to a joint's End Site, `NAME.end`);
each point lists the names it may go by, the first one the file has wins. Built-in maps are for
std.human's segments: CMU's two BVH namings (cgspeed's 3dsMax release, as in tests/data, and its
MotionBuilder release) and Mixamo's (`mixamorig:` or any other namespace prefix is ignored).
`--map MAP.toml` gives any other (`retarget_toml`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from marionette_lang.core.diagnostics import Span

Names = tuple[str, ...]  # the names one point may go by


@dataclass(frozen=True)
class Bone:
    """Segment `segment` points from `start` to `end` (each a point's names); `span` locates it in a map file."""

    segment: str
    start: Names
    end: Names
    span: Span | None = None


@dataclass(frozen=True)
class BoneMap:
    """A name map: the bones, and the joint whose position and turn carry the figure's root."""

    name: str
    root: Names
    bones: tuple[Bone, ...]
    path: str = ""  # the map file, "" for a built-in
    root_span: Span | None = None


def _sides(pairs: dict[str, tuple[Names, Names]]) -> tuple[Bone, ...]:
    """Bones for `left_` and `right_` segments from one table written with `{L}`/`{S}` for the side."""
    out: list[Bone] = []
    for segment, (start, end) in pairs.items():
        if "{s}" not in segment:
            out.append(Bone(segment, start, end))
            continue
        for side, letter in (("left", "L"), ("right", "R")):
            def fill(names: Names, side: str = side, letter: str = letter) -> Names:
                return tuple(n.format(S=side.capitalize(), L=letter, l=letter.lower()) for n in names)
            out.append(Bone(segment.format(s=side), fill(start), fill(end)))
    return tuple(out)


# cgspeed's 3dsMax-friendly release (tests/data/cmu/131_01.bvh): LeftHip LeftKnee ..., lowerback Chest Chest2.
CMU = BoneMap("cmu", ("Hips",), _sides({
    "{s}_thigh": (("{S}Hip",), ("{S}Knee",)),
    "{s}_leg": (("{S}Knee",), ("{S}Ankle",)),
    "{s}_foot": (("{S}Ankle",), ("{S}Toe.end",)),
    "spine_lumbar": (("Hips",), ("Chest",)),
    "spine_thoracic": (("Chest",), ("Chest2",)),
    "neck": (("lowerneck",), ("Head",)),
    "head": (("Head",), ("Head.end",)),
    "{s}_clavicle": (("{S}Collar",), ("{S}Shoulder",)),
    "{s}_arm": (("{S}Shoulder",), ("{S}Elbow",)),
    "{s}_forearm": (("{S}Elbow",), ("{S}Wrist",)),
    "{s}_hand": (("{l}hand",), ("{L}Fingers",)),
}))

# cgspeed's MotionBuilder-friendly release: the same 31 joints named LeftUpLeg LeftLeg ..., LowerBack Spine Spine1.
CMU_MB = BoneMap("cmu-motionbuilder", ("Hips",), _sides({
    "{s}_thigh": (("{S}UpLeg",), ("{S}Leg",)),
    "{s}_leg": (("{S}Leg",), ("{S}Foot",)),
    "{s}_foot": (("{S}Foot",), ("{S}ToeBase.end",)),
    "spine_lumbar": (("Hips",), ("Spine",)),
    "spine_thoracic": (("Spine",), ("Spine1",)),
    "neck": (("Neck",), ("Head",)),
    "head": (("Head",), ("Head.end",)),
    "{s}_clavicle": (("{S}Shoulder",), ("{S}Arm",)),
    "{s}_arm": (("{S}Arm",), ("{S}ForeArm",)),
    "{s}_forearm": (("{S}ForeArm",), ("{S}Hand",)),
    "{s}_hand": (("{S}FingerBase",), ("{S}HandIndex1",)),
}))

# Mixamo (`mixamorig:Hips`, ...): Spine Spine1 Spine2 above the hips, HeadTop_End above the head.
MIXAMO = BoneMap("mixamo", ("Hips",), _sides({
    "{s}_thigh": (("{S}UpLeg",), ("{S}Leg",)),
    "{s}_leg": (("{S}Leg",), ("{S}Foot",)),
    "{s}_foot": (("{S}Foot",), ("{S}ToeBase",)),
    "spine_lumbar": (("Hips",), ("Spine1",)),
    "spine_thoracic": (("Spine1",), ("Neck",)),
    "neck": (("Neck",), ("Head",)),
    "head": (("Head",), ("HeadTop_End", "Head.end")),
    "{s}_clavicle": (("{S}Shoulder",), ("{S}Arm",)),
    "{s}_arm": (("{S}Arm",), ("{S}ForeArm",)),
    "{s}_forearm": (("{S}ForeArm",), ("{S}Hand",)),
    "{s}_hand": (("{S}Hand",), ("{S}HandMiddle1", "{S}HandIndex1")),
}))

BUILT_IN = {m.name: m for m in (CMU, CMU_MB, MIXAMO)}


_USD_NAMESPACE = re.compile(r"^mixamorig\d*_")  # a USD prim name has no `:`: Blender writes `mixamorig_Hips`


def bare(name: str) -> str:
    """A joint name without its namespace (`mixamorig:LeftArm` -> `LeftArm`), as built-in maps match
    it; also Mixamo's namespace as a USD exporter spells it (`mixamorig_LeftArm`, `mixamorig1_Hips`)."""
    return _USD_NAMESPACE.sub("", name.rsplit(":", 1)[-1])
