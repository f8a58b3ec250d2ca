kind: local              # Prefect's thread pool in this process
workers: 1               # (Dask only)
threads_per_worker: 1    # (Dask only)
address: ""              # (Dask only) tcp://host:port of an existing scheduler; "" starts a LocalCluster
branches_per_batch: 8    # branches per rollout / render / shard task (coarse: Prefect costs tens of ms a task)
planning_slots: 1        # centroid / tree / trajectory stages at once, in plan order (0: all ready ones)
dagger_slots: 3          # DAgger flight stages at once, in plan order: one flies while another relabels
render_slots: 2          # shard stages (render + perceive + write) at once, in plan order (0: all ready ones): the
                         # renders share this process's GIL, and more at once only starve the MPC workers
mpc_processes: 2         # worker processes for the MPC: expert rollouts beside the renders, DAgger relabelling beside the
                         # flights (0: in the stage's thread, one solve at a time under the CasADi lock)
dask: {}                 # (Dask only) Dask settings while a run lasts; see dask.yaml
