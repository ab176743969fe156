"""Traverse positions read live from a serial port (optional extra: pyserial).

The line protocol: the traverse controller sends one position per line, in
mm, as a bare number or after a tag::

    123.45
    Y 123.45
    POS=123.45 mm
    y_mm: 123.45

Every line is timestamped with the host's monotonic clock when it arrives, so
that :func:`profilometry.acquire.traverse.join_traverse` can join positions to frames
by time.  Lines that carry no position (banners, ``OK``, errors) are counted
and ignored.  A controller that only answers queries is polled by sending
``poll`` (e.g. ``"?"``) every ``poll_interval_s``.

``--traverse serial:PORT[@BAUD][,poll=CMD]`` on the command line, e.g.
``serial:/dev/ttyUSB0@115200,poll=?``; any URL that pyserial's
``serial_for_url`` accepts works as PORT (``loop://`` for a loopback test).
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable

import numpy as np

from profilometry.core.errors import ParameterError

__all__ = ["parse_position_line", "SerialTraverse", "open_serial_traverse", "parse_serial_spec"]

_LINE = re.compile(r"^\s*(?:[A-Za-z_]+\s*[:= ]\s*)?([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(?:mm)?\s*$")


def parse_position_line(line: bytes | str) -> float | None:
    """The position (mm) in one protocol line, or None if the line carries none."""
    if isinstance(line, bytes):
        line = line.decode("ascii", errors="replace")
    m = _LINE.match(line.strip("\r\n\x00"))
    if not m:
        return None
    v = float(m.group(1))
    return v if np.isfinite(v) else None


class SerialTraverse:
    """Read traverse positions from a line-oriented port in a background thread.

    Parameters
    ----------
    port : object
        Has ``readline() -> bytes`` (returning ``b""`` on a read timeout),
        and ``write(bytes)`` / ``close()`` (a ``serial.Serial``, or any such object).
    poll : str, optional
        Command sent (with ``\\n``) every ``poll_interval_s`` to ask for the position.
    poll_interval_s : float
    clock : callable
        Monotonic clock, s (the recorder's frames use the same one).
    """

    def __init__(self, port, *, poll: str | None = None, poll_interval_s: float = 0.05, clock: Callable[[], float] = time.monotonic):
        self.port = port
        self.poll = poll
        self.poll_interval_s = float(poll_interval_s)
        self.clock = clock
        self._t: list[float] = []
        self._y: list[float] = []
        self.ignored = 0
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def feed(self, line: bytes | str, t: float | None = None) -> None:
        """Record one line received at time ``t`` (default: now)."""
        v = parse_position_line(line)
        if v is None:
            if (line.strip() if isinstance(line, str) else line.strip()):
                self.ignored += 1
            return
        self._t.append(self.clock() if t is None else float(t))
        self._y.append(v)

    def _work(self):
        next_poll = 0.0
        while not self._stop.is_set():
            try:
                if self.poll is not None and self.clock() >= next_poll:
                    self.port.write((self.poll + "\n").encode("ascii"))
                    next_poll = self.clock() + self.poll_interval_s
                line = self.port.readline()
            except Exception as exc:  # noqa: BLE001 - a lost port ends the log, not the recording
                self.error = exc
                return
            if line:
                self.feed(line)

    def start(self) -> None:
        """Start reading in a background thread."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._work, name="serial-traverse", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop reading and close the port."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        close = getattr(self.port, "close", None)
        if callable(close):
            try:
                close()
            except Exception:  # noqa: BLE001
                pass

    def samples(self) -> tuple[np.ndarray, np.ndarray]:
        """``(t_s, y_mm)``: arrival times (monotonic clock) and positions, strictly increasing in t."""
        t = np.asarray(self._t, dtype=np.float64)
        y = np.asarray(self._y, dtype=np.float64)
        if t.size > 1:
            keep = np.append(np.diff(t) > 0, True)
            t, y = t[keep], y[keep]
        return t, y


def parse_serial_spec(spec: str) -> tuple[str, int, str | None]:
    """``"PORT[@BAUD][,poll=CMD]"`` -> ``(port, baud, poll)`` (baud 9600 by default)."""
    poll = None
    head, *opts = spec.split(",")
    for o in opts:
        k, _, v = o.partition("=")
        if k.strip() != "poll" or not v:
            raise ParameterError("traverse", f"serial:{spec}: unknown option {o!r} (known: poll=CMD)")
        poll = v
    port, _, baud = head.rpartition("@") if "@" in head else (head, "", "")
    if not port:
        raise ParameterError("traverse", f"serial:{spec}: no port given")
    try:
        rate = int(baud) if baud else 9600
    except ValueError:
        raise ParameterError("traverse", f"serial:{spec}: baud rate must be an integer, got {baud!r}") from None
    return port, rate, poll


def open_serial_traverse(spec: str) -> SerialTraverse:
    """Open ``serial:PORT[@BAUD][,poll=CMD]`` (without the ``serial:``) with pyserial.

    Raises
    ------
    ParameterError
        ``traverse``: pyserial is missing or the port cannot be opened.
    """
    port, baud, poll = parse_serial_spec(spec)
    try:
        import serial  # pyserial, the optional extra "serial"
    except ImportError:
        raise ParameterError("traverse", f"serial:{spec}: needs pyserial (pip install pyserial)") from None
    try:
        dev = serial.serial_for_url(port, baudrate=baud, timeout=0.1)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise ParameterError("traverse", f"serial:{spec}: cannot open the port ({exc})") from None
    return SerialTraverse(dev, poll=poll)
