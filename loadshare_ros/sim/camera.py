"""A Kinect v1 depth camera: ray casting, axial noise, disparity quantisation, projector shadows.

The camera looks along +z of its optical frame (``camera_depth_optical_frame``: x right, y down).
Every pixel (u, v) casts one ray through ((u - cx) / fx, (v - cy) / fy, 1); the first surface hit
gives the true depth z. A point has depth only if the structured-light projector, offset by the
baseline along +x, also sees it (otherwise it lies in the projector's shadow, which on a Kinect
falls to the left of foreground edges) and if 0.5 <= z <= 4.0 m.

Noise is axial: sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2 [m] (Nguyen, Izadi, Lovell 2012). The
Kinect reports disparity d = f b / z in 1/8 pixel steps, so depth is quantised with the step
q(z) = z^2 / (8 f b). Nguyen's sigma was measured on quantised output, so the Gaussian part is
sigma_g = sqrt(sigma^2 - q^2 / 12 - p q^2), and the total error of the output keeps sigma(z).

Most of a Kinect's disparity error is fixed for a static scene (it comes from matching the fixed
speckle pattern), so the Gaussian part is a per-pixel field drawn once per sequence; from frame to
frame a fraction p (``flicker``) of the pixels reads one disparity step off, up or down (variance
p q^2, accounted for above). Besides matching the sensor, it keeps recordings compressible.
``noise_persistence`` sets how much of the Gaussian variance is that fixed field: 1 is the model
above, 0 draws the whole Gaussian part anew every frame; a real Kinect lies between the two.

The ray cast depends only on the geometry, the noise only on the frame, so ``cast`` and
``expose`` are separate: a sequence casts each distinct geometry once (``sequence.simulate``).
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class KinectModel:
    """Intrinsics and error model of a Kinect v1 depth camera (defaults: the ROS openni driver).

    Attributes:
        width, height: image size [px].
        fx, fy, cx, cy: pinhole intrinsics [px].
        min_range, max_range: depth limits along z [m]; outside them a pixel is NaN.
        baseline: projector offset along +x of the optical frame [m].
        sigma_a, sigma_b, sigma_z0: axial noise sigma(z) = a + b (z - z0)^2 [m].
        subpixel: disparity steps per pixel (1/8 px quantisation).
        flicker: fraction of pixels one disparity step off in each frame.
        noise_persistence: fraction of the Gaussian noise variance fixed per pixel for a whole
            sequence (1: a static field; 0: independent noise in every frame).
    """

    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    min_range: float = 0.5
    max_range: float = 4.0
    baseline: float = 0.075
    sigma_a: float = 0.0012
    sigma_b: float = 0.0019
    sigma_z0: float = 0.4
    subpixel: int = 8
    flicker: float = 0.02
    noise_persistence: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.noise_persistence <= 1.0:
            raise ValueError(f"noise_persistence must be in [0, 1], got {self.noise_persistence}")

    def sigma(self, z: np.ndarray) -> np.ndarray:
        """Total axial standard deviation [m] at depth z [m] (any shape)."""
        return self.sigma_a + self.sigma_b * (np.asarray(z) - self.sigma_z0) ** 2

    def quantisation_step(self, z: np.ndarray) -> np.ndarray:
        """Depth step [m] of one disparity step at depth z [m]."""
        return np.asarray(z) ** 2 / (self.subpixel * self.fx * self.baseline)

    def pixel_rays(self) -> np.ndarray:
        """(height, width, 3) float64 ray directions in the optical frame, z component 1."""
        u = (np.arange(self.width) - self.cx) / self.fx
        v = (np.arange(self.height) - self.cy) / self.fy
        rays = np.empty((self.height, self.width, 3))
        rays[..., 0] = u[None, :]
        rays[..., 1] = v[:, None]
        rays[..., 2] = 1.0
        return rays

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) pixel coordinates (u, v) of (N, 3) points in the optical frame [m]."""
        p = np.atleast_2d(points)
        return np.stack(
            [self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], axis=1
        )


@dataclasses.dataclass(frozen=True)
class DepthFrame:
    """One simulated depth frame.

    Attributes:
        xyz: (height, width, 3) float32 points in the optical frame [m], NaN without depth.
        part_ids: (height, width) int32 index of the mesh each pixel's ray hit first, -1 for
            none (also where the output is NaN because of a shadow or the range).
        shadow: (height, width) bool, hit by the camera ray but not lit by the projector.
    """

    xyz: np.ndarray
    part_ids: np.ndarray
    shadow: np.ndarray


@dataclasses.dataclass(frozen=True)
class Raycast:
    """The exact, noise-free result of casting every pixel's ray into a geometry.

    Attributes:
        z: (height * width,) float64 true depth [m], NaN where the ray hits nothing.
        ids: (height * width,) int64 index of the mesh hit first, -1 for none.
        shadow: (height * width,) bool, hit by the camera ray but not lit by the projector.
    """

    z: np.ndarray
    ids: np.ndarray
    shadow: np.ndarray


def cast(
    model: KinectModel, meshes: list[tuple[np.ndarray, np.ndarray]], world_T_camera: np.ndarray
) -> Raycast:
    """Cast the camera's and the projector's rays into triangle meshes.

    Args:
        model: the camera.
        meshes: per part, (vertices (V, 3) float [m] in the world frame, triangles (T, 3) int).
        world_T_camera: (4, 4) pose of the optical frame in the world.
    Returns:
        The exact depths; ``ids`` index ``meshes``.
    """
    import open3d as o3d  # heavy (~170 MB): only the simulator needs it

    scene = o3d.t.geometry.RaycastingScene()
    for vertices, triangles in meshes:
        scene.add_triangles(
            o3d.core.Tensor(np.asarray(vertices, dtype=np.float32)),
            o3d.core.Tensor(np.asarray(triangles, dtype=np.uint32)),
        )
    rot, origin = world_T_camera[:3, :3], world_T_camera[:3, 3]
    rays_cam = model.pixel_rays().reshape(-1, 3)
    norm = np.linalg.norm(rays_cam, axis=1)
    dirs = (rays_cam / norm[:, None]) @ rot.T
    n = len(dirs)
    rays = np.empty((n, 6), dtype=np.float32)
    rays[:, :3] = origin
    rays[:, 3:] = dirs
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    t_hit = hit["t_hit"].numpy().astype(np.float64)
    ids = hit["geometry_ids"].numpy().astype(np.int64)
    valid = np.isfinite(t_hit)
    ids = np.where(valid, ids, -1)

    # Projector shadow: the segment from the projector to the surface point must be free.
    projector = origin + rot[:, 0] * model.baseline
    points = origin + dirs * np.where(valid, t_hit, 0.0)[:, None]
    to_point = points[valid] - projector
    dist = np.linalg.norm(to_point, axis=1)
    shadow_rays = np.empty((len(dist), 6), dtype=np.float32)
    shadow_rays[:, :3] = projector
    shadow_rays[:, 3:] = to_point / dist[:, None]
    # Occluded when the projector's ray meets another surface more than 1 mm before the point
    # (the margin keeps the surface itself from shadowing its own point).
    t_proj = scene.cast_rays(o3d.core.Tensor(shadow_rays))["t_hit"].numpy()
    occluded = t_proj < dist - 1e-3
    shadow = np.zeros(n, dtype=bool)
    shadow[np.flatnonzero(valid)[occluded]] = True
    z = np.where(valid, t_hit / norm, np.nan)  # ray length over |ray| = depth along z
    return Raycast(z, ids, shadow)


def expose(
    model: KinectModel,
    raycast: Raycast,
    static_noise: np.ndarray | None,
    rng: np.random.Generator | None = None,
) -> DepthFrame:
    """One depth frame of a cast geometry: the sensor's noise, quantisation and range.

    Args:
        model: the camera.
        raycast: the geometry's exact depths (``cast``).
        static_noise: (height, width) standard normal field, the fixed part of the noise (drawn
            once per sequence); None gives the exact ray-cast depth (no noise, no quantisation).
        rng: draws the frame's flicker and its share of fresh noise (seed it per frame for
            reproducibility); needed with noise.
    """
    z = raycast.z
    if static_noise is not None:
        z = _noisy_depth(model, z, static_noise.reshape(-1), rng)
    lit = np.isfinite(raycast.z) & ~raycast.shadow & (z >= model.min_range) & (z <= model.max_range)
    z = np.where(lit, z, np.nan)
    xyz = (model.pixel_rays().reshape(-1, 3) * z[:, None]).astype(np.float32)
    shape = (model.height, model.width)
    return DepthFrame(
        xyz.reshape(*shape, 3),
        np.where(lit, raycast.ids, -1).astype(np.int32).reshape(shape),
        raycast.shadow.reshape(shape),
    )


def render(
    model: KinectModel,
    meshes: list[tuple[np.ndarray, np.ndarray]],
    world_T_camera: np.ndarray,
    static_noise: np.ndarray | None,
    rng: np.random.Generator | None = None,
) -> DepthFrame:
    """Ray-cast one depth frame of triangle meshes: ``expose(cast(...))`` (arguments as there)."""
    return expose(model, cast(model, meshes, world_T_camera), static_noise, rng)


def _noisy_depth(
    model: KinectModel, z: np.ndarray, static: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Depth with the axial noise, quantised to the disparity steps, one step of flicker (NaN kept)."""
    step = model.quantisation_step(z)
    sigma_g = np.sqrt(np.maximum(model.sigma(z) ** 2 - step**2 * (1.0 / 12.0 + model.flicker), 0.0))
    fb = model.fx * model.baseline
    field = static
    if model.noise_persistence < 1.0:  # the two fields are independent: the variances add to 1
        fresh = rng.standard_normal(z.shape)
        field = np.sqrt(model.noise_persistence) * static + np.sqrt(1.0 - model.noise_persistence) * fresh
    disparity = np.round(model.subpixel * fb / (z + field * np.nan_to_num(sigma_g)))
    flick = rng.random(z.shape) < model.flicker
    disparity += np.where(flick, rng.integers(0, 2, z.shape) * 2 - 1, 0)
    with np.errstate(divide="ignore"):
        return model.subpixel * fb / disparity
