"""Comparing floats that two machines computed (imported as ``tests.numerics``).

numpy, OpenCV and LAMMPS choose their SIMD kernels at run time from the CPU, so a sum, a
dot product or an interpolation done on a machine with AVX-512 and on one without differ
in the last bits.  A value stored in a bundled file (or written in a test as a golden
number) was computed on the machine that wrote it; a test that recomputes it must allow
for that difference, and only for that: the tolerance is derived from the computation,
a few units in the last place per term that the result sums, not a guess of "close
enough".  Exact equality stays only where one process computes both sides.
"""

from __future__ import annotations

import numpy as np

#: units in the last place that one term of a reduction may move its result by when the
#: kernel that sums it changes (pairwise and SIMD-lane summation orders bound it by a few)
ULPS_PER_TERM = 4


def cross_machine_rtol(n_terms: int, *, ulps: int = ULPS_PER_TERM, dtype=np.float64) -> float:
    """Relative tolerance for a value recomputed on another CPU.

    Parameters
    ----------
    n_terms : int
        How many terms the computation reduces (samples summed, points fitted): each may
        round differently under another kernel.
    ulps : int
        Units in the last place allowed per term.
    dtype : numpy dtype
        The floating type the value was computed in.

    Returns
    -------
    float
        ``ulps * eps(dtype) * n_terms``.
    """
    if n_terms < 1:
        raise ValueError(f"n_terms must be at least 1, got {n_terms}")
    return float(ulps * np.finfo(dtype).eps * n_terms)


def assert_close_across_machines(actual, desired, *, n_terms: int, ulps: int = ULPS_PER_TERM, err_msg: str = "") -> None:
    """Assert that a recomputation agrees with a value another machine computed.

    NaN matches NaN (not measured on either machine) and infinities must agree exactly;
    finite values agree within :func:`cross_machine_rtol` relative to the larger
    magnitude of the array (an absolute floor of that much times its scale, so that a
    value near zero in an array of order one is not held to a relative tolerance of
    its own).

    Parameters
    ----------
    actual, desired : array_like
        Same shape.
    n_terms : int
        Terms reduced to make each value (see :func:`cross_machine_rtol`).
    ulps : int
        Units in the last place allowed per term.
    err_msg : str
        Named in the failure.
    """
    a = np.asarray(actual, dtype=np.float64)
    d = np.asarray(desired, dtype=np.float64)
    rtol = cross_machine_rtol(n_terms, ulps=ulps)
    finite = np.isfinite(d)
    scale = float(np.max(np.abs(d[finite]))) if finite.any() else 0.0
    np.testing.assert_allclose(a, d, rtol=rtol, atol=rtol * scale, equal_nan=True, err_msg=err_msg)
