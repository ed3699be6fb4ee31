"""``python -m ni_mav`` is the same as the ``ni-mav`` command."""

from ni_mav.cli import main

# Guarded: worker processes started with "spawn" (Dask's LocalCluster, multiprocessing) import
# the parent's main module again, and must not run the command a second time.
if __name__ == "__main__":
    raise SystemExit(main())
