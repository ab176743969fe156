"""Benchmark: edges (1 mm threshold), maximum and volume on synthetic traverse sweeps with known truth (issue 15).

Four geometries of :class:`profilometry.synthetic.dune.DuneModel` (three
parabolic lateral profiles and the rotating model's flat-topped one), three
seeds each, 4 sweeps at 250 mm/s and 100 fps covering the whole dune, 0.3 mm
noise, a 3-4.5 mm blind zone at the blade and 20 % of the frames with a
dropout.  Prints the largest error of y-, y+ (against the truth at the time
of the frame that saw the edge), y_max (at the sweep time) and of the volume
of each sweep (:func:`profilometry.analysis.surface.surface_from_profiles`,
against ``V = m / rho``).  Run it on this tree and on another to compare::

    PYTHONPATH=. python benchmarks/lateral_edges.py
"""

from __future__ import annotations

import numpy as np

from profilometry.analysis.lateral import lateral_profiles
from profilometry.synthetic.dune import DuneModel, synthetic_profiles, traverse_frames

try:  # the surface is new with issue 15: an older tree measures the edges only
    from profilometry.analysis.surface import surface_from_profiles
except ImportError:  # pragma: no cover
    surface_from_profiles = None

GEOMETRIES = {
    "ballotini 1000 g, parabolic": (dict(), (60.0, 700.0)),
    "sand 750 g, parabolic": (dict(material="sand", mass_g=750.0), (60.0, 700.0)),
    "grit 1500 g r0 350, parabolic": (dict(material="grit", mass_g=1500.0, r0_mm=350.0), (100.0, 700.0)),
    "ballotini 250 g, model (flat top)": (dict(lateral="model", mass_g=250.0), (20.0, 900.0)),
}


def main() -> None:
    for name, (kw, (ya, yb)) in GEOMETRIES.items():
        worst = np.zeros(4)
        missing = 0
        for seed in (0, 1, 2):
            m = DuneModel(**kw)
            t, y = traverse_frames(12.0, y_start=ya, y_end=yb, speed_mm_s=250.0, fps=100.0, n_sweeps=4, pause_s=10.0)
            ps = synthetic_profiles(m, t, y, noise_mm=0.3, dropout_fraction=0.2, rng=np.random.default_rng(seed))
            lat = lateral_profiles(ps, edge_mm=1.0)
            for k in range(len(lat.time)):
                near = np.abs(ps.time - lat.time[k]) < 3.0
                for side, ye in ((0, lat.y_minus[k]), (1, lat.y_plus[k])):
                    if not np.isfinite(ye):
                        missing += 1
                        continue
                    j = np.argmin(np.abs(ps.y[near] - ye))
                    worst[side] = max(worst[side], abs(ye - m.edges(ps.time[near][j], threshold=1.0)[side]))
                worst[2] = max(worst[2], abs(lat.y_max[k] - float(m.y_max(lat.time[k]))))
            if surface_from_profiles is not None and kw.get("lateral") != "model":  # the model conserves a wedge's volume, not V
                surf = surface_from_profiles(ps)
                worst[3] = max(worst[3], float(np.max(np.abs(surf.volume_mm3 / m.volume_mm3 - 1.0))) * 100.0)
        vol = f"  volume {worst[3]:.2f} %" if surface_from_profiles is not None and kw.get("lateral") != "model" else ""
        print(f"{name:36s} |y- err| {worst[0]:.2f} mm  |y+ err| {worst[1]:.2f} mm  |y_max err| {worst[2]:.2f} mm"
              f"  edges missing {missing}{vol}", flush=True)


if __name__ == "__main__":
    main()
