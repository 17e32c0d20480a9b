"""The runtime's pieces against closed forms: rotations, quaternions, inbetweening, FK."""

from __future__ import annotations

import math

import numpy as np
import pytest

from marionette_lang.runtime.fk import world_transforms
from marionette_lang.runtime.inbetween import linear
from marionette_lang.runtime.rotations import continuous, euler_matrices, euler_quaternions
from marionette_lang.runtime.skeleton import Skeleton


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def test_rotations_turn_clockwise_seen_from_the_positive_axis() -> None:
    # Rx(90deg) is the right-handed rotation by -90deg: +y goes to -z.
    np.testing.assert_allclose(euler_matrices(np.radians([90.0, 0, 0])) @ [0, 1, 0], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(euler_matrices(np.radians([0, 90.0, 0])) @ [0, 0, 1], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(euler_matrices(np.radians([0, 0, 90.0])) @ [1, 0, 0], [0, -1, 0], atol=1e-12)


def test_euler_order_is_rz_ry_rx() -> None:
    a = np.radians([20.0, -35.0, 70.0])
    single = [euler_matrices(np.array(v)) for v in ([a[0], 0, 0], [0, a[1], 0], [0, 0, a[2]])]
    np.testing.assert_allclose(euler_matrices(a), single[2] @ single[1] @ single[0], atol=1e-12)


def test_quaternions_equal_the_matrices() -> None:
    rng = np.random.default_rng(3)
    angles = rng.uniform(-math.pi, math.pi, size=(200, 3))
    quats = euler_quaternions(angles)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=-1), 1.0, atol=1e-12)
    mats = euler_matrices(angles)
    for q, m in zip(quats, mats, strict=True):
        np.testing.assert_allclose(quat_to_matrix(q), m, atol=1e-12)


def test_quaternion_signs_are_continuous_over_frames() -> None:
    angles = np.zeros((50, 1, 3))
    angles[:, 0, 2] = np.linspace(0, 4 * math.pi, 50)  # two full turns: w changes sign twice
    raw = euler_quaternions(angles)
    fixed = continuous(raw)
    assert np.all(np.sum(fixed[1:] * fixed[:-1], axis=-1) > 0)
    assert fixed[0, 0, 3] >= 0
    np.testing.assert_allclose(np.abs(np.sum(fixed * raw, axis=-1)), 1.0, atol=1e-12)  # same rotations


def test_linear_inbetweening_holds_outside_the_keys() -> None:
    keys = np.array([0.0, 13.0, 22.0])
    values = np.array([[0.0], [1.3], [0.4]])
    t = np.arange(-5.0, 30.0)
    got = linear(keys, values, t)[:, 0]
    np.testing.assert_allclose(got[t < 0], 0.0)
    np.testing.assert_allclose(got[t > 22], 0.4)
    np.testing.assert_allclose(got[(t >= 0) & (t <= 13)], np.arange(0, 14) * 0.1, atol=1e-12)
    np.testing.assert_allclose(got[t == 17.5], 0.85)


def test_a_single_key_is_held_everywhere() -> None:
    got = linear(np.array([4.0]), np.array([[1.0, 2.0]]), np.arange(10.0))
    assert got.shape == (10, 2) and np.all(got == [1.0, 2.0])


def test_world_transforms_compose_parent_first() -> None:
    skel = Skeleton(("root", "root/a", "root/a/b"), np.array([-1, 0, 1]), np.array([0, 1, 2]),
                    np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 1.0]))
    local = np.tile(np.eye(4), (2, 3, 1, 1))
    local[:, 1, :3, :3] = euler_matrices(np.radians([90.0, 0, 0]))  # a turns its +z to +y, so b sits at +y
    local[:, 2, 2, 3] = 1.0
    world = world_transforms(skel, local)
    np.testing.assert_allclose(world[:, 2, :3, 3], [[0, 1, 0]] * 2, atol=1e-12)


@pytest.mark.parametrize("frames", [1, 7])
def test_world_transforms_apply_the_placement(frames: int) -> None:
    skel = Skeleton(("root",), np.array([-1]), np.array([0]), np.array([0.0]), np.array([0.0]))
    placement = np.eye(4)
    placement[:3, 3] = [1, 2, 3]
    world = world_transforms(skel, np.tile(np.eye(4), (frames, 1, 1, 1)), placement)
    np.testing.assert_allclose(world[:, 0, :3, 3], [[1, 2, 3]] * frames)


@pytest.mark.parametrize("joints", [65, 300, 5000, 20000])
def test_wide_trees_compose_by_depth_exactly_as_one_by_one(joints: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """A tree of many joints on few levels is composed a depth at a time (fk._levels), in chunks
    of joints (20,000 joints: several), and may be written over its local transforms; the result
    is bit for bit the joint-by-joint composition, on random wide trees."""
    from marionette_lang.runtime import fk

    rng = np.random.default_rng(joints)
    parents = np.array([-1] + [int(rng.integers(0, min(j, 4))) for j in range(1, joints)])
    skel = Skeleton(tuple(f"j{i}" for i in range(joints)), parents, np.zeros(joints, dtype=np.int64),
                    rng.random(joints), rng.random(joints))
    angles, root_at = rng.normal(size=(4, joints, 3)), rng.normal(size=(4, 3))
    local = fk.local_transforms(skel, angles, root_at)
    assert fk._levels(parents) is not None and len(fk._levels(parents)) * 4 < joints
    by_depth = fk.world_transforms(skel, local)
    over_local = fk.world_transforms(skel, fk.local_transforms(skel, angles, root_at), in_place=True)
    monkeypatch.setattr(fk, "_levels", lambda parents: None)
    one_by_one = fk.world_transforms(skel, local)
    assert np.array_equal(by_depth, one_by_one) and np.array_equal(over_local, one_by_one)
