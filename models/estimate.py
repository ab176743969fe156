"""A fitted parameter that says when the data cannot tell its value: the one rule of every fit in :mod:`models`.

A least-squares value on a bound of the fit, or one whose standard error is
larger than the range the fit allows it, is not a measurement: it is reported
as *undetermined* with the reason, never as a number.  :func:`fit_parameter`
applies the rule; a :class:`FitParameter` carries the outcome into
``fit.json``, ``numbers.json`` and ``summary.md`` (:meth:`FitParameter.as_dict`,
:meth:`FitParameter.text`).

The rule, in order (the first that applies is the reason):

1. no finite value;
2. on a bound: the solver holds it there (``active``), or it lies within
   1e-6 of the range, or within 1e-3 of its standard error, of the bound;
3. no finite, positive standard error (the data do not vary with it);
4. its standard error exceeds its allowed range ``hi - lo``;
5. the data do not exclude a bound at two standard errors: with a profile
   (the increase of the scaled chi-square when the parameter is held at that
   bound and the others refitted) an increase below 4; without one, the
   interval ``value -+ 2 err`` reaching past the bound.  A value the data
   cannot tell from its bound is not a measurement of it (a single master
   curve at Fr 0.02 put mu2 at 74 +- 9.5 deg, truth 30, with mu2 = mu1 only
   2.4 up in chi-square).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["FitParameter", "fit_parameter", "undetermined_reason"]

#: Standard errors by which a determined value must stay clear of its bounds.
SIGMAS = 2.0
#: The increase of the scaled chi-square that excludes a bound: SIGMAS**2.
PROFILE_DELTA_CHI2 = SIGMAS**2


def _fmt(v: float, spec: str) -> str:
    return format(v, spec)


def undetermined_reason(value: float, err: float, lo: float, hi: float, *, active: int = 0, profile: tuple | None = None,
                        lo_text: str | None = None, hi_text: str | None = None, unit: str = "") -> str | None:
    """Why a fitted value is undetermined (None: it is determined); see the module docstring for the rule.

    Parameters
    ----------
    value, err : float
        The fitted value and its standard error.
    lo, hi : float
        The bounds of the fit (``-inf`` / ``inf`` for none).
    active : {-1, 0, 1}
        The solver's bound flag (``scipy.optimize.least_squares``'s ``active_mask``).
    profile : tuple of (float or None, float or None), optional
        Increase of the scaled chi-square with the parameter held at ``lo`` and
        at ``hi`` (None: not profiled on that side).
    lo_text, hi_text : str, optional
        How to name the bounds (default: their values).
    unit : str
        Appended to the numbers in the reason.

    Returns
    -------
    str or None
    """
    u = f" {unit}" if unit else ""
    lo_s = lo_text if lo_text is not None else f"{lo:.4g}{u}"
    hi_s = hi_text if hi_text is not None else f"{hi:.4g}{u}"
    if not math.isfinite(value):
        return "the fit gave no value"
    span = hi - lo
    tol = 1e-6 * span if math.isfinite(span) else 0.0
    near = 1e-3 * err if math.isfinite(err) and err > 0 else 0.0
    if active < 0 or (math.isfinite(lo) and value - lo <= max(tol, near)):
        return f"on its lower bound {lo_s}"
    if active > 0 or (math.isfinite(hi) and hi - value <= max(tol, near)):
        return f"on its upper bound {hi_s}"
    if not (math.isfinite(err) and err > 0):
        return "no finite standard error: the data do not vary with it"
    if err > span:
        return f"its standard error {err:.2g}{u} exceeds its allowed range [{lo_s}, {hi_s}]"
    p_lo, p_hi = profile if profile is not None else (None, None)
    if p_lo is not None and p_lo < PROFILE_DELTA_CHI2:
        return f"the data do not exclude its lower bound {lo_s} (the chi-square rises by only {p_lo:.2g} there: within {SIGMAS:g} standard errors)"
    if p_hi is not None and p_hi < PROFILE_DELTA_CHI2:
        return f"the data do not exclude its upper bound {hi_s} (the chi-square rises by only {p_hi:.2g} there: within {SIGMAS:g} standard errors)"
    if p_lo is None and math.isfinite(lo) and value - SIGMAS * err < lo:
        return f"{SIGMAS:g} standard errors ({err:.2g}{u} each) reach past its lower bound {lo_s}: the data cannot tell it from there"
    if p_hi is None and math.isfinite(hi) and value + SIGMAS * err > hi:
        return f"{SIGMAS:g} standard errors ({err:.2g}{u} each) reach past its upper bound {hi_s}: the data cannot tell it from there"
    return None


@dataclass(frozen=True)
class FitParameter:
    """One fitted parameter, its standard error and whether the data determine it.

    Attributes
    ----------
    name : str
        Its key in the reports (e.g. ``"delta_mm"``).
    value, err : float
        What the solver returned (``value`` may sit on a bound: report through
        :meth:`reported`, :meth:`as_dict` or :meth:`text`, never this field alone).
    lo, hi : float
        The bounds of the fit.
    unit : str
    reason : str or None
        Why it is undetermined (None: determined).
    """

    name: str
    value: float
    err: float
    lo: float = -math.inf
    hi: float = math.inf
    unit: str = ""
    reason: str | None = None

    @property
    def determined(self) -> bool:
        """Whether the data determine it."""
        return self.reason is None

    def reported(self) -> tuple[float | None, float | None]:
        """(value, err) as reported: (None, None) when undetermined."""
        return (float(self.value), float(self.err)) if self.determined else (None, None)

    def as_dict(self, key: str | None = None, err_key: str | None = None) -> dict:
        """``{key: value, err_key: err, key + "_undetermined": reason}`` (value and err None when undetermined).

        ``key`` defaults to :attr:`name`, ``err_key`` to ``key + "_err"``.
        """
        key = self.name if key is None else key
        value, err = self.reported()
        return {key: value, (key + "_err" if err_key is None else err_key): err, key + "_undetermined": self.reason}

    def text(self, spec: str = ".3g", err_spec: str = ".2g") -> str:
        """``"0.438 ± 0.055"`` (with the unit), or ``"undetermined (reason)"``."""
        if not self.determined:
            return f"undetermined ({self.reason})"
        u = f" {self.unit}" if self.unit else ""
        return f"{_fmt(self.value, spec)} ± {_fmt(self.err, err_spec)}{u}"


def fit_parameter(name: str, value: float, err: float, lo: float = -math.inf, hi: float = math.inf, *, unit: str = "",
                  active: int = 0, profile: tuple | None = None, lo_text: str | None = None, hi_text: str | None = None) -> FitParameter:
    """A :class:`FitParameter` with the rule of :func:`undetermined_reason` applied."""
    reason = undetermined_reason(float(value), float(err), float(lo), float(hi), active=int(active), profile=profile,
                                 lo_text=lo_text, hi_text=hi_text, unit=unit)
    return FitParameter(name, float(value), float(err), float(lo), float(hi), unit, reason)
