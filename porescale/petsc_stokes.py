"""Old import path of :mod:`porescale.stokes.petsc`, kept for one release (the same module object);
``mpiexec -n N python -m porescale.petsc_stokes SNAPSHOT.npz ...`` still runs
:func:`porescale.stokes.petsc_main.main`."""
import sys

if __name__ == "__main__":
    from porescale.stokes.petsc_main import main

    sys.exit(main())
else:
    import porescale.stokes.petsc as _module

    sys.modules[__name__] = _module
