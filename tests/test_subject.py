"""Subject calibration (issue 14, item 2) on a synthetic subject posed by the runtime's forward kinematics.

The subject is std.human (female_50) with every segment 1.1 times as long and every skin marker moved
2 cm in a random direction from its nominal place. The trial is what docs/subject-calibration.md asks
for: a second of standing in the anatomical (rest) pose, the stance held to within about a degree,
then a functional part in which every joint moves through part of its range, with 1 mm noise and
dropped samples. The fit must find the lengths to 1% and the offsets to 5 mm, and the species it
writes must compile to the fitted lengths.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Body, Program
from marionette_lang.interchange.subject_source import subject_source
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.skeleton import skeleton
from marionette_lang.runtime.solve.subject import SubjectFit, calibrate_subject
from marionette_lang.runtime.solve.subject_groups import chains, scale_groups
from marionette_lang.runtime.solve.whole_body import Markers

SCALE, SHIFT, NOISE = 1.1, 0.02, 0.001
STAND, MOVE = 30, 150  # frames of standing and of the functional part


def compiled(tmp: Path, text: str) -> Program:
    path = tmp / "main.mar"
    path.write_text(text, encoding="utf-8")
    diags = Diagnostics()
    program = compile_path(path, diags)
    assert program is not None and not diags.errors, "\n".join(diags.render(d) for d in diags.items)
    return program


@pytest.fixture(scope="module")
def human(tmp_path_factory: pytest.TempPathFactory) -> Body:
    program = compiled(tmp_path_factory.mktemp("human"), "marionette 1\nuse std.human\n")
    return next(b for b in program.bodies if b.name == "female_50")


def skin(body: Body) -> Markers:
    """Three markers on every segment but the root: a radius out from the bone, around it and along it."""
    segs, offsets, names = [], [], []
    for s, seg in enumerate(body.segments):
        if seg.parent < 0:
            continue
        for k in range(3):
            turn = 2 * math.pi * k / 3 + 0.4 * s
            segs.append(s)
            offsets.append((seg.radius * math.cos(turn), seg.radius * math.sin(turn), (0.25 + 0.25 * k) * seg.length))
            names.append(f"{seg.name}_{k}")
    return Markers(np.array(segs), np.array(offsets), np.ones(len(segs)), tuple(names))


def subject(body: Body, nominal: Markers, seed: int = 7) -> tuple[Body, Markers]:
    """The subject: every length times SCALE, every marker SHIFT from its nominal place scaled with its bone."""
    rng = np.random.default_rng(seed)
    big = replace(body, segments=tuple(replace(s, length=SCALE * s.length) for s in body.segments))
    direction = rng.normal(size=nominal.offsets.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    placed = nominal.offsets * [1.0, 1.0, SCALE] + SHIFT * direction
    return big, Markers(nominal.segments, placed, nominal.weights, nominal.names)


def trial_motion(body: Body, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(F, S, 3) angles and (F, 3) root path: standing, then every moving axis swinging through part of
    its range, each at its own rate, from the rest pose and back."""
    rng = np.random.default_rng(seed)
    rest = np.array([s.rest for s in body.segments])
    frames = STAND + MOVE
    angles = np.repeat(rest[None], frames, axis=0)
    lo = np.array([[-np.inf if lim is None else lim[0] for lim in s.limits] for s in body.segments])
    hi = np.array([[np.inf if lim is None else lim[1] for lim in s.limits] for s in body.segments])
    sway = np.radians(rng.normal(0.0, 0.5, (3, *rest.shape))).repeat(STAND // 3, axis=0)  # three stances
    sway[:, :2] = 0.0  # the root and its redundant link
    angles[:STAND] = np.clip(rest + sway * (hi > lo), lo, hi)
    t = np.linspace(0.0, 1.0, MOVE)
    ramp = np.sin(math.pi * t)  # up from the rest pose and back down
    for s, seg in enumerate(body.segments[2:], start=2):
        for a, lim in enumerate(seg.limits):
            if lim is None or lim[1] - lim[0] < 1e-9:
                continue
            lo, hi = max(lim[0], rest[s, a] - math.radians(40)), min(lim[1], rest[s, a] + math.radians(40))
            cycles = rng.uniform(1.0, 3.0)
            swing = np.sin(2 * math.pi * cycles * t + rng.uniform(0, 2 * math.pi))
            middle, half = (lo + hi) / 2, (hi - lo) / 2 * 0.9
            angles[STAND:, s, a] = rest[s, a] + ramp * (middle + half * swing - rest[s, a])
    for s, seg in enumerate(body.segments):  # the knee's rule: it turns sideways only as far as it bends
        if seg.lock is not None:
            bend = np.clip((angles[:, s, seg.lock.cond_axis] - seg.lock.threshold) / math.radians(60), 0.0, 1.0)
            angles[:, s, seg.lock.axis] *= bend
    root = np.repeat(np.array([body.root_at]) + np.array([0.3, -0.2, 0.0]), frames, axis=0)
    angles[:, 0, 2] = 0.6  # facing 34 degrees (the root's range is 0..360 degrees)
    angles[STAND:, 0, 2] += 0.4 * ramp * np.sin(2 * math.pi * t)  # turning on the spot
    return angles, root


def observe(body: Body, markers: Markers, angles: np.ndarray, root_at: np.ndarray, seed: int = 5) -> np.ndarray:
    """(F, M, 3) where the runtime's forward kinematics puts the markers, with noise and 3% dropped."""
    skel = skeleton(body)
    world = world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root_at))
    joint = np.array([int(np.flatnonzero(skel.segment_of == s)[0]) for s in markers.segments])
    at = world[:, joint]
    out = np.einsum("fmij,mj->fmi", at[..., :3, :3], markers.offsets) + at[..., :3, 3]
    rng = np.random.default_rng(seed)
    out += rng.normal(0.0, NOISE, out.shape)
    out[rng.random(out.shape[:2]) < 0.03] = np.nan
    return out


@pytest.fixture(scope="module")
def case(human: Body) -> tuple[Body, Markers, SubjectFit]:
    nominal = skin(human)
    big, placed = subject(human, nominal)
    angles, root = trial_motion(big)
    fit = calibrate_subject(human, nominal, observe(big, placed, angles, root), static=np.arange(STAND),
                            grouping="segment")
    return big, placed, fit


def test_lengths_within_one_percent_and_offsets_within_5mm(human: Body, case: tuple[Body, Markers, SubjectFit]) -> None:
    big, placed, fit = case
    truth = np.array([s.length for s in big.segments])
    got = np.array([s.length for s in fit.body.segments])
    moving = truth > 0
    error = np.abs(got[moving] / truth[moving] - 1)
    miss = np.linalg.norm(fit.markers.offsets - placed.offsets, axis=1)
    print(f"lengths: max {100 * error.max():.3f}% mean {100 * error.mean():.3f}%; "
          f"offsets: max {1e3 * miss.max():.2f} mm RMS {1e3 * np.sqrt((miss ** 2).mean()):.2f} mm; "
          f"residual RMS {1e3 * fit.rms:.3f} mm max {1e3 * fit.max:.2f} mm; {fit.iterations} iterations")
    assert error.max() < 0.01, dict(zip(np.array(human.names)[moving], np.round(100 * error, 3), strict=True))
    assert miss.max() < 0.005, dict(zip(placed.names, np.round(1e3 * miss, 2), strict=True))
    assert fit.rms < 1.1 * math.sqrt(3) * NOISE and fit.max < 6 * NOISE  # the 3-D noise (sqrt 3 sigma), nothing else


def test_the_reported_spread_covers_the_error_and_a_static_trial_alone_is_reported_unidentified(
        human: Body, case: tuple[Body, Markers, SubjectFit]) -> None:
    big, placed, fit = case
    assert (np.abs(fit.group_scales - SCALE) < 4 * fit.group_sd).all(), (fit.group_scales, fit.group_sd)
    angles, root = trial_motion(big)
    nominal = skin(human)
    alone = calibrate_subject(human, nominal, observe(big, placed, angles, root)[:STAND], static=np.arange(STAND))
    error = np.abs(np.array([s.length for s in alone.body.segments]) / np.maximum(
        [s.length for s in big.segments], 1e-12) - 1)[[s.length > 0 for s in big.segments]]
    print(f"static alone: lengths max {100 * error.max():.2f}%, sd {100 * alone.group_sd.min():.1f}% to "
          f"{100 * alone.group_sd.max():.1f}%; with the functional part sd {100 * fit.group_sd.min():.2f}% to "
          f"{100 * fit.group_sd.max():.2f}%")
    assert error.max() > 0.01  # a standing pose cannot tell a marker's offset along a bone from its length
    assert alone.group_sd.min() > 2 * fit.group_sd.max()  # and the report says so


def test_scale_groups_follow_chains_sides_and_what_markers_show(human: Body) -> None:
    names = human.names
    chain = chains(human)
    assert chain[names.index("left_foot")] == chain[names.index("left_hip")] != chain[names.index("right_hip")]
    assert chain[names.index("neck")] == chain[names.index("head")] != chain[names.index("spine_thoracic")]
    assert chain[names.index("left_clavicle")] != chain[names.index("spine_thoracic")]
    markers = skin(human)
    member, groups = scale_groups(human, markers.segments, markers.weights, "segment", False)
    assert ("left_forearm", "left_hand") in groups and ("neck", "head") in groups  # leaves show no length
    assert member[names.index("root")] == member[names.index("center_hip")] == -1
    _, sym = scale_groups(human, markers.segments, markers.weights, "chain", True)
    assert len(sym) == 4 and ("spine_lumbar", "spine_thoracic") in sym
    no_forearm = markers.weights * (markers.segments != names.index("left_hand"))
    _, fewer = scale_groups(human, markers.segments, no_forearm, "segment", False)
    assert ("left_arm", "left_forearm", "left_hand") in fewer  # nothing below the forearm shows its length
    _, named = scale_groups(human, markers.segments, markers.weights, {"left_arm": "arms", "right_arm": "arms"},
                            False)
    assert ("left_arm", "right_arm") in named
    with pytest.raises(ValueError, match="grouping"):
        scale_groups(human, markers.segments, markers.weights, "limbs", False)


def test_the_written_species_and_marker_set_compile_to_the_fit(tmp_path: Path, human: Body,
                                                            case: tuple[Body, Markers, SubjectFit]) -> None:
    _, _, fit = case
    weights = fit.markers.weights.copy()
    weights[3], weights[4] = 0.5, 0.0
    fit = replace(fit, markers=replace(fit.markers, weights=weights))
    labels = [f"Subject07:{n.upper()}" for n in fit.markers.names]
    text = subject_source(fit, "subject07", "human", "subject07_markers", labels=labels)
    assert re.search(r"^species subject07 : human \{$", text, re.M) and "(weight 0)" in text
    program = compiled(tmp_path, text)
    body = next(b for b in program.bodies if b.name == "subject07")
    assert body.kind == "species" and body.names == human.names
    np.testing.assert_allclose([s.length for s in body.segments], [s.length for s in fit.body.segments], atol=1e-6)
    np.testing.assert_allclose([s.radius for s in body.segments], [s.radius for s in human.segments], atol=1e-6)

    def lowest(b: Body) -> float:
        skel = skeleton(b)
        rest = np.array([[s.rest for s in b.segments]])
        return float(world_transforms(skel, local_transforms(skel, joint_angles(skel, rest),
                                                             np.array([b.root_at])))[0, :, 2, 3].min())

    assert abs(lowest(body) - lowest(human)) < 1e-6  # the subject stands where the class stands
    assert abs(body.root_at[2] - human.root_at[2]) > 0.05  # on longer legs
    tracker = next(t for t in program.trackers if t.name == "subject07_markers")
    kept = np.flatnonzero(weights > 0)
    assert [m.label for m in tracker.markers] == [labels[k] for k in kept]
    assert [m.name for m in tracker.markers] == [fit.markers.names[k] for k in kept]
    np.testing.assert_allclose([m.offset for m in tracker.markers], fit.markers.offsets[kept], atol=6e-6)
    np.testing.assert_allclose([m.weight for m in tracker.markers], weights[kept])
    assert [body.segments[m.segment].name for m in tracker.markers] == [
        human.segments[int(s)].name for s in fit.markers.segments[kept]]


def test_one_scale_per_chain_and_side_fits_the_same_subject(human: Body,
                                                            case: tuple[Body, Markers, SubjectFit]) -> None:
    big, placed, _ = case
    angles, root = trial_motion(big)
    fit = calibrate_subject(human, skin(human), observe(big, placed, angles, root), static=np.arange(STAND),
                            grouping="chain", symmetric=True)
    assert len(fit.groups) == 4
    miss = np.linalg.norm(fit.markers.offsets - placed.offsets, axis=1)
    print(f"chains, symmetric: scales {np.round(fit.group_scales, 4)}, offsets max {1e3 * miss.max():.2f} mm")
    assert np.abs(fit.group_scales / SCALE - 1).max() < 0.01 and miss.max() < 0.005
