import os

from profilometry.app.steps import StepCache, fingerprint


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
    out.write_text("x")
    assert StepCache(tmp_path).fresh("s", "abc", [out])
    assert not StepCache(tmp_path).fresh("s", "abd", [out])
