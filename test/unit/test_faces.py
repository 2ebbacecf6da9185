"""Face fitting on the simulator's Kinect frames (after the cloud_filter chain) and on real clouds.

``sim_object(name)`` (also used by test_grasps.py) renders the first frame of a ``loadshare_ros.sim``
scene (object alone), runs ``core.target.extract_target`` on it and returns the scene (ground
truth in the world frame), the target and the world_T_camera rotation/translation.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from conftest import REAL_DATA

from loadshare_ros.core.faces import FaceError, fit_faces
from loadshare_ros.core.pcd import read_pcd
from loadshare_ros.core.target import CloudFilterConfig, extract_target
from loadshare_ros.core.voxels import voxel_grid
from loadshare_ros.sim.scenes import make_scene
from loadshare_ros.sim.sequence import KINECT, simulate


@functools.cache
def sim_object(name: str, seed: int = 0):
    """(scene, target, R, o) of a simulated scene: p_world = R @ p_cam + o."""
    scene = make_scene(name)
    frame = next(simulate(scene, KINECT, seed, range(1)))
    target = extract_target(frame.xyz, CloudFilterConfig())
    return scene, target, scene.world_T_camera[:3, :3], scene.world_T_camera[:3, 3]


def support(target):
    return target.foot, target.plane[:3]


def fit(name: str, seed: int = 0):
    scene, target, rot, origin = sim_object(name, seed)
    return fit_faces(target.points, support=support(target)), scene, rot, origin


def fit_population(seed: int, kind: str, frames: int = 1):
    """(fit_faces result, scene) on the last of the first ``frames`` frames of population scene
    ``seed`` (a ``kind``), with static noise."""
    from loadshare_ros.sim import population

    draw = population.draw(seed, 1.0)
    scene = population.build(draw)
    assert draw.kind == kind
    *_, frame = simulate(scene, dataclasses.replace(KINECT, noise_persistence=1.0), seed, range(frames))
    target = extract_target(frame.xyz, CloudFilterConfig())
    return fit_faces(target.points, support=support(target)), scene


def box_face_truth(part):
    """{outward world normal (rounded to the part frame's axes): side lengths} of a box part."""
    rot, size = part.pose[:3, :3], np.asarray(part.size)
    truth = []
    for axis in range(3):
        others = sorted((size[k] for k in range(3) if k != axis), reverse=True)
        for sign in (-1, 1):
            centre = part.center + sign * rot[:, axis] * size[axis] / 2
            truth.append((sign * rot[:, axis], np.array(others), centre))
    return truth


def assert_box_faces_found_once(
    result, scene, rot, origin, fill: float = 0.8, sides: float = 0.015
) -> set[int]:
    """Every face on a true face of the box, none twice, its sides within ``sides`` [m]; the
    true faces found."""
    truth = box_face_truth(scene.parts[0])
    matched = set()
    for face in result.faces:
        n_w = rot @ face.normal
        k = int(np.argmax([np.dot(n_w, t[0]) for t in truth]))
        normal, lengths, centre = truth[k]
        assert np.dot(n_w, normal) > np.cos(np.radians(3.0))
        assert k not in matched, "a face was found twice"
        matched.add(k)
        np.testing.assert_allclose(face.lengths, lengths, atol=sides)
        assert abs(np.dot(rot @ face.centre + origin - centre, normal)) < 0.01  # on the true plane
        assert face.fill > fill
    return matched


@pytest.mark.parametrize("seed", [0, 1])
def test_box_visible_faces_have_the_true_sides(seed):
    result, scene, rot, origin = fit("box", seed)
    assert len(assert_box_faces_found_once(result, scene, rot, origin)) == 3  # top, two sides


@pytest.mark.parametrize("seed", [27, 30])  # population boxes 2.5 m away, static noise
def test_a_far_face_seen_in_depth_layers_is_one_face(seed):
    """At 2.5 m a face looking at the camera has its points on two depth levels 1.5-2 cm
    apart, each filling the face; each was fitted as a face of its own (the twin's points then
    blocked the hand on the other). One face, on the true plane, its reach spanning both."""
    result, scene = fit_population(seed, "box")
    rot, origin = scene.world_T_camera[:3, :3], scene.world_T_camera[:3, 3]
    assert_box_faces_found_once(result, scene, rot, origin, fill=0.6, sides=0.03)
    assert len(result.layers) > len(result.faces)  # it was seen in layers
    assert max(f.reach for f in result.faces) > 0.01


@pytest.mark.parametrize(("seed", "kind"), [(102, "bench"), (41, "stool"), (46, "bench")])
def test_a_top_seen_at_a_slant_from_far_is_one_face(seed, kind):
    """From 2.2-2.5 m a seat is sampled in rows a depth step apart along it, and the RANSAC
    rounds fitted strips of rows as faces of their own (the bench 102 in seven, the stool in
    two), their rectangles along the rows, not the seat: the edges read along the strips' ends
    stood 1-2 cm off the seat. Pieces of one plane are one face, the seat's."""
    result, scene = fit_population(seed, kind)
    rot = scene.world_T_camera[:3, :3]
    seat = sorted(scene.parts[0].size[:2], reverse=True)
    for faces in (result.faces, result.layers):  # the borders are read on the layers
        ups = [f for f in faces if (rot @ f.normal)[2] > 0.98]
        assert len(ups) == 1, [np.round(f.lengths, 3) for f in ups]
        assert np.all(ups[0].lengths > 0.85 * np.array(seat)), (ups[0].lengths, seat)
        assert np.all(ups[0].lengths < np.array(seat) + 0.02), (ups[0].lengths, seat)


def test_a_strip_that_fills_too_little_alone_joins_its_top():
    """Box 214 of the population, 2.4 m away, on the frame it latches on: the RANSAC round of
    its top split it into two patches, one of them rows crossing its rectangle (fill below
    ``min_fill``). That one was dropped, the top was fitted as a 9.5 cm strip of its 15.7 cm,
    and no grasp was left that the arm could reach. The top is one face again, as on the
    frames before and after."""
    result, scene = fit_population(214, "box", frames=10)
    rot = scene.world_T_camera[:3, :3]
    top = sorted(scene.parts[0].size[:2], reverse=True)
    ups = [f for f in result.faces if (rot @ f.normal)[2] > 0.98]
    assert len(ups) == 1, [np.round(f.lengths, 3) for f in ups]
    assert np.all(ups[0].lengths > 0.85 * np.array(top)), (ups[0].lengths, top)
    assert np.all(ups[0].lengths < np.array(top) + 0.035), (ups[0].lengths, top)


def test_faces_are_well_formed():
    result, *_ = fit("box")
    for face in result.faces:
        np.testing.assert_allclose(np.linalg.norm(face.axes, axis=1), 1.0, atol=1e-9)
        np.testing.assert_allclose(np.cross(face.axes[0], face.axes[1]), face.normal, atol=1e-9)
        assert face.lengths[0] >= face.lengths[1]
        assert np.dot(face.normal, -face.centre) > 0  # towards the camera at the origin
        corners = face.local(face.corners())
        np.testing.assert_allclose(np.abs(corners[:, :2]), np.tile(face.lengths / 2, (4, 1)), atol=1e-9)


@pytest.mark.parametrize("name", ["table_pose1", "table_pose2"])
def test_table_top_found_and_never_the_floor(name):
    result, scene, rot, origin = fit(name)
    top = scene.parts[0]
    ups = [f for f in result.faces if (rot @ f.normal)[2] > 0.99]
    assert len(ups) == 1
    np.testing.assert_allclose(ups[0].lengths, sorted(top.size[:2], reverse=True), atol=0.015)
    assert abs((rot @ ups[0].centre + origin)[2] - 0.50) < 0.01
    heights = [(rot @ f.centre + origin)[2] for f in result.faces]
    assert min(heights) > 0.02, "the floor is never a face"


def test_chair_seat_and_backrest():
    result, scene, rot, origin = fit("chair")
    seat, back = scene.parts[0], scene.parts[1]
    found = {"seat": False, "back": False}
    for f in result.faces:
        n_w, c_w = rot @ f.normal, rot @ f.centre + origin
        if n_w[2] > 0.99 and abs(c_w[2] - 0.45) < 0.01:
            found["seat"] = True
            np.testing.assert_allclose(f.lengths, sorted(seat.size[:2], reverse=True), atol=0.015)
        if np.dot(n_w, -back.pose[:3, 1]) > 0.99 and f.lengths[1] > 0.3:
            found["back"] = True  # the backrest's front, facing the seat
            np.testing.assert_allclose(f.lengths, (back.size[0], back.size[2]), atol=0.03)
    assert found == {"seat": True, "back": True}


def test_an_upright_face_seen_in_part_has_upright_sides():
    """A slab's side seen in part: its points fill a parallelogram, the upper border cut at 20 deg
    (what hides it runs at a slant). The calipers take the slanted border as a side (a bench's
    end slab was set 23 deg off, its edges' candidates up to 4.7 cm off it); standing on the
    support, the face's sides are along and across up, spanning the points."""
    rng = np.random.default_rng(3)
    x = rng.uniform(0.0, 0.35, 6000)
    z = 0.2 + np.tan(np.radians(20.0)) * x + rng.uniform(0.0, 0.30, 6000)
    y = 1.5 + rng.normal(0.0, 0.002, 6000)  # the face at y = 1.5, seen from the origin
    pts = np.column_stack([x, y, z]).astype(np.float32)
    floor = (np.zeros(3), np.array([0.0, 0.0, 1.0]))

    (face,) = fit_faces(pts, support=floor).faces
    up = np.abs(face.axes @ floor[1])
    assert up.max() > np.cos(np.radians(0.5))  # one side upright within half a degree
    # spanning the points, but for the 0.5 % trimmed off each side (the corners hold few here)
    tall = 0.30 + 0.35 * np.tan(np.radians(20.0))
    np.testing.assert_allclose(sorted(face.lengths), [0.35, tall], atol=0.04)

    (calipers,) = fit_faces(pts).faces  # no support: nothing says which way is up
    assert np.degrees(np.arccos(np.abs(calipers.axes @ floor[1]).max())) > 15.0


def test_sphere_has_no_face():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(20000, 3))
    pts = 0.12 * d / np.linalg.norm(d, axis=1, keepdims=True) + [0.0, 0.0, 1.0]
    pts = pts[pts[:, 2] < 1.0][:5000]  # the half the camera sees
    pts += rng.normal(0, KINECT.sigma(1.0), pts.shape)
    result = fit_faces(pts)
    assert result.faces == ()
    assert result.rejected["curved"] >= 1


@pytest.mark.parametrize("n", [0, 10])
def test_tiny_cloud_raises(n):
    with pytest.raises(FaceError) as info:
        fit_faces(np.zeros((n, 3)) + np.arange(n)[:, None] * 0.01)
    assert info.value.n_points == n


def test_nan_points_are_dropped_and_indices_refer_to_the_input():
    _, target, *_ = sim_object("box")
    pts = np.vstack([np.full((300, 3), np.nan, np.float32), target.points])
    result = fit_faces(pts, support=support(target))
    assert len(result.faces) == 3
    for f in result.faces:
        assert np.all(f.indices >= 300)
        assert np.all(np.abs(f.local(pts[f.indices])[:, 2]) <= 0.01 + 1e-6)


def test_deterministic_for_a_seed():
    a, *_ = fit("box")
    b = fit_faces(sim_object("box")[1].points, support=support(sim_object("box")[1]))
    np.testing.assert_array_equal([f.centre for f in a.faces], [f.centre for f in b.faces])


def _real_xyz(name: str):
    data = read_pcd(REAL_DATA / name).data
    return data, np.stack([data["x"], data["y"], data["z"]], -1).astype(np.float32)


def test_real_mosd_boxes():
    """mosd_test5: two cereal boxes on a table. Each box by its ground-truth label, voxelised as
    cloud_filter does, the table plane from the chain. Recorded: box 20 shows its front
    (about 0.21 x 0.14 m) and a sliver of its top (0.14 x 0.04 m); box 30 its top seen at a
    grazing angle (0.24 x 0.06 m) and its front (0.15 x 0.06 m visible)."""
    data, xyz = _real_xyz("mosd_test5.pcd")
    target = extract_target(xyz, CloudFilterConfig())
    label = data["label"].ravel()
    for obj in (20, 30):
        pts = voxel_grid(xyz.reshape(-1, 3)[(label >= obj) & (label < obj + 10)], 0.01)
        result = fit_faces(pts, support=support(target))
        assert 1 <= len(result.faces) <= 4, (obj, result)
        for f in result.faces:
            assert 0.03 < f.lengths[1] <= f.lengths[0] < 0.30  # cereal-box sized
            assert f.fill > 0.6 and f.reach < 0.015
            assert abs(np.dot(f.normal, target.plane[:3])) < 0.2 or np.dot(f.normal, target.plane[:3]) > 0.95
        biggest = result.faces[0]
        assert biggest.lengths[0] > 0.12


def test_real_grabber_frame_box():
    """The cardboard box in the grabber frame (the chain's largest cluster). Recorded (chain of
    this writing): a side face about 0.56 x 0.25 m (0.44 x 0.24 m with a later cluster that lost
    part of it), partly hidden (fill 0.5-0.6, near the default face.min_fill: the test asks for
    0.5 so that it checks the geometry, not that margin), and a front face about 0.28 x 0.20 m
    (fill 0.97). Both are vertical and meet at right angles."""
    _, xyz = _real_xyz("frame_20121214T142256.332395.pcd")
    target = extract_target(xyz, CloudFilterConfig())
    result = fit_faces(target.points, min_fill=0.5, support=support(target))
    assert len(result.faces) >= 2
    side, front = result.faces[:2]
    for f in (side, front):
        assert abs(np.dot(f.normal, target.plane[:3])) < 0.15  # vertical
        assert f.reach < 0.015
    assert abs(np.dot(side.normal, front.normal)) < 0.15
    assert 0.40 < side.lengths[0] < 0.60 and 0.22 < side.lengths[1] < 0.28
    np.testing.assert_allclose(front.lengths, (0.28, 0.20), atol=0.03)


def test_dilate_and_opening_equal_ndimage():
    """The shifted-OR dilation (and the opening built from it) give ndimage's grids exactly, on
    grids with an empty border as the face fitting builds them."""
    from scipy import ndimage

    from loadshare_ros.core.faces import _dilate

    rng = np.random.default_rng(3)
    square = np.ones((3, 3))
    for shape in [(3, 3), (5, 9), (17, 12), (40, 31)]:
        for density in (0.2, 0.6, 0.9):
            grid = np.zeros(shape, dtype=bool)
            grid[1:-1, 1:-1] = rng.random((shape[0] - 2, shape[1] - 2)) < density
            np.testing.assert_array_equal(_dilate(grid), ndimage.binary_dilation(grid, structure=square))
            np.testing.assert_array_equal(
                _dilate(~_dilate(~grid)), ndimage.binary_opening(grid, structure=square)
            )


def test_local_rows_equal_local():
    result, *_ = fit("box")
    pts = sim_object("box")[1].points
    for f in result.faces:
        expected = (pts.astype(float) - f.centre) @ np.vstack([f.axes, f.normal]).T
        np.testing.assert_allclose(f.local(pts), expected, atol=1e-12)
        np.testing.assert_allclose(f.local_rows(pts.T.astype(float)), expected.T, atol=1e-12)


def test_a_plane_spread_beyond_the_face_grid_is_a_face_error():
    """A dense face and a few points of its plane a kilometre away (within MAX_COORDINATE) asked
    numpy for a grid of 1 cm cells across the kilometre: a MemoryError."""
    rng = np.random.default_rng(0)
    face = np.column_stack([rng.uniform(-0.15, 0.15, (3000, 2)), np.full(3000, 1.0)])
    far = np.column_stack([rng.uniform(-900.0, 900.0, (20, 2)), np.full(20, 1.0)])
    with pytest.raises(FaceError, match="grid"):
        fit_faces(np.vstack([face, far]).astype(np.float32))
