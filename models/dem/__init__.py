"""DEM of the planar bulldozer on LAMMPS (paper, section 4.3).

Modules: :mod:`.params` (dimensionless parameters), :mod:`.inputs` (pure
LAMMPS input builders), :mod:`.run` (thin subprocess / in-process runner),
:mod:`.parse` (dump and log parsing), :mod:`.analysis` (free surface, master
curve, wedge mass, blade friction, fields, spreading fits), :mod:`.evolution` (a run window by window, order
by the blade), :mod:`.figures`; ``DATA_DIR`` the bundled predictions
(``data/*.h5``, read and written by :mod:`profilometry.io.dem`, made by
:mod:`profilometry.app.dem_bundle`; ``profilometry dem`` is :mod:`profilometry.app.dem_cli`).

Cluster job script (SLURM; the same input as here, only more ranks)::

    #!/bin/bash
    #SBATCH --job-name=bulldozer-U1
    #SBATCH --ntasks=64
    #SBATCH --time=24:00:00
    #SBATCH --output=%x.%j.out
    source ~/venvs/profilometry/bin/activate      # pip install 'profilometry[dem]'
    # the paper's slot: 150 x 5 DELTA, 20 000 grains (layer; blade 20 radii up), settled 20 000 steps with
    # the base at rest, then 4 passes; restart files every 10 000 steps:
    profilometry dem slot --paper --speed 1 --passes 4 --restart-every 10000 \\
        --np $SLURM_NTASKS --workdir $SCRATCH/paper_layer_U1 -o slot_paper_layer_U1.h5
    # after a time-out, resubmit the same line with --resume (continues from restart.slot.a/b, or from
    # the settled state if it stopped before its first restart file); no layer: --no-layer (10 000 grains)
    # lateral spreading with the layer (~1.2 M grains: 60 copies of the paper's slot), the copies
    # decorrelated first (an evolution stage of the replicated slot with perturbed velocities):
    # profilometry dem spread --from $SCRATCH/paper_layer_U1 --copies 60 --decorrelate-steps 50000 \\
    #     --steps 1300000 --np $SLURM_NTASKS -o spread_paper_layer_U1.h5
    # (its miniature, this line with 3 copies of 300 grains: tests/models/dem/test_dem_lammps.py::
    # test_the_cluster_jobs_layered_spreading_line_runs_as_a_miniature)
    # lateral spreading without the layer to the paper's t_max = 11 650 (7 420 000 steps): 200 copies (2 240 radii),
    # so that its edges stay within 0.9 of the periodic half-width to the end (models.dem.analysis.domain_check;
    # the bundled run's joint fits, extrapolated, need 173-196 copies there; its 72 hold only to t ~ 600):
    # profilometry dem spread --from $SCRATCH/paper_nolayer_U1 --copies 200 --decorrelate-steps 15000 \
    #     --decorrelate-copies 31 --steps 7420000 --sample-every 10000 --restart-every 20000 --blade-height 130 \
    #     --np $SLURM_NTASKS -o spread_paper_nolayer_U1_tmax.h5
    # the speeds around the collapse boundary (issue 28: H(U) near its minimum, Fr = 0.3 at |U_b| ~ 3), each
    # started from the evolved state of the previous speed as the paper does (no settling), 8 passes, then
    # measured window by window to see that they are steady:
    prev=$SCRATCH/paper_layer_U2                  # a finished paper-size |U_b| = 2 run (the line above, --speed 2)
    for U in 2.5 3 3.2; do
        profilometry dem slot --paper --speed $U --passes 8 --start-from $prev/restart.slot.final \
            --restart-every 10000 --np $SLURM_NTASKS --workdir $SCRATCH/paper_layer_U$U -o slot_paper_layer_U$U.h5
        profilometry dem passes --workdir $SCRATCH/paper_layer_U$U -o evolution_paper_layer_U$U.h5
        prev=$SCRATCH/paper_layer_U$U
    done

or by hand: ``mpirun -np 64 lmp -in in.0.slot -log log.0.lammps`` in the run folder.
"""

from pathlib import Path

__all__ = ["DATA_DIR"]

#: Folder of the bundled reduced DEM predictions (``slot_*.h5``, ``spread_*.h5``).
DATA_DIR = Path(__file__).parent / "data"
