"""Output layer: one schema, the run/sweep/natconv writers, checkpoint, one reader.

Layout of a run file, format version 2 (H5MD 1.1 for the trajectories; every
``value`` dataset has a ``unit`` attribute; T snapshots, S series intervals, F
field snapshots; ``step`` (int64) = round(t / dt) DEM steps; elements sharing a
clock hard-link the same ``step``/``time`` datasets)::

    (userblock)                         bytes 0-511, before HDF5's superblock: b"VIGS-GEN" and the
                                        writer's uint64 generation counter (odd while it writes)
    /h5md                               attrs: version [1, 1]; author/name, creator/{name, version}
    /particles/spheres/box              attrs: dimension 3, boundary [none, none, none];
                                        edges (3,) m container bounding box, offset (3,) m
    /particles/spheres/position/{value (T, N, 3) m, step (T,), time (T,) s}   t = 0 at vibration start
    /particles/spheres/velocity/...         (T, N, 3) m/s
    /particles/spheres/angular_velocity/... (T, N, 3) rad/s
    /particles/spheres/contact_force/...    (T, N, 3) N   sum of contact forces on each sphere
    /observables/wall_displacement/{value (T,) m, step, time}   layer a sin(2 pi f t), snapshot clock
    /observables/kinetic_energy/{value (S,) J, step (S,), time (S,) s}   E_TK, end of each interval
    /observables/rotational_energy/...      (S,) J
    /observables/new_contacts/...           (S, 5) 1   attrs: columns
    /vigs_jax                           attrs: format "vigs_jax-run", version 2, package_version,
                                        created, config (YAML)
    /vigs_jax/static/wall_sites         (Nw, 3) m  layer centres at zero displacement
    /vigs_jax/static/radius             ()  m      attrs: mass [kg]
    /vigs_jax/initial/position          (N, 3) m   packing at t = 0 (settled)
    /vigs_jax/checkpoint                the full model state after the last complete chunk,
                                        one dataset per pytree leaf named by its path
                                        (vigs_jax.outputs.checkpoint); attrs: time [s]

An immersed run adds::

    /particles/spheres/fluid_force/...  (T, N, 3) N   stress part of the hydrodynamic force;
                                        total = fluid_force + buoyancy
    /particles/spheres/fluid_torque/... (T, N, 3) N m
    /observables/fluid_kinetic_energy/... (S,) J;  /observables/cfl/... (S,) 1
    /vigs_jax/static/buoyancy           (3,) N     -rho_f V_p g, the same on every sphere
    /vigs_jax/static/grid               attrs: shape, dx [m], origin [m] (cell (i,j,k) centred at
                                        origin + (i+1/2, j+1/2, k+1/2) dx)
    /fields/velocity/{value (F, nz, ny, nx, 3) m/s, step, time}   at cell centres, (u_x, u_y, u_z)
    /fields/pressure/...                (F, nz, ny, nx) Pa  without the hydrostatic part
    /fields/alpha/...                   (F, nz, ny, nx) 1   fluid fraction
                                        (axes z, y, x as XDMF reads a 3DCoRectMesh;
                                        RunFile.fields returns (F, x, y, z[, 3]))
    RUN.xdmf                            next to the file, entries appended (outputs.xdmf)

Every element is appended chunk by chunk, each chunk one unit of :mod:`.live` (the
base of the run, sweep and natural-convection writers): space reserved first (a full
disk stops the run before the file is touched), the checkpoint written beside the old
one (``/vigs_jax/checkpoint_new``) and moved in, a failure part-way rolled back to the
last complete chunk, signals held until the unit ends (:mod:`.signals`). One writer per
file: an fcntl lock taken before HDF5 opens it, the holder's pid in the ``writer_pid``
attribute of /vigs_jax (:mod:`.lock`). Readers welcome: a generation counter in the
file's 512-byte userblock is odd while a unit is written; ``live.read_live`` retries a
read that met one (docs/reliability.md). Sweep and natural-convection files:
:mod:`.sweep_file`, :mod:`.natconv_file`.
"""
from .checkpoint import load_state, save_state
from .reader import RunFile, open_run, read_fields
from .run_file import RunWriter, load_checkpoint, read_config_yaml, truncate_after
from .schema import FORMAT, VERSION, Quantity
from .sweep_file import SweepWriter, open_sweep, read_summary
from .xdmf import write_xdmf

__all__ = ["FORMAT", "VERSION", "Quantity", "RunFile", "RunWriter", "SweepWriter", "load_checkpoint", "load_state",
           "open_run", "open_sweep", "read_config_yaml", "read_fields", "read_summary", "save_state",
           "truncate_after", "write_xdmf"]
