# Dask configuration for the workers of commnav sweeps (the same setting as WORKER_CONFIG in
# commnav_swarm/analysis/executors.py, which the LocalCluster of `--executor dask` applies itself).
#
# A Dask nanny starts its worker process with MALLOC_TRIM_THRESHOLD_=65536 by default. Any explicit value of that
# variable turns off glibc's adaptive mmap threshold, and a run — which allocates and frees many NumPy arrays —
# then spends ~70 % more CPU time (measured: 3.1 s instead of 1.85 s for three fig4 runs of 300 steps). `null` leaves
# the variable unset. docker/dask/compose.yaml mounts this file; for workers started by hand:
#   DASK_CONFIG=docker/dask/dask.yaml dask worker tcp://HOST:8786 --nthreads 1
distributed:
  nanny:
    pre-spawn-environ:
      MALLOC_TRIM_THRESHOLD_: null
