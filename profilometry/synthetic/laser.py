"""Laser-line frames on a dune surface, with their ground truth.

A laser sheet (a :class:`~profilometry.core.geometry.Plane`) cuts a surface
``z = height(x, y)`` (world mm; z = 0 the layer; the dune in x > 0 against a
vertical blade at x = 0).  The intersection curve is found by marching along x
in the sheet (a bisection in z at every sample), projected with
:func:`~profilometry.core.geometry.project_points` (distortion included), and the
stripe is rendered as a Gaussian of the *image* distance to that polyline,
supersampled with a box filter.  With noise, speckle and texture off, the
intensity-weighted centre of every column lies on the projected curve to a few
thousandths of a pixel (tested to < 0.02 px).

On top of the stripe:

- **laser speckle**: multiplicative, spatially correlated (a Gaussian-filtered
  complex white field whose squared modulus is exponential, i.e. fully developed
  speckle, blended with 1 to the chosen contrast).  It is image-space
  ("subjective") speckle and is re-drawn every frame from the ``rng`` given:
  on a granular surface the grains of the flowing dune and of the turning
  table move by a sizeable fraction of a grain between frames, which
  decorrelates the pattern, and a frozen pattern would make the error of every
  frame the same (pass the same seed each frame to freeze it);
- **grain texture** (:class:`GrainTexture`): an albedo field in *table*
  coordinates, so it moves with the rotating table (``table_angle``);
- an ambient light with a linear gradient and a colour tint, sensor noise and
  saturation (:func:`~profilometry.synthetic._sensor.expose`), dropouts (x
  intervals where the line is missing, e.g. shadowed), JPEG compression, and
  optionally the short vertical line that the sheet draws on the blade face.

Parts of the line hidden from the camera by the surface itself are detected by
ray marching and are neither drawn nor counted as visible in the truth.

Writers: :func:`write_video` (``cv2.VideoWriter``, MJPG by default) and
:func:`write_frames` (a folder of numbered images).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

from profilometry.core.colours import laser_bgr
from profilometry.core.files import atomic_path
from profilometry.core.geometry import Camera, Plane, pixel_rays, project_points
from profilometry.synthetic._sensor import expose, jpeg_roundtrip, supersample_offsets

__all__ = [
    "LaserTruth",
    "GrainTexture",
    "LaserRenderer",
    "sheet_surface_curve",
    "render_laser_frame",
    "write_video",
    "write_frames",
    "FWHM_PER_SIGMA",
    "wedge_height",
]

FWHM_PER_SIGMA = 2.0 * np.sqrt(2.0 * np.log(2.0))

HeightFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass
class LaserTruth:
    """Ground truth of one rendered laser frame.

    Attributes
    ----------
    x, y, z : ndarray of shape (N,)
        World points (mm) of the sheet/surface intersection, in increasing x;
        ``z`` is the true height along the line.
    uv : ndarray of shape (N, 2)
        Their projections in pixels (distortion included; NaN behind the camera).
    visible : ndarray of bool, shape (N,)
        Drawn and seen: inside the image, not hidden by the surface, not in a dropout.
    blade_uv : ndarray of shape (M, 2)
        Projection of the short line on the blade face (empty when not drawn).
    sheet : Plane
        The sheet used for this frame.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    uv: np.ndarray
    visible: np.ndarray
    blade_uv: np.ndarray
    sheet: Plane

    def height_on_grid(self, x_grid, *, visible_only: bool = True) -> np.ndarray:
        """True height (mm) interpolated onto ``x_grid`` (mm), NaN where not visible."""
        xg = np.asarray(x_grid, dtype=np.float64)
        h = np.interp(xg, self.x, self.z, left=np.nan, right=np.nan)
        if visible_only:
            vis = np.interp(xg, self.x, self.visible.astype(np.float64), left=0.0, right=0.0)
            h[vis < 1.0 - 1e-9] = np.nan
        return h

    def y_at_layer(self) -> float:
        """World y (mm) where the sheet meets z = 0 at x = 0."""
        n = self.sheet.normal
        return float(self.sheet.d / n[1])


class GrainTexture:
    """Albedo of a granular surface, fixed to the rotating table.

    A random field of grain-sized blobs on a regular grid in table coordinates
    (mm, origin at the table's centre ``centre`` in world x, y), sampled with
    bilinear interpolation.

    Parameters
    ----------
    rng : numpy.random.Generator
    grain_mm : float
        Grain size (correlation length of the albedo), mm.
    contrast : float
        Standard deviation of the albedo relative to its mean (0 = uniform).
    mean : float
        Mean albedo (0..1).
    extent_mm : float
        Half-size of the textured square in table coordinates (mm).
    centre : (float, float)
        World (x, y) of the table's rotation axis, mm.
    """

    def __init__(self, rng: np.random.Generator, *, grain_mm: float = 1.0, contrast: float = 0.25, mean: float = 0.7,
                 extent_mm: float = 700.0, centre=(0.0, 0.0)):
        if not grain_mm > 0:
            raise ValueError(f"grain_mm: must be positive, got {grain_mm}")
        self.res = grain_mm / 3.0
        self.extent = float(extent_mm)
        self.centre = np.asarray(centre, dtype=np.float64).reshape(2)
        n = int(np.ceil(2 * self.extent / self.res)) + 1
        if n > 8192:
            self.res = 2 * self.extent / 8191
            n = 8192
        field = rng.standard_normal((n, n)).astype(np.float32)
        field = cv2.GaussianBlur(field, (0, 0), sigmaX=max(grain_mm / self.res / 2.0, 0.5), borderType=cv2.BORDER_REFLECT)
        field /= max(float(field.std()), 1e-12)
        self.image = np.clip(mean * (1.0 + contrast * field), 0.02, 1.0).astype(np.float32)

    def albedo(self, x: np.ndarray, y: np.ndarray, table_angle: float = 0.0) -> np.ndarray:
        """Albedo at world points ``(x, y)`` (mm, any shape) when the table has turned by ``table_angle`` rad."""
        c, s = np.cos(table_angle), np.sin(table_angle)
        dx, dy = np.asarray(x) - self.centre[0], np.asarray(y) - self.centre[1]
        tx = c * dx + s * dy  # rotate world back into table coordinates
        ty = -s * dx + c * dy
        mx = ((tx + self.extent) / self.res).astype(np.float32)
        my = ((ty + self.extent) / self.res).astype(np.float32)
        shape = mx.shape
        n = mx.size
        cols = 4096
        rows = max(-(-n // cols), 1)
        fx = np.zeros(rows * cols, np.float32)
        fy = np.zeros(rows * cols, np.float32)
        fx[:n], fy[:n] = mx.ravel(), my.ravel()
        out = cv2.remap(self.image, fx.reshape(rows, cols), fy.reshape(rows, cols), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        return out.ravel()[:n].reshape(shape).astype(np.float64)


def _sheet_y(sheet: Plane, x, z):
    n = sheet.normal
    return (sheet.d - n[0] * x - n[2] * z) / n[1]


def sheet_surface_curve(sheet: Plane, height: HeightFn, x: np.ndarray, *, z_bounds=(-1000.0, 1000.0), iterations: int = 60) -> np.ndarray:
    """Points of the intersection of the sheet with ``z = height(x, y)`` at given x.

    Parameters
    ----------
    sheet : Plane
        The laser sheet ``n . X = d`` (world mm) with ``n_y != 0``.
    height : callable
        Vectorised ``height(x, y) -> z`` in mm.
    x : ndarray of shape (N,)
        World x of the samples, mm.
    z_bounds : (float, float)
        Bracket of the bisection in z (the surface must lie inside), mm.

    Returns
    -------
    ndarray of shape (N, 3)
        World points (x, y, z) in mm.
    """
    x = np.asarray(x, dtype=np.float64)
    if abs(sheet.normal[1]) < 1e-9:
        raise ValueError("sheet: normal has no y component; a laser sheet must cross the y axis")
    if abs(sheet.normal[2]) < 1e-12:
        y = _sheet_y(sheet, x, 0.0) * np.ones_like(x)
        z = np.asarray(height(x, y), dtype=np.float64) * np.ones_like(x)
        return np.column_stack([x, y, z])
    lo = np.full_like(x, z_bounds[0])
    hi = np.full_like(x, z_bounds[1])
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        f = mid - np.asarray(height(x, _sheet_y(sheet, x, mid)), dtype=np.float64)
        pos = f > 0
        hi = np.where(pos, mid, hi)
        lo = np.where(pos, lo, mid)
    z = 0.5 * (lo + hi)
    return np.column_stack([x, _sheet_y(sheet, x, z), z])


def _occluded(centre: np.ndarray, pts: np.ndarray, height: HeightFn, samples: int = 96, eps: float = 1e-3) -> np.ndarray:
    """True where the segment from a surface point to the camera passes below the surface."""
    s = np.linspace(0.0, 1.0, samples + 1)[1:-1] ** 2  # denser near the point
    P = pts[:, None, :] + s[None, :, None] * (centre - pts)[:, None, :]
    h = np.asarray(height(P[..., 0], P[..., 1]), dtype=np.float64)
    return np.any(h > P[..., 2] + eps, axis=1)


def _polyline_distance(curves: list[np.ndarray], q: np.ndarray) -> np.ndarray:
    """Distance (px) of query points (Q, 2) to the union of polylines (each (n_i, 2))."""
    pts, seg_ok = [], []
    for c in curves:
        if len(c) == 0:
            continue
        pts.append(c)
        ok = np.ones(len(c), dtype=bool)
        ok[-1] = False  # no segment from the last point of one polyline to the next
        seg_ok.append(ok)
    if not pts:
        return np.full(len(q), np.inf)
    P = np.concatenate(pts)
    ok = np.concatenate(seg_ok)
    tree = cKDTree(P)
    dist, k = tree.query(q)
    best = dist.copy()
    for kk in (k - 1, k):  # the segments before and after the nearest vertex
        valid = (kk >= 0) & (kk < len(P) - 1)
        kk_c = np.clip(kk, 0, len(P) - 2)
        valid &= ok[kk_c]
        a, b = P[kk_c], P[kk_c + 1]
        ab = b - a
        L2 = np.einsum("ij,ij->i", ab, ab)
        t = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
        d = np.linalg.norm(q - (a + t[:, None] * ab), axis=1)
        best = np.where(valid & (d < best), d, best)
    return best


def _split_runs(mask: np.ndarray) -> list[slice]:
    """Slices of the runs of True in a 1-D boolean array."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(m))
    return [slice(a, b) for a, b in zip(edges[::2], edges[1::2])]


class LaserRenderer:
    """Render laser-line frames for one camera (pixel rays are cached).

    Parameters
    ----------
    camera : Camera
    colour : str
        Laser colour (``red``, ``green``, ``blue``, ``white``).
    stripe_fwhm_px : float
        Full width at half maximum of the stripe across the line, pixels.
    power : float
        Peak stripe radiance on a white surface, grey levels (255 = saturation).
    supersample : int
        Samples per pixel side for the stripe's box filter.
    """

    def __init__(self, camera: Camera, *, colour: str = "red", stripe_fwhm_px: float = 4.0, power: float = 180.0, supersample: int = 3):
        if not stripe_fwhm_px > 0:
            raise ValueError(f"stripe_fwhm_px: must be positive, got {stripe_fwhm_px}")
        if supersample < 1:
            raise ValueError(f"supersample: must be >= 1, got {supersample}")
        self.camera = camera
        self.colour = colour
        self.bgr = laser_bgr(colour)
        self.sigma = float(stripe_fwhm_px) / FWHM_PER_SIGMA
        self.power = float(power)
        self.supersample = int(supersample)
        W, H = camera.image_size
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        self._centre, D = pixel_rays(camera, np.column_stack([u.ravel(), v.ravel()]))
        self._rays = D.reshape(H, W, 3)

    # -- geometry ---------------------------------------------------------
    def surface_points(self, height: HeightFn, *, iterations: int = 4) -> np.ndarray:
        """World points (H, W, 3) where each pixel's ray meets the surface (fixed-point iteration)."""
        C, D = self._centre, self._rays
        dz = np.where(np.abs(D[..., 2]) > 1e-9, D[..., 2], -1e-9)
        s = (0.0 - C[2]) / dz
        for _ in range(iterations):
            P = C + s[..., None] * D
            z = np.asarray(height(P[..., 0], P[..., 1]), dtype=np.float64)
            s = (z - C[2]) / dz
        return C + s[..., None] * D

    def curve(self, sheet: Plane, height: HeightFn, *, x_range=(0.0, 400.0), step_mm: float = 0.05,
              dropouts: Sequence[tuple[float, float]] = (), blade_height: float | None = None) -> LaserTruth:
        """The true line of a frame: world points, projections and visibility."""
        x0, x1 = float(x_range[0]), float(x_range[1])
        n = max(int(np.ceil((x1 - x0) / step_mm)) + 1, 2)
        x = np.linspace(x0, x1, n)
        P = sheet_surface_curve(sheet, height, x)
        uv = project_points(self.camera, P)
        W, H = self.camera.image_size
        m = 3.0 * self.sigma
        inside = np.isfinite(uv).all(axis=1) & (uv[:, 0] > -m) & (uv[:, 0] < W - 1 + m) & (uv[:, 1] > -m) & (uv[:, 1] < H - 1 + m)
        vis = inside.copy()
        if vis.any():
            vis[vis] = ~_occluded(self._centre, P[vis], height)
        for a, b in dropouts:
            vis &= ~((x >= min(a, b)) & (x <= max(a, b)))
        blade_uv = np.empty((0, 2))
        if blade_height is not None and x0 <= 0.0 and self._centre[0] > 0:
            z0 = float(sheet_surface_curve(sheet, height, np.array([0.0]))[0, 2])
            if blade_height > z0:
                zb = np.linspace(z0, float(blade_height), max(int((blade_height - z0) / step_mm), 2))
                B = np.column_stack([np.zeros_like(zb), _sheet_y(sheet, 0.0, zb), zb])
                blade_uv = project_points(self.camera, B)
                blade_uv = blade_uv[np.isfinite(blade_uv).all(axis=1)]
        return LaserTruth(P[:, 0], P[:, 1], P[:, 2], uv, vis, blade_uv, sheet)

    def stripe(self, truth: LaserTruth) -> np.ndarray:
        """Stripe profile (H, W) in [0, 1]: box-filtered Gaussian of the distance to the visible curve."""
        W, H = self.camera.image_size
        curves = [truth.uv[sl] for sl in _split_runs(truth.visible)]
        if len(truth.blade_uv):
            curves.append(truth.blade_uv)
        out = np.zeros((H, W), dtype=np.float32)
        curves = [c for c in curves if len(c) >= 2]
        if not curves:
            return out
        reach = 4.5 * self.sigma + 1.0
        mask = np.zeros((H, W), dtype=np.uint8)
        shift = 4
        for c in curves:
            pts = np.rint(c * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(mask, [pts], False, 255, thickness=int(2 * np.ceil(reach) + 1), lineType=cv2.LINE_8, shift=shift)
        vv, uu = np.nonzero(mask)
        if len(vv) == 0:
            return out
        offs = supersample_offsets(self.supersample)
        q = (np.column_stack([uu, vv]).astype(np.float64)[:, None, :] + offs[None, :, :]).reshape(-1, 2)
        d = _polyline_distance(curves, q).reshape(len(vv), -1)
        val = np.exp(-0.5 * (d / self.sigma) ** 2).mean(axis=1)
        out[vv, uu] = val
        return out

    # -- rendering --------------------------------------------------------
    def render(
        self,
        sheet: Plane,
        height: HeightFn,
        *,
        rng: np.random.Generator | None = None,
        x_range=(0.0, 400.0),
        table_angle: float = 0.0,
        texture: GrainTexture | None = None,
        speckle_contrast: float = 0.0,
        speckle_px: float = 1.5,
        ambient: float = 0.0,
        ambient_gradient=(0.0, 0.0),
        ambient_bgr=(1.0, 1.0, 1.0),
        read_noise: float = 0.0,
        shot_noise: float = 0.0,
        dropouts: Sequence[tuple[float, float]] = (),
        blade_height: float | None = None,
        blade_albedo: float = 0.45,
        jpeg_quality: int | None = None,
        grey: bool = False,
    ) -> tuple[np.ndarray, LaserTruth]:
        """Render one frame.

        Parameters
        ----------
        sheet : Plane
            Laser sheet in world mm.
        height : callable
            Vectorised surface ``height(x, y) -> z`` (mm).
        rng : numpy.random.Generator, optional
            Needed when speckle or noise is on.
        x_range : (float, float)
            World x interval of the line that is drawn, mm.
        table_angle : float
            Rotation of the table (and its grain texture) about its centre, rad.
        texture : GrainTexture, optional
            Albedo of the grains; uniform 0.7 when None.
        speckle_contrast : float
            Standard deviation / mean of the multiplicative speckle (0 = off, 1 = fully developed).
        speckle_px : float
            Correlation length of the speckle in pixels.
        ambient : float
            Ambient radiance on a white surface at the image centre, grey levels.
        ambient_gradient : (float, float)
            Relative change of the ambient light across the image width and height.
        ambient_bgr : (float, float, float)
            Colour of the ambient light (B, G, R weights).
        read_noise, shot_noise : float
            Sensor noise (see :func:`~profilometry.synthetic._sensor.expose`).
        dropouts : sequence of (float, float)
            World x intervals (mm) where the line is missing.
        blade_height : float, optional
            Draw the line on the blade face x = 0 up to this height (mm).
        blade_albedo : float
            Albedo of the blade (x < 0).
        jpeg_quality : int, optional
            Compress the frame with JPEG at this quality.
        grey : bool
            Return a grey (H, W) frame instead of BGR (H, W, 3).

        Returns
        -------
        frame : ndarray of uint8, shape (H, W, 3) (or (H, W) when ``grey``)
        truth : LaserTruth
        """
        if (speckle_contrast or read_noise or shot_noise) and rng is None:
            raise ValueError("rng: a numpy.random.Generator is needed when speckle or noise is on")
        if not 0.0 <= speckle_contrast <= 1.0:
            raise ValueError(f"speckle_contrast: must be in [0, 1], got {speckle_contrast}")
        W, H = self.camera.image_size
        truth = self.curve(sheet, height, x_range=x_range, dropouts=dropouts, blade_height=blade_height)
        stripe = self.stripe(truth)
        need_surface = texture is not None or ambient > 0
        if need_surface:
            S = self.surface_points(height)
            if texture is not None:
                albedo = texture.albedo(S[..., 0], S[..., 1], table_angle)
            else:
                albedo = np.full((H, W), 0.7)
            albedo = np.where(S[..., 0] < 0, blade_albedo, albedo)
        else:
            albedo = np.full((H, W), 0.7)
        if speckle_contrast > 0:
            stripe = stripe * self._speckle(rng, speckle_contrast, speckle_px)
        rad = (albedo / 0.7 * self.power * stripe)[..., None] * self.bgr[None, None, :]
        if ambient > 0:
            u = (np.arange(W) / max(W - 1, 1) - 0.5)[None, :]
            v = (np.arange(H) / max(H - 1, 1) - 0.5)[:, None]
            amb = ambient * (1.0 + ambient_gradient[0] * u + ambient_gradient[1] * v) * albedo
            rad = rad + amb[..., None] * np.asarray(ambient_bgr, dtype=np.float64)[None, None, :]
        if grey:
            rad = rad @ np.array([0.114, 0.587, 0.299])
        frame = expose(rad, rng=rng, read_noise=read_noise, shot_noise=shot_noise)
        if jpeg_quality is not None:
            frame = jpeg_roundtrip(frame, jpeg_quality)
        return frame, truth

    def _speckle(self, rng: np.random.Generator, contrast: float, size_px: float) -> np.ndarray:
        W, H = self.camera.image_size
        re = rng.standard_normal((H, W)).astype(np.float32)
        im = rng.standard_normal((H, W)).astype(np.float32)
        re = cv2.GaussianBlur(re, (0, 0), sigmaX=max(size_px, 0.3), borderType=cv2.BORDER_REFLECT)
        im = cv2.GaussianBlur(im, (0, 0), sigmaX=max(size_px, 0.3), borderType=cv2.BORDER_REFLECT)
        inten = re * re + im * im
        inten /= max(float(inten.mean()), 1e-12)  # exponential, mean 1, std 1
        return ((1.0 - contrast) + contrast * inten).astype(np.float32)


def render_laser_frame(camera: Camera, sheet: Plane, height: HeightFn, *, colour: str = "red", stripe_fwhm_px: float = 4.0,
                       power: float = 180.0, supersample: int = 3, **options) -> tuple[np.ndarray, LaserTruth]:
    """One-shot :meth:`LaserRenderer.render` (build a :class:`LaserRenderer` to render many frames)."""
    r = LaserRenderer(camera, colour=colour, stripe_fwhm_px=stripe_fwhm_px, power=power, supersample=supersample)
    return r.render(sheet, height, **options)


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float, *, fourcc: str = "MJPG",
                quality: int | None = None) -> Path:
    """Write BGR uint8 frames (all the same size) to a video file, atomically.

    Parameters
    ----------
    path : path-like
        Output file (``.avi`` for MJPG).
    frames : iterable of ndarray of shape (H, W, 3), uint8
    fps : float
        Frame rate stored in the file.
    fourcc : str
        Four-character codec code understood by ``cv2.VideoWriter``.
    quality : int, optional
        JPEG quality (0-100) of an MJPG file; uses OpenCV's own MJPEG encoder,
        whose quality can be set (FFmpeg's default otherwise).

    Returns
    -------
    pathlib.Path
    """
    if not fps > 0:
        raise ValueError(f"fps: must be positive, got {fps}")
    if len(fourcc) != 4:
        raise ValueError(f"fourcc: must have 4 characters, got {fourcc!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the container is chosen from the extension, so the temporary name keeps it
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.part{path.suffix}")
    try:
        writer = None
        count = 0
        try:
            for f in frames:
                f = np.asarray(f)
                if f.ndim == 2:
                    f = cv2.cvtColor(f, cv2.COLOR_GRAY2BGR)
                if writer is None:
                    size = (f.shape[1], f.shape[0])
                    if quality is not None and fourcc == "MJPG":
                        writer = cv2.VideoWriter(str(tmp), cv2.CAP_OPENCV_MJPEG, cv2.VideoWriter_fourcc(*fourcc), float(fps), size)
                    else:
                        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*fourcc), float(fps), size)
                    if not writer.isOpened():
                        raise OSError(f"{path}: cv2.VideoWriter could not open the file with codec {fourcc!r}")
                    if quality is not None and not writer.set(cv2.VIDEOWRITER_PROP_QUALITY, float(quality)):
                        raise ValueError(f"quality: codec {fourcc!r} does not take a quality setting")
                elif (f.shape[1], f.shape[0]) != size:
                    raise ValueError(f"frames: frame {count} is {f.shape[1]}x{f.shape[0]}, expected {size[0]}x{size[1]}")
                writer.write(np.ascontiguousarray(f, dtype=np.uint8))
                count += 1
        finally:
            if writer is not None:
                writer.release()
        if count == 0:
            raise ValueError("frames: no frames to write")
        os.replace(tmp, path)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise
    return path


def write_frames(folder: str | os.PathLike, frames: Iterable[np.ndarray], *, pattern: str = "frame_{:05d}.png") -> list[Path]:
    """Write frames as numbered images into ``folder`` (each file written atomically)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i, f in enumerate(frames):
        p = folder / pattern.format(i)
        ok, buf = cv2.imencode(p.suffix, np.asarray(f))
        if not ok:
            raise OSError(f"{p}: cv2.imencode failed")
        with atomic_path(p) as tmp:
            tmp.write_bytes(buf.tobytes())
        out.append(p)
    return out


def wedge_height(H: float = 40.0, mu: float = 0.6, *, front_radius: float = 0.0, blade: bool = True) -> HeightFn:
    """A simple dune for tests: ``h = max(0, H - mu x)`` with an optionally rounded front.

    Parameters
    ----------
    H : float
        Depth at the blade (mm).
    mu : float
        Slope (dimensionless); the toe is at ``x = H / mu``.
    front_radius : float
        Width (mm) of the smooth transition at the toe (0: a sharp kink).
    blade : bool
        Zero height behind the blade (x < 0).

    Returns
    -------
    callable ``height(x, y) -> z`` (mm), vectorised
    """

    def height(x, y):
        x = np.asarray(x, dtype=np.float64)
        base = H - mu * x
        if front_radius > 0:
            r = float(front_radius)
            z = r * np.logaddexp(0.0, base / r)  # smooth max(base, 0), within r log 2 of it at the toe
        else:
            z = np.maximum(base, 0.0)
        if blade:
            z = np.where(x >= 0, z, 0.0)
        return z * np.ones_like(np.asarray(y, dtype=np.float64))

    return height
