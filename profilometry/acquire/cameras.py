"""Cameras and frame sources of a recording: open ``--camera SPEC``, read its settings, yield its frames.

``SPEC`` is a device index, a video file, a stream URL, ``virtual:...``
(the virtual rig, :mod:`profilometry.synthetic.virtual_camera`) or
``pylon:...`` (a machine-vision camera through Basler's pylon SDK,
:mod:`~profilometry.acquire.pylon_camera`).

Every source is a :class:`Camera`, the one interface the recorder uses:
``frames()`` yields :class:`Captured` frames (the image, the host's time, the
camera's time and, for a machine-vision camera, its frame id and clock ticks),
``settings()`` what it reports, ``features()`` every feature it has,
``stats()`` its counters and ``release()``.  :class:`OpenCvCamera` wraps
anything with OpenCV's ``read()``/``get(prop)`` (``cv2.VideoCapture``, the
virtual camera); :func:`open_camera` opens a ``SPEC`` as a :class:`Camera`.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from profilometry.acquire import pylon_camera
from profilometry.core.errors import ParameterError
from profilometry.synthetic.virtual_camera import DEFAULTS, load_virtual_config, open_virtual, parse_virtual_options

__all__ = ["Captured", "Camera", "OpenCvCamera", "PylonCamera", "as_camera", "captured_frames", "camera_settings", "opencv_settings", "open_camera",
           "source_kind", "virtual_fps"]


class Captured(NamedTuple):
    """One frame as the camera delivered it: the image, the host's monotonic time (s) when it arrived, the camera's
    own time (s: ``CAP_PROP_POS_MSEC``, or a machine-vision camera's clock; NaN where it reports none), and a
    machine-vision camera's frame (block) id and timestamp in device ticks (-1 where there are none)."""

    image: np.ndarray
    t_host: float
    t_camera: float
    block_id: int = -1
    device_timestamp: int = -1


class Camera:
    """The interface of a recording's source (what :func:`~profilometry.acquire.recorder.record` uses).

    Attributes
    ----------
    kind : str
        ``device, file, url, virtual`` or ``pylon``.
    frame_ids : bool
        The frames carry the camera's frame ids (drops are counted from their gaps).
    free_running : bool
        The camera exposes at its own rate (False under a hardware trigger:
        gaps in time are then not drops).
    end_is_normal : bool
        The source ending ends the recording normally (files, a finite virtual
        camera); for a camera it means the camera was lost.
    rig, truth, metadata, n_frames
        What a virtual camera knows of its scene (None otherwise).
    """

    kind = "device"
    frame_ids = False
    free_running = True
    end_is_normal = False
    rig = None
    truth = None
    metadata = None
    n_frames = None

    def frames(self, *, clock: Callable[[], float] = time.monotonic) -> Iterator[Captured]:
        """The frames until the source ends."""
        raise NotImplementedError

    def settings(self) -> dict:
        """What the camera reports about itself (``camera.json`` ``reported``; ``width``, ``height``, ``fps`` where known)."""
        return {}

    def features(self) -> dict:
        """Every readable feature, by name (``camera.json`` ``features``); empty where the camera has no feature tree."""
        return {}

    def requested_features(self) -> dict:
        """The features set on the command line, as read back from the camera."""
        return {}

    def stats(self) -> dict:
        """Counters for the ``[acquisition]`` table (e.g. frames the camera dropped)."""
        return {}

    def release(self) -> None:
        """Close the camera."""


class OpenCvCamera(Camera):
    """A :class:`Camera` over anything with OpenCV's ``read() -> (ok, frame)`` and ``get(prop)``.

    Parameters
    ----------
    cap : object
        ``cv2.VideoCapture``, the virtual camera or a test source.
    kind : str
        What ``SPEC`` named (:func:`source_kind`).
    """

    def __init__(self, cap, kind: str = "device"):
        self.cap = cap
        self.kind = kind
        self.end_is_normal = kind in ("file", "virtual")
        for name in ("rig", "truth", "metadata", "n_frames"):
            setattr(self, name, getattr(cap, name, None))

    def frames(self, *, clock: Callable[[], float] = time.monotonic) -> Iterator[Captured]:
        return captured_frames(self.cap, clock=clock)

    def settings(self) -> dict:
        return opencv_settings(self.cap)

    def stats(self) -> dict:
        stats = getattr(self.cap, "stats", None)
        return dict(stats()) if callable(stats) else {}

    def release(self) -> None:
        self.cap.release()


class PylonCamera(Camera):
    """A machine-vision camera through Basler's pylon SDK (:class:`~profilometry.acquire.pylon_camera.PylonDevice`).

    Its frames carry the camera's block ids and device timestamps; it runs
    free or under a trigger (``free_running`` False under a hardware trigger).
    """

    kind = "pylon"
    frame_ids = True

    def __init__(self, device: pylon_camera.PylonDevice):
        self.device = device
        self.free_running = device.free_running
        self._grabbing = None

    def frames(self, *, clock: Callable[[], float] = time.monotonic) -> Iterator[Captured]:
        self._grabbing = self.device.grab(clock=clock)
        for image, t_host, t_cam, block_id, ticks in self._grabbing:
            yield Captured(image, t_host, t_cam, block_id, ticks)

    def settings(self) -> dict:
        return self.device.settings()

    def features(self) -> dict:
        return self.device.features()

    def requested_features(self) -> dict:
        return dict(self.device.requested)

    def stats(self) -> dict:
        return self.device.stats()

    def release(self) -> None:
        if self._grabbing is not None:  # stop the grab (and its trigger thread) before the camera closes
            with contextlib.suppress(Exception):
                self._grabbing.close()
        self.device.release()


def as_camera(source, kind: str = "device") -> Camera:
    """``source`` as a :class:`Camera` (an OpenCV-like source is wrapped in :class:`OpenCvCamera`)."""
    return source if isinstance(source, Camera) else OpenCvCamera(source, kind)


def captured_frames(cap, *, clock: Callable[[], float] = time.monotonic) -> Iterator[Captured]:
    """The frames of ``cap`` (anything with ``read() -> (ok, frame)`` and ``get(prop)``) until ``read()`` fails."""
    while True:
        ok, frame = cap.read()
        now = clock()
        if not ok or frame is None:
            return
        try:
            cam = float(cap.get(cv2.CAP_PROP_POS_MSEC)) / 1e3
        except Exception:  # noqa: BLE001 - a backend without timestamps
            cam = float("nan")
        yield Captured(frame, now, cam)


_PROPS = {
    "width": "CAP_PROP_FRAME_WIDTH",
    "height": "CAP_PROP_FRAME_HEIGHT",
    "fps": "CAP_PROP_FPS",
    "fourcc": "CAP_PROP_FOURCC",
    "format": "CAP_PROP_FORMAT",
    "frame_count": "CAP_PROP_FRAME_COUNT",
    "brightness": "CAP_PROP_BRIGHTNESS",
    "contrast": "CAP_PROP_CONTRAST",
    "saturation": "CAP_PROP_SATURATION",
    "hue": "CAP_PROP_HUE",
    "gain": "CAP_PROP_GAIN",
    "exposure": "CAP_PROP_EXPOSURE",
    "auto_exposure": "CAP_PROP_AUTO_EXPOSURE",
    "gamma": "CAP_PROP_GAMMA",
    "white_balance_blue_u": "CAP_PROP_WHITE_BALANCE_BLUE_U",
    "white_balance_red_v": "CAP_PROP_WHITE_BALANCE_RED_V",
    "auto_wb": "CAP_PROP_AUTO_WB",
    "sharpness": "CAP_PROP_SHARPNESS",
    "focus": "CAP_PROP_FOCUS",
    "autofocus": "CAP_PROP_AUTOFOCUS",
    "zoom": "CAP_PROP_ZOOM",
    "buffer_size": "CAP_PROP_BUFFERSIZE",
    "convert_rgb": "CAP_PROP_CONVERT_RGB",
}


def camera_settings(camera) -> dict:
    """What a camera (a :class:`Camera` or an OpenCV-like source) reports about itself."""
    return as_camera(camera).settings()


def opencv_settings(cap) -> dict:
    """What a VideoCapture-like source reports about itself (unsupported properties left out)."""
    out: dict = {}
    with contextlib.suppress(Exception):
        out["backend"] = str(cap.getBackendName())
    for name, prop in _PROPS.items():
        pid = getattr(cv2, prop, None)
        if pid is None:
            continue
        try:
            v = float(cap.get(pid))
        except Exception:  # noqa: BLE001 - a backend that throws on a property just lacks it
            continue
        if not math.isfinite(v) or v == -1:
            continue
        if name == "fourcc":
            code = int(v)
            text = "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4))
            out[name] = text if code and text.isprintable() else code
        elif name in ("width", "height", "frame_count", "format", "buffer_size") or v == int(v):
            out[name] = int(v) if name != "fps" else v
        else:
            out[name] = v
    extra = getattr(cap, "settings", None)
    if callable(extra):
        out.update(extra())
    return out


def source_kind(spec: str) -> str:
    """``"device"``, ``"file"``, ``"url"``, ``"virtual"`` or ``"pylon"``: what ``--camera SPEC`` names."""
    s = spec.strip()
    if s.startswith("virtual:") or s == "virtual":
        return "virtual"
    if s.startswith("pylon:") or s == "pylon":
        return "pylon"
    if re.fullmatch(r"\d+", s):
        return "device"
    if "://" in s:
        return "url"
    return "file"


def open_camera(
    spec: str,
    *,
    fps: float | None = None,
    width: int | None = None,
    height: int | None = None,
    virtual_config: str | os.PathLike | None = None,
    virtual_frames: int | None = None,
    features: Sequence[tuple[str, str]] = (),
    trigger: str = "free",
    quiet: bool = True,
) -> tuple[Camera, str]:
    """Open ``--camera SPEC``; returns ``(camera, kind)``.

    ``SPEC`` is a device index (``"0"``), a video file, a stream URL,
    ``virtual:[key=value,...]`` for :class:`~profilometry.synthetic.virtual_camera.VirtualCamera`
    (options merged over ``virtual_config``, a JSON file), or ``pylon:emulation``,
    ``pylon:SERIAL`` or ``pylon:`` (the first Basler camera found) for
    :class:`~profilometry.acquire.pylon_camera.PylonCamera`.  ``kind`` is one of
    ``device, file, url, virtual, pylon``.  Requested ``fps``/``width``/``height`` are
    set on devices, machine-vision cameras and the virtual camera (a camera may ignore them: its
    reported settings are what :meth:`Camera.settings` records).
    ``virtual_frames`` is the virtual camera's stream length when its options
    do not give ``frames`` (the recorder's limit, so that it can prerender).
    ``features`` (GenICam ``(name, value)`` pairs, set in order) and ``trigger``
    (``free``, ``software`` or a line such as ``Line1``) are for machine-vision cameras only.

    Raises
    ------
    ParameterError
        ``camera``: it cannot be opened; ``feature``, ``trigger``: a bad feature or trigger.
    """
    kind = source_kind(spec)
    if kind == "pylon":
        serial = spec.split(":", 1)[1].strip() if ":" in spec else ""
        return PylonCamera(pylon_camera.open_pylon(serial, features=features, fps=fps, width=width, height=height, trigger=trigger)), kind
    if features:
        raise ParameterError("feature", f"GenICam features are set on machine-vision cameras (pylon:...), not on {spec}")
    if trigger != "free":
        raise ParameterError("trigger", f"a trigger is set on machine-vision cameras (pylon:...), not on {spec}")
    if kind == "virtual":
        opts = spec.split(":", 1)[1] if ":" in spec else ""
        overrides = {}
        if fps is not None:
            overrides["fps"] = fps
        if width is not None:
            overrides["width"] = width
        if height is not None:
            overrides["height"] = height
        if virtual_frames is not None and "frames=" not in opts:
            if virtual_config is None or load_virtual_config(virtual_config).get("frames") is None:
                overrides["frames"] = int(virtual_frames)
        return OpenCvCamera(open_virtual(opts, config=virtual_config, overrides=overrides, quiet=quiet), kind), kind
    if kind == "file" and not Path(spec).exists():
        raise ParameterError("camera", f"{spec}: no such file, and not a device index, URL, virtual: or pylon:")
    cap = cv2.VideoCapture(int(spec) if kind == "device" else spec)
    if not cap.isOpened():
        cap.release()
        what = {"device": "camera device", "url": "stream", "file": "video file"}[kind]
        raise ParameterError("camera", f"{spec}: cannot open the {what}")
    if kind == "device":
        if width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(width))
        if height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(height))
        if fps:
            cap.set(cv2.CAP_PROP_FPS, float(fps))
    return OpenCvCamera(cap, kind), kind


def virtual_fps(camera: str, virtual_config=None) -> float:
    """The frame rate a ``virtual:`` source will run at (for its stream length); 1 for other sources."""
    if source_kind(camera) != "virtual":
        return 1.0
    opts = parse_virtual_options(camera.split(":", 1)[1] if ":" in camera else "")
    base = load_virtual_config(virtual_config) if virtual_config is not None else {}
    return float(opts.get("fps", base.get("fps", DEFAULTS["fps"])))
