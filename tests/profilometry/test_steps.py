import json
import os

import h5py
import numpy as np

from profilometry.app.steps import StepCache, fingerprint, readable


def test_fingerprint_changes_with_params_and_files(tmp_path):
    f = tmp_path / "a.txt"
    f.write_text("1")
    a = fingerprint({"k": 1}, [f])
    assert fingerprint({"k": 1}, [f]) == a
    assert fingerprint({"k": 2}, [f]) != a
    f.write_text("22")
    os.utime(f, ns=(1, 10**9))
    assert fingerprint({"k": 1}, [f]) != a


def test_glob_and_missing_files(tmp_path):
    (tmp_path / "x1.png").write_text("a")
    fp1 = fingerprint({}, [str(tmp_path / "*.png")])
    (tmp_path / "x2.png").write_text("b")
    assert fingerprint({}, [str(tmp_path / "*.png")]) != fp1
    assert fingerprint({}, [tmp_path / "none"]) != fingerprint({}, [])


def test_cache_fresh_only_with_outputs(tmp_path):
    c = StepCache(tmp_path)
    out = tmp_path / "o.h5"
    c.done("s", "abc")
    assert not c.fresh("s", "abc", [out])
    with h5py.File(out, "w") as f:
        f["x"] = np.arange(3.0)
    assert StepCache(tmp_path).fresh("s", "abc", [out])
    assert not StepCache(tmp_path).fresh("s", "abd", [out])


def test_a_corrupt_output_makes_the_step_run_again(tmp_path):
    out = tmp_path / "o.h5"
    with h5py.File(out, "w") as f:
        f["x"] = np.arange(1000.0)
    c = StepCache(tmp_path)
    c.done("s", "abc", [out])
    assert StepCache(tmp_path).fresh("s", "abc", [out])
    out.write_bytes(out.read_bytes()[: out.stat().st_size // 2])  # truncated
    assert not StepCache(tmp_path).fresh("s", "abc", [out])


def test_a_step_is_marked_done_only_once_its_outputs_read_back(tmp_path):
    good, bad = tmp_path / "a.json", tmp_path / "b.json"
    good.write_text('{"a": 1}')
    bad.write_text('{"a": NaN}')
    c = StepCache(tmp_path)
    c.done("s", "abc", [good, bad])
    assert "s" not in json.loads((tmp_path / ".steps.json").read_text()) if (tmp_path / ".steps.json").exists() else True
    assert not StepCache(tmp_path).fresh("s", "abc", [good])
    c.done("s", "abc", [good])
    assert StepCache(tmp_path).fresh("s", "abc", [good])
    assert not list(tmp_path.glob(".*.part*")) and not list(tmp_path.glob("*.tmp"))


def test_readable_knows_the_output_kinds(tmp_path):
    (tmp_path / "e.csv").write_text("x_mm,h_mm\n")
    (tmp_path / "f.csv").write_text("x_mm,h_mm\n0,1\n")
    (tmp_path / "g.png").write_bytes(b"not a png")
    (tmp_path / "h.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    assert [readable(tmp_path / n) for n in ("e.csv", "f.csv", "g.png", "h.h5", "missing.json")] == [False, True, False, False, False]
