"""The stages of the DAG, one module per family, over the content-addressed store (`tasks.store`):

    scene        scene build, query centroid            (scene + semantics)
    planning     RRT* tree, branches + trajectories
    rollouts     randomised MPC rollouts per batch of branches
    perception   render + perceive + shard write (per rollout batch)
    dataset      the shards assembled into one Zarr group
    training     history encoder, command policy, ONNX export
    evaluation   one stage per evaluation split, the report

Each family declares its stages (`tasks.stage.Stage`) and builds their nodes; `tasks.catalog` lists every
declaration, `tasks.prefect_tasks` turns them into Prefect tasks. Importing this package does not import
Prefect: the CLI configures Prefect's environment first.
"""
