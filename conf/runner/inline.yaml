kind: inline             # every stage in this process, one after the other, no Prefect server (same store, keys, outputs)
workers: 1               # (Dask only)
threads_per_worker: 1    # torch CPU threads for the render stages (1, as runner=local: the same numbers bit for bit)
address: ""              # (Dask only)
branches_per_batch: 8    # branches per rollout / render / shard stage instance
planning_slots: 1        # (local only)
dagger_slots: 3          # (local only)
mpc_processes: 0         # (stages run one at a time: nothing runs beside the MPC)
dask: {}                 # (Dask only)
