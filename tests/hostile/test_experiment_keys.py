"""Poisoned experiment.toml keys for ``profilometry run``: the error names the key and the file."""

from __future__ import annotations

import shutil

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from tests.hostile.contract import case_dir, check_contract, examples

SETTINGS = settings(max_examples=examples(40), deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

#: (section, key, valid TOML value) of the experiment file below.
KEYS = [
    ("experiment", "mass_g", "250.0"), ("experiment", "r0_mm", "250.0"), ("experiment", "omega_rad_s", "0.05"),
    ("experiment", "delta_mm", "5.0"), ("experiment", "t0_s", "1.0"), ("experiment", "fps", "1.0"),
    ("experiment", "material", '"ballotini_1mm"'), ("video", "x_range_mm", "[0.0, 150.0]"), ("video", "dx_mm", "0.5"),
    ("sweep", "fps", "2.0"), ("sweep", "t0_s", "-6.0"), ("sweep", "dx_mm", "0.5"), ("analysis", "edge_mm", "2.0"),
    ("experiment", "y0_mm", "250.0"), ("analysis", "method", '"steger"'), ("analysis", "master_count", "15"),
]
POISON = ["nan", "inf", "-inf", "-1.0", "0.0", "1e300", '"x"', "[]", "true", "[1.0]", "[5.0, 1.0]", "[nan, 1.0]"]


def _toml(values: dict) -> str:
    sections: dict[str, list[str]] = {}
    for (sec, key, _), v in values.items():
        sections.setdefault(sec, []).append(f"{key} = {v}")
    sections.setdefault("experiment", []).insert(0, 'name = "hostile"')
    sections["calibration"] = ['rig = "rig.json"']
    sections["video"].insert(0, 'source = "dune.avi"')
    sections["sweep"][:0] = ['source = "sweep.avi"', 'traverse = "traverse.csv"', "x_range_mm = [0.0, 150.0]"]
    return "\n".join(f"[{sec}]\n" + "\n".join(lines) + "\n" for sec, lines in sections.items())


@SETTINGS
@given(key=st.sampled_from(KEYS), value=st.sampled_from(POISON))
# values the file accepts: the whole chain runs on them (the generated cases mostly fail fast at load)
@example(key=("experiment", "delta_mm", "5.0"), value="0.0")
@example(key=("experiment", "omega_rad_s", "0.05"), value="0.0")
@example(key=("sweep", "t0_s", "-6.0"), value="0.0")
def test_poisoned_experiment_key(valid, key, value):
    d = case_dir()
    for name in ("dune.avi", "sweep.avi", "traverse.csv", "rig.json"):
        shutil.copy(valid / name, d / name)
    values = {k: k[2] for k in KEYS}
    values[key] = value
    exp = d / "experiment.toml"
    exp.write_text(_toml(values))
    out = d / "out"
    inputs = [d / n for n in ("dune.avi", "sweep.avi", "traverse.csv", "rig.json", "experiment.toml")]
    check_contract(["run", str(exp), "--no-dem", "--quiet", "--out", str(out)], klass="poisoned TOML key", inputs=inputs,
                   outputs=[], names=[key[1]], folder=d)
