"""Textured frames of a granular surface moving with a known velocity: the truth for PIV.

The paper's outlook (section 6) measures the surface velocity of a dune of
black-and-white aquarium sand by PIV.  This module films such a surface on the
virtual rig with a motion known exactly:

- :class:`TableRotation`: the grains carried by the turning table, a rigid
  rotation at ``Omega`` about the table's axis ``(x, y) = (-delta, 0)``
  (paper, section 4.2.2): ``U_x = -Omega y``, ``U_y = Omega (x + delta)``, so
  that ``U_x`` varies linearly with the radius y;
- :class:`AvalancheFlow`: the table's rotation plus an avalanche on the dune's
  surface that accelerates down the slope towards the front (+x) and has a
  lateral component (+y), both known in closed form.

Velocities are *horizontal*: a grain at ``(x, y)`` on the surface
``z = h(x, y)`` moves with ``(u, v)`` along the table plane while staying on
the (steady) surface, so its vertical speed is ``u h_x + v h_y``.  Frame ``k``
at ``t = k / fps`` shows at every surface point the albedo of the grain that
is there at time t: the point traced back along the flow to t = 0
(:meth:`backtrace`; exact for the rotation, RK4 for the avalanche) and looked
up in a grain texture fixed to the table at t = 0
(:class:`~profilometry.synthetic.laser.GrainTexture`, or its black-and-white
mixture :class:`BlackWhiteSand`).

:class:`SurfaceRenderer` intersects every (supersampled) pixel ray with the
surface once (:func:`~profilometry.core.geometry.rays_to_surface`: the first
hit, so the dune hides what lies behind it), then renders frames by
texture look-up, box filtering, a uniform light, an optional laser stripe
(the :class:`~profilometry.synthetic.laser.LaserRenderer`'s, to test the
mask), sensor noise and JPEG.  :class:`FlowScene` puts a camera, a dune, a
flow and a texture together: :func:`rotating_table_scene` and
:func:`avalanche_scene` are the scenes of the tests and of
``benchmarks/piv.py``.

Units: world mm, seconds, rad/s (docs/spec.md §1); images in pixels.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.ndimage import map_coordinates

from profilometry.core.colours import laser_bgr
from profilometry.core.geometry import Camera, HeightFn, Plane, look_at_pose, pixel_rays, pixels_to_normalized, rays_to_surface
from profilometry.core.rig import Rig
from profilometry.synthetic._sensor import box_downsample, expose, jpeg_roundtrip
from profilometry.synthetic.laser import GrainTexture, LaserRenderer, write_frames

__all__ = [
    "TableRotation",
    "AvalancheFlow",
    "dune_height",
    "BlackWhiteSand",
    "SurfaceRenderer",
    "FlowScene",
    "rotating_table_scene",
    "avalanche_scene",
]


# ---------------------------------------------------------------------------
# motions
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class TableRotation:
    """The turning table: a rigid rotation at ``omega_rad_s`` about ``(x, y) = (-delta_mm, 0)``.

    ``U_x = -Omega y`` and ``U_y = Omega (x + delta)`` in mm/s (the paper's basal
    velocity field, section 4.2.2); positive ``Omega`` carries the table
    towards the blade (``U_x < 0`` for y > 0).
    """

    omega_rad_s: float = 0.2
    delta_mm: float = 20.0

    def velocity(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal velocity ``(U_x, U_y)`` in mm/s at world points (mm, any shape)."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        return -self.omega_rad_s * y, self.omega_rad_s * (x + self.delta_mm)

    def speed_at(self, radius_mm: float) -> float:
        """The table's speed at a distance ``radius_mm`` from its axis, mm/s."""
        return abs(self.omega_rad_s) * float(radius_mm)

    def backtrace(self, x, y, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Where the material at ``(x, y)`` at time ``t`` (s) was at t = 0 (exact rotation by ``-Omega t``)."""
        a = -self.omega_rad_s * float(t)
        c, s = math.cos(a), math.sin(a)
        dx = np.asarray(x, dtype=np.float64) + self.delta_mm
        dy = np.asarray(y, dtype=np.float64)
        return c * dx - s * dy - self.delta_mm, s * dx + c * dy


def _smooth_envelope(s):
    """``(27/4) s^2 (1 - s)`` on [0, 1] (0 outside): rises from the blade, peaks (1) at s = 2/3, 0 at the front."""
    s = np.asarray(s, dtype=np.float64)
    return np.where((s > 0.0) & (s < 1.0), 6.75 * s * s * (1.0 - s), 0.0)


def _plateau(s, ramp: float = 0.3):
    """1 on the middle of [0, 1], 0 outside, smooth (C1) ramps over ``ramp`` at either end."""
    s = np.asarray(s, dtype=np.float64)
    a = np.clip(s / ramp, 0.0, 1.0)
    b = np.clip((1.0 - s) / ramp, 0.0, 1.0)
    return a * a * (3.0 - 2.0 * a) * b * b * (3.0 - 2.0 * b)


@dataclass(frozen=True)
class AvalancheFlow:
    """The table's rotation plus a surface avalanche on a dune ``dune_height(H, mu, ...)``.

    On the dune (front ``X(y) = H(y) / mu``, ``s = x / X(y)``, lateral weight
    ``w(y) = (H(y) / H)^2``) the surface grains move, relative to the table, with

    - ``u_av = avalanche_mm_s * (27/4) s^2 (1 - s) * w(y)`` down the slope (+x):
      accelerating from the blade towards the front, peaking at s = 2/3, and
      stopping at the toe (the paper's "perpendicular surface velocity increases
      towards the front of the dune");
    - ``v_av = lateral_mm_s * p(s) * w(y)`` along the blade (+y), ``p`` a
      plateau (1 for 0.3 <= s <= 0.7, smooth ramps to 0 at the blade and the front).

    Parameters
    ----------
    table : TableRotation
    H_mm, mu, y_centre_mm, half_width_mm : float
        The dune (as in :func:`dune_height`).
    avalanche_mm_s, lateral_mm_s : float
        Peak speeds of the two parts, mm/s.
    max_step_s : float
        Largest RK4 step of :meth:`backtrace`, s.
    """

    table: TableRotation = field(default_factory=TableRotation)
    H_mm: float = 50.0
    mu: float = 0.6
    y_centre_mm: float = 250.0
    half_width_mm: float = 120.0
    avalanche_mm_s: float = 25.0
    lateral_mm_s: float = 5.0
    max_step_s: float = 0.04

    def _dune_coords(self, x, y):
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        Hy = self.H_mm * np.clip(1.0 - ((y - self.y_centre_mm) / self.half_width_mm) ** 2, 0.0, None)
        front = Hy / self.mu
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(front > 1e-9, x / np.where(front > 1e-9, front, 1.0), -1.0)
        w = (Hy / self.H_mm) ** 2
        return s, w

    def excess_velocity(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """The avalanche alone (velocity relative to the table), mm/s."""
        s, w = self._dune_coords(x, y)
        return self.avalanche_mm_s * _smooth_envelope(s) * w, self.lateral_mm_s * _plateau(s) * w

    def velocity(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal velocity ``(U_x, U_y)`` in mm/s: the table's plus the avalanche."""
        ut, vt = self.table.velocity(x, y)
        ua, va = self.excess_velocity(x, y)
        return ut + ua, vt + va

    def backtrace(self, x, y, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Where the material at ``(x, y)`` at time ``t`` was at t = 0.

        The exact rotation for points whose path back stays off the dune (the
        avalanche is zero there), RK4 backwards in time (steps of at most
        ``max_step_s``) for the others.
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        t = float(t)
        x0, y0 = self.table.backtrace(x, y, t)
        if t == 0.0:
            return x0, y0
        # points that may meet the dune on their way back: within the distance travelled of its bounding box
        reach = abs(t) * (abs(self.table.omega_rad_s) * (np.hypot(np.abs(x) + self.table.delta_mm, np.abs(y)))
                          + abs(self.avalanche_mm_s) + abs(self.lateral_mm_s)) + 1.0
        near = ((x > -reach) & (x < self.H_mm / self.mu + reach)
                & (np.abs(y - self.y_centre_mm) < self.half_width_mm + reach))
        if not near.any():
            return x0, y0
        xs, ys = x[near].copy(), y[near].copy()
        n = max(int(math.ceil(abs(t) / self.max_step_s)), 1)
        h = -t / n
        for _ in range(n):
            k1 = self.velocity(xs, ys)
            k2 = self.velocity(xs + 0.5 * h * k1[0], ys + 0.5 * h * k1[1])
            k3 = self.velocity(xs + 0.5 * h * k2[0], ys + 0.5 * h * k2[1])
            k4 = self.velocity(xs + h * k3[0], ys + h * k3[1])
            xs += h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            ys += h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        x0, y0 = x0.copy(), y0.copy()
        x0[near], y0[near] = xs, ys
        return x0, y0


def dune_height(H_mm: float = 50.0, mu: float = 0.6, *, y_centre_mm: float = 250.0, half_width_mm: float = 120.0,
                front_radius_mm: float = 2.0, lateral: bool = True) -> HeightFn:
    """A dune against the blade: ``h = H(y) - mu x`` (rounded at the toe), ``H(y)`` a parabola across y.

    Parameters
    ----------
    H_mm : float
        Depth at the blade at ``y_centre_mm``, mm.
    mu : float
        Slope; the front lies at ``x = H(y) / mu``.
    y_centre_mm, half_width_mm : float
        ``H(y) = H (1 - ((y - y_c) / half_width)^2)`` (0 beyond), mm.
    front_radius_mm : float
        Width of the smooth transition at the toe, mm (0: a kink).
    lateral : bool
        False: a dune uniform along y (``H(y) = H``), as one laser profile sees it.

    Returns
    -------
    callable ``height(x, y) -> z`` (mm), vectorised; 0 behind the blade (x < 0).
    """

    def height(x, y):
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if lateral:
            Hy = H_mm * np.clip(1.0 - ((y - y_centre_mm) / half_width_mm) ** 2, 0.0, None)
        else:
            Hy = np.full(np.broadcast(x, y).shape, float(H_mm))
        base = Hy - mu * x
        if front_radius_mm > 0:
            r = float(front_radius_mm)
            z = r * np.logaddexp(0.0, base / r)  # a smooth max(base, 0)
        else:
            z = np.maximum(base, 0.0)
        z = np.minimum(z, Hy)
        return np.where(x >= 0, z, 0.0)

    return height


class BlackWhiteSand(GrainTexture):
    """A mixture of black and white grains fixed to the table (the paper's PIV sand).

    The :class:`~profilometry.synthetic.laser.GrainTexture` field thresholded at
    its ``white_fraction`` quantile, grains about ``grain_mm`` across with soft
    edges (a Gaussian of 0.15 grain).

    Parameters
    ----------
    rng : numpy.random.Generator
    grain_mm : float
    white_fraction : float
        Area fraction of white grains.
    black, white : float
        Albedos of the two kinds.
    extent_mm, centre :
        As for :class:`~profilometry.synthetic.laser.GrainTexture`.
    """

    def __init__(self, rng: np.random.Generator, *, grain_mm: float = 1.0, white_fraction: float = 0.5, black: float = 0.1,
                 white: float = 0.85, extent_mm: float = 500.0, centre=(0.0, 0.0)):
        if not 0.0 < white_fraction < 1.0:
            raise ValueError(f"white_fraction: must lie in (0, 1), got {white_fraction}")
        super().__init__(rng, grain_mm=grain_mm, contrast=1.0, mean=0.5, extent_mm=extent_mm, centre=centre)
        thr = float(np.quantile(self.image[:: 7, :: 7], 1.0 - white_fraction))
        img = np.where(self.image > thr, np.float32(white), np.float32(black))
        self.image = cv2.GaussianBlur(img, (0, 0), sigmaX=max(0.15 * grain_mm / self.res, 0.3), borderType=cv2.BORDER_REFLECT)


# ---------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------


def _supersampled_rays(camera: Camera, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Rays through an n x n grid of samples in every pixel: centre (3,), directions (H*n*W*n, 3).

    The lens is undistorted exactly at the pixel centres (and one pixel beyond
    the border) and interpolated (cubic splines) in between: the normalized
    coordinates vary smoothly, so the directions agree with exact
    undistortion to about 1e-8 rad.
    """
    W, H = camera.image_size
    us = (np.arange(W * n) + 0.5) / n - 0.5
    vs = (np.arange(H * n) + 0.5) / n - 0.5
    uu, vv = np.meshgrid(us, vs)
    if n == 1:
        return pixel_rays(camera, np.column_stack([uu.ravel(), vv.ravel()]))
    m = 3  # pixels beyond the border, so that the splines' boundary conditions stay outside
    gu, gv = np.meshgrid(np.arange(-m, W + m, dtype=np.float64), np.arange(-m, H + m, dtype=np.float64))
    xy = pixels_to_normalized(camera, np.column_stack([gu.ravel(), gv.ravel()])).reshape(H + 2 * m, W + 2 * m, 2)
    coords = np.stack([vv.ravel() + m, uu.ravel() + m])
    xn = map_coordinates(xy[..., 0], coords, order=3, mode="nearest")
    yn = map_coordinates(xy[..., 1], coords, order=3, mode="nearest")
    d = np.column_stack([xn, yn, np.ones_like(xn)]) @ camera.R
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return camera.centre, d


class SurfaceRenderer:
    """Frames of a textured, steady surface seen by one camera (the ray hits are computed once).

    Parameters
    ----------
    camera : Camera
    height : callable
        The surface ``height(x, y) -> z`` (mm), 0 <= z <= ``z_max_mm``.
    z_max_mm : float
        Upper bound of the surface (mm).
    supersample : int
        Samples per pixel side (box filter).
    """

    def __init__(self, camera: Camera, height: HeightFn, *, z_max_mm: float = 100.0, supersample: int = 2):
        if supersample < 1:
            raise ValueError(f"supersample: must be >= 1, got {supersample}")
        self.camera = camera
        self.height = height
        self.supersample = n = int(supersample)
        W, H = camera.image_size
        C, D = _supersampled_rays(camera, n)
        P = rays_to_surface(C, D, height, z_max_mm=float(z_max_mm))
        self.points = P.reshape(H * n, W * n, 3)

    def albedo(self, texture: GrainTexture, flow, t: float, *, blade_albedo: float = 0.3) -> np.ndarray:
        """Albedo (H, W) at time ``t``: each sample's grain traced back to t = 0, box-filtered."""
        P = self.points
        x0, y0 = flow.backtrace(P[..., 0], P[..., 1], t)
        a = texture.albedo(x0, y0, 0.0)
        a = np.where(P[..., 0] < 0.0, blade_albedo, a)  # the blade and what lies behind it do not move
        a = np.where(np.isfinite(P[..., 0]), a, 0.0)
        return box_downsample(a, self.supersample)

    def render(self, texture: GrainTexture, flow, t: float, *, light: float = 200.0, light_gradient=(0.0, 0.0),
               rng: np.random.Generator | None = None, read_noise: float = 0.0, shot_noise: float = 0.0,
               laser_stripe: np.ndarray | None = None, laser_colour: str = "red", laser_power: float = 200.0,
               jpeg_quality: int | None = None) -> np.ndarray:
        """One BGR uint8 frame (H, W, 3) at time ``t`` (s).

        Parameters
        ----------
        texture : GrainTexture
            Albedo fixed to the table at t = 0.
        flow : TableRotation or AvalancheFlow
            Anything with ``backtrace(x, y, t)``.
        light : float
            Radiance of a white grain, grey levels (neutral colour).
        light_gradient : (float, float)
            Relative change of the light across the image width and height.
        rng : numpy.random.Generator, optional
            Needed when noise is on.
        laser_stripe : ndarray of shape (H, W), optional
            A stripe profile in [0, 1] (:meth:`LaserRenderer.stripe`) drawn in ``laser_colour``.
        jpeg_quality : int, optional
        """
        W, H = self.camera.image_size
        a = self.albedo(texture, flow, t)
        u = (np.arange(W) / max(W - 1, 1) - 0.5)[None, :]
        v = (np.arange(H) / max(H - 1, 1) - 0.5)[:, None]
        lum = light * (1.0 + light_gradient[0] * u + light_gradient[1] * v) * a
        rad = np.repeat(lum[..., None], 3, axis=2)
        if laser_stripe is not None:
            rad = rad + (laser_power * laser_stripe * np.clip(a / 0.7, 0.0, 1.5))[..., None] * laser_bgr(laser_colour)[None, None, :]
        frame = expose(rad, rng=rng, read_noise=read_noise, shot_noise=shot_noise)
        if jpeg_quality is not None:
            frame = jpeg_roundtrip(frame, jpeg_quality)
        return frame


# ---------------------------------------------------------------------------
# scenes
# ---------------------------------------------------------------------------


@dataclass
class FlowScene:
    """A camera filming a textured dune on the turning table, with the truth of its motion.

    Attributes
    ----------
    rig : Rig
        The true rig (camera, laser sheet at ``y = y0``, laser colour).
    height : callable
        The steady surface ``h(x, y)``, mm.
    flow : TableRotation or AvalancheFlow
        The motion (``velocity``, ``backtrace``).
    texture : GrainTexture
    fps : float
    renderer : SurfaceRenderer
    laser : bool
        Draw the laser stripe (the sheet ``rig.laser_plane``) on every frame.
    noise : float
        Read noise, grey levels (frame ``k`` draws it from ``default_rng([seed, k])``).
    seed : int
    jpeg_quality : int or None
    y0_mm : float
        Lateral position of the dune's centre, mm (where the table speed is quoted).
    """

    rig: Rig
    height: HeightFn
    flow: object
    texture: GrainTexture
    fps: float
    renderer: SurfaceRenderer
    laser: bool = False
    noise: float = 1.0
    seed: int = 0
    jpeg_quality: int | None = None
    y0_mm: float = 250.0
    _stripe: np.ndarray | None = field(default=None, init=False, repr=False)

    @property
    def camera(self) -> Camera:
        return self.rig.camera

    @property
    def table(self) -> TableRotation:
        return self.flow.table if isinstance(self.flow, AvalancheFlow) else self.flow

    @property
    def table_speed_mm_s(self) -> float:
        """The table's speed at the dune's centre ``(0, y0)``, mm/s: the scale of the error targets."""
        return self.table.speed_at(math.hypot(self.table.delta_mm, self.y0_mm))

    def stripe(self) -> np.ndarray:
        """The laser stripe profile (H, W) in [0, 1] of the rig's sheet on the surface (computed once)."""
        if self._stripe is None:
            lr = LaserRenderer(self.camera, colour=self.rig.laser_colour, stripe_fwhm_px=4.0)
            truth = lr.curve(self.rig.laser_plane, self.height, x_range=(0.0, 400.0))
            self._stripe = lr.stripe(truth)
        return self._stripe

    def frame(self, k: int) -> np.ndarray:
        """Frame ``k`` (BGR uint8) at ``t = k / fps``."""
        rng = np.random.default_rng([self.seed, int(k)])
        return self.renderer.render(self.texture, self.flow, k / self.fps, rng=rng, read_noise=self.noise,
                                    laser_stripe=self.stripe() if self.laser else None, laser_colour=self.rig.laser_colour,
                                    jpeg_quality=self.jpeg_quality)

    def frames(self, n: int) -> list[np.ndarray]:
        """Frames 0 .. n-1."""
        return [self.frame(k) for k in range(int(n))]

    def velocity(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """True horizontal surface velocity ``(U_x, U_y)`` at world ``(x, y)``, mm/s."""
        return self.flow.velocity(x, y)

    def height_grid(self, x, y) -> np.ndarray:
        """The true heights on a grid: array (len(y), len(x)), mm."""
        X, Y = np.meshgrid(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        return np.asarray(self.height(X, Y), dtype=np.float64)

    def write_frames(self, folder: str | os.PathLike, n: int) -> list[Path]:
        """Frames 0 .. n-1 as numbered PNG files in ``folder``."""
        return write_frames(folder, self.frames(n))


def _scene_camera(width: int, height: int, y0: float, focal_px: float | None, centre: Sequence[float] | None,
                  target: Sequence[float] | None) -> Camera:
    f = float(focal_px) if focal_px is not None else 800.0 * width / 640.0
    K = [[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
    c = list(centre) if centre is not None else [170.0, y0 - 230.0, 380.0]
    g = list(target) if target is not None else [70.0, y0, 0.0]
    rvec, tvec = look_at_pose(c, g)
    return Camera(K, (-0.05, 0.01, 0.0, 0.0, 0.0), rvec, tvec, (int(width), int(height)))


def _scene(flow, height: HeightFn, *, width: int, height_px: int, fps: float, y0_mm: float, seed: int, supersample: int,
           laser: bool, laser_colour: str, noise: float, jpeg_quality: int | None, focal_px, camera_centre, camera_target,
           z_max_mm: float, grain_mm: float = 1.0) -> FlowScene:
    cam = _scene_camera(width, height_px, y0_mm, focal_px, camera_centre, camera_target)
    table = flow.table if isinstance(flow, AvalancheFlow) else flow
    rig = Rig(cam, Plane([0.0, 1.0, 0.0], y0_mm), laser_colour, quality={"virtual": "truth"}, extra={"virtual_truth": True})
    # the texture must cover every visible point at every angle the table turns through (radius from the axis)
    texture = BlackWhiteSand(np.random.default_rng([seed, 1 << 20]), grain_mm=grain_mm, extent_mm=y0_mm + 260.0, centre=(-table.delta_mm, 0.0))
    renderer = SurfaceRenderer(cam, height, z_max_mm=z_max_mm, supersample=supersample)
    return FlowScene(rig, height, flow, texture, float(fps), renderer, laser=laser, noise=noise, seed=seed,
                     jpeg_quality=jpeg_quality, y0_mm=y0_mm)


def rotating_table_scene(*, omega_rad_s: float = 0.2, delta_mm: float = 20.0, y0_mm: float = 250.0, H_mm: float = 50.0,
                         mu: float = 0.6, half_width_mm: float = 120.0, lateral: bool = True, width: int = 640, height: int = 480, fps: float = 25.0,
                         seed: int = 0, supersample: int = 2, laser: bool = False, laser_colour: str = "red", noise: float = 1.0,
                         jpeg_quality: int | None = None, focal_px: float | None = None, camera_centre=None,
                         camera_target=None, grain_mm: float = 1.0) -> FlowScene:
    """Black-and-white sand carried by the table in rigid rotation, a dune at rest in it (grains ``grain_mm`` across).

    The dune (:func:`dune_height`, ``H_mm = 0``: the flat layer alone) moves with
    the table like the rest: every surface grain has the horizontal velocity
    ``(-Omega y, Omega (x + delta))``; the surface itself stays where it is.
    """
    h = dune_height(H_mm, mu, y_centre_mm=y0_mm, half_width_mm=half_width_mm, lateral=lateral) if H_mm > 0 else (lambda x, y: np.zeros(np.broadcast(x, y).shape))
    return _scene(TableRotation(omega_rad_s, delta_mm), h, width=width, height_px=height, fps=fps, y0_mm=y0_mm, seed=seed,
                  supersample=supersample, laser=laser, laser_colour=laser_colour, noise=noise, jpeg_quality=jpeg_quality,
                  focal_px=focal_px, camera_centre=camera_centre, camera_target=camera_target, z_max_mm=max(H_mm, 0.0) + 5.0,
                  grain_mm=grain_mm)


def avalanche_scene(*, omega_rad_s: float = 0.2, delta_mm: float = 20.0, y0_mm: float = 250.0, H_mm: float = 50.0, mu: float = 0.6,
                    half_width_mm: float = 120.0, avalanche_fraction: float = 0.5, lateral_fraction: float = 0.1,
                    width: int = 640, height: int = 480, fps: float = 25.0, seed: int = 0, supersample: int = 2,
                    laser: bool = False, laser_colour: str = "red", noise: float = 1.0, jpeg_quality: int | None = None,
                    focal_px: float | None = None, camera_centre=None, camera_target=None) -> FlowScene:
    """The table's rotation plus a surface avalanche on the dune (:class:`AvalancheFlow`).

    ``avalanche_fraction`` and ``lateral_fraction`` give the peak speeds of the
    avalanche (down the slope, +x) and of its lateral part (+y) as fractions of
    the table's speed at the dune's centre.
    """
    table = TableRotation(omega_rad_s, delta_mm)
    U = table.speed_at(math.hypot(delta_mm, y0_mm))
    flow = AvalancheFlow(table, H_mm=H_mm, mu=mu, y_centre_mm=y0_mm, half_width_mm=half_width_mm,
                         avalanche_mm_s=avalanche_fraction * U, lateral_mm_s=lateral_fraction * U)
    h = dune_height(H_mm, mu, y_centre_mm=y0_mm, half_width_mm=half_width_mm)
    return _scene(flow, h, width=width, height_px=height, fps=fps, y0_mm=y0_mm, seed=seed, supersample=supersample, laser=laser,
                  laser_colour=laser_colour, noise=noise, jpeg_quality=jpeg_quality, focal_px=focal_px,
                  camera_centre=camera_centre, camera_target=camera_target, z_max_mm=H_mm + 5.0)
