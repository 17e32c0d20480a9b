"""`marionette export bvh`: one figure of a compiled scene as a BVH file, in world space.

The BVH joints are the segments: `root` is the ROOT with six channels and carries the
figure's placement and the up-axis conversion; every other segment is a JOINT at
(0, 0, length of its parent) in its parent's frame, whose `Zrotation Yrotation Xrotation`
are its angles negated (SPEC section 5's clockwise Rz Ry Rx is the standard right-handed
Rz(-z) Ry(-y) Rx(-x)). Leaves end in an End Site at (0, 0, length), so importing the file
again (SPEC section 9) reproduces every joint position.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.exits import Exit
from marionette_lang.core.ir import Figure, Scene
from marionette_lang.core.names import did_you_mean
from marionette_lang.core.outputs import check_target, write_text_atomic
from marionette_lang.interchange.bvh_import import UNITS, UP, output_path
from marionette_lang.runtime.fk import placement_matrix
from marionette_lang.runtime.inbetween import sample_figure
from marionette_lang.runtime.rotations import euler_matrices, matrix_euler


def bvh_text(scene: Scene, figure: Figure, unit: float, up: str) -> str:
    """The whole file: hierarchy, then one line of 6 + 3 (S - 1) values per scene frame."""
    segs = figure.body.segments
    frames = np.arange(scene.start, scene.end + 1, dtype=np.float64)
    angles, root_at = sample_figure(figure, frames)
    to_file = UP[up].T  # the inverse of the import's file -> world rotation
    place = placement_matrix(figure.at, figure.facing)
    position = (root_at @ place[:3, :3].T + place[:3, 3]) @ to_file.T / unit
    root_rot = to_file @ place[:3, :3] @ euler_matrices(angles[:, 0])
    channels = np.empty((len(frames), 3 * len(segs) + 3))
    channels[:, :3] = position
    # Every joint's (z, y, x) angles negated, in degrees, continuous over frames.
    ours = np.concatenate([np.unwrap(matrix_euler(root_rot), axis=0)[:, None], angles[:, 1:]], axis=1)
    channels[:, 3:] = -np.degrees(ours[:, :, ::-1]).reshape(len(frames), -1)
    lines = ["HIERARCHY"]
    parents = {s.parent for s in segs}
    stack: list[int] = []

    def close() -> None:
        i = stack.pop()
        pad = "\t" * len(stack)
        if i not in parents:
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET 0 0 {segs[i].length / unit:.10g}",
                          f"{pad}\t}}"])
        lines.append(f"{pad}}}")

    for i, seg in enumerate(segs):
        while stack and stack[-1] != seg.parent:
            close()
        pad = "\t" * len(stack)
        offset = 0.0 if seg.parent < 0 else segs[seg.parent].length / unit
        lines += [f"{pad}{'JOINT' if stack else 'ROOT'} {seg.name}", f"{pad}{{", f"{pad}\tOFFSET 0 0 {offset:.10g}",
                  f"{pad}\tCHANNELS " + ("3 Zrotation Yrotation Xrotation" if stack else
                                         "6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")]
        stack.append(i)
    while stack:
        close()
    lines += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {1.0 / scene.fps:.10g}", ""]
    row = " ".join(["%.6f"] * channels.shape[1]) + "\n"
    # One formatting call for the whole block, not a Python loop over frames.
    return "\n".join(lines) + (row * len(frames)) % tuple(channels.ravel().tolist())


def pick_figure(scene: Scene, name: str | None, diags: Diagnostics) -> Figure | None:
    names = [f.name for f in scene.figures]
    if name is None and len(names) == 1:
        return scene.figures[0]
    if name is None:
        diags.error("E121", f"scene `{scene.name}` has {len(names)} figures; pick one with --figure NAME"
                    if names else f"scene `{scene.name}` has no figure to export", None,
                    f"figures: {', '.join(names)}" if names else "add a figure to the scene")
        return None
    if name not in names:
        diags.error("E121", f"scene `{scene.name}` has no figure `{name}`", None,
                    did_you_mean(name, names) or f"figures: {', '.join(names)}")
        return None
    return scene.figures[names.index(name)]


def export_bvh(src: Path, load: Callable[[Diagnostics], Scene | None], output: Path | None = None, *,
               figure: str | None = None, length_unit: str = "cm", up: str = "y", scale: float = 1.0,
               force: bool = False) -> int:
    """`marionette export bvh`: one figure of the scene `load` compiles from `src` as OUT.bvh; 0
    written, 1 bad input (diagnostics printed). The output is checked first (and must not be `src`,
    nor read-only unless `force`), and `load` (which puts its diagnostics in the bag it is given)
    runs only when it is good."""
    diags = Diagnostics()
    out = output_path(output, src, ".bvh", diags)
    if out is not None and not check_target(out, [src], force, diags):
        out = None
    scene = load(diags) if out is not None else None
    picked = pick_figure(scene, figure, diags) if scene is not None else None
    diags.print()
    if out is None or scene is None or picked is None:
        return Exit.INPUT_ERROR
    write_text_atomic(out, bvh_text(scene, picked, UNITS[length_unit] * scale, up))
    frames = scene.frame_count
    print(f"wrote {out} (figure {picked.name} of scene {scene.name}: {len(picked.body.segments)} joints, "
          f"{frames} frame{'s' * (frames != 1)} at {scene.fps:g} fps)")
    return Exit.OK
