"""The landmark tables behind marionette_lang/std/markers.mar, and the writer that turns them into
marker offsets in std.human's segment frames (docs/std-markers.md gives the sources).

Each landmark is placed on std.human (species female_50) in the rest pose, the anatomical position
(facing +X, left +Y, up +Z): a point at fraction `t` along a segment from its proximal joint (0)
to its distal joint (1), moved by a world offset (metres, anterior, left, up). The offset in the
segment's own frame follows from the segment's rest transform. `python tests/std_markers.py`
rewrites the file; tests/test_markers.py checks that it is current.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "marionette_lang" / "std" / "markers.mar"

# (name, label, segment, t, (anterior, left, up) m, weight); a left-side row is mirrored for the right
# when its name starts with "l" and its segment with "left_".
PLUG_IN_GAIT = [
    ("lfhd", "LFHD", "head", 0.0, (0.070, 0.050, 0.120), 1.0),
    ("lbhd", "LBHD", "head", 0.0, (-0.080, 0.050, 0.100), 1.0),
    ("c7", "C7", "spine_thoracic", 1.0, (-0.070, 0.0, 0.0), 1.0),
    ("t10", "T10", "spine_thoracic", 0.3, (-0.100, 0.0, 0.0), 1.0),
    ("clav", "CLAV", "spine_thoracic", 1.0, (0.070, 0.0, -0.020), 1.0),
    ("strn", "STRN", "spine_thoracic", 0.35, (0.100, 0.0, 0.0), 1.0),
    ("rbak", "RBAK", "spine_thoracic", 0.6, (-0.090, -0.080, 0.0), 0.5),
    ("lsho", "LSHO", "left_clavicle", 1.0, (0.0, 0.0, 0.030), 1.0),
    ("lupa", "LUPA", "left_arm", 0.5, (0.0, 0.045, 0.0), 0.5),
    ("lelb", "LELB", "left_arm", 1.0, (0.0, 0.035, 0.0), 1.0),
    ("lfrm", "LFRM", "left_forearm", 0.5, (-0.020, 0.030, 0.0), 0.5),
    ("lwra", "LWRA", "left_forearm", 1.0, (0.0, 0.030, 0.0), 1.0),
    ("lwrb", "LWRB", "left_forearm", 1.0, (0.0, -0.025, 0.0), 1.0),
    ("lfin", "LFIN", "left_hand", 0.45, (-0.020, 0.010, 0.0), 1.0),
    ("lasi", "LASI", "center_hip", 0.0, (0.060, 0.115, -0.010), 1.0),
    ("lpsi", "LPSI", "center_hip", 0.0, (-0.100, 0.045, 0.0), 1.0),
    ("lthi", "LTHI", "left_thigh", 0.6, (0.0, 0.084, 0.0), 0.5),
    ("lkne", "LKNE", "left_thigh", 1.0, (0.0, 0.050, 0.0), 1.0),
    ("ltib", "LTIB", "left_leg", 0.6, (0.0, 0.050, 0.0), 0.5),
    ("lank", "LANK", "left_leg", 1.0, (0.0, 0.035, 0.0), 1.0),
    ("lhee", "LHEE", "left_foot", 0.0, (-0.050, 0.0, -0.040), 1.0),
    ("ltoe", "LTOE", "left_foot", 0.0, (0.160, 0.0, -0.025), 1.0),
]

# The right upper limb and thorax of shared/data/pyomeca (Wu et al. 2005's ISB landmarks, as
# the pyomeca project's shoulder model names them). std.human has no scapula: its markers ride
# on the clavicle, which carries the shoulder girdle, at half weight.
UPPER_BODY = [
    ("asis_r", "ASISr", "center_hip", 0.0, (0.060, -0.115, -0.010), 1.0),
    ("asis_l", "ASISl", "center_hip", 0.0, (0.060, 0.115, -0.010), 1.0),
    ("psis_r", "PSISr", "center_hip", 0.0, (-0.100, -0.045, 0.0), 1.0),
    ("psis_l", "PSISl", "center_hip", 0.0, (-0.100, 0.045, 0.0), 1.0),
    ("ster", "STER", "spine_thoracic", 1.0, (0.070, 0.0, -0.020), 1.0),
    ("ster_r", "STERr", "spine_thoracic", 1.0, (0.070, -0.020, -0.030), 1.0),
    ("ster_l", "STERl", "spine_thoracic", 1.0, (0.070, 0.020, -0.030), 1.0),
    ("xiph", "XIPH", "spine_thoracic", 0.35, (0.100, 0.0, 0.0), 1.0),
    ("t1", "T1", "spine_thoracic", 1.0, (-0.070, 0.0, 0.010), 1.0),
    ("t10", "T10", "spine_thoracic", 0.3, (-0.100, 0.0, 0.0), 1.0),
    ("clav_sc", "CLAV_SC", "right_clavicle", 0.1, (0.030, 0.0, 0.010), 1.0),
    ("clav_m", "CLAVm", "right_clavicle", 0.3, (0.030, 0.0, 0.015), 1.0),
    ("clav_ant", "CLAV_ant", "right_clavicle", 0.5, (0.035, 0.0, 0.010), 1.0),
    ("clav_post", "CLAV_post", "right_clavicle", 0.5, (-0.010, 0.0, 0.020), 1.0),
    ("clav_l", "CLAVl", "right_clavicle", 0.75, (0.020, 0.0, 0.020), 1.0),
    ("clav_ac", "CLAV_AC", "right_clavicle", 0.95, (0.0, 0.0, 0.020), 1.0),
    ("acro_tip", "ACRO_tip", "right_clavicle", 1.0, (0.0, -0.010, 0.020), 1.0),
    ("scap_aa", "SCAP_AA", "right_clavicle", 0.95, (-0.040, 0.0, 0.010), 0.5),
    ("scap_l", "SCAPl", "right_clavicle", 0.75, (-0.060, 0.0, -0.050), 0.5),
    ("scap_m", "SCAPm", "right_clavicle", 0.5, (-0.080, 0.0, -0.060), 0.5),
    ("scap_cp", "SCAP_CP", "right_clavicle", 0.75, (0.040, 0.0, -0.030), 0.5),
    ("scap_rs", "SCAP_RS", "right_clavicle", 0.35, (-0.090, 0.0, -0.010), 0.5),
    ("scap_sa", "SCAP_SA", "right_clavicle", 0.4, (-0.080, 0.0, 0.010), 0.5),
    ("scap_ia", "SCAP_IA", "right_clavicle", 0.45, (-0.080, 0.0, -0.130), 0.5),
    ("delt", "DELT", "right_arm", 0.35, (0.0, -0.045, 0.0), 1.0),
    ("arm_l", "ARMl", "right_arm", 0.5, (0.0, -0.045, 0.0), 1.0),
    ("arm_m", "ARMm", "right_arm", 0.5, (0.0, 0.040, 0.0), 1.0),
    ("arm_p_up", "ARMp_up", "right_arm", 0.3, (-0.045, 0.0, 0.0), 1.0),
    ("arm_p_do", "ARMp_do", "right_arm", 0.65, (-0.040, 0.0, 0.0), 1.0),
    ("epic_l", "EPICl", "right_arm", 1.0, (0.0, -0.035, 0.0), 1.0),
    ("epic_m", "EPICm", "right_arm", 1.0, (0.0, 0.035, 0.0), 1.0),
    ("larm_m", "LARMm", "right_forearm", 0.5, (0.0, 0.030, 0.0), 1.0),
    ("larm_l", "LARMl", "right_forearm", 0.5, (0.0, -0.030, 0.0), 1.0),
    ("larm_elb", "LARM_elb", "right_forearm", 0.1, (-0.030, 0.0, 0.0), 1.0),
    ("larm_ant", "LARM_ant", "right_forearm", 0.4, (0.030, 0.0, 0.0), 1.0),
    ("styl_r", "STYLr", "right_forearm", 1.0, (0.0, -0.030, 0.0), 1.0),
    ("styl_r_up", "STYLr_up", "right_forearm", 0.85, (0.0, -0.030, 0.0), 1.0),
    ("styl_u", "STYLu", "right_forearm", 1.0, (0.0, 0.025, 0.0), 1.0),
    ("wrist", "WRIST", "right_hand", 0.05, (-0.020, 0.0, 0.0), 1.0),
    ("index", "INDEX", "right_hand", 0.5, (0.0, -0.020, 0.0), 1.0),
    ("last_c", "LASTC", "right_hand", 0.45, (0.0, 0.020, 0.0), 1.0),
    ("med_h", "MEDH", "right_hand", 0.25, (0.0, 0.025, 0.0), 1.0),
    ("lat_h", "LATH", "right_hand", 0.25, (0.0, -0.025, 0.0), 1.0),
]


def mirrored(rows: list) -> list:
    """Plug-in Gait's left rows and their right twins (y negated), in the guide's order."""
    out = []
    for row in rows:
        out.append(row)
        name, label, seg, t, (a, left, up), w = row
        if (name.startswith("l") and seg.startswith("left_")) or (seg == "center_hip" and label.startswith("L")):
            out.append(("r" + name[1:], "R" + label[1:], seg.replace("left_", "right_"), t, (a, -left, up), w))
        elif seg == "head" and label.startswith("L"):
            out.append(("r" + name[1:], "R" + label[1:], seg, t, (a, -left, up), w))
    return out


def rest_frames() -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """std.human's (female_50) segment names, rest rotations (S, 3, 3), origins (S, 3), lengths (S,)."""
    import tempfile

    from marionette_lang.compiler import compile_path
    from marionette_lang.core.diagnostics import Diagnostics
    from marionette_lang.runtime.solve import body_model

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rest.mar"
        path.write_text("use std.human\nscene s {\n  frames 0..0\n  figure f : female_50 {}\n}\n")
        program = compile_path(path, Diagnostics())
    assert program is not None
    body = program.scenes[0].figures[0].body
    m = body_model.model(body)
    q = body_model.pack(m, np.array([s.rest for s in body.segments])[None], np.array([body.root_at]))
    rot, origin, _ = body_model.frames(m, q)
    return [s.name for s in body.segments], rot[0], origin[0], np.array([s.length for s in body.segments])


def _cm(v: float) -> str:
    text = f"{v * 100:.1f}".replace("-0.0", "0.0")
    return text.removesuffix(".0") + "cm"


def tracker(name: str, rows: list, note: str) -> list[str]:
    names, rot, origin, lengths = rest_frames()
    out = [f"# {note}", f"tracker {name} for human {{"]
    for marker, label, seg, t, world, weight in rows:
        i = names.index(seg)
        point = origin[i] + t * lengths[i] * rot[i][:, 2] + np.array(world)
        local = rot[i].T @ (point - origin[i])
        at = " ".join(_cm(v) for v in local)
        extra = f" weight {weight:g}" if weight != 1.0 else ""
        out.append(f"  marker {marker} on {seg} at {at}{extra} label \"{label}\"")
    out.append("}")
    return out


def text() -> str:
    head = ["# std.markers: marker sets for std.human, for `take \"trial.c3d\" via NAME` (issue 14).",
            "#", "# Offsets are in each segment's frame, placed on female_50 in the rest pose from the",
            "# landmark tables of tests/std_markers.py; docs/std-markers.md cites where the landmarks",
            "# come from. Fit a subject's own with `marionette calibrate-subject`.", "marionette 1", "",
            "use std.human", ""]
    body = tracker("plug_in_gait", mirrored(PLUG_IN_GAIT), "Vicon Plug-in Gait's full-body marker set (39 markers).")
    upper = tracker("upper_body", UPPER_BODY, "The right upper limb and thorax of shared/data/pyomeca "
                    "(ISB shoulder landmarks).")
    body += ["", *upper]
    from marionette_lang.format import format_source

    return format_source("\n".join(head + body) + "\n")  # in `marionette fmt`'s layout, as std's files are


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    OUT.write_text(text(), encoding="utf-8")
    print(f"wrote {OUT}")
