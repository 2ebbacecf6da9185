"""CoG estimators on single-view synthetic clouds: the support-plane box against the paper's AABB.

The scenes are rendered here (``render``): parts are boxes standing on the floor, sampled densely,
z-buffered into a 640x480 Kinect image (fx = fy = 525) so hidden faces and occluded parts vanish,
with axial noise sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2 along the rays, then voxelised at 1 cm as
cloud_filter does. test_human_grasp.py reuses them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from loadshare_ros.core.cog import CogError, aabb_centre, estimate_cog, footprint_yaw, support_box

FX, CX, CY, WIDTH, HEIGHT = 525.0, 319.5, 239.5, 640, 480


@dataclasses.dataclass(frozen=True)
class Scene:
    """Parts (boxes: (centre, size) in the object frame, z up, floor at z = 0) and their densities."""

    parts: tuple
    densities: tuple

    def cog_object(self) -> np.ndarray:
        mass = np.array([np.prod(s) * d for (_, s), d in zip(self.parts, self.densities)])
        return (np.array([c for c, _ in self.parts]) * mass[:, None]).sum(0) / mass.sum()


BOX = Scene(parts=(((0.0, 0.0, 0.10), (0.40, 0.30, 0.20)),), densities=(1.0,))
TABLE = Scene(
    parts=(
        ((0.0, 0.0, 0.735), (1.20, 0.70, 0.03)),
        ((0.55, 0.30, 0.36), (0.04, 0.04, 0.72)),
        ((-0.55, 0.30, 0.36), (0.04, 0.04, 0.72)),
        ((0.55, -0.30, 0.36), (0.04, 0.04, 0.72)),
        ((-0.55, -0.30, 0.36), (0.04, 0.04, 0.72)),
    ),
    densities=(1.0,) * 5,
)
CHAIR = Scene(
    parts=(
        ((0.0, 0.0, 0.45), (0.45, 0.45, 0.03)),
        ((0.0, 0.21, 0.70), (0.45, 0.03, 0.50)),
        ((0.2, 0.2, 0.22), (0.03, 0.03, 0.44)),
        ((-0.2, 0.2, 0.22), (0.03, 0.03, 0.44)),
        ((0.2, -0.2, 0.22), (0.03, 0.03, 0.44)),
        ((-0.2, -0.2, 0.22), (0.03, 0.03, 0.44)),
    ),
    densities=(1.0,) * 6,
)
SCENES = {"box": BOX, "table": TABLE, "chair": CHAIR}


@dataclasses.dataclass(frozen=True)
class View:
    """Object placement and camera: world frame z up, floor z = 0."""

    object_xy: tuple = (0.0, 0.0)
    yaw: float = 0.4  # object yaw [rad]
    camera: tuple = (0.3, -2.0, 1.3)

    def object_to_world(self, p: np.ndarray) -> np.ndarray:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        return p @ r.T + np.array([*self.object_xy, 0.0])

    def world_to_camera(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, t): p_cam = R @ (p_world - t); optical frame (z forward, x right, y down)."""
        eye = np.array(self.camera)
        target = np.array([*self.object_xy, 0.3])
        z = (target - eye) / np.linalg.norm(target - eye)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        return np.stack([x, np.cross(z, x), z]), eye

    def to_camera(self, p_world: np.ndarray) -> np.ndarray:
        r, t = self.world_to_camera()
        return (p_world - t) @ r.T

    def plane(self) -> tuple[np.ndarray, np.ndarray]:
        """Floor point and up normal in the camera frame."""
        r, _ = self.world_to_camera()
        return self.to_camera(np.array([[*self.object_xy, 0.0]]))[0], r @ np.array([0.0, 0.0, 1.0])


def box_surface(centre, size, spacing: float) -> np.ndarray:
    """(N, 3) points on the six faces of an axis-aligned box, about ``spacing`` apart."""
    centre, size = np.asarray(centre, float), np.asarray(size, float)
    faces = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        nu, nv = (max(2, int(np.ceil(size[a] / spacing)) + 1) for a in (u, v))
        gu, gv = np.meshgrid(np.linspace(-0.5, 0.5, nu), np.linspace(-0.5, 0.5, nv), indexing="ij")
        for sign in (-0.5, 0.5):
            f = np.zeros((gu.size, 3))
            f[:, u], f[:, v], f[:, axis] = gu.ravel(), gv.ravel(), sign
            faces.append(centre + f * size)
    return np.concatenate(faces)


def kinect_sigma(z: np.ndarray) -> np.ndarray:
    return 0.0012 + 0.0019 * (z - 0.4) ** 2


def render(
    parts_world: list[np.ndarray], view: View, rng: np.random.Generator, voxel: float = 0.01
) -> list[np.ndarray]:
    """The camera-visible, noisy, voxelised points of each part (camera frame).

    Args:
        parts_world: per part, (N_i, 3) dense surface samples in the world frame.
    Returns:
        Per part, (M_i, 3) float32 points [m]; a pixel belongs to the part nearest the camera.
    """
    pts = view.to_camera(np.concatenate(parts_world))
    label = np.concatenate([np.full(len(p), i) for i, p in enumerate(parts_world)])
    front = pts[:, 2] > 0.3
    pts, label = pts[front], label[front]
    u = np.round(FX * pts[:, 0] / pts[:, 2] + CX).astype(int)
    v = np.round(FX * pts[:, 1] / pts[:, 2] + CY).astype(int)
    inside = (u >= 0) & (u < WIDTH) & (v >= 0) & (v < HEIGHT)
    pts, label, pix = pts[inside], label[inside], (v * WIDTH + u)[inside]
    order = np.lexsort((pts[:, 2], pix))  # per pixel, the nearest sample first
    first = np.ones(len(order), bool)
    first[1:] = pix[order][1:] != pix[order][:-1]
    keep = order[first]
    pts, label = pts[keep], label[keep]
    pts = pts * (1.0 + rng.normal(size=len(pts)) * kinect_sigma(pts[:, 2]) / pts[:, 2])[:, None]
    out = []
    for i in range(len(parts_world)):
        p = pts[label == i]
        if len(p) == 0:
            out.append(np.zeros((0, 3), np.float32))
            continue
        _, inverse, counts = np.unique(
            np.floor(p / voxel).astype(np.int64), axis=0, return_inverse=True, return_counts=True
        )
        sums = np.zeros((len(counts), 3))
        np.add.at(sums, inverse.ravel(), p)
        out.append((sums / counts[:, None]).astype(np.float32))
    return out


def object_samples(scene: Scene, view: View) -> np.ndarray:
    return view.object_to_world(np.concatenate([box_surface(c, s, 0.003) for c, s in scene.parts]))


def scene_cloud(scene: Scene, view: View, seed: int = 0) -> tuple[np.ndarray, np.ndarray, tuple]:
    """(visible object points (N, 3) camera frame, true CoG (3,) camera frame, plane)."""
    rng = np.random.default_rng(seed)
    (points,) = render([object_samples(scene, view)], view, rng)
    cog = view.to_camera(view.object_to_world(scene.cog_object()[None]))[0]
    return points, cog, view.plane()


def in_plane_error(estimate: np.ndarray, truth: np.ndarray, normal: np.ndarray) -> tuple[float, float]:
    """(in-plane, vertical) distance [m] between two points, given the plane's normal."""
    d = estimate - truth
    vertical = float(np.dot(d, normal))
    return float(np.linalg.norm(d - vertical * normal)), abs(vertical)


VIEWS = [
    View(),
    View(yaw=-0.3, camera=(-0.8, -1.8, 1.5)),
    View(yaw=1.2, camera=(1.2, -1.6, 1.1)),
    View(object_xy=(0.4, 0.5), yaw=0.0, camera=(0.0, -1.5, 1.6)),
    View(yaw=2.8, camera=(-0.5, 2.2, 1.4)),
]  # from behind: a chair shows its backrest's back


@pytest.mark.parametrize("name", list(SCENES))
@pytest.mark.parametrize("view_index", range(len(VIEWS)))
def test_mirrored_cog_meets_the_in_plane_tolerance(name, view_index):
    points, truth, (origin, normal) = scene_cloud(SCENES[name], VIEWS[view_index], seed=view_index)
    err, vertical = in_plane_error(estimate_cog(points, "mirrored", origin, normal), truth, normal)
    assert err <= {"box": 0.02, "table": 0.04, "chair": 0.04}[name]
    assert vertical <= 0.1


@pytest.mark.parametrize("view_index", range(len(VIEWS)))
def test_support_box_beats_camera_aabb_on_symmetric_objects(view_index):
    # A box and a table are symmetric: the plane-aligned box centre is their CoG; the camera-axis
    # box is tilted with the view and misses the hidden side.
    for scene in (BOX, TABLE):
        points, truth, (origin, normal) = scene_cloud(scene, VIEWS[view_index], seed=view_index)
        box_err, _ = in_plane_error(estimate_cog(points, "support_box", origin, normal), truth, normal)
        aabb_err, _ = in_plane_error(estimate_cog(points, "aabb"), truth, normal)
        assert box_err <= 0.01
        assert box_err < aabb_err


def test_chair_backrest_pulls_the_mirrored_cog_not_the_box_centre():
    # The backrest carries half of the chair's mass: the footprint centre is 10 cm off, the
    # mirrored surface (which does not mirror the backrest onto the seat's visible front) is not.
    points, truth, (origin, normal) = scene_cloud(CHAIR, VIEWS[0])
    mirrored, _ = in_plane_error(estimate_cog(points, "mirrored", origin, normal), truth, normal)
    box, _ = in_plane_error(estimate_cog(points, "support_box", origin, normal), truth, normal)
    assert box > 0.08
    assert mirrored < 0.02


def test_box_size_and_axes_of_a_box():
    view = VIEWS[0]
    points, _, (origin, normal) = scene_cloud(BOX, view)
    box = support_box(points, origin, normal)
    np.testing.assert_allclose(box.size, [0.40, 0.30, 0.20], atol=0.025)
    np.testing.assert_allclose(box.axes[:, 2], normal, atol=1e-9)
    np.testing.assert_allclose(box.axes.T @ box.axes, np.eye(3), atol=1e-9)
    assert np.linalg.det(box.axes) == pytest.approx(1.0)
    # The long side follows the object's yaw (up to the side's sign).
    r, _ = view.world_to_camera()
    long_side = r @ np.array([np.cos(view.yaw), np.sin(view.yaw), 0.0])
    assert abs(np.dot(box.axes[:, 0], long_side)) > np.cos(np.radians(3))


def test_box_is_closed_down_to_the_plane():
    # Raise the plane under the points: the box's bottom follows the plane, not the points.
    points, _, (origin, normal) = scene_cloud(BOX, VIEWS[1])
    low = support_box(points, origin - 0.1 * normal, normal)
    high = support_box(points, origin, normal)
    assert low.size[2] == pytest.approx(high.size[2] + 0.1, abs=1e-6)
    np.testing.assert_allclose(low.centre, high.centre - 0.05 * normal, atol=1e-6)


def test_min_area_rectangle_finds_a_rotated_rectangle():
    rng = np.random.default_rng(1)
    uv = rng.uniform([-0.2, -0.1], [0.2, 0.1], size=(500, 2))
    angle = 0.3
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    assert footprint_yaw(uv @ rot.T) == pytest.approx(angle, abs=0.02)


def test_aabb_is_the_camera_axis_box_centre():
    pts = np.array([[0, 0, 1], [1, 2, 3], [0.5, 0.5, 2.0], [1, 0, 1], [np.nan, 0, 0]], dtype=float)
    np.testing.assert_allclose(aabb_centre(pts), [0.5, 1.0, 2.0], atol=0.01)


@pytest.mark.parametrize(
    "points, match",
    [
        (np.zeros((2, 3)), "at least"),
        (np.full((10, 3), np.nan), "at least"),
        (np.zeros((10, 2)), "shape"),
        (np.column_stack([np.linspace(0, 1, 10), np.full(10, -0.5), np.linspace(1, 2, 10)]), "no area"),
    ],
)
def test_bad_points_raise_cog_error(points, match):
    with pytest.raises(CogError, match=match):
        support_box(points, np.zeros(3), np.array([0.0, -1.0, 0.0]))


def test_bad_plane_and_method_raise():
    points, _, (origin, normal) = scene_cloud(BOX, VIEWS[0])
    with pytest.raises(CogError, match="plane"):
        support_box(points, origin, np.zeros(3))
    with pytest.raises(CogError, match="below"):
        support_box(points, origin + 2.0 * normal, normal)
    with pytest.raises(CogError, match="needs the support plane"):
        estimate_cog(points, "support_box")
    with pytest.raises(CogError, match="unknown"):
        estimate_cog(points, "obb", origin, normal)


@pytest.mark.parametrize("persistence", [0.0, 1.0])  # independent and static noise
def test_a_far_slanted_top_weighs_by_its_area_not_its_sampling(persistence):
    """Population table 105, 1.2 m long and 1.9 m away: the Kinect samples its slanted top in
    rows a depth step apart, denser at the near end. Cells of 1 cm weigh that end over the far
    one and put the CoG 4 cm toward it; cells of a depth step at the table's range do not."""
    from loadshare_ros.core.target import extract_target
    from loadshare_ros.sim import population
    from loadshare_ros.sim.cell import cell_params
    from loadshare_ros.sim.offline import cog_error, load_configs
    from loadshare_ros.sim.sequence import KINECT, ground_truth, simulate

    draw = population.draw(105, persistence)
    scene = population.build(draw)
    assert draw.kind == "table"
    model = dataclasses.replace(KINECT, noise_persistence=persistence)
    target = extract_target(
        next(simulate(scene, model, 105, range(1))).xyz,
        load_configs(cell_params(scene), executor=False).cloud_filter,
    )
    truth = ground_truth(scene, model, 105)

    def error(depth_step: float) -> float:
        return cog_error(
            truth, estimate_cog(target.points, "mirrored", target.foot, target.plane[:3], depth_step)
        )[0]

    assert error(0.0) > 0.035  # 1 cm cells: off the 4 cm bound's edge
    assert error(0.0032) < 0.025
