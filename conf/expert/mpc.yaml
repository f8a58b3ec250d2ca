# Privileged tracking MPC expert (singer_core.control.mpc.MPCParams). Plain values only.
horizon_s: 2.0             # s, prediction horizon: 40 steps at drone.control_hz = 20
model_substeps: 1          # RK4 substeps per 0.05 s inside the prediction model (the simulator uses 5)
w_position: [100.0, 100.0, 100.0]  # per m² of position error (x, y, z world)
w_velocity: [10.0, 10.0, 10.0]     # per (m/s)² of velocity error
w_attitude: [50.0, 50.0, 50.0]     # on vec(q_ref^-1 q), ≈ half-angle errors in rad
w_input: [5.0, 1.0, 1.0, 1.0]      # on u - u_ref: normalised thrust, body rates (rad/s); all > 0
terminal_factor: 5.0       # terminal state weights = stage weights x this
solver: sqp_hpipm          # sqp_hpipm (Gauss-Newton SQP + HPIPM, fast) | ipopt (reference)
sqp_iter: 1                # SQP iterations per warm-started solve: 1 = real-time iteration
sqp_cold_iter: 10          # SQP iterations for a cold solve (the first of an episode)
sqp_step_tol: 1.0e-4       # stop once |step|_inf falls below this
sqp_require_convergence: false  # true: a solve ending above sqp_step_tol counts as failed
qp_mode: speed             # HPIPM mode: speed_abs | speed | balance | robust
qp_max_iter: 50            # HPIPM interior-point iterations per QP (warm-started QPs take 2-3, cold ones 6-8)
ipopt_max_iter: 100        # IPOPT iteration cap (reference solver)
ipopt_tol: 1.0e-8          # IPOPT convergence tolerance
ipopt_mu_init: 0.1         # IPOPT initial barrier parameter (warm-started solves)
codegen: true              # QP data as compiled C where `compiler` is found (same solves, 2.4x faster: 2.66 -> 1.12 ms,
                           # benchmarks/bench_mpc.py); first build ~15-20 s, then cached. Without gcc: the VM, one warning
codegen_flags: [-O1]       # -O2 evaluates ~15% faster than -O1 but takes ~2x longer to compile
compiler: gcc              # C compiler executable for codegen
cache_dir: ""              # compiled-library cache; empty = <system temp dir>/singer_mpc_codegen
max_tracking_error: 1.5  # m; a rollout farther than this from its reference is discarded as diverged
