"""Runs on LAMMPS itself (the dem/test extras install it): contact law and a tiny slot."""


import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

import models.dem as dem_package
from models.dem import inputs as I
from models.dem.analysis import analyse_slot, analyse_spread, copies_rms_offset
from models.dem.params import ContactParams, SlotParams
from models.dem.parse import iter_dump, parse_series_text
from models.dem.run import decorrelate_copies, run_in_process, run_lammps, run_slot, run_spread, spread_setup
from profilometry.app.cli import main
from profilometry.core.errors import InputError
from profilometry.io.dem import read_slot

C = ContactParams()


def _collide(tmp_path, *, in_process=False, **kw):
    text = I.collision_input_text(C, out_file="c.txt", **kw)
    if in_process:
        run_in_process(text, tmp_path)
    else:
        run_lammps(text, tmp_path, quiet=True)
    return np.loadtxt(tmp_path / "c.txt")


def test_head_on_collision_restitution_is_zero(tmp_path):
    a = _collide(tmp_path, in_process=True, v_normal=1.0, steps=600)
    v1, v2 = a[-1, 1], a[-1, 3]
    e = (v1 - v2) / 1.0
    assert abs(e) < 1e-6  # measured: ~1e-14
    assert v1 + v2 == pytest.approx(1.0)  # momentum
    assert v1 == pytest.approx(0.5, abs=1e-6)


def test_collision_with_frozen_particle(tmp_path):
    a = _collide(tmp_path, v_normal=2.0, frozen_target=True, steps=600)
    assert abs(a[-1, 3]) < 1e-6  # the grain stops dead on an immobile one
    assert np.allclose(a[:, 1:3], 0)  # the frozen one never moves


def test_coulomb_friction_while_sliding(tmp_path):
    # grazing a frozen grain, tangential speed 3 > normal speed 1: slides throughout
    a = _collide(tmp_path, v_normal=1.0, v_tangential=3.0, start_x=-2.05, frozen_target=True, steps=300)
    F = -a[:, 6:8]  # force on the mobile grain
    r = a[:, 8:10]
    n = r / np.linalg.norm(r, axis=1)[:, None]
    fn = (F * n).sum(1)
    ft = F[:, 1] * n[:, 0] - F[:, 0] * n[:, 1]
    m = np.abs(fn) > 0.5
    assert m.sum() > 10
    np.testing.assert_allclose(np.abs(ft[m] / fn[m]), 0.3, rtol=1e-6)
    assert (a[m, 5] != 0).any()  # friction spins the grain


def test_max_overlap_below_one_percent(tmp_path):
    # relative impact speed 5 (above the fastest base speed bundled): overlap < 1 % of a radius
    a = _collide(tmp_path, v_normal=5.0, steps=400)
    gap = 0.5 + np.cumsum(a[:, 1] - a[:, 3]) * C.dt  # surface separation (x2 starts at -2.5)
    assert 0 < -gap.min() < 0.01


@pytest.fixture(scope="module")
def tiny_slot(tmp_path_factory):
    wd = tmp_path_factory.mktemp("slot")
    p = SlotParams(speed=2.0, layer=False, particles=500, nx=16, ny=3, behind=3, blade_height=40.0,
                   steps=6000, sample_every=500, seed=4)
    run_slot(p, wd, quiet=True)
    return wd, p


def test_tiny_slot_conserves_particles_and_builds_a_wedge(tiny_slot):
    wd, p = tiny_slot
    frames = list(iter_dump(wd / "dump.0.slot"))
    assert frames[-1].step == 6000
    assert all(len(f) == p.particles for f in frames)
    assert len(np.unique(frames[-1]["id"])) == p.particles
    res = analyse_slot(wd, p, steady_fraction=0.3)
    a = res.attrs
    assert a["M_w"] > 0.5 * p.particles  # most grains ride with the blade
    x, h = res.x, res.h
    near = np.nanmean(h[(x > 0) & (x < 6)])
    far = np.nanmean(np.where(np.isfinite(h[(x > 25) & (x < 30)]), h[(x > 25) & (x < 30)], 0.0))
    assert near > far + 5  # a wedge against the blade
    assert a["F_x"] < 0 and a["mu_x"] > 0.1  # the dune pushes the blade back


def test_tiny_slot_resume_continues(tiny_slot, tmp_path):
    wd, p = tiny_slot

    wd2 = tmp_path / "copy"
    shutil.copytree(wd, wd2)
    p2 = p.replace(steps=7000)
    run = run_slot(p2, wd2, resume=True, quiet=True)
    assert len(run.series) == 2
    s1 = parse_series_text(run.series[1].read_text())
    assert s1[-1, 0] == 7000 and s1[0, 0] > 5000
    fr = list(iter_dump(run.dumps[1]))
    assert len(fr[-1]) == p.particles and fr[-1].step == 7000


def test_tiny_spread_from_the_slot(tiny_slot, tmp_path):

    wd, p = tiny_slot
    run, res, yc = run_spread(wd, p, tmp_path / "spread", copies=4, steps=1000, sample_every=500, quiet=True)
    q = run.params
    assert q.ny == 4 * p.ny and yc == pytest.approx(q.width / 2)
    assert 0.1 * 4 * p.particles < q.particles < 4 * p.particles  # the half-cone cut removed grains
    frames = list(iter_dump(run.dumps[0]))
    assert all(len(f) == q.particles for f in frames)
    first = frames[0]
    rho = np.hypot(np.maximum(first["x"], 0), first["y"] - yc)
    near, far = rho < 4, rho > 20
    assert np.percentile(first["z"][near], 90) > np.percentile(first["z"][far], 90) + 2  # a mound at the blade centre
    ser, fits = analyse_spread(tmp_path / "spread", q, y_centre=yc, h_layer=0.0)
    assert len(ser["time"]) == len(frames) and np.isfinite(ser["H"]).all() and (ser["H"] > 2).all()
    assert {f"{a}_{k}" for a in ("A", "p", "t_v") for k in "HXY"} <= set(fits)
    assert fits["V"] > 0 and np.isfinite(ser["V"]).all()
    # the wedge mass M_w(t) of the series (no layer: every grain rides with the blade, M_w about the grains)
    mw = ser["M_w"][1:]  # block averages: none yet at step 0
    assert np.isfinite(mw).all() and np.all(np.abs(mw - q.particles) < 0.5 * q.particles)
    assert {"joint_p1", "joint_p2", "joint_mu"} <= set(fits)  # (p_M needs 4 samples of M_w: tested without LAMMPS)
    # grains are conserved, and the mound's volume with them (to the surface's resolution)
    assert np.ptp(ser["V"]) < 0.2 * np.mean(ser["V"])


def test_dem_spread_cli(tiny_slot, tmp_path):

    wd, p = tiny_slot
    out = tmp_path / "spread.h5"
    assert main(["dem", "spread", "--from", str(wd), "--copies", "3", "--steps", "1000", "--sample-every", "500",
                 "-q", "-o", str(out)]) == 0
    ds = read_slot(out)
    assert ds.attrs["kind"] == "spread" and ds.attrs["copies"] == 3 and "Y_ratio" in ds.attrs
    assert ds["h_centre"].shape == (len(ds["time"]), len(ds["x"])) and "y_plus" in ds
    assert ds["H_lateral"].shape == (len(ds["time"]), len(ds["y"]))
    assert main(["dem", "spread", "--from", str(tmp_path / "nothing"), "-o", str(out)]) == 2
    # how far it ran: finished here; a run stopped early is analysed to its last dump and says so
    assert ds.attrs["run_finished"] and int(ds.attrs["steps_run"]) == int(ds.attrs["steps_planned"]) == 1000
    (Path(str(out) + ".run") / "restart.slot.final").unlink()
    part = tmp_path / "part.h5"
    assert main(["dem", "spread", "--from", str(wd), "--copies", "3", "--steps", "1000", "--analyse-only",
                 "--workdir", str(out) + ".run", "-q", "-o", str(part)]) == 0
    assert not read_slot(part).attrs["run_finished"] and float(read_slot(part).attrs["time_run"]) == pytest.approx(1000 * p.contact.dt)
    for bad in (["--decorrelate-copies", "1"], ["--decorrelate-copies", "4"], ["--restart-every", "0"]):
        assert main(["dem", "spread", "--from", str(wd), "--copies", "3", "-q", "-o", str(tmp_path / "x.h5"), *bad]) == 2


def test_a_band_of_decorrelated_copies_is_centred_in_the_wider_domain(tiny_slot, tmp_path):
    """The paper-size spreading decorrelates only the copies under the half-cone (31 of 72)."""
    wd, p = tiny_slot
    band, copies = 11, 14
    wide, _, after = decorrelate_copies(wd, p, tmp_path, copies=band, steps=300, in_process=True)
    q, text, res, yc = spread_setup(wd, p, copies=copies, steps=100, sample_every=50, wide=wide, band_copies=band)
    full, *_ = spread_setup(wd, p, copies=copies, steps=100, sample_every=50)
    assert q.ny == copies * p.ny and yc == pytest.approx(q.width / 2)
    assert q.particles == pytest.approx(full.particles, rel=0.1)  # the same half-cone, cut from the evolved band
    lines = text.splitlines()
    start = lines.index("Atoms # sphere") + 2
    end = lines.index("", start)
    atoms = np.array([[float(v) for v in ln.split()[:7]] for ln in lines[start:end]])  # id type diameter density x y z
    mobile = atoms[atoms[:, 1] == I.MOBILE]
    assert len(mobile) == q.particles and np.abs(mobile[:, 5] - yc).max() <= band * p.width / 2
    assert abs(np.mean(mobile[:, 5]) - yc) < 3.0
    with pytest.raises(InputError, match="--decorrelate-copies: 3 copies"):
        spread_setup(wd, p, copies=copies, steps=100, sample_every=50, wide=wide[: 3 * p.particles], band_copies=3)


def test_gran_hooke_is_the_same_contact_law(tmp_path):
    # two mobile grains, oblique impact (sliding, then rolling): the faster kernel gives the same trajectories

    runs = {}
    for style in ("granular", "gran/hooke"):
        c = dataclasses.replace(C, style=style)
        wd = tmp_path / style.replace("/", "_")
        wd.mkdir()
        run_lammps(I.collision_input_text(c, out_file="c.txt", v_normal=1.0, v_tangential=0.8, start_x=-2.3, steps=500),
                   wd, quiet=True)
        runs[style] = np.loadtxt(wd / "c.txt")
    a, b = runs["granular"], runs["gran/hooke"]
    assert np.abs(a[:, 1:6]).max() > 0.1  # something happened
    # measured: 2e-11 head on; 3e-4 of the speeds when sliding (the kernels differ in rounding and in the
    # slip velocity's details), where the velocities change by ~0.1-0.3
    np.testing.assert_allclose(b[:, 1:6], a[:, 1:6], rtol=0, atol=1e-3)
    with pytest.raises(ValueError, match="style"):
        dataclasses.replace(C, style="hertz").validate()


def _by_id(frame, key):
    return frame[key][np.argsort(frame["id"])]


def test_settled_run_stopped_and_resumed_matches_an_uninterrupted_one(tmp_path):
    # the paper-size runner on a miniature: settle (base at rest), run, "stop" (the final restart file is
    # removed, as if killed after the periodic one), resume; against the same run uninterrupted
    p = SlotParams(speed=2.0, layer=True, gap=4.0, particles=300, nx=16, ny=3, behind=3, blade_height=40.0,
                   steps=1200, sample_every=200, seed=5)
    run_slot(p, tmp_path / "full", settle_steps=400, restart_every=200, in_process=True)
    run_slot(p.replace(steps=600), tmp_path / "part", settle_steps=400, restart_every=200, in_process=True)
    (tmp_path / "part" / "restart.slot.final").unlink()
    run = run_slot(p, tmp_path / "part", resume=True, restart_every=200, in_process=True)
    assert len(run.series) == 2
    full = {f.step: f for f in iter_dump(tmp_path / "full" / "dump.0.slot")}
    resumed = {f.step: f for f in iter_dump(run.dumps[1])}
    assert sorted(resumed) == [600, 800, 1000, 1200]
    a, b = full[1200], resumed[1200]
    assert len(b) == p.particles and np.array_equal(np.sort(a["id"]), np.sort(b["id"]))
    moved = np.abs(_by_id(a, "x") - _by_id(full[1000], "x")).max()  # ~0.5 radii in 200 steps
    # LAMMPS recomputes the forces from the full-step velocities on reading a restart (the damping saw the
    # half-step ones): a one-off kick of order dt; measured 0.014 radii after 600 steps, no exponential growth
    for key in ("x", "z"):
        assert np.abs(_by_id(a, key) - _by_id(b, key)).max() < 0.1 * moved
    sf = parse_series_text((tmp_path / "full" / "series.0.txt").read_text())
    sr = parse_series_text(run.series[1].read_text())
    np.testing.assert_allclose(sr[:, 4], sf[sf[:, 0] > 600, 4], rtol=5e-3)  # sum of vx: M_w(t)
    # the settled state was the start: the grains had packed before the base moved
    assert (tmp_path / "part" / "settle" / "restart.settle.final").exists()
    settle = parse_series_text((tmp_path / "part" / "settle" / "series.settle.txt").read_text())
    assert abs(settle[-1, 4]) < 0.05 * abs(sf[0, 4])


def test_copies_decorrelate_before_the_half_cone_cut(tiny_slot, tmp_path):
    wd, p = tiny_slot
    wide, before, after = decorrelate_copies(wd, p, tmp_path, copies=3, steps=1000, in_process=True)
    assert before < 1e-9  # replicate_y: identical copies
    assert after > 0.5  # measured 1.6 radii (0.0003 without the velocity noise)
    assert len(wide) == 3 * p.particles
    q, text, res, yc = spread_setup(wd, p, copies=3, steps=100, sample_every=50, wide=wide)
    assert 0.1 * 3 * p.particles < q.particles < 3 * p.particles and yc == pytest.approx(q.width / 2)
    n_atoms = int(text.splitlines()[2].split()[0])
    assert n_atoms > q.particles  # plus the base and the blade
    assert copies_rms_offset(np.arange(1, len(wide) + 1), wide, n_per_copy=p.particles, width=p.width) == after


def test_dem_slot_analyse_only_states_size_window_and_throughput(tiny_slot, tmp_path):
    wd, p = tiny_slot
    out = tmp_path / "a.h5"
    assert main(["dem", "slot", "--analyse-only", "--workdir", str(wd), "-q", "-o", str(out)]) == 0
    a = read_slot(out).attrs
    assert a["slot"].startswith("16 x 3 DELTA") and int(a["particles"]) == p.particles
    assert int(a["steps_run"]) == 6000 and int(a["ranks"]) == 1 and float(a["atom_steps_per_s"]) > 1e5
    assert len(a["steady_window_time"]) == 2 and "steady_window" in a["steady_rule"]


def test_a_spreading_set_up_started_again_reuses_its_decorrelation(tiny_slot, tmp_path):
    wd, p = tiny_slot
    kw = dict(copies=4, steps=200, sample_every=100, quiet=True, decorrelate_steps=200, in_process=True)
    run_spread(wd, p, tmp_path / "s", **kw)
    dump = tmp_path / "s" / "decorrelate" / "dump.0.slot"
    stamp = dump.stat().st_mtime_ns
    run, _, _ = run_spread(wd, p, tmp_path / "s", **kw | {"sample_every": 50})  # started again with denser dumps
    assert dump.stat().st_mtime_ns == stamp and len(list(iter_dump(run.dumps[0]))) == 5
    run_spread(wd, p, tmp_path / "s", **kw | {"decorrelate_steps": 100})  # another decorrelation: run anew
    assert dump.stat().st_mtime_ns != stamp


def test_a_resumed_spreading_part_supersedes_the_frames_it_repeats(tiny_slot, tmp_path):
    """A spreading run resumed from a restart file writes its dumps again from that step (dump.1.slot)."""
    wd, p = tiny_slot
    run, _, yc = run_spread(wd, p, tmp_path / "s", copies=4, steps=400, sample_every=100, quiet=True, in_process=True)
    q = run.params
    whole, _ = analyse_spread(tmp_path / "s", q, y_centre=yc, h_layer=0.0)
    text = (tmp_path / "s" / "dump.0.slot").read_text()
    frames = text.split("ITEM: TIMESTEP\n")[1:]
    (tmp_path / "s" / "dump.1.slot").write_text("".join("ITEM: TIMESTEP\n" + f for f in frames[2:]))  # from step 200 on
    again, _ = analyse_spread(tmp_path / "s", q, y_centre=yc, h_layer=0.0)
    np.testing.assert_array_equal(again["time"], whole["time"])
    np.testing.assert_allclose(again["Y"], whole["Y"])


def _job_script_spread_line() -> list[str]:
    """The layered spreading line of the cluster job script (``models.dem``'s docstring), as argv."""
    lines = [ln.strip().lstrip("#").strip() for ln in dem_package.__doc__.splitlines()]
    i = next(k for k, ln in enumerate(lines) if ln.startswith("profilometry dem spread"))
    text = " ".join(ln.rstrip("\\").strip() for ln in lines[i:i + 2])
    return text.split()[1:]


def test_the_cluster_jobs_layered_spreading_line_runs_as_a_miniature(tmp_path):
    """Issue 16: the job script's layered spreading (about 1.2 M grains on a cluster), run with its own options
    on a miniature layered slot (2 copies of 300 grains instead of 60 of 20 000, hundreds of steps)."""
    slot = tmp_path / "paper_layer_U1"
    p = SlotParams(speed=2.0, layer=True, gap=4.0, particles=300, nx=16, ny=3, behind=3, blade_height=40.0,
                   steps=1200, sample_every=200, seed=5)
    run_slot(p, slot, settle_steps=200, in_process=True)
    argv = _job_script_spread_line()
    assert argv[:2] == ["dem", "spread"] and "--decorrelate-steps" in argv and "--decorrelate-copies" not in argv
    small = {"$SCRATCH/paper_layer_U1": str(slot), "60": "3", "50000": "200", "1300000": "300", "$SLURM_NTASKS": "1",
             "spread_paper_layer_U1.h5": str(tmp_path / "spread.h5")}
    argv = [small.get(a, a) for a in argv]
    assert set(small.values()) <= set(argv)  # every option of the line was found and shrunk
    assert main(argv + ["--sample-every", "100", "-q"]) == 0
    a = read_slot(tmp_path / "spread.h5").attrs
    assert a["layer"] and float(a["h_layer"]) > 0 and int(a["copies"]) == 3 and a["source_run"] == "paper_layer_U1"
    assert int(a["decorrelate_steps"]) == 200 and float(a["copies_rms_offset_after"]) > float(a["copies_rms_offset_before"])
    assert a["run_finished"] and int(a["steps_run"]) == 300


def test_static_friction_kernel_caps_the_tangential_force_at_coulomb(tmp_path):
    """gran/hooke/history (the paper's static-friction alternative, issue 28): a tangential spring over the contact,
    capped at mu |F_n|: sliding at first (|F_t| = mu |F_n|), never above it."""
    c = dataclasses.replace(C, style="gran/hooke/history")
    assert "pair_style gran/hooke/history" in I.collision_input_text(c, v_normal=1.0)
    run_lammps(I.collision_input_text(c, out_file="c.txt", v_normal=1.0, v_tangential=3.0, start_x=-2.05,
                                      frozen_target=True, steps=300), tmp_path, quiet=True)
    a = np.loadtxt(tmp_path / "c.txt")
    F, r = -a[:, 6:8], a[:, 8:10]
    n = r / np.linalg.norm(r, axis=1)[:, None]
    fn, ft = (F * n).sum(1), F[:, 1] * n[:, 0] - F[:, 0] * n[:, 1]
    m = np.abs(fn) > 0.5
    ratio = np.abs(ft[m] / fn[m])
    assert m.sum() > 10 and ratio.max() == pytest.approx(0.3, rel=1e-3) and np.all(ratio <= 0.3 * (1 + 1e-6))
