"""`tracker NAME for CLASS { ... }` (issue 5's syntax), checked into the IR."""

from __future__ import annotations

from pathlib import Path

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics

ISSUE = """use std.human
tracker suit for human {
  calibration "calib/rig.json"
  rate 120Hz
  filter lowpass 6Hz
  led 1 2 3 -> left_forearm     # a group pulsed together: one virtual point at the segment's distal joint
  led 4 5 -> left_arm           # the elbow
  derive center_hip = mid(left_hip, right_hip)
}
"""


def test_the_issues_tracker_compiles_to_its_bindings(tmp_path: Path) -> None:
    src = tmp_path / "suit.mar"
    src.write_text(ISSUE)
    diags = Diagnostics()
    program = compile_path(src, diags)
    assert program is not None and not diags.items, [diags.render(d) for d in diags.items]
    (suit,) = program.trackers
    body = next(b for b in program.bodies if b.name == "human")
    assert (suit.name, suit.class_name, suit.calibration, suit.rate, suit.lowpass) == (
        "suit", "human", "calib/rig.json", 120.0, 6.0)
    assert [(g.ids, body.names[g.segment]) for g in suit.groups] == [((1, 2, 3), "left_forearm"), ((4, 5), "left_arm")]
    (center,) = suit.derived
    assert (body.names[center.segment], center.function, [body.names[a] for a in center.args]) == (
        "center_hip", "mid", ["left_hip", "right_hip"])
    assert suit.groups[0].span.line == 6
