kind: dask               # prefect-dask DaskTaskRunner
workers: 2               # LocalCluster worker processes (one per core here)
threads_per_worker: 1
address: ""              # tcp://host:port attaches to an existing Dask cluster (Slurm, Kubernetes, ...)
branches_per_batch: 8
planning_slots: 1        # (local only: Dask schedules its own workers)
dagger_slots: 3          # (local only: Dask schedules its own workers)
render_slots: 2          # (local only: Dask schedules its own workers)
mpc_processes: 0         # (each Dask worker is a process already)
dask:                    # Dask settings while a run lasts (they shape the LocalCluster started here)
  distributed:
    nanny:
      pre-spawn-environ:
        # Dask makes glibc trim the heap after every 64 KiB freed: rendering's large temporaries then cost ~1.5x the
        # CPU in a worker. null leaves glibc's own adaptive threshold.
        MALLOC_TRIM_THRESHOLD_: null
    worker:
      preload: [tasks.catalog]  # import the stage code as the workers start, side by side, not at each one's first task
      profile:
        enabled: false   # the statistical profiler samples every worker thread's stack every 10 ms
    scheduler:
      allowed-failures: 3  # reruns of a task whose worker died while running it, before the run fails
