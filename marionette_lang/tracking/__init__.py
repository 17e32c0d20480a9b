"""Scripting by enactment (issue 5), one subpackage a concept: `wire` (protocol, takes, recorder),
`optics` (cameras, calibration, triangulation), `solving` (groups, filters, gaps, pipelines, live)
and `simulator` (the simulated suit). The commands that drive them live in `commands`.

`RECORDINGS` is what the command layer gives the compiler for `take "FILE" via TRACKER`: a
processor per recording suffix, each importing its pipeline (and scipy) only when a take needs it.
"""

from __future__ import annotations

from pathlib import Path

from marionette_lang.core.ir import Body, Recorded, RecordingProcessor, Tracker


def process_mtake(path: Path, tracker: Tracker, body: Body) -> Recorded:
    """A `.mtake` suit recording through the offline pipeline (tracking.solving.pipeline)."""
    from marionette_lang.tracking.solving.pipeline import process_take

    return process_take(path, tracker, body)


def process_markers(path: Path, tracker: Tracker, body: Body) -> Recorded:
    """A lab's C3D or TRC markers through the tracker's marker set (tracking.solving.markers)."""
    from marionette_lang.tracking.solving.markers import solve_markers

    return solve_markers(path, tracker, body)


RECORDINGS: dict[str, RecordingProcessor] = {".mtake": process_mtake, ".c3d": process_markers,
                                              ".trc": process_markers}
