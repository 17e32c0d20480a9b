"""The whole-body marker solver (issue 14, item 3) against the runtime's forward kinematics.

Bodies, walks and scripts are compiled from source; markers are placed on the skin of the figure that
the runtime's own forward kinematics poses, off the joint centres, with noise and dropout; the solved
angles go back through that same forward map and are compared with the truth.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Body, Program
from marionette_lang.core.take import Take, save_take
from marionette_lang.runtime.curves import hold_limits
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.inbetween import sample_figure
from marionette_lang.runtime.skeleton import skeleton
from marionette_lang.runtime.solve import body_model
from marionette_lang.runtime.solve.whole_body import Markers, fit_markers

SOURCE = """marionette 1
use std.human

pose reach for human {
  left_arm       x 40deg  y -60deg
  left_forearm   y -70deg z 30deg
  left_hand      x 10deg  y -20deg
  right_arm      x -20deg y -30deg
  right_forearm  y -50deg z -20deg
  left_thigh     y -30deg
  left_leg       y 40deg
  spine_lumbar   y -10deg z 8deg
  neck           x 5deg
  head           z 20deg
  root           at 0.2m 0.1m 0.93m z 30deg
}

pose crouch for human {
  left_thigh     x 20deg y -60deg
  left_leg       y 70deg x 10deg
  left_foot      y -70deg
  right_thigh    y -50deg
  right_leg      y 60deg
  right_arm      x -60deg y -80deg
  right_forearm  y -90deg z 40deg
  right_hand     y 20deg
  spine_thoracic y -15deg z 10deg
  head           x -10deg y 8deg
  root           at 0.4m -0.1m 0.8m z -20deg y 5deg
}

script act for human {
  fps 30
  key rest   then 29
  key reach  then 29
  key crouch then 29
  key reach  then 29
  key rest
}

scene walking {
  fps 30
  figure wendy : female_50 { walk { step 70cm speed 1.3m/s steps 6 timing angular frames 120 } }
}

scene acting {
  fps 30
  figure wendy : female_50 { play act from 0 }
}
"""

SPINE = ("spine_lumbar", "spine_thoracic")
ARMS = ("left_arm", "left_forearm", "right_arm", "right_forearm")


@pytest.fixture(scope="module")
def program(tmp_path_factory: pytest.TempPathFactory) -> Program:
    path = tmp_path_factory.mktemp("whole_body") / "scenes.mar"
    path.write_text(SOURCE, encoding="utf-8")
    diags = Diagnostics()
    compiled = compile_path(path, diags)
    assert compiled is not None and not diags.errors, "\n".join(diags.render(d) for d in diags.items)
    return compiled


def motion(program: Program, scene: str) -> tuple[Body, np.ndarray, np.ndarray]:
    """The figure's body and its (F, S, 3) angles and (F, 3) root path at every scene frame."""
    sc = program.scene(scene)
    fig = sc.figures[0]
    angles, root_at = sample_figure(fig, np.arange(sc.start, sc.start + sc.frame_count, dtype=np.float64))
    return fig.body, angles, root_at


def joints(body: Body, angles: np.ndarray, root_at: np.ndarray) -> np.ndarray:
    """(F, J, 4, 4) skeleton-space transforms of every joint, end joints included."""
    skel = skeleton(body)
    return world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root_at))


def skin(body: Body, skip: tuple[str, ...] = (), per: int = 3, near: tuple[float, float] = (0.25, 0.75),
         only: tuple[str, ...] = ()) -> Markers:
    """`per` markers on each segment's surface: a radius out from the bone, spread around it and along it
    (between fractions `near` of its length), none on the root, `skip`ped segments, or outside `only`."""
    segs, offsets = [], []
    for s, seg in enumerate(body.segments):
        if seg.parent < 0 or seg.name in skip or (only and seg.name not in only):
            continue
        for k in range(per):
            turn = 2 * math.pi * k / per + 0.4 * s
            along = near[0] + (near[1] - near[0]) * k / max(per - 1, 1)
            segs.append(s)
            offsets.append((seg.radius * math.cos(turn), seg.radius * math.sin(turn), along * seg.length))
    return Markers(np.array(segs), np.array(offsets), np.ones(len(segs)))


def observe(body: Body, markers: Markers, angles: np.ndarray, root_at: np.ndarray, noise: float = 0.0,
            dropout: float = 0.0, seed: int = 0) -> np.ndarray:
    """(F, M, 3) where the runtime's forward kinematics puts the markers, with noise and NaN dropouts."""
    skel = skeleton(body)
    joint = np.array([int(np.flatnonzero(skel.segment_of == s)[0]) for s in markers.segments])
    world = joints(body, angles, root_at)[:, joint]
    out = np.einsum("fmij,mj->fmi", world[..., :3, :3], markers.offsets) + world[..., :3, 3]
    rng = np.random.default_rng(seed)
    if noise:
        out = out + rng.normal(0.0, noise, out.shape)
    if dropout:
        out[rng.random(out.shape[:2]) < dropout] = np.nan
    return out


def moving_axes(body: Body) -> np.ndarray:
    """(S, 3) axes that can turn: unbounded, or with a range wider than one value."""
    return np.array([[lim is None or lim[1] > lim[0] for lim in seg.limits] for seg in body.segments])


def errors(body: Body, fit_angles: np.ndarray, fit_root: np.ndarray, angles: np.ndarray,
           root_at: np.ndarray) -> tuple[float, float]:
    """Joint position RMS (metres, every joint) and joint angle RMS (degrees, every moving axis)."""
    miss = joints(body, fit_angles, fit_root)[..., :3, 3] - joints(body, angles, root_at)[..., :3, 3]
    turn = np.angle(np.exp(1j * (fit_angles - angles)))[:, moving_axes(body)]
    return float(np.sqrt((miss ** 2).sum(-1).mean())), float(np.degrees(np.sqrt((turn ** 2).mean())))


def test_the_jacobian_is_the_derivative_of_forward_kinematics(program: Program) -> None:
    body, angles, root_at = motion(program, "acting")
    m = body_model.model(body)
    markers = skin(body)
    pairs = body_model.coupling(m, markers.segments)
    q = body_model.pack(m, angles[::20], root_at[::20])

    def places(q: np.ndarray) -> np.ndarray:
        rot, origin, _ = body_model.frames(m, q)
        return body_model.positions(rot, origin, markers.segments, markers.offsets)

    rot, origin, turned = body_model.frames(m, q)
    weight = np.ones((len(q), len(markers)))
    jac = body_model.jacobian(m, pairs, rot, origin, turned, places(q), weight)
    dense = np.zeros((len(q), m.size, len(markers), 3))
    dense[:, pairs.param, pairs.marker] = jac
    eps = 1e-6
    for k in range(m.size):
        up, down = q.copy(), q.copy()
        up[:, k] += eps
        down[:, k] -= eps
        numeric = (places(up) - places(down)) / (2 * eps)
        assert np.abs(dense[:, k] - numeric).max() < 1e-8, k


@pytest.mark.parametrize("scene", ["walking", "acting"])
def test_skin_markers_with_noise_and_dropout(program: Program, scene: str) -> None:
    body, angles, root_at = motion(program, scene)
    markers = skin(body)
    assert len(markers) == 3 * (len(body.segments) - 1)
    observed = observe(body, markers, angles, root_at, noise=1e-3, dropout=0.05, seed=1)
    fit = fit_markers(body, markers, observed)
    position, angle = errors(body, fit.angles, fit.root_at, angles, root_at)
    print(f"\n{scene}: {len(markers)} skin markers, 1 mm noise, 5% dropout: joint position RMS "
          f"{1000 * position:.2f} mm, joint angle RMS {angle:.2f} deg, marker residual RMS {1000 * fit.rms:.2f} mm "
          f"(max {1000 * fit.max:.2f} mm)")
    assert position <= 5e-3
    assert angle <= 2.0
    # what the solver reports is the fit it found: about the noise, 1 mm per coordinate
    assert 1e-3 < fit.rms < 2.5e-3


@pytest.mark.parametrize("scene", ["walking", "acting"])
def test_an_unmarked_spine_is_fitted_from_the_rest_of_the_body(program: Program, scene: str) -> None:
    body, angles, root_at = motion(program, scene)
    markers = skin(body, skip=SPINE)
    assert not set(SPINE) & {body.names[s] for s in markers.segments}
    observed = observe(body, markers, angles, root_at, noise=1e-3, dropout=0.05, seed=2)
    fit = fit_markers(body, markers, observed)
    position, angle = errors(body, fit.angles, fit.root_at, angles, root_at)
    print(f"\n{scene}, spine unmarked: joint position RMS {1000 * position:.2f} mm, joint angle RMS {angle:.2f} deg")
    assert position <= 10e-3


@pytest.mark.parametrize("scene", ["walking", "acting"])
def test_the_elbow_from_shoulder_and_wrist(program: Program, scene: str) -> None:
    """No markers on the upper arms or forearms: the shoulders' (on the clavicles) and the wrists' (on
    the hands, next to the wrist) fix the elbows, as the thesis finds the elbow from shoulder and wrist."""
    body, angles, root_at = motion(program, scene)
    rest = skin(body, skip=(*ARMS, "left_hand", "right_hand"))
    wrists = skin(body, only=("left_hand", "right_hand"), near=(0.05, 0.3))
    markers = Markers(np.concatenate([rest.segments, wrists.segments]),
                      np.concatenate([rest.offsets, wrists.offsets]), np.ones(len(rest) + len(wrists)))
    assert not set(ARMS) & {body.names[s] for s in markers.segments}
    observed = observe(body, markers, angles, root_at, noise=1e-3, dropout=0.05, seed=3)
    fit = fit_markers(body, markers, observed)
    skel = skeleton(body)
    elbows = [int(np.flatnonzero(skel.segment_of == body.index(f"{side}_forearm"))[0]) for side in ("left", "right")]
    miss = np.linalg.norm(joints(body, fit.angles, fit.root_at)[:, elbows, :3, 3]
                          - joints(body, angles, root_at)[:, elbows, :3, 3], axis=-1)
    rms, median = float(np.sqrt((miss ** 2).mean())), float(np.median(miss))
    print(f"\n{scene}: elbows from shoulders and wrists: RMS {1000 * rms:.2f} mm, median {1000 * median:.2f} mm, "
          f"max {1000 * miss.max():.2f} mm")
    # Where the elbow is nearly straight, the hand's markers barely show which way it bends: the walk's
    # first frames (a 12-degree elbow, started from the straight rest pose) are most of its RMS.
    assert rms <= 15e-3 and median <= 5e-3


def test_exact_markers_come_back_exactly(program: Program) -> None:
    body, angles, root_at = motion(program, "acting")
    markers = skin(body, per=2)
    fit = fit_markers(body, markers, observe(body, markers, angles, root_at))
    position, _ = errors(body, fit.angles, fit.root_at, angles, root_at)
    assert position < 1e-5 and fit.rms < 1e-5


def test_the_residual_report(program: Program) -> None:
    body, angles, root_at = motion(program, "walking")
    markers = skin(body)
    observed = observe(body, markers, angles, root_at, noise=5e-4, seed=4)
    observed[:, 7] = np.nan  # never seen
    observed[10:20, 3] = np.nan
    observed[30, 12] += (0.0, 0.0, 0.05)  # one marker 5 cm off in one frame
    fit = fit_markers(body, markers, observed)
    assert fit.residuals.shape == (len(angles), len(markers))
    assert np.isnan(fit.residuals[:, 7]).all() and np.isnan(fit.marker_rms[7]) and np.isnan(fit.marker_max[7])
    assert np.isnan(fit.residuals[10:20, 3]).all() and np.isfinite(fit.residuals[20:, 3]).all()
    # the outlier is the worst residual of the take, in its frame, and the fit spreads it a little only
    assert fit.max == pytest.approx(fit.residuals[30, 12]) and fit.frame_max[30] == fit.max
    assert 0.03 < fit.max < 0.05
    seen = np.isfinite(fit.residuals)
    assert fit.rms == pytest.approx(math.sqrt(np.mean(fit.residuals[seen] ** 2)))
    assert fit.marker_rms[3] == pytest.approx(math.sqrt(np.nanmean(fit.residuals[:, 3] ** 2)))
    assert fit.frame_rms[30] == pytest.approx(math.sqrt(np.nanmean(fit.residuals[30] ** 2)))
    # residuals are distances from where the fitted pose puts each marker
    again = observe(body, markers, fit.angles, fit.root_at)
    assert np.allclose(np.linalg.norm(again - observed, axis=-1)[seen], fit.residuals[seen], atol=1e-12)


def test_limits_are_bounds_and_the_knee_lock_holds(program: Program) -> None:
    body, angles, root_at = motion(program, "acting")
    markers = skin(body)
    # noise pushes straight knees, locked twists and knees past their range: none of it may show
    observed = observe(body, markers, angles, root_at, noise=3e-3, seed=5)
    fit = fit_markers(body, markers, observed)
    held, clamped, broken = hold_limits(fit.angles, body)
    assert not clamped.any() and not broken.any()
    assert np.array_equal(held, fit.angles)
    # markers that ask for a knee hyperextended 10 degrees and turned 15 sideways: the knee stops straight
    # (y = 0), where the lock holds its x at 0. (The rule is `unless y > 0deg`: a fit may also take a
    # hair of bend, y > 0, to free x, and does on a few of these frames; the rule then holds as well.)
    knee = body.index("left_leg")
    wrong = angles.copy()
    wrong[:20, knee] = (math.radians(15.0), math.radians(-10.0), 0.0)
    lock = fit_markers(body, markers, observe(body, markers, wrong, root_at, noise=1e-3, seed=9))
    x, y = lock.angles[:20, knee, 0], lock.angles[:20, knee, 1]
    assert (y >= 0.0).all() and np.count_nonzero(y == 0.0) >= 10 and (x[y == 0.0] == 0.0).all()
    assert np.array_equal(hold_limits(lock.angles, body)[0], lock.angles)
    # a tighter range given to the solver bounds it, whatever the markers say
    limits = list(seg.limits for seg in body.segments)
    arm = body.index("left_arm")
    limits[arm] = ((0.0, math.radians(20.0)), *body.segments[arm].limits[1:])
    bounded = fit_markers(body, markers, observed, limits=tuple(limits))
    assert bounded.angles[:, arm, 0].max() <= math.radians(20.0) + 1e-12
    assert bounded.angles[:, arm, 0].max() == pytest.approx(math.radians(20.0))
    assert bounded.marker_rms.max() > fit.marker_rms.max()


def test_a_turned_figure_starts_from_its_rigid_pelvis(program: Program) -> None:
    """The first frame starts from the rest pose set on the pelvis's markers, so a figure facing away
    and far from the origin is found without an initial pose; one given is used as it is."""
    body, angles, root_at = motion(program, "walking")
    turned = angles.copy()
    turned[:, 0, 2] += math.radians(170.0)
    far = root_at + np.array([3.0, -2.0, 0.0])
    markers = skin(body)
    observed = observe(body, markers, turned, far, noise=1e-3, seed=6)
    fit = fit_markers(body, markers, observed)
    position, angle = errors(body, fit.angles, fit.root_at, turned, far)
    assert position < 3e-3 and angle < 1.0
    given = fit_markers(body, markers, observed[:5], initial=(turned[0], far[0]))
    assert errors(body, given.angles, given.root_at, turned[:5], far[:5])[0] < 3e-3


def test_smoothing_trades_jitter_for_fit(program: Program) -> None:
    body, angles, root_at = motion(program, "walking")
    markers = skin(body)
    observed = observe(body, markers, angles, root_at, noise=4e-3, seed=7)
    rough = fit_markers(body, markers, observed)
    smooth = fit_markers(body, markers, observed, smoothing=1e-2)

    def jitter(a: np.ndarray) -> float:
        return float(np.sqrt((np.diff(a, 2, axis=0) ** 2).mean()))

    assert jitter(smooth.angles) < 0.6 * jitter(rough.angles)
    assert smooth.rms > rough.rms  # it no longer fits each frame alone
    # and, the walk being smooth, it lands nearer the truth
    assert errors(body, smooth.angles, smooth.root_at, angles, root_at)[1] < errors(
        body, rough.angles, rough.root_at, angles, root_at)[1]


def test_the_fit_plays_as_an_angles_take(program: Program, tmp_path: Path) -> None:
    """What the solver gives is what a figure plays: written as an angles take and compiled into a scene,
    the figure's sampled angles are the fit's."""
    body, angles, root_at = motion(program, "acting")
    markers = skin(body)
    fit = fit_markers(body, markers, observe(body, markers, angles, root_at, noise=1e-3, seed=8))
    save_take(tmp_path / "fit.npz", Take(kind="angles", fps=30.0, names=body.names, class_name="human",
                                         angles=fit.angles, root_at=fit.root_at))
    (tmp_path / "play.mar").write_text(
        "marionette 1\nuse std.human\nscene replay {\n  fps 30\n"
        f"  frames 0..{len(angles) - 1}\n  figure wendy : female_50 {{ take \"fit.npz\" }}\n}}\n", encoding="utf-8")
    diags = Diagnostics()
    replay = compile_path(tmp_path / "play.mar", diags)
    assert replay is not None and not diags.errors, "\n".join(diags.render(d) for d in diags.items)
    played, played_root = sample_figure(replay.scene("replay").figures[0], np.arange(len(angles), dtype=np.float64))
    assert np.allclose(played, fit.angles, atol=1e-12) and np.allclose(played_root, fit.root_at, atol=1e-12)


def test_bad_input_is_refused(program: Program) -> None:
    body = motion(program, "walking")[0]
    markers = skin(body)
    with pytest.raises(ValueError, match="observed must be"):
        fit_markers(body, markers, np.zeros((4, len(markers) + 1, 3)))
    with pytest.raises(ValueError, match="segment"):
        fit_markers(body, Markers(np.array([99]), np.zeros((1, 3)), np.ones(1)), np.zeros((2, 1, 3)))
    with pytest.raises(ValueError, match="weights"):
        Markers(np.array([1]), np.zeros((1, 3)), -np.ones(1))
    with pytest.raises(ValueError, match="smoothing"):
        fit_markers(body, markers, np.zeros((2, len(markers), 3)), smoothing=-1.0)
    empty = fit_markers(body, markers, np.zeros((0, len(markers), 3)))
    assert empty.angles.shape == (0, len(body.segments), 3) and math.isnan(empty.rms)
    unseen = fit_markers(body, markers, np.full((3, len(markers), 3), np.nan))
    assert np.isfinite(unseen.angles).all() and np.isnan(unseen.residuals).all()
