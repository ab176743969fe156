"""The live preview of a recording: line quality and heights of every Nth frame, one text line each.

Pure pieces (:func:`saturation_fraction`, :func:`sparkline`,
:func:`live_line`, :func:`visible_x_grid`) and :class:`LiveView`, which runs
the extractor (:class:`~profilometry.extract.extractor.LineExtractor`) on the
frames it is given in a thread of its own.
"""

from __future__ import annotations

import contextlib
import queue
import sys
import threading
from collections.abc import Callable

import numpy as np

from profilometry.core.colours import laser_bgr
from profilometry.core.errors import ParameterError
from profilometry.core.geometry import project_points
from profilometry.core.log import get_logger
from profilometry.extract.extractor import LineExtractor

__all__ = ["saturation_fraction", "sparkline", "live_line", "visible_x_grid", "LiveView"]

logger = get_logger(__name__)

_BLOCKS = " ▁▂▃▄▅▆▇█"
_ASCII = " .:-=+*#%@"


def saturation_fraction(frame: np.ndarray, laser_colour: str = "red", *, min_contrast: float = 30.0) -> tuple[float, float]:
    """Laser-line quality from one frame without a rig.

    For each image column, the peak of the laser's dominant channel counts as a
    line pixel if it stands ``min_contrast`` grey levels above the column's
    median.

    Returns
    -------
    found : float
        Fraction of columns where a line pixel was found.
    saturated : float
        Fraction of those peaks at 255 (flat-topped, saturated line).
    """
    a = np.asarray(frame)
    chan = a if a.ndim == 2 else a[..., int(np.argmax(laser_bgr(laser_colour)))]
    peak = chan.max(axis=0).astype(np.float64)
    base = np.median(chan, axis=0)
    line = peak - base >= min_contrast
    if not line.any():
        return 0.0, 0.0
    return float(line.mean()), float(np.mean(peak[line] >= 255))


def sparkline(values, *, width: int = 60, ascii_only: bool = False) -> str:
    """A one-line text plot of ``values`` (NaN shown as ``·`` or ``_``), resampled to ``width``."""
    v = np.asarray(values, dtype=np.float64).ravel()
    chars = _ASCII if ascii_only else _BLOCKS
    gap = "_" if ascii_only else "·"
    if v.size == 0:
        return ""
    edges = np.linspace(0, v.size, min(width, v.size) + 1).astype(int)
    bins = []
    for a, b in zip(edges[:-1], edges[1:]):
        seg = v[a:max(b, a + 1)]
        seg = seg[np.isfinite(seg)]
        bins.append(seg.mean() if seg.size else np.nan)
    bins = np.asarray(bins)
    fin = np.isfinite(bins)
    if not fin.any():
        return gap * len(bins)
    lo, hi = min(0.0, np.nanmin(bins)), np.nanmax(bins)
    span = hi - lo if hi > lo else 1.0
    idx = np.where(fin, np.clip(np.rint((bins - lo) / span * (len(chars) - 1)), 0, len(chars) - 1), 0).astype(int)
    return "".join(chars[i] if f else gap for i, f in zip(idx, fin))


def live_line(index: int, t_s: float, x_mm, h_mm, *, found: float, saturated: float, width: int = 50, ascii_only: bool = False) -> str:
    """The live-view line: sparkline of h(x), its maximum, line found and saturation."""
    x = np.asarray(x_mm, dtype=np.float64)
    h = np.asarray(h_mm, dtype=np.float64)
    fin = np.isfinite(h)
    if fin.any():
        k = int(np.nanargmax(np.where(fin, h, -np.inf)))
        peak = f"max {h[k]:6.1f} mm at x={x[k]:.0f} mm"
    else:
        peak = "no line"
    flag = ""
    if found < 0.5:
        flag = "  <- little line found"
    elif saturated > 0.2:
        flag = "  <- saturated: lower the laser power or the exposure"
    return f"live {index:6d} t={t_s:7.2f}s |{sparkline(h, width=width, ascii_only=ascii_only)}| {peak}  line {100 * found:3.0f}%  sat {100 * saturated:4.1f}%{flag}"


def visible_x_grid(rig, *, x_range_mm=(0.0, 300.0), dx_mm: float = 1.0) -> np.ndarray:
    """The part of an x grid (mm) where the rig's sheet meets the layer z = 0 inside the image."""
    x = np.arange(float(x_range_mm[0]), float(x_range_mm[1]) + 0.5 * dx_mm, dx_mm)
    n = rig.laser_plane.normal
    y = (rig.laser_plane.d - n[0] * x) / n[1]
    uv = project_points(rig.camera, np.column_stack([x, y, np.zeros_like(x)]))
    W, H = rig.camera.image_size
    inside = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
    if inside.sum() < 2:
        return x
    i = np.flatnonzero(inside)
    return x[i[0] : i[-1] + 1]


class LiveView:
    """Every ``every``-th frame extracted with the rig in a background thread; one line each.

    The lines go to ``stream`` or, without one, to this module's logger at
    INFO (``profilometry acquire --live`` shows them on stderr).  The capture
    loop never waits for it: a frame arriving while the previous one is still
    being processed is skipped.  Without a rig the line shows only the
    quality indicators.
    """

    def __init__(self, every: int, *, rig=None, laser_colour: str = "red", x_range_mm=(0.0, 300.0), dx_mm: float = 1.0, stream=None,
                 extract: Callable | None = None):
        if every < 1:
            raise ParameterError("every", f"must be a positive frame count, got {every}")
        self.every = int(every)
        self.rig = rig
        self.colour = rig.laser_colour if rig is not None else laser_colour
        self.x_range = x_range_mm
        self.dx = dx_mm
        self.stream = stream
        enc = (getattr(stream if stream is not None else sys.stderr, "encoding", None) or "").lower()
        self.ascii_only = "utf" not in enc
        self._extract = extract
        self._lx = None
        self._slot: queue.Queue = queue.Queue(maxsize=1)
        self.lines: list[str] = []
        self._error_said = False
        self._thread = threading.Thread(target=self._work, name="acquire-live", daemon=True)
        self._thread.start()

    def __call__(self, index: int, t_s: float, frame: np.ndarray) -> None:
        if index % self.every:
            return
        with contextlib.suppress(queue.Full):
            self._slot.put_nowait((index, t_s, frame))

    def _heights(self, frame):
        if self._extract is not None:
            return self._extract(frame, self.rig)
        if self.rig is None:
            return None
        if self._lx is None:
            lx = LineExtractor(self.rig, visible_x_grid(self.rig, x_range_mm=self.x_range, dx_mm=self.dx))
            lx.check_frame(frame, "live view")
            lx.prepare(frame)
            self._lx = lx
        h, _amp, _y = self._lx.process(frame)
        return self._lx.x_grid, h

    def _work(self):
        while True:
            item = self._slot.get()
            if item is None:
                return
            index, t_s, frame = item
            found, sat = saturation_fraction(frame, self.colour)
            xh = None
            try:
                xh = self._heights(frame)
            except Exception as exc:  # noqa: BLE001 - the live view must never stop a recording
                if not self._error_said:
                    logger.warning("live view: no heights (%s); showing line quality only", exc)
                    self._error_said = True
            if xh is not None:
                x, h = xh
                found = float(np.mean(np.isfinite(h))) if np.size(h) else 0.0
                text = live_line(index, t_s, x, h, found=found, saturated=sat, ascii_only=self.ascii_only)
            else:
                text = f"live {index:6d} t={t_s:7.2f}s  line in {100 * found:3.0f}% of columns  sat {100 * sat:4.1f}%"
            self._say(text)

    def _say(self, text: str):
        self.lines.append(text)
        if self.stream is None:
            logger.info("%s", text)
            return
        with contextlib.suppress(Exception):
            self.stream.write(text + "\n")
            self.stream.flush()

    def close(self):
        with contextlib.suppress(queue.Full):
            self._slot.put(None, timeout=30)
        self._thread.join(timeout=30)
