"""Row (5a): the offline pipeline's throughput in body-frames a second, against only decoding.

Input (bench/tracked.py): 10 s at 120 Hz of a std.human figure in a 30-LED garment (10 groups of
3), two cameras, occlusion and 1% sample loss, as protocol bytes. Subject: what `marionette
solve` does to a take's bytes: `decode_all`, `regular` (the frame grid), then `process` (lookup
tables, triangulation, groups, zero-phase low-pass, gap fill, three solves within the limits).
Baseline: the floor of reading the same bytes, `decode_all` and `FrameBatch.codes()` alone.
Target (issue 5): at least 2,000 body-frames a second; the ratio to the floor is reported.

Checked: the floor's codes are the simulator's, sample for sample; the pipeline's points lie
within a few millimetres of where the groups truly were (median asserted under 5 mm).
"""

from __future__ import annotations

import numpy as np

from bench.timing import Row, Timing, fmt_s, measure, samples_text
from bench.tracked import DROPOUT, RATE, SECONDS, group_truth, take
from marionette_lang.tracking.optics.camera import dequantize
from marionette_lang.tracking.optics.triangulate import reconstruct
from marionette_lang.tracking.solving.pipeline import Processed, process, regular
from marionette_lang.tracking.wire.decode import decode_all

TARGET = 2_000.0  # body-frames a second
ROUNDS = 5
FLOOR_PER_ROUND = 5


def run() -> Row:
    t = take()

    def pipeline(whole_body: bool = False) -> Processed:
        batch, _ = decode_all(t.data)
        codes, _, lost = regular(batch)
        return process(codes, RATE, t.tracker, t.body, t.rig, lost=lost, whole_body=whole_body)

    def floor() -> np.ndarray:
        batch, _ = decode_all(t.data)
        return batch.codes()

    codes = floor()
    sent = np.moveaxis(t.truth.codes, 0, 1)  # (F, C, N, 2)
    assert codes.shape[0] == t.frames and np.array_equal(codes[:, :, :t.leds], sent), "decode differs from the sent"
    out = pipeline()  # also the warm-up
    error = np.linalg.norm(out.points[:, t.wear.groups] - group_truth(t), axis=-1) * 1e3
    assert out.lost == 0 and np.median(error) < 5.0, (out.lost, np.median(error))
    sub: list[float] = []
    base: list[float] = []
    for _ in range(ROUNDS):
        sub += measure(pipeline, 1).samples
        base += measure(floor, FLOOR_PER_ROUND, warmup=1).samples
    st, bt = Timing(tuple(sub)), Timing(tuple(base))
    whole = measure(lambda: pipeline(whole_body=True), 3)  # what `process` picks for this garment by itself
    tri = measure(lambda: reconstruct(t.rig, dequantize(codes), axis=1), 3)
    fps, floor_fps = t.frames / st.median, t.frames / bt.median
    ratio = st.median / bt.median
    seen = float(t.truth.visible.mean())
    details = [
        f"Take: {t.frames:,} body-frames ({SECONDS:g} s at {RATE:g} Hz), one std.human figure (female_50, "
        f"{len(t.body.segments)} segments), {t.leds} LEDs in {len(t.wear.groups)} groups of 3, 2 cameras, occlusion "
        f"and {DROPOUT:.0%} sample loss ({seen:.0%} of LED samples seen); {len(t.data):,} bytes. Rig calibrated "
        f"from the grid (reprojection RMS {', '.join(f'{r:.2f}' for r in t.calibration_rms)} sensor units).",
        f"Pipeline (decode_all + regular + process): {fps:,.0f} body-frames/s, median {fmt_s(st.median)} of "
        f"{len(sub)} runs ({samples_text(st)}); {st.median / t.frames * 1e6:.0f} us a frame.",
        f"Floor (decode_all + codes() only): {floor_fps:,.0f} body-frames/s, median {fmt_s(bt.median)} of "
        f"{len(base)} runs ({samples_text(bt)}).",
        f"Of the pipeline, lookup-table correction and triangulation alone take {fmt_s(tri.median)}; the rest is "
        "groups, filtering, gap filling and the three solves.",
        f"Accuracy (not timed): the solver's input points within {np.median(error):.1f} mm of the truth at the "
        f"median, {np.percentile(error, 99):.1f} mm at the 99th percentile (long occlusions, filled); group samples "
        f"seen {out.seen:.0%}; warnings: {'; '.join(out.warnings) or 'none'}.",
        "Judged on throughput alone (the 2-core machine is shared, so expect runs to move by some 10%); the "
        "ratio to the floor is reported.",
        "The per-segment solve is timed (`process(..., whole_body=False)`): this garment has no groups on the "
        "spine, so since issue 14 `process` fits it as one body by itself (tracking/solving/sparse.py), more "
        f"exactly and more slowly: {t.frames / whole.median:,.0f} body-frames/s, median {fmt_s(whole.median)} of "
        f"{len(whole.samples)} runs (reported, no target).",
    ]
    return Row("5a", f"offline pipeline, {t.frames:,} body-frames, {t.leds} LEDs, 2 cameras",
               "decode_all + regular + process (per-segment)", "decode_all + codes() only", st, bt, "pipeline / decode",
               ratio, f"reported; pipeline >= {TARGET:,.0f} body-frames/s", fps >= TARGET, details)
