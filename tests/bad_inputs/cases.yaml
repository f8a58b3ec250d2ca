# The bad-input corpus: what a user can get wrong on the command line, and what `singer` must answer.
# Each case: the CLI arguments ({ply}: this folder's ply/, {file}: a regular file) and fragments the one
# `error:` line must contain (the file, key or value, and what to do). paths.artifacts is added by the test.
# Every case must exit with status 2, print exactly one line on stderr and no traceback.

# --- malformed PLY assets (placed as the only object of a small room) ------------------------------
- id: ply_truncated
  args: [render, "scene.objects=[{label: blob, asset: '{ply}/truncated.ply'}]"]
  expect: [truncated.ply, "body is truncated", "expected 4,352 bytes", re-export]
- id: ply_wrong_type
  args: [render, "scene.objects=[{label: blob, asset: '{ply}/wrong_types.ply'}]"]
  expect: [wrong_types.ply, "property 'x' has type 'uchar'", "must be float or double"]
- id: ply_list_property
  args: [render, "scene.objects=[{label: blob, asset: '{ply}/list_property.ply'}]"]
  expect: [list_property.ply, "'opacity' is a list"]
- id: ply_nan
  args: [render, "scene.objects=[{label: blob, asset: '{ply}/nan_opacity.ply'}]"]
  expect: [nan_opacity.ply, "'opacity' has 1 NaN/Inf values (first at vertex 7)"]
- id: ply_inf
  args: [render, "scene.objects=[{label: blob, asset: '{ply}/inf_position.ply'}]"]
  expect: [inf_position.ply, "'x' has 1 NaN/Inf values (first at vertex 3)"]
- id: ply_huge_count
  args: [render, "scene.objects=[{label: blob, asset: '{ply}/huge_count.ply'}]"]
  expect: [huge_count.ply, "1,000,000,000,000 exceeds max_gaussians=20,000,000", "re-export"]
- id: ply_big_endian
  args: [render, "scene.objects=[{label: blob, asset: '{ply}/big_endian.ply'}]"]
  expect: [big_endian.ply, "'binary_big_endian' is not supported", "re-export as binary_little_endian"]
- id: ply_missing_property
  args: [render, "scene.objects=[{label: blob, asset: '{ply}/missing_rotation.ply'}]"]
  expect: [missing_rotation.ply, "missing required vertex properties: rot_3"]
- id: ply_not_a_ply
  args: [render, "scene.objects=[{label: blob, asset: '{ply}/not_a_ply.ply'}]"]
  expect: [not_a_ply.ply, "not a PLY file (wrong magic"]
- id: ply_empty
  args: [render, "scene.objects=[{label: blob, asset: '{ply}/empty.ply'}]"]
  expect: [empty.ply, "not a PLY file"]
- id: ply_missing_file
  args: [render, "scene.objects=[{label: blob, asset: '{ply}/no_such.ply'}]"]
  expect: [no_such.ply, "neither a packaged asset", "donut_fused.ply"]

# --- bad configs -----------------------------------------------------------------------------------
- id: unknown_key
  args: [status, planner.iteratons=5]
  expect: [planner.iteratons, "Key 'iteratons' not in 'RRTStarParams'"]
- id: list_item_override
  args: [status, scene=donut_kitchen, "scene.objects.1.asset=x.ply"]
  expect: [scene.objects.1.asset=x.ply, "override the whole list (e.g. scene.objects=[...])"]
- id: unknown_group_option
  args: [status, experiment=nope]
  expect: ["experiment/nope", "Available options in 'experiment': paper quick smoke"]
- id: bad_override_syntax
  args: [status, "query='unclosed"]
  expect: ["query='unclosed", override_grammar]
- id: wrong_type_int
  args: [status, planner.iterations=many]
  expect: [planner.iterations=many, "could not be converted to Integer"]
- id: wrong_type_float_for_int
  args: [status, randomization.rollouts_per_branch=1.5]
  expect: [randomization.rollouts_per_branch=1.5, Integer]
- id: wrong_type_list
  args: [status, drone.mass=heavy]
  expect: [drone.mass=heavy, Float]
- id: negative_rollouts
  args: [status, randomization.rollouts_per_branch=-1]
  expect: ["randomization.rollouts_per_branch must be >= 1, got -1"]
- id: negative_control_rate
  args: [status, drone.control_hz=-20]
  expect: [drone.control_hz, "got -20"]
- id: negative_perception_rate
  args: [status, perception.rate_hz=-1]
  expect: ["perception.rate_hz must be > 0, got -1.0"]
- id: perception_rates_disagree
  args: [status, runtime.perception_hz=10]
  expect: ["runtime.perception_hz=10.0 differs from perception.rate_hz=12.0"]
- id: mpc_processes_under_dask
  args: [status, runner=dask, runner.mpc_processes=1]
  expect: ["runner.mpc_processes=1 with runner=dask", "add Dask workers instead"]
- id: negative_dataset_rate
  args: [status, dataset.control_hz=-20]
  expect: ["dataset.control_hz must be > 0 Hz, got -20.0"]
- id: negative_learning_rate
  args: [status, train.lr=-0.001]
  expect: ["train.lr must be > 0, got -0.001"]
- id: negative_horizon
  args: [status, expert.horizon_s=-1]
  expect: [expert.horizon_s, "got -1.0"]
- id: negative_trials
  args: [status, eval.trials_per_split=-2]
  expect: ["eval.trials_per_split must be >= 1, got -2"]
- id: negative_seed
  args: [status, seed=-1]
  expect: ["seed must be a non-negative integer", "got -1"]
- id: unknown_device
  args: [status, device=tpu]
  expect: ["device must be cpu, cuda or cuda:N, got 'tpu'"]
- id: unknown_backend
  args: [status, render.backend=vulkan]
  expect: ["render.backend must be one of", "'vulkan'"]
- id: unknown_runner
  args: [status, runner.kind=slurm]
  expect: ["runner.kind must be inline, local or dask, got 'slurm'"]
- id: nan_pose
  args: [status, "pose=[0.0,0.0,-1.0,nan]"]
  expect: ["pose must be empty or [x, y, z, yaw_deg] of 4 finite numbers"]
- id: empty_query_list
  args: [status, "queries.targets=[]"]
  expect: ["queries.targets is empty", "conf/queries/"]
- id: empty_query
  args: [status, "queries.targets=[{scene: office, query: ''}]"]
  expect: ["queries.targets has an empty query for scene 'office'"]
- id: missing_query
  args: [status, "queries.targets=[{scene: office}]"]
  expect: [TargetParams, "missing mandatory value: query"]
- id: unknown_scene
  args: [status, "queries.targets=[{scene: atlantis, query: chair}]"]
  expect: ["unknown scene 'atlantis'", "shipped scenes: courtyard"]
- id: bounds_without_free_space
  args: [render, scene.bounds_margin=9]
  expect: ["scene.bounds_margin must be in [0, 1.50)", "got 9.0"]
- id: image_size_mismatch
  args: [status, camera.width=32]
  expect: ["camera is 32x36 but dataset.image_width/height is 64x36", "make them equal"]
- id: scene_name_escapes
  args: [render, "scene.name=../../outside"]
  expect: ["scene.name must be a plain name", "'../../outside'"]
- id: cache_dir_outside_artifacts
  args: [status, expert.cache_dir=/tmp/elsewhere]
  expect: ["expert.cache_dir='/tmp/elsewhere'", "outside paths.artifacts", "use a path inside it"]
- id: tracking_store_outside_artifacts
  args: [status, "tracking.uri=sqlite:////etc/mlflow.db"]
  expect: ["tracking.uri='/etc/mlflow.db'", "outside paths.artifacts"]
- id: artifacts_under_a_file
  args: [generate, "paths.artifacts={file}/artifacts"]
  expect: ["artifacts folder", "is not writable (Not a directory)", "set paths.artifacts="]

# --- inputs that only fail once their stage runs (the generate flow; scene and centroid are cached) ---
- id: query_matches_nothing
  args: [generate, "queries.targets=[{scene: office, query: flying saucer}]"]
  expect: ["query 'flying saucer' matches nothing in scene 'office'", "closest labels:", "lower semantics.threshold"]
- id: no_free_space_for_the_planner
  args: [generate, planner.rho=5.0]
  expect: ["planner: no free space in bounds", "rho=5.0 m", "lower planner.rho"]
- id: altitude_outside_the_room
  args: [generate, "planner.altitude=[5.0,6.0]"]
  expect: ["planner: no free space", "planner.altitude=[5.0, 6.0], clamped into the bounds", "set planner.altitude inside them"]

# --- what `singer render` shows: the configured perception backend and an unambiguous query (issue 16) ---
- id: render_clipseg_without_weights
  args: [render, scene=office, "query=office chair", perception=clipseg, perception.clipseg.weights=/no/such/folder]
  expect: ["perception.clipseg.weights: '/no/such/folder' is not a folder", "huggingface-cli download", "perception.clipseg.weights=<folder>"]
- id: query_ambiguous
  args: [render, scene=office, "query=the chair"]
  expect: ["query 'the chair' is ambiguous in scene 'office'", "office chair 0.", "red chair 0.", "name the one you mean (e.g. query='"]
