"""The cross-machine float comparison (tests.numerics) allows kernel rounding and nothing more."""

import numpy as np
import pytest

from tests.numerics import assert_close_across_machines, cross_machine_rtol


def test_rtol_grows_with_the_terms_reduced():
    assert cross_machine_rtol(1) == pytest.approx(4 * np.finfo(np.float64).eps)
    assert cross_machine_rtol(300) == pytest.approx(300 * cross_machine_rtol(1))
    with pytest.raises(ValueError, match="n_terms"):
        cross_machine_rtol(0)


def test_a_sum_in_another_order_passes_a_real_change_fails():
    """A sum taken in another order (what another SIMD kernel does) differs in its last bits and passes;
    one ulp per term more than the allowance, or a NaN where a number was, fails."""
    x = np.random.default_rng(7).normal(size=4096)
    forward, backward = float(np.sum(x)), float(sum(x[::-1].tolist()))
    assert_close_across_machines(backward, forward, n_terms=x.size)
    with pytest.raises(AssertionError):
        assert_close_across_machines(forward * (1 + 10 * cross_machine_rtol(x.size)), forward, n_terms=x.size)
    with pytest.raises(AssertionError):
        assert_close_across_machines(np.nan, forward, n_terms=x.size)
    assert_close_across_machines([np.nan, 1.0], [np.nan, 1.0], n_terms=1)


def test_a_value_near_zero_is_held_to_its_arrays_scale():
    """A profile's value near zero beside values of order one: the rounding of the large terms is allowed."""
    d = np.array([1.0, 0.5, 1e-17])
    assert_close_across_machines(d + [0, 0, 3e-16], d, n_terms=1)
    with pytest.raises(AssertionError):
        assert_close_across_machines(d + [0, 0, 1e-12], d, n_terms=1)
