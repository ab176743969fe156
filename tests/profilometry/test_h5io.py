import hashlib

import h5py
import numpy as np
import pytest
import xarray as xr
from numpy.testing import assert_array_equal

from profilometry.core.errors import InputError
from profilometry.io.dem import write_spread
from profilometry.io.h5 import Dataset, described, read_dataset, recording_provenance, write_dataset
from profilometry.io.piv import PivSet, write_piv


def _ds():
    rng = np.random.default_rng(0)
    h = rng.normal(size=(4, 5)).astype(np.float32)
    h[1, 2] = np.nan
    return Dataset(
        coords={"time": np.arange(4.0), "x": np.linspace(0, 2, 5), "profile": np.arange(3)},
        data_vars={"h": (("time", "x"), h), "H": (("profile",), np.array([1.0, 2.0, 3.0]))},
        attrs={"format": "test/1", "meta": {"a": 1}, "mass_g": 500.0},
        var_attrs=described({"time": ("s", "time"), "x": ("mm", "world x"), "h": ("mm", "height"), "H": ("mm", "depth")}),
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


@pytest.mark.parametrize("damage,words", [
    (lambda b: b[: len(b) // 3], "not a complete HDF5 file (truncated?)"),
    (lambda b: b"", "empty file, not HDF5"),
    (lambda b: b"\0" * len(b), "not an HDF5 file"),
])
def test_damaged_files_are_named_in_one_line_without_hdf5_text(tmp_path, damage, words):
    p = write_dataset(tmp_path / "a.h5", _ds())
    p.write_bytes(damage(p.read_bytes()))
    with pytest.raises(InputError) as exc:
        read_dataset(p)
    assert str(exc.value) == f"{p}: {words}"


def test_check_layout_names_the_file_and_the_variable(tmp_path):
    from profilometry.io.h5 import check_layout

    ds = _ds()
    spec = dict(coords={"time": "increasing", "x": "increasing"}, variables={"h": ("time", "x")})
    check_layout(ds, "a.h5", **spec)
    bad = {
        "time must be increasing": lambda d: d.coords.__setitem__("time", np.array([0.0, 2.0, 1.0, 3.0])),
        "x must be finite": lambda d: d.coords.__setitem__("x", np.array([0.0, np.nan, 1.0, 1.5, 2.0])),
        "h has shape 4x4, expected 4x5 (time, x)": lambda d: d.data_vars.__setitem__("h", (("time", "x"), np.zeros((4, 4)))),
        "variable h is missing": lambda d: d.data_vars.pop("h"),
    }
    for words, change in bad.items():
        d = _ds()
        change(d)
        with pytest.raises(InputError, match="^a.h5: " + words.replace("(", r"\(").replace(")", r"\)")):
            check_layout(d, "a.h5", **spec)
    with pytest.raises(InputError, match="holds infinite values"):
        d = _ds()
        d.data_vars["h"][1][0, 0] = np.inf
        check_layout(d, "a.h5", **spec, finite=("h",))


def test_files_written_are_sealed_and_an_edited_one_is_still_read(tmp_path):
    import h5py

    from profilometry.io.h5 import seal_state

    p = write_dataset(tmp_path / "a.h5", _ds())
    assert seal_state(p) == "intact"
    with xr.open_dataset(p, engine="h5netcdf") as x:  # the user block is invisible to other readers
        assert x["h"].shape == (4, 5)
    with h5py.File(p, "r+") as f:
        f.attrs["note"] = "edited by hand"
    assert seal_state(p) == "damaged"
    back = read_dataset(p)  # read the safe way, in a child process
    assert back.attrs["note"] == "edited by hand"
    assert_array_equal(back["h"], _ds()["h"])
    q = write_dataset(tmp_path / "b.h5", _ds())
    q.write_bytes(q.read_bytes()[:-100])
    assert seal_state(q) == "truncated"
    with pytest.raises(InputError, match="not a complete HDF5 file"):
        read_dataset(q)


def test_a_library_crash_on_a_damaged_file_stays_in_the_child(tmp_path):
    import os
    import signal

    from profilometry.io.h5 import _in_child

    p = write_dataset(tmp_path / "a.h5", _ds())
    with pytest.raises(InputError, match=r"a.h5: damaged HDF5 file: the HDF5 library crashes reading it \(SIGABRT\)"):
        _in_child(lambda path: os.abort(), p)
    with pytest.raises(InputError, match=r"\(SIGSEGV\)"):
        _in_child(lambda path: os.kill(os.getpid(), signal.SIGSEGV), p)
    with pytest.raises(InputError, match="asks for more memory"):
        _in_child(lambda path: bytearray(2**62), p)
    assert _in_child(lambda path: path.name, p) == "a.h5"


def test_a_child_that_never_finishes_is_stopped(tmp_path, monkeypatch):
    import time

    from profilometry.io import h5

    p = write_dataset(tmp_path / "a.h5", _ds())
    monkeypatch.setattr(h5, "CHILD_SECONDS", 0.5)
    t = time.perf_counter()
    with pytest.raises(InputError, match="did not finish"):
        h5._in_child(lambda path: time.sleep(60), p)
    assert time.perf_counter() - t < 10


def test_a_child_looping_on_the_cpu_is_stopped_by_its_cpu_limit(tmp_path, monkeypatch):
    """The HDF5 library can loop for ever on damaged metadata: the child's CPU limit ends it, named as damage."""
    import time

    from profilometry.io import h5

    p = write_dataset(tmp_path / "a.h5", _ds())
    monkeypatch.setattr(h5, "CHILD_SECONDS", 1.0)

    def spin(path):
        while True:
            pass

    t = time.perf_counter()
    with pytest.raises(InputError, match=r"a.h5: .*did not finish in 1 s"):
        h5._in_child(spin, p)
    assert time.perf_counter() - t < 10


def test_a_variable_without_units_or_long_name_is_refused_and_nothing_is_written(tmp_path):
    ds = _ds()
    del ds.var_attrs["h"]["units"]
    with pytest.raises(ValueError, match="'h'.*units"):
        write_dataset(tmp_path / "a.h5", ds)
    ds = _ds()
    ds.var_attrs["x"]["long_name"] = " "
    with pytest.raises(ValueError, match="'x'.*long_name"):
        write_dataset(tmp_path / "a.h5", ds)
    assert list(tmp_path.iterdir()) == []


def test_descriptions_and_provenance_round_trip(tmp_path):
    src = tmp_path / "source.bin"
    src.write_bytes(b"abc")
    ds = _ds()
    ds.attrs["source"] = str(src)
    with recording_provenance(command="profilometry test --x 1", experiment="e.toml"):
        p = write_dataset(tmp_path / "a.h5", ds)
    back = read_dataset(p)
    assert back.var_attrs["h"] == {"units": "mm", "long_name": "height"}
    assert back.var_attrs["profile"] == {"units": "1", "long_name": "index of the profile"}  # an index describes itself
    assert back.attrs["command"] == "profilometry test --x 1" and back.attrs["experiment"] == "e.toml"
    assert back.attrs["source_sha256"] == hashlib.sha256(b"abc").hexdigest()
    assert back.attrs["software"].startswith("profilometry ")
    # outside the block: the process's own command line
    assert "profilometry test" not in read_dataset(write_dataset(tmp_path / "b.h5", _ds())).attrs["command"]


def test_dem_and_piv_files_are_described(tmp_path):
    nt, ny, nx = 2, 3, 4
    series = {"time": np.arange(nt, dtype=float), "y": np.linspace(-1, 1, ny), "x": np.arange(nx, dtype=float),
              "H_lateral": np.ones((nt, ny)), "h_centre": np.ones((nt, nx)), "H": np.ones(nt), "novel": np.zeros(nt)}
    dem = write_spread(tmp_path / "spread.h5", series, {"speed": 1.0})
    f = np.zeros((nt, ny, nx))
    piv = write_piv(tmp_path / "piv.h5", PivSet(np.arange(nx), np.arange(ny), np.arange(nt), np.ones(nt), np.arange(nt), f, f, f, f,
                                                 f, f, f, f, np.ones((nt, ny, nx), bool)))
    for p in (dem, piv):
        with xr.open_dataset(p, engine="h5netcdf") as x:
            for name in x.variables:
                assert x[name].attrs.get("units") and x[name].attrs.get("long_name"), (p.name, name)
    with xr.open_dataset(piv, engine="h5netcdf") as x:
        assert x["valid"].dtype == bool and x["U_x"].attrs["units"] == "mm s-1"


def test_signalling_nans_read_back_as_quiet_nans(tmp_path):
    """A flipped byte can leave a signalling NaN in float data: it reads back as NaN that casts and sums without a warning
    (warnings are errors in this suite)."""
    p = write_dataset(tmp_path / "a.h5", _ds())
    bits = np.array([0x7F800001, 0xFF800123], dtype=np.uint32).view(np.float32)
    with h5py.File(p, "r+") as f:
        f["h"][0, :2] = bits
        f.attrs["mass_g"] = bits.astype(np.float32)[0]
    raw = h5py.File(p, "r")["h"][0, :2]
    with pytest.warns(RuntimeWarning):
        np.asarray(raw, dtype=np.float64)  # the trap this guards against
    back = read_dataset(p)
    h = np.asarray(back["h"], dtype=np.float64)
    assert np.isnan(h[0, :2]).all() and np.isnan(h[1, 2])
    assert_array_equal(h[2:], _ds()["h"][2:])
    assert np.isnan(float(back.attrs["mass_g"]))
