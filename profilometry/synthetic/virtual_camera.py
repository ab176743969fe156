"""A virtual camera: a ``cv2.VideoCapture``-like source that films the virtual rig in real time.

:class:`VirtualCamera` delivers frames paced at its frame rate, like a camera:
frame ``k`` is exposed at ``t0 + k / fps`` (``t0`` the first ``read()``) into a
ring of ``buffer_frames`` driver buffers; ``read()`` returns the oldest buffered
frame (waiting for the next exposure if none is buffered), and a frame exposed
while every buffer is full is dropped, as a V4L2 driver drops frames when the
application falls behind.  ``get(cv2.CAP_PROP_POS_MSEC)`` is the exposure time of
the frame last read (ms since the first exposure), so a recorder sees drops as
gaps in the timestamps; :attr:`VirtualCamera.dropped_slots` lists them for tests.

Frames come from a ``render(k) -> uint8 image`` callable.  Rendering a laser
frame takes longer than a frame period on a small machine, so a background
thread renders ahead, and ``prerender`` frames are rendered before the clock
starts (all of them for a recording of known length), so that the camera keeps
its rate and any drop is the consumer's.  Frames whose render was not ready
when the consumer wanted them are counted in :attr:`VirtualCamera.render_waits`.

Scenes: :class:`DuneScene` (the default: a :class:`~profilometry.synthetic.dune.DuneModel`
cut by a laser sheet at ``y0`` and rendered by
:class:`~profilometry.synthetic.laser.LaserRenderer`, with its true rig and truth)
and :func:`bars_pattern` (a cheap test pattern whose frames carry their index).
:func:`open_virtual` builds a camera from ``--camera virtual:key=value,...`` and
an optional JSON file.
"""

from __future__ import annotations

import collections
import json
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from profilometry.core.colours import laser_bgr
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.geometry import Camera, Plane, look_at_pose
from profilometry.core.rig import Rig
from profilometry.io.imagecheck import MAX_IMAGE_PIXELS
from profilometry.synthetic.dune import DuneModel
from profilometry.synthetic.laser import GrainTexture, LaserRenderer

__all__ = ["VirtualCamera", "DuneScene", "bars_pattern", "bars_index", "open_virtual", "DEFAULTS"]

#: Options of ``virtual:...`` / ``--virtual-config`` and their defaults.
DEFAULTS: dict = {
    "fps": 25.0,
    "frames": None,  # None: endless
    "width": 640,
    "height": 480,
    "seed": 0,
    "buffer": 4,  # driver buffers
    "prerender": "auto",  # "auto" = every frame when frames is known, else 2 s
    "pattern": "dune",  # "dune" or "bars"
    "t_start_s": -1.0,  # dune time of frame 0 (t = 0: the pile touches the blade; a second of flat layer first)
    "laser_colour": "red",
    "stripe_fwhm_px": 4.0,
    "power": 150.0,
    "supersample": 1,
    "speckle": 0.5,
    "speckle_px": 1.5,
    "read_noise": 2.0,
    "shot_noise": 0.0,
    "ambient": 0.0,
    "texture": False,
    "jpeg_quality": None,
    "x_max_mm": 300.0,
    "sheet_y_mm": None,  # default: the dune's y0 (= r0)
    "focal_px": None,  # default: 1000 px at 640 wide, scaled with the width
    "camera_centre_mm": None,  # default: [90, y0 - 330, 330]
    "camera_target_mm": None,  # default: [85, y0, 20]
    "dist_coeffs": [-0.05, 0.01, 0.0, 0.0, 0.0],
    # DuneModel keyword arguments.  The table turns at 0.2 rad/s, four times the paper's
    # typical 0.05 rad/s, so that the rapid adjustment (T_i = R0 / (r0 Omega) = 2.2 s) and a
    # whole quasi-steady master-curve window fit in a 20 s recording.
    "dune": {"omega_rad_s": 0.2},
}


class VirtualCamera:
    """A paced, buffered frame source with the ``cv2.VideoCapture`` interface.

    Parameters
    ----------
    render : callable
        ``render(k) -> ndarray`` (uint8, (H, W) or (H, W, 3)): frame ``k``.
        Called from a background thread, in increasing ``k``.
    fps : float
        Frame rate, frames per second.
    n_frames : int, optional
        Length of the stream (``read()`` then returns ``(False, None)``); endless if None.
    size : tuple of int
        ``(width, height)`` reported by ``get``.
    buffer_frames : int
        Driver buffers: frames exposed while all are full are dropped.
    prerender : int
        Frames rendered before the clock starts (at the first ``read()``).
    ahead : int, optional
        Frames the render thread may keep ahead of the consumer (memory bound);
        default ``max(prerender, 2 * fps)``.
    clock, sleep : callable
        Monotonic clock (s) and sleep, for tests.
    settings : dict, optional
        Extra settings reported by :meth:`settings`.
    rig : Rig, optional
        The true rig of the scene.
    truth : dict, optional
        The scene's truth (JSON-ready).
    metadata : dict, optional
        Experiment metadata of the scene (``[experiment]`` keys).
    """

    def __init__(
        self,
        render: Callable[[int], np.ndarray],
        *,
        fps: float = 25.0,
        n_frames: int | None = None,
        size: tuple[int, int] = (640, 480),
        buffer_frames: int = 4,
        prerender: int = 0,
        ahead: int | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        settings: dict | None = None,
        rig=None,
        truth: dict | None = None,
        metadata: dict | None = None,
        on_prerender: Callable[[int, int], None] | None = None,
    ):
        if not fps > 0:
            raise ValueError(f"fps: must be positive, got {fps}")
        if n_frames is not None and n_frames < 1:
            raise ValueError(f"n_frames: must be positive, got {n_frames}")
        if buffer_frames < 1:
            raise ValueError(f"buffer_frames: must be at least 1, got {buffer_frames}")
        self._render = render
        self.fps = float(fps)
        self.n_frames = None if n_frames is None else int(n_frames)
        self.size = (int(size[0]), int(size[1]))
        self.buffer_frames = int(buffer_frames)
        self.prerender = int(min(prerender, n_frames) if n_frames is not None else prerender)
        self.ahead = int(ahead if ahead is not None else max(self.prerender, 2 * math.ceil(fps), 1))
        self._clock = clock
        self._sleep = sleep
        self._settings = dict(settings or {})
        self.rig = rig
        self.truth = truth
        self.metadata = dict(metadata or {})
        self._on_prerender = on_prerender
        # delivery state
        self._t0: float | None = None
        self._next_exposure = 0  # next slot to be exposed
        self._queue: collections.deque = collections.deque()  # exposed, buffered slots
        self._last_slot = -1
        self.dropped_slots: list[int] = []
        self.render_waits = 0
        # render thread
        self._frames: dict[int, np.ndarray] = {}
        self._rendered = 0  # slots 0 .. _rendered-1 rendered (or skipped)
        self._consumed = -1  # last slot handed out
        self._error: BaseException | None = None
        self._stop = False
        self._cv = threading.Condition()
        self._opened = True
        self._thread = threading.Thread(target=self._produce, name="virtual-camera", daemon=True)
        self._thread.start()

    # -- render thread ----------------------------------------------------
    def _produce(self):
        k = 0
        while True:
            with self._cv:
                while not self._stop and (k - self._consumed > self.ahead):
                    self._cv.wait()
                if self._stop or (self.n_frames is not None and k >= self.n_frames):
                    return
                k = max(k, self._consumed + 1)
            try:
                frame = np.ascontiguousarray(self._render(k))
            except BaseException as exc:  # noqa: BLE001 - handed to the consumer
                with self._cv:
                    self._error = exc
                    self._cv.notify_all()
                return
            with self._cv:
                self._frames[k] = frame
                self._rendered = k + 1
                self._cv.notify_all()
            if self._on_prerender is not None and k < self.prerender:
                self._on_prerender(k + 1, self.prerender)
            k += 1

    def _wait_rendered(self, k: int) -> np.ndarray:
        with self._cv:
            if k not in self._frames and self._error is None:
                self.render_waits += 1
            while k not in self._frames and self._error is None and not self._stop:
                self._cv.wait(timeout=1.0)
            if self._error is not None:
                raise RuntimeError(f"virtual camera: rendering frame {k} failed ({self._error})") from self._error
            frame = self._frames.pop(k, None)
            for old in [j for j in self._frames if j < k]:
                del self._frames[old]
            self._consumed = k
            self._cv.notify_all()
        return frame

    # -- VideoCapture interface ---------------------------------------------
    def isOpened(self) -> bool:  # noqa: N802 - OpenCV's name
        return self._opened

    def getBackendName(self) -> str:  # noqa: N802 - OpenCV's name
        return "virtual"

    def _exposure_time(self, k: int) -> float:
        return self._t0 + k / self.fps

    def _expose_until(self, now: float) -> None:
        """Expose every slot up to ``now`` into the buffers (or drop it when they are full)."""
        while self.n_frames is None or self._next_exposure < self.n_frames:
            k = self._next_exposure
            if self._exposure_time(k) > now:
                break
            if len(self._queue) < self.buffer_frames:
                self._queue.append(k)
            else:
                self.dropped_slots.append(k)
            self._next_exposure += 1

    def read(self, image=None):
        """The next frame: ``(True, frame)``, or ``(False, None)`` at the end or after :meth:`release`."""
        if not self._opened:
            return False, None
        if self._t0 is None:
            with self._cv:  # the clock starts once the prerendered frames are ready
                while self._rendered < self.prerender and self._error is None and not self._stop:
                    self._cv.wait(timeout=1.0)
                if self._error is not None:
                    raise RuntimeError(f"virtual camera: rendering failed ({self._error})") from self._error
            self._t0 = self._clock()
        self._expose_until(self._clock())
        if not self._queue:
            if self.n_frames is not None and self._next_exposure >= self.n_frames:
                return False, None
            wait = self._exposure_time(self._next_exposure) - self._clock()
            if wait > 0:
                self._sleep(wait)
            self._expose_until(max(self._clock(), self._exposure_time(self._next_exposure)))
        k = self._queue.popleft()
        frame = self._wait_rendered(k)
        self._last_slot = k
        if frame is None:  # released meanwhile
            return False, None
        return True, frame

    def grab(self) -> bool:
        ok, _ = self.read()
        return ok

    def get(self, prop: int) -> float:
        """Properties as OpenCV reports them (-1 for unsupported ones)."""
        if prop == cv2.CAP_PROP_POS_MSEC:
            return 1e3 * self._last_slot / self.fps if self._last_slot >= 0 else 0.0
        if prop == cv2.CAP_PROP_POS_FRAMES:
            return float(self._last_slot + 1)
        if prop == cv2.CAP_PROP_FPS:
            return self.fps
        if prop == cv2.CAP_PROP_FRAME_WIDTH:
            return float(self.size[0])
        if prop == cv2.CAP_PROP_FRAME_HEIGHT:
            return float(self.size[1])
        if prop == cv2.CAP_PROP_FRAME_COUNT:
            return float(self.n_frames) if self.n_frames is not None else -1.0
        if prop == cv2.CAP_PROP_BUFFERSIZE:
            return float(self.buffer_frames)
        return -1.0

    def set(self, prop: int, value: float) -> bool:
        """Settings are fixed when the virtual camera is built: always False."""
        return False

    def settings(self) -> dict:
        """What the virtual camera reports beyond OpenCV's properties."""
        return {
            "virtual": True,
            "buffer_frames": self.buffer_frames,
            "prerender": self.prerender,
            **self._settings,
        }

    def stats(self) -> dict:
        """Counters of the stream so far: frames the camera dropped, reads that waited for a render."""
        return {"camera_dropped": len(self.dropped_slots), "render_waits": self.render_waits}

    def release(self) -> None:
        with self._cv:
            self._stop = True
            self._opened = False
            self._cv.notify_all()
        self._thread.join(timeout=30)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    def __del__(self):  # pragma: no cover - best effort
        try:
            with self._cv:
                self._stop = True
                self._cv.notify_all()
        except Exception:  # noqa: BLE001
            pass


# ---------------------------------------------------------------------------
# Scenes
# ---------------------------------------------------------------------------


def bars_pattern(width: int, height: int, *, colour: str = "red") -> Callable[[int], np.ndarray]:
    """A cheap test pattern: a bright bar moving down the frame; pixel (0, 0..3) holds ``k``.

    Returns
    -------
    callable
        ``render(k) -> ndarray`` of uint8, shape (height, width, 3).
    """

    bgr = (laser_bgr(colour) * 230).astype(np.uint8)

    def render(k: int) -> np.ndarray:
        img = np.full((height, width, 3), 20, np.uint8)
        row = (3 * k) % max(height - 4, 1) + 2
        img[row - 2 : row + 2, :] = bgr
        img[0, 0:4, 0] = np.frombuffer(np.uint32(k).tobytes(), np.uint8)
        return img

    return render


def bars_index(frame: np.ndarray) -> int:
    """The frame index stored by :func:`bars_pattern`."""
    return int(np.frombuffer(np.ascontiguousarray(frame[0, 0:4, 0]).tobytes(), np.uint32)[0])


class DuneScene:
    """Frames of a synthetic bulldozing experiment seen by a camera across a laser sheet.

    The sheet is the plane y = ``sheet_y_mm`` (perpendicular profiles at the
    pile's ``y0``); frame ``k`` shows the dune at time ``t_start_s + k / fps``
    (s after the pile touches the blade) with the table turned by ``Omega t``.
    Each frame's speckle and noise come from ``numpy.random.default_rng([seed, k])``,
    so a frame is the same whichever frames were dropped.

    Parameters
    ----------
    config : dict
        The options of :data:`DEFAULTS` (missing ones take the defaults).
    """

    def __init__(self, config: dict):

        c = {**DEFAULTS, **config}
        c["dune"] = {**DEFAULTS["dune"], **dict(config.get("dune") or {})}
        self.config = c
        W, H = int(c["width"]), int(c["height"])
        try:
            self.dune = DuneModel(**dict(c["dune"] or {}))
        except (TypeError, ValueError) as exc:
            raise InputError(f"virtual camera: bad dune option ({exc})") from None
        y0 = self.dune.y0_mm
        ys = float(c["sheet_y_mm"]) if c["sheet_y_mm"] is not None else y0
        f = float(c["focal_px"]) if c["focal_px"] is not None else 1000.0 * W / 640.0
        K = [[f, 0.0, (W - 1) / 2.0], [0.0, f, (H - 1) / 2.0], [0.0, 0.0, 1.0]]
        centre = c["camera_centre_mm"] or [90.0, ys - 330.0, 330.0]
        target = c["camera_target_mm"] or [85.0, ys, 20.0]
        rvec, tvec = look_at_pose(centre, target)
        self.camera = Camera(K, c["dist_coeffs"], rvec, tvec, (W, H))
        self.sheet = Plane([0.0, 1.0, 0.0], ys)
        self.rig = Rig(self.camera, self.sheet, str(c["laser_colour"]), quality={"virtual": "truth"}, extra={"virtual_truth": True})
        self.renderer = LaserRenderer(self.camera, colour=str(c["laser_colour"]), stripe_fwhm_px=float(c["stripe_fwhm_px"]), power=float(c["power"]), supersample=int(c["supersample"]))
        self.fps = float(c["fps"])
        self.t_start = float(c["t_start_s"])
        self.seed = int(c["seed"])
        self.texture = GrainTexture(np.random.default_rng([self.seed, 1 << 30]), extent_mm=y0 + 400.0) if c["texture"] else None

    def time_of(self, k: int) -> float:
        """Dune time (s after the pile touches the blade) of frame ``k``."""
        return self.t_start + k / self.fps

    def __call__(self, k: int) -> np.ndarray:
        c = self.config
        t = self.time_of(k)
        rng = np.random.default_rng([self.seed, int(k)])
        frame, _ = self.renderer.render(
            self.sheet,
            self.dune.surface(t),
            rng=rng,
            x_range=(0.0, float(c["x_max_mm"])),
            table_angle=self.dune.omega_rad_s * t,
            texture=self.texture,
            speckle_contrast=float(c["speckle"]),
            speckle_px=float(c["speckle_px"]),
            ambient=float(c["ambient"]),
            read_noise=float(c["read_noise"]),
            shot_noise=float(c["shot_noise"]),
            jpeg_quality=None if c["jpeg_quality"] is None else int(c["jpeg_quality"]),
        )
        return frame

    def metadata(self) -> dict:
        """``[experiment]`` values of the scene (t0_s: video time of the collision)."""
        d = self.dune
        return {
            "material": d.material,
            "mass_g": d.mass_g,
            "r0_mm": d.r0_mm,
            "omega_rad_s": d.omega_rad_s,
            "delta_mm": float(d.delta_mm),
            "y0_mm": d.y0_mm,
            "t0_s": 0.0 - self.t_start,
        }

    def truth(self) -> dict:
        """The dune's truth, the sheet and the frame timing (JSON-ready)."""
        return {
            "dune": self.dune.to_dict(),
            "sheet": {"normal": self.sheet.normal.tolist(), "d": float(self.sheet.d)},
            "t_start_s": self.t_start,
            "fps": self.fps,
            "virtual_config": {k: v for k, v in self.config.items()},
        }


# ---------------------------------------------------------------------------
# virtual:key=value,... -> VirtualCamera
# ---------------------------------------------------------------------------


def _parse_value(text: str):
    t = text.strip()
    low = t.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null", ""):
        return None
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        return t


def _dune_keys() -> set[str]:

    return {f.name for f in fields(DuneModel) if not f.name.startswith("_")}


def parse_virtual_options(options: str) -> dict:
    """``"fps=25,frames=50,material=sand"`` -> config dict (dune keys go under ``"dune"``).

    Raises :class:`ParameterError` naming ``options``.
    """
    out: dict = {}
    dune: dict = {}
    dkeys = None
    for part in filter(None, (p.strip() for p in options.split(","))):
        if "=" not in part:
            raise ParameterError("options", f"expected key=value, got {part!r}")
        k, v = (s.strip() for s in part.split("=", 1))
        if k in DEFAULTS:
            out[k] = _parse_value(v)
            continue
        if dkeys is None:
            dkeys = _dune_keys()
        if k in dkeys:
            dune[k] = _parse_value(v) if k != "material" else v
            continue
        raise ParameterError("options", f"unknown option {k!r} (known: {', '.join(sorted(set(DEFAULTS) | dkeys))})")
    if dune:
        out["dune"] = dune
    return out


def load_virtual_config(path: str | os.PathLike) -> dict:
    """Read a virtual camera's JSON configuration (keys of :data:`DEFAULTS`, ``dune`` a table); errors name the file."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: virtual camera configuration not found")
    try:
        data = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"{p}: expected a JSON object (a virtual camera configuration)")
    unknown = sorted(set(data) - set(DEFAULTS))
    if unknown:
        raise InputError(f"{p}: unknown key(s) {', '.join(unknown)} (known: {', '.join(DEFAULTS)})")
    return data


def open_virtual(options: str = "", *, config: str | os.PathLike | dict | None = None, overrides: dict | None = None, quiet: bool = True) -> VirtualCamera:
    """Build a :class:`VirtualCamera` from ``virtual:`` options over an optional JSON config.

    Precedence: ``overrides`` (e.g. a frame rate given apart) > ``options`` > ``config`` > :data:`DEFAULTS`.
    A bad value is a :class:`ParameterError` naming ``options`` (wherever it was set).
    """
    base = dict(config) if isinstance(config, dict) else (load_virtual_config(config) if config is not None else {})
    opts = parse_virtual_options(options)
    c = {**DEFAULTS, **base, **opts, **(overrides or {})}
    c["dune"] = {**DEFAULTS["dune"], **dict(base.get("dune") or {}), **dict(opts.get("dune") or {})}
    try:
        fps = float(c["fps"])
        W, H = int(c["width"]), int(c["height"])
        frames = None if c["frames"] is None else int(c["frames"])
        buffer = int(c["buffer"])
    except (TypeError, ValueError) as exc:
        raise ParameterError("options", f"bad option value ({exc})") from None
    if not fps > 0 or W < 16 or H < 16 or (frames is not None and frames < 1) or buffer < 1:
        raise ParameterError("options", "need fps > 0, width and height >= 16, frames >= 1, buffer >= 1")
    if W * H > MAX_IMAGE_PIXELS:  # checked before anything is rendered (a 100000 x 100000 frame is 75 GB of floats)
        raise ParameterError("width", f"a {W} x {H} frame ({W * H:.3g} pixels) is more than the {MAX_IMAGE_PIXELS:.3g} "
                                      "pixels a frame may have")
    pre = c["prerender"]
    if pre == "auto" or pre is None:
        pre = frames if frames is not None else int(2 * fps)
    elif pre == "all":
        if frames is None:
            raise ParameterError("options", "prerender=all needs frames=N (or a duration)")
        pre = frames
    try:
        pre = int(pre)
    except (TypeError, ValueError):
        raise ParameterError("options", f"prerender must be auto, all or a frame count, got {c['prerender']!r}") from None
    pattern = c["pattern"]
    on_pre = None
    if not quiet and pre > 0:
        on_pre = _prerender_reporter(pre)
    common = dict(fps=fps, n_frames=frames, size=(W, H), buffer_frames=buffer, prerender=pre, on_prerender=on_pre)
    if pattern == "bars":
        return VirtualCamera(bars_pattern(W, H, colour=str(c["laser_colour"])), settings={"pattern": "bars"}, **common)
    if pattern != "dune":
        raise ParameterError("options", f"pattern must be dune or bars, got {pattern!r}")
    scene = DuneScene(c)
    settings = {"pattern": "dune", "t_start_s": scene.t_start, "seed": scene.seed, "laser_colour": str(c["laser_colour"])}
    return VirtualCamera(scene, settings=settings, rig=scene.rig, truth=scene.truth(), metadata=scene.metadata(), **common)


def _prerender_reporter(total: int) -> Callable[[int, int], None]:


    bar = tqdm(total=total, desc="virtual camera: rendering", unit="frame", file=sys.stderr, leave=False, dynamic_ncols=True)
    state = {"n": 0}

    def report(done: int, _total: int) -> None:
        bar.update(done - state["n"])
        state["n"] = done
        if done >= total:
            bar.close()

    return report
