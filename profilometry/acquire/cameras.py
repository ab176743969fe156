"""Cameras and frame sources of a recording: open ``--camera SPEC``, read its settings, yield its frames.

``SPEC`` is a device index, a video file, a stream URL or ``virtual:...``
(the virtual rig, :mod:`profilometry.synthetic.virtual_camera`).
:func:`open_camera` opens it as an object with ``read()`` and ``get(prop)``
(``cv2.VideoCapture`` or the virtual camera), :func:`camera_settings` records
what it reports, and :func:`captured_frames` turns it into the frames of the
recording pipeline, each with the host's and the camera's time.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from profilometry.core.errors import ParameterError
from profilometry.synthetic.virtual_camera import DEFAULTS, load_virtual_config, open_virtual, parse_virtual_options

__all__ = ["Captured", "captured_frames", "camera_settings", "open_camera", "source_kind", "virtual_fps"]


class Captured(NamedTuple):
    """One frame as the camera delivered it: the image, the host's monotonic time (s) when ``read()`` returned,
    and the camera's own time (s, ``CAP_PROP_POS_MSEC``; NaN where it reports none)."""

    image: np.ndarray
    t_host: float
    t_camera: float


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


def camera_settings(cap) -> dict:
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
    """``"device"``, ``"file"``, ``"url"`` or ``"virtual"``: what ``--camera SPEC`` names."""
    s = spec.strip()
    if s.startswith("virtual:") or s == "virtual":
        return "virtual"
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
    quiet: bool = True,
):
    """Open ``--camera SPEC``; returns ``(capture, kind)``.

    ``SPEC`` is a device index (``"0"``), a video file, a stream URL, or
    ``virtual:[key=value,...]`` for :class:`~profilometry.synthetic.virtual_camera.VirtualCamera`
    (options merged over ``virtual_config``, a JSON file).  ``kind`` is one of
    ``device, file, url, virtual``.  Requested ``fps``/``width``/``height`` are
    set on devices and the virtual camera (a camera may ignore them: its
    reported settings are what :func:`camera_settings` records).
    ``virtual_frames`` is the virtual camera's stream length when its options
    do not give ``frames`` (the recorder's limit, so that it can prerender).

    Raises
    ------
    ParameterError
        ``spec`` (the camera): it cannot be opened.
    """
    kind = source_kind(spec)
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
        return open_virtual(opts, config=virtual_config, overrides=overrides, quiet=quiet), kind
    if kind == "file" and not Path(spec).exists():
        raise ParameterError("camera", f"{spec}: no such file, and not a device index, URL or virtual:")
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
    return cap, kind


def virtual_fps(camera: str, virtual_config=None) -> float:
    """The frame rate a ``virtual:`` source will run at (for its stream length); 1 for other sources."""
    if source_kind(camera) != "virtual":
        return 1.0
    opts = parse_virtual_options(camera.split(":", 1)[1] if ":" in camera else "")
    base = load_virtual_config(virtual_config) if virtual_config is not None else {}
    return float(opts.get("fps", base.get("fps", DEFAULTS["fps"])))
