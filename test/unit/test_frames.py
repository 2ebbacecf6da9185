"""The static transform tree: lookups through a common root, loops refused."""

from __future__ import annotations

import numpy as np
import pytest

from loadshare_ros.core.frames import TransformTree, pose_matrix, pose_tuple


def _pose(rng: np.random.Generator) -> np.ndarray:
    return pose_matrix(np.concatenate([rng.uniform(-2, 2, 3), rng.normal(size=4)]))


def test_pose_tuple_inverts_pose_matrix():
    rng = np.random.default_rng(0)
    for _ in range(20):
        m = _pose(rng)
        np.testing.assert_allclose(pose_matrix(pose_tuple(m)), m, atol=1e-12)


def test_lookup_composes_through_the_common_root():
    rng = np.random.default_rng(1)
    world_camera, world_stand, stand_base = _pose(rng), _pose(rng), _pose(rng)
    tree = TransformTree()
    tree.set("world", "camera", world_camera)
    tree.set("/world", "stand", world_stand)  # tf2 ignores a leading slash
    tree.set("stand", "base", stand_base)
    expected = np.linalg.inv(world_camera) @ world_stand @ stand_base
    np.testing.assert_allclose(tree.lookup("camera", "base"), expected, atol=1e-12)
    np.testing.assert_allclose(tree.lookup("base", "camera"), np.linalg.inv(expected), atol=1e-12)
    np.testing.assert_allclose(tree.lookup("base", "base"), np.eye(4), atol=1e-12)
    # a point on the base, expressed in the camera both ways
    p_base = np.array([0.1, 0.2, 0.3, 1.0])
    np.testing.assert_allclose(
        np.linalg.inv(world_camera) @ world_stand @ stand_base @ p_base,
        tree.lookup("camera", "base") @ p_base,
        atol=1e-12,
    )


def test_unconnected_frames_give_none_and_a_replaced_edge_counts():
    tree = TransformTree()
    tree.set("world", "camera", np.eye(4))
    assert tree.lookup("camera", "base") is None
    assert tree.lookup("camera", "unknown") is None
    moved = np.eye(4)
    moved[:3, 3] = (0.0, 0.0, 1.0)
    tree.set("world", "base", np.eye(4))
    tree.set("world", "base", moved)
    np.testing.assert_allclose(tree.lookup("camera", "base")[:3, 3], (0.0, 0.0, 1.0))


def test_loops_and_bad_edges_are_refused():
    tree = TransformTree()
    tree.set("a", "b", np.eye(4))
    tree.set("b", "c", np.eye(4))
    tree.set("a", "r", np.eye(4))
    with pytest.raises(ValueError, match="loop"):
        tree.set("c", "a", np.eye(4))
    with pytest.raises(ValueError, match="loop"):
        tree.set("c", "b", np.eye(4))  # replaces b's edge, still a loop
    with pytest.raises(ValueError, match="loop"):
        tree.set("a", "a", np.eye(4))
    with pytest.raises(ValueError, match="frame names"):
        tree.set("", "b", np.eye(4))
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        tree.set("a", "d", bad)
    np.testing.assert_allclose(tree.lookup("c", "r"), np.eye(4))  # the refused edges left no trace
