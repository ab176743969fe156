import numpy as np
import pytest
import xarray as xr
from numpy.testing import assert_array_equal

from profilometry.core.errors import InputError
from profilometry.io.h5 import Dataset, read_dataset, write_dataset


def _ds():
    rng = np.random.default_rng(0)
    h = rng.normal(size=(4, 5)).astype(np.float32)
    h[1, 2] = np.nan
    return Dataset(
        coords={"time": np.arange(4.0), "x": np.linspace(0, 2, 5), "profile": np.arange(3)},
        data_vars={"h": (("time", "x"), h), "H": (("profile",), np.array([1.0, 2.0, 3.0]))},
        attrs={"format": "test/1", "meta": {"a": 1}, "mass_g": 500.0},
    )


def test_round_trip_and_xarray(tmp_path):
    p = write_dataset(tmp_path / "a.h5", _ds())
    back = read_dataset(p, expect_format="test/1")
    assert_array_equal(back["h"], _ds()["h"])
    assert back.data_vars["h"][0] == ("time", "x")
    with xr.open_dataset(p, engine="h5netcdf") as x:
        assert x["h"].dims == ("time", "x")
        assert np.isnan(float(x["h"][1, 2]))
        assert float(x.attrs["mass_g"]) == 500.0


def test_failed_write_keeps_older_file(tmp_path):
    p = write_dataset(tmp_path / "a.h5", _ds())
    bad = _ds()
    bad.data_vars["h"] = (("time",), np.zeros((4, 5)))
    with pytest.raises(ValueError):
        write_dataset(p, bad)
    assert read_dataset(p)["h"].shape == (4, 5)
    assert [q.name for q in tmp_path.iterdir()] == ["a.h5"]


def test_wrong_format_and_not_hdf5(tmp_path):
    p = write_dataset(tmp_path / "a.h5", _ds())
    with pytest.raises(InputError, match="format"):
        read_dataset(p, expect_format="other/1")
    q = tmp_path / "b.h5"
    q.write_text("hello")
    with pytest.raises(InputError, match="not an HDF5"):
        read_dataset(q)
