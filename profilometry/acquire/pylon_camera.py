"""Machine-vision cameras through Basler's pylon SDK (``pypylon``): ``--camera pylon:SERIAL`` and ``pylon:emulation``.

A GenICam camera is set by its features, named as the GenICam standard
(SFNC) names them: ``ExposureTime`` (us), ``Gain`` (dB), ``PixelFormat``,
``AcquisitionFrameRate`` (Hz), ``Width``, ``Height``, ``OffsetX``, ``OffsetY``
(the region of interest), ``TriggerMode``...  :func:`parse_feature` reads
``--feature NAME=VALUE``, :func:`features_from_toml` the ``[camera.features]``
table of an ``experiment.toml`` (a template, or an earlier recording's, which
holds the features it was recorded with), :func:`apply_features` sets them in
order and reads them back, and :func:`walk_features` reads every readable
feature of the camera's node map for ``camera.json``.

:class:`PylonDevice` grabs with the camera's own clock: each frame carries
its block id (``GrabResult.BlockID``) and its device timestamp
(``GrabResult.TimeStamp``, in ticks of ``GevTimestampTickFrequency`` on GigE
cameras, ns on USB3 and GigE 2 cameras), so a recording counts dropped frames
from the gaps in the ids.  It runs free (the camera's own frame rate), under a
hardware trigger (``trigger="Line1"``: ``TriggerSelector=FrameStart``,
``TriggerMode=On``, ``TriggerSource=Line1``) or under a software trigger
fired at the frame rate from a thread (``trigger="software"``; for tests and
for the emulated camera, which has no lines).

``pylon:emulation`` is the SDK's emulated camera (``PYLON_CAMEMU``, set here
when it is not set): a test pattern, or in image-file mode
(``TestImageSelector=Off``, ``ImageFileMode=On``, ``ImageFilename=FOLDER``)
the images of a folder in name order, one per frame, round and round.  It
numbers its frames but reports a device timestamp of 0, so a recording from it
is timed by the host clock.

:class:`~profilometry.acquire.cameras.PylonCamera` is the recording's
:class:`~profilometry.acquire.cameras.Camera` over a :class:`PylonDevice`.
``pypylon`` is an optional dependency (the ``pylon`` extra); it is imported
when a pylon camera is opened.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import threading
import time
import tomllib
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np

from profilometry.core.errors import InputError, ParameterError
from profilometry.core.log import get_logger

__all__ = ["PylonDevice", "open_pylon", "parse_feature", "features_from_toml", "apply_features", "walk_features", "to_frame",
           "PIXEL_FORMATS", "TRIGGERS"]

logger = get_logger(__name__)

#: the pixel formats a recording stores (8 bits a channel: the lossless writers' frames), and what becomes of them
PIXEL_FORMATS = {
    "Mono8": "grey",
    "BGR8": "BGR", "BGR8Packed": "BGR",
    "RGB8": "RGB", "RGB8Packed": "RGB",
    # OpenCV names a Bayer pattern by its second row: a sensor's RG (RGGB) is OpenCV's BG
    "BayerRG8": cv2.COLOR_BayerBG2BGR, "BayerBG8": cv2.COLOR_BayerRG2BGR,
    "BayerGR8": cv2.COLOR_BayerGB2BGR, "BayerGB8": cv2.COLOR_BayerGR2BGR,
}

#: ``--trigger`` values besides a line name (``Line1``, ``Line2``, ...)
TRIGGERS = ("free", "software")

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: memory for the SDK's grab buffers, bytes (frames the camera may get ahead of the capture loop)
SDK_BUFFER_BYTES = 256e6
#: how long a free-running camera may stay silent before it counts as lost, s (at least; also 10 frame periods)
LOST_AFTER_S = 2.0


def parse_feature(text: str) -> tuple[str, str]:
    """``NAME=VALUE`` (``--feature``) -> ``(name, value)``; a :class:`ParameterError` (``feature``) if it is not one."""
    name, sep, value = str(text).partition("=")
    name, value = name.strip(), value.strip()
    if not sep or not _NAME.fullmatch(name) or not value:
        raise ParameterError("feature", f"expected NAME=VALUE with a GenICam feature name (e.g. ExposureTime=2000), got {text!r}")
    return name, value


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, (int, float, str)):
        return str(v)
    raise TypeError(type(v).__name__)


def features_from_toml(path: str | os.PathLike) -> list[tuple[str, str]]:
    """The ``[camera.features]`` table of a TOML file (e.g. an ``experiment.toml``) as ``(name, value)`` pairs, in file order.

    Raises
    ------
    InputError
        Naming the file: missing, not TOML, no ``[camera.features]`` table, or a value that is not a string, number or boolean.
    """
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{p}: not a TOML file ({exc})") from None
    table = (doc.get("camera") or {}).get("features") if isinstance(doc.get("camera"), dict) else None
    if not isinstance(table, dict):
        raise InputError(f"{p}: no [camera.features] table (GenICam feature names and values)")
    out = []
    for k, v in table.items():
        if not _NAME.fullmatch(k):
            raise InputError(f"{p}: [camera.features] {k}: not a GenICam feature name")
        try:
            out.append((k, _toml_value(v)))
        except TypeError:
            raise InputError(f"{p}: [camera.features] {k}: must be a string, number or boolean, got {type(v).__name__}") from None
    return out


def _short(exc: BaseException) -> str:
    """The first sentence of a GenICam exception (its message without the file and line)."""
    return re.split(r" : \w*Exception thrown", str(exc))[0].strip() or type(exc).__name__


def _value(node, genicam):
    """A readable node's value as a number, a boolean or a string (None for a node that is not a value)."""
    iface = node.GetNode().GetPrincipalInterfaceType()
    if iface == genicam.intfIInteger:
        return int(node.GetValue())
    if iface == genicam.intfIFloat:
        return float(node.GetValue())
    if iface == genicam.intfIBoolean:
        return bool(node.GetValue())
    if iface in (genicam.intfIEnumeration, genicam.intfIString):
        return str(node.ToString())
    return None


def walk_features(nodemap, genicam) -> dict:
    """Every readable value feature of a GenICam node map: ``{name: number, boolean or string}``, sorted by name.

    The features are the nodes the camera lists under its categories (the
    SFNC names); the SDK's helper nodes, categories, commands, enumeration
    entries, ports and registers are left out, and so is a feature that fails
    to read.  A feature behind a selector (``TriggerMode`` of
    ``TriggerSelector``) is read at the selector's current value.
    """
    out = {}
    for node in nodemap.GetNodes():
        try:
            if not node.GetNode().IsFeature() or not genicam.IsReadable(node):
                continue
            v = _value(node, genicam)
        except Exception:  # noqa: BLE001 - a node that fails to read is not reported
            continue
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            continue
        out[str(node.GetNode().GetName())] = v
    return dict(sorted(out.items()))


def _same(asked: str, got) -> bool:
    try:
        a = float(asked)
        return math.isclose(a, float(got), rel_tol=1e-4, abs_tol=1e-9)  # a camera steps a float through its raw integer
    except (TypeError, ValueError):
        return str(asked).strip().lower() == str(got).strip().lower() or (str(got) in ("True", "False") and
                                                                          str(asked).lower() in ("1", "0", "true", "false")
                                                                          and (str(asked).lower() in ("1", "true")) == (got is True))


def apply_features(nodemap, pairs: Sequence[tuple[str, str]], genicam) -> dict:
    """Set GenICam features in order and read them back; returns ``{name: value read back}``.

    The camera may round a value to its increment (a warning says so).  Set
    a feature that depends on another after it: ``Width`` before ``OffsetX``,
    ``AcquisitionFrameRateEnable`` before ``AcquisitionFrameRate``.

    Raises
    ------
    ParameterError
        ``feature``, naming it and the camera's reason: no such feature, not
        writable (now), a value out of range or not one of its entries.
    """
    for name, value in pairs:
        node = _node(nodemap, name)
        if node is None:
            raise ParameterError("feature", f"{name}={value}: the camera has no feature {name} (camera.json lists the ones it has)")
        if not genicam.IsWritable(node):
            raise ParameterError("feature", f"{name}={value}: {name} is not writable now (set by another feature first, e.g. "
                                            "TriggerMode, AcquisitionFrameRateEnable, or read-only on this camera)")
        try:
            node.FromString(str(value))
        except Exception as exc:  # noqa: BLE001 - every GenICam error is the user's value
            entries = ""
            with contextlib.suppress(Exception):
                entries = f" (one of {', '.join(node.GetSymbolics())})"
            raise ParameterError("feature", f"{name}={value}: {_short(exc)}{entries}") from None
    back = {}
    for name, value in pairs:
        node = nodemap.GetNode(name)
        with contextlib.suppress(Exception):
            back[name] = _value(node, genicam)
        if name in back and not _same(value, back[name]):
            logger.warning("feature %s: asked %s, the camera set %s", name, value, back[name])
    return back


def to_frame(array: np.ndarray, pixel_format: str) -> np.ndarray:
    """A grabbed buffer as a recording's frame: grey (H, W) or BGR (H, W, 3) uint8 (Bayer demosaiced, RGB reordered)."""
    how = PIXEL_FORMATS[pixel_format]
    a = np.asarray(array)
    if how == "grey":
        return a if a.ndim == 2 else a[..., 0]
    if how == "BGR":
        return a
    if how == "RGB":
        return np.ascontiguousarray(a[..., ::-1])
    return cv2.cvtColor(a if a.ndim == 2 else a[..., 0], how)


def _node(nodemap, name: str):
    """The node ``name`` of a node map, or None where the camera has none (pypylon gives an invalid placeholder)."""
    node = nodemap.GetNode(name)
    if node is None:
        return None
    valid = getattr(node, "IsValid", None)
    return node if valid is None or valid() else None


def _first(nodemap, genicam, names: Sequence[str]):
    """The value of the first readable feature of ``names`` (None if none is)."""
    for n in names:
        node = _node(nodemap, n)
        with contextlib.suppress(Exception):
            if node is not None and genicam.IsReadable(node):
                return _value(node, genicam)
    return None


def _writable(nodemap, genicam, name: str) -> bool:
    node = _node(nodemap, name)
    return node is not None and bool(genicam.IsWritable(node))


class PylonDevice:
    """A machine-vision camera through pypylon, open and set.

    Built by :func:`open_pylon` (which sets its features); :meth:`grab` grabs
    until :meth:`release` or until a free-running camera stays silent for
    :data:`LOST_AFTER_S` (or 10 frame periods, whichever is longer).

    Parameters
    ----------
    camera : pypylon.pylon.InstantCamera
        Open and set.
    pylon, genicam : module
        pypylon's modules.
    trigger : str
        ``free``, ``software`` or a line (``Line1``).
    fps : float, optional
        The rate of the software trigger, Hz (default: the camera's frame rate).
    requested : dict, optional
        The features set, read back.
    buffers : int
        Grab buffers of the SDK (frames the camera may get ahead of the recorder), at
        most :data:`SDK_BUFFER_BYTES` of them and at least 8.
    """

    def __init__(self, camera, pylon, genicam, *, trigger: str = "free", fps: float | None = None, requested: dict | None = None,
                 buffers: int = 64):
        self.camera, self._pylon, self._genicam = camera, pylon, genicam
        self.trigger = trigger
        self.free_running = trigger in TRIGGERS  # a hardware trigger may stay silent: the lab decides when frames come
        self.requested = dict(requested or {})
        nm = camera.GetNodeMap()
        payload = _first(nm, genicam, ["PayloadSize"]) or 0
        # the SDK's buffers: up to ``buffers``, within SDK_BUFFER_BYTES (the writer's queue holds the rest), at least 8
        self.buffers = max(8, min(int(buffers), int(SDK_BUFFER_BYTES // payload) if payload > 0 else int(buffers)))
        self.pixel_format = str(nm.GetNode("PixelFormat").ToString())
        tick = _first(nm, genicam, ["GevTimestampTickFrequency", "TimestampTickFrequency"])
        self.tick_hz = float(tick) if tick else 1e9
        self.fps = float(fps) if fps else None
        self.failed = 0
        self.triggers_fired = self.triggers_missed = 0
        self._stop = threading.Event()
        self._trigger_thread: threading.Thread | None = None

    def settings(self) -> dict:
        """What the camera reports: device, size, pixel format, frame rate, exposure, gain, trigger."""
        nm, g = self.camera.GetNodeMap(), self._genicam
        info = self.camera.GetDeviceInfo()
        out = {"backend": "pylon", "vendor": str(info.GetVendorName()), "model": str(info.GetModelName()),
               "serial": str(info.GetSerialNumber()), "device_class": str(info.GetDeviceClass()),
               "width": _first(nm, g, ["Width"]), "height": _first(nm, g, ["Height"]),
               "offset_x": _first(nm, g, ["OffsetX"]), "offset_y": _first(nm, g, ["OffsetY"]),
               "pixel_format": self.pixel_format,
               "fps": _first(nm, g, ["ResultingFrameRate", "ResultingFrameRateAbs", "AcquisitionFrameRate", "AcquisitionFrameRateAbs"]),
               "exposure_us": _first(nm, g, ["ExposureTime", "ExposureTimeAbs"]),
               "gain": _first(nm, g, ["Gain", "GainRaw"]),
               "trigger": self.trigger, "trigger_mode": _first(nm, g, ["TriggerMode"]),
               "trigger_source": _first(nm, g, ["TriggerSource"]), "timestamp_tick_hz": self.tick_hz}
        return {k: v for k, v in out.items() if v is not None}

    def features(self) -> dict:
        """Every readable feature (:func:`walk_features`)."""
        return walk_features(self.camera.GetNodeMap(), self._genicam)

    def stats(self) -> dict:
        """Frames that failed in the camera or its link, and software triggers fired (and not, the camera being busy)."""
        out = {"camera_failed_frames": self.failed}
        if self.trigger == "software":
            out["software_triggers"] = self.triggers_fired
            out["software_triggers_missed"] = self.triggers_missed
        return out

    def grab(self, *, clock: Callable[[], float] = time.monotonic) -> Iterator[tuple[np.ndarray, float, float, int, int]]:
        """Grab until :meth:`release` or the camera is lost: ``(frame, t_host_s, t_camera_s, block_id, device_timestamp)``.

        ``t_camera_s`` is the device timestamp in s (NaN where the camera reports 0).
        """
        pylon = self._pylon
        cam = self.camera
        cam.MaxNumBuffer.Value = self.buffers
        cam.StartGrabbing(pylon.GrabStrategy_OneByOne)
        if self.trigger == "software":
            self._start_software_trigger()
        elif self.trigger != "free":
            logger.info("waiting for triggers on %s", self.trigger)
        period = 1.0 / self.fps if self.fps else 0.0
        lost_after = max(LOST_AFTER_S, 10.0 * period)
        last = clock()
        try:
            while not self._stop.is_set() and cam.IsGrabbing():
                r = cam.RetrieveResult(200, pylon.TimeoutHandling_Return)
                now = clock()
                if r is None or not r.IsValid():
                    if self.free_running and now - last > lost_after:
                        logger.warning("no frame from the camera for %.1f s", now - last)
                        return
                    continue
                try:
                    if not r.GrabSucceeded():
                        self.failed += 1
                        if self.failed <= 5:
                            logger.warning("frame %d failed in the camera or its link: %s", r.BlockID, r.ErrorDescription)
                        continue
                    image = to_frame(r.Array, self.pixel_format)
                    ts, bid = int(r.TimeStamp), int(r.BlockID)
                finally:
                    r.Release()
                last = now
                yield image, now, ts / self.tick_hz if ts > 0 else float("nan"), bid, ts
        finally:
            self._stop_software_trigger()
            with contextlib.suppress(Exception):
                cam.StopGrabbing()

    def release(self) -> None:
        """Stop grabbing and close the camera."""
        self._stop.set()
        self._stop_software_trigger()
        with contextlib.suppress(Exception):
            self.camera.StopGrabbing()
        with contextlib.suppress(Exception):
            self.camera.Close()

    # -- the software trigger -------------------------------------------------------------------

    def _start_software_trigger(self) -> None:
        rate = self.fps or float(self.settings().get("fps") or 0.0)
        if not rate > 0:
            raise ParameterError("fps", "a software trigger needs a frame rate")
        self._trigger_stop = threading.Event()
        self._trigger_thread = threading.Thread(target=self._fire, args=(1.0 / rate,), name="pylon-software-trigger", daemon=True)
        self._trigger_thread.start()

    def _fire(self, period: float) -> None:
        pylon, cam = self._pylon, self.camera
        t0 = time.monotonic()
        k = 0
        while not self._trigger_stop.is_set():
            delay = t0 + k * period - time.monotonic()
            if delay > 0 and self._trigger_stop.wait(delay):
                return
            try:
                if cam.WaitForFrameTriggerReady(1000, pylon.TimeoutHandling_Return):
                    cam.ExecuteSoftwareTrigger()
                    self.triggers_fired += 1
                else:
                    self.triggers_missed += 1  # the camera was still busy: no exposure, so no frame is missing
            except Exception as exc:  # noqa: BLE001 - the grab loop sees the camera go silent
                logger.warning("software trigger: %s", _short(exc))
                return
            k += 1

    def _stop_software_trigger(self) -> None:
        t = self._trigger_thread
        if t is not None:
            self._trigger_stop.set()
            t.join(timeout=5)
            self._trigger_thread = None


def _import_pylon():
    try:
        with warnings.catch_warnings():
            # pypylon's SWIG types warn at import ("builtin type SwigPyPacked has no __module__ attribute"); turned into
            # an error (pytest's -W error) that warning crashes the extension's initialisation
            warnings.simplefilter("ignore", DeprecationWarning)
            from pypylon import genicam, pylon  # noqa: PLC0415 - the optional extra "pylon"
    except ImportError:
        raise ParameterError("camera", "pylon: cameras need pypylon (pip install 'profilometry[pylon]')") from None
    return pylon, genicam


def _device(pylon, serial: str):
    """The pylon device of ``pylon:SERIAL`` (``emulation``: the emulated camera; empty: the first real camera)."""
    emulation = serial.lower() in ("emulation", "emu", "camemu")
    if emulation and not os.environ.get("PYLON_CAMEMU"):
        os.environ["PYLON_CAMEMU"] = "1"  # read by the SDK's transport layer factory when it is first made
    tlf = pylon.TlFactory.GetInstance()
    devices = list(tlf.EnumerateDevices())
    if emulation:
        found = [d for d in devices if d.GetDeviceClass() == "BaslerCamEmu"]
        if not found:
            raise ParameterError("camera", "pylon:emulation: the SDK offers no emulated camera (set PYLON_CAMEMU=1 before the program starts)")
    elif serial:
        found = [d for d in devices if d.GetSerialNumber() == serial]
        if not found:
            have = ", ".join(f"{d.GetModelName()} {d.GetSerialNumber()}" for d in devices) or "none"
            raise ParameterError("camera", f"pylon:{serial}: no camera with that serial number (found: {have})")
    else:
        found = [d for d in devices if d.GetDeviceClass() != "BaslerCamEmu"]
        if not found:
            raise ParameterError("camera", "pylon: no Basler camera found (connected and powered? pylon:emulation for the emulator)")
    return tlf.CreateDevice(found[0])


def _trigger_features(nodemap, genicam, trigger: str) -> list[tuple[str, str]]:
    if trigger not in TRIGGERS and not re.fullmatch(r"Line\d+", trigger):
        raise ParameterError("trigger", f"must be free, software or a line (Line1, Line2, ...), got {trigger!r}")
    if _node(nodemap, "TriggerMode") is None:
        if trigger == "free":
            return []
        raise ParameterError("trigger", f"{trigger}: the camera has no TriggerMode")
    pairs = [("TriggerSelector", "FrameStart")] if _writable(nodemap, genicam, "TriggerSelector") else []
    if trigger == "free":
        return [*pairs, ("TriggerMode", "Off")]
    return [*pairs, ("TriggerMode", "On"), ("TriggerSource", "Software" if trigger == "software" else trigger)]


def _rate_features(nodemap, genicam, fps: float) -> list[tuple[str, str]]:
    pairs = [("AcquisitionFrameRateEnable", "1")] if _node(nodemap, "AcquisitionFrameRateEnable") is not None else []
    for name in ("AcquisitionFrameRate", "AcquisitionFrameRateAbs"):
        if _node(nodemap, name) is not None:
            return [*pairs, (name, repr(float(fps)))]
    logger.warning("the camera has no AcquisitionFrameRate; --fps only judges drops")
    return []


def open_pylon(serial: str = "", *, features: Sequence[tuple[str, str]] = (), fps: float | None = None, width: int | None = None,
               height: int | None = None, trigger: str = "free", buffers: int = 64) -> PylonDevice:
    """Open a Basler camera and set it; see the module docstring.

    Parameters
    ----------
    serial : str
        ``emulation``, a serial number, or empty for the first camera found.
    features : sequence of (str, str)
        GenICam features, set in order after the trigger and ``width``/``height``
        and before ``fps`` (an ``AcquisitionFrameRate`` among them wins over ``fps``).
    fps : float, optional
        Frame rate, Hz: set as ``AcquisitionFrameRate`` when running free, the
        rate of a software trigger; under a hardware trigger the expected rate.
    width, height : int, optional
        ``Width`` and ``Height`` (unless among ``features``).
    trigger : str
        ``free``, ``software`` or a line (``Line1``).
    buffers : int
        Grab buffers of the SDK.

    Raises
    ------
    ParameterError
        ``camera`` (none found, pypylon missing, cannot be opened), ``feature``
        (a bad feature, or a pixel format that the recording cannot store), ``trigger``.
    """
    pylon, genicam = _import_pylon()
    try:
        cam = pylon.InstantCamera(_device(pylon, serial))
        cam.Open()
    except ParameterError:
        raise
    except Exception as exc:  # noqa: BLE001 - the SDK's reasons (in use by another program, ...)
        raise ParameterError("camera", f"pylon:{serial}: cannot open the camera ({_short(exc)})") from None
    try:
        nm = cam.GetNodeMap()
        names = {n for n, _ in features}
        pairs = _trigger_features(nm, genicam, trigger)
        pairs += [(n, str(int(v))) for n, v in (("Width", width), ("Height", height)) if v and n not in names]
        pairs += list(features)
        if fps and trigger == "free" and not names & {"AcquisitionFrameRate", "AcquisitionFrameRateAbs"}:
            pairs += _rate_features(nm, genicam, fps)
        back = apply_features(nm, pairs, genicam)
        pf = str(nm.GetNode("PixelFormat").ToString())
        if pf not in PIXEL_FORMATS:
            raise ParameterError("feature", f"PixelFormat {pf}: a recording stores 8-bit frames; set one of {', '.join(PIXEL_FORMATS)}")
        requested = {n: back[n] for n in dict(features) if n in back}
        return PylonDevice(cam, pylon, genicam, trigger=trigger, fps=fps, requested=requested, buffers=buffers)
    except BaseException:
        with contextlib.suppress(Exception):
            cam.Close()
        raise
