"""DEM of the planar bulldozer on LAMMPS (paper, section 4.3).

Modules: :mod:`.params` (dimensionless parameters), :mod:`.inputs` (pure
LAMMPS input builders), :mod:`.run` (thin subprocess / in-process runner),
:mod:`.parse` (dump and log parsing), :mod:`.analysis` (free surface, master
curve, wedge mass, blade friction, fields, spreading fits), :mod:`.figures`; ``DATA_DIR`` the bundled predictions
(``data/*.h5``, read and written by :mod:`profilometry.io.dem`, made by
:mod:`profilometry.app.dem_bundle`; ``profilometry dem`` is :mod:`profilometry.app.dem_cli`).

Cluster job script (SLURM; the same input as here, only more ranks)::

    #!/bin/bash
    #SBATCH --job-name=bulldozer-U1
    #SBATCH --ntasks=64
    #SBATCH --time=24:00:00
    #SBATCH --output=%x.%j.out
    source ~/venvs/profilometry/bin/activate      # pip install 'profilometry[dem]'
    # full paper scale: 150 x 5 DELTA, 20 000 particles, many passes; resumable:
    profilometry dem slot --speed 1 --nx 150 --particles 20000 --passes 50 \\
        --np $SLURM_NTASKS --workdir $SCRATCH/slot_U1 -o slot_U1.h5
    # after a time-out, resubmit with --resume added (continues from restart.slot.a/b)
    # lateral spreading (~1.2 M particles: 60 copies of the slot):
    # profilometry dem spread --from $SCRATCH/slot_U1 --copies 60 --steps 1300000 \\
    #     --np $SLURM_NTASKS -o spread_U1.h5

or by hand: ``mpirun -np 64 lmp -in in.0.slot -log log.0.lammps`` in the run folder.
"""

from pathlib import Path

__all__ = ["DATA_DIR"]

#: Folder of the bundled reduced DEM predictions (``slot_*.h5``, ``spread_*.h5``).
DATA_DIR = Path(__file__).parent / "data"
