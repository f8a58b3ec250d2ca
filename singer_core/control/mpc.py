"""CasADi MPC expert: multiple-shooting least-squares tracking on the shared quadrotor model.

Decision variables, in HPIPM's stage order: w = [u_0, x_1, u_1, x_2, ..., u_(N-1), x_N] (x_0 is the
measured state, a parameter). Parameters p = [x_0 (10), x_ref ((N+1) x 10, row-major), u_ref (N x 4,
row-major), theta (2)], so a new state, reference or randomised (mass, k_th) never rebuilds anything.

Cost 1/2 sum |r|² over residuals sqrt(W)(p - p_ref), sqrt(W)(v - v_ref), sqrt(W) vec(q_ref^-1 (x) q)
(|vec|² = 1 - (q.q_ref)²: smooth and blind to the sign of q) and sqrt(W)(u - u_ref); the terminal
state is weighted `terminal_factor` times more. Dynamics x_(k+1) = F(x_k, u_k, theta) with
`casadi_step_function`; input box bounds from DroneParams.

Solvers (`expert.solver`):
- `sqp_hpipm` (default): Gauss-Newton SQP. Each iteration linearises the dynamics, forms the PSD
  Hessian J'J of the residuals and solves the stage-structured QP with HPIPM (Riccati-based
  interior point). Warm-started from the shifted previous solution, one iteration per control step
  is the real-time iteration scheme. The QP-data function can be generated as C, compiled once and
  cached on disk under a hash of its source (`codegen`).
- `ipopt` (reference): the same NLP solved to convergence by IPOPT with an exact Hessian.

A failed solve (solver error, non-finite input or result, IPOPT not converged, zero iterations, or
no convergence when `sqp_require_convergence`) applies the next input of the last accepted plan and
is counted in `MPCState`; nothing is kept in globals.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import casadi as ca
import numpy as np

from singer_core.control.params import MPCParams
from singer_core.dynamics.quadrotor import INPUT_DIM, STATE_DIM, THETA_DIM, DroneParams, casadi_step_function, step
from singer_core.errors import SingerError

__all__ = ["MPCError", "MPCExpert", "MPCParams", "MPCState", "SolveInfo", "TrackResult", "track"]

Array = np.ndarray
STAGE = INPUT_DIM + STATE_DIM  # one stage of w: (u_k, x_k+1)
# CasADi's HPIPM interface boxes every variable and replaces infinite bounds by this value. Its
# default (1e8) makes HPIPM's relative stopping test stall on cold QPs; SQP steps of the state are
# far below 1e3 (m, m/s, unit quaternions), so the boxes stay inactive.
_HPIPM_INF = 1e3


class MPCError(SingerError):
    """The MPC cannot be built or called as configured (shapes, code generation)."""


@dataclass(frozen=True)
class MPCState:
    """Controller state, passed in and returned by `MPCExpert.solve`.

    w: [N, 14] warm start, rows (u_k, x_k+1), already shifted to the next control step (None: cold);
    lam_g: [N*10] dynamics multipliers (IPOPT warm start); plan: [N, 4] remaining inputs of the last
    accepted solve, shifted (the fallback); counters over the controller's life.
    """

    w: Array | None = None
    lam_g: Array | None = None
    plan: Array | None = None
    solves: int = 0
    failures: int = 0
    consecutive_failures: int = 0
    iterations: int = 0


@dataclass(frozen=True)
class SolveInfo:
    """success: the input came from this solve (else the fallback plan); status: solver's word;
    iterations: SQP or IPOPT iterations; step_norm: last SQP step (inf-norm, NaN for IPOPT);
    cost: 1/2 sum |r|² at the solution (SQP: its Gauss-Newton model; NaN on failure);
    solve_time_s: wall time; predicted: [N+1, 10] states, x then the plan's x_1..x_N."""

    success: bool
    status: str
    iterations: int
    step_norm: float
    cost: float
    solve_time_s: float
    predicted: Array = field(repr=False)


# ----------------------------------------------------------------------------------------------
# The problem, built once per (params, drone)
# ----------------------------------------------------------------------------------------------


def _quat_error(q: ca.SX, q_ref: ca.SX) -> ca.SX:
    """Vector part of q_ref^-1 (x) q (Hamilton, xyzw): [3], zero iff q = ±q_ref."""
    ax, ay, az, aw = -q_ref[0], -q_ref[1], -q_ref[2], q_ref[3]
    bx, by, bz, bw = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _build(params: MPCParams, drone: DroneParams, n: int) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """Symbolic w [14N], p [10 + 10(N+1) + 4N + 2], residuals r(w, p) and defects g(w, p) [10N]."""
    f = casadi_step_function(drone.dt, params.model_substeps, drone.gravity)
    w = ca.SX.sym("w", STAGE * n)
    p = ca.SX.sym("p", STATE_DIM * (n + 2) + INPUT_DIM * n + THETA_DIM)
    x_ref = ca.reshape(p[STATE_DIM : STATE_DIM * (n + 2)], STATE_DIM, n + 1)
    u_ref = ca.reshape(p[STATE_DIM * (n + 2) : -THETA_DIM], INPUT_DIM, n)
    theta = p[-THETA_DIM:]
    sp, sv, sq = (
        np.sqrt(np.asarray(getattr(params, k), dtype=float)) for k in ("w_position", "w_velocity", "w_attitude")
    )
    su = np.sqrt(np.asarray(params.w_input, dtype=float))
    x_prev, res, gaps = p[:STATE_DIM], [], []
    for k in range(n):
        u_k = w[STAGE * k : STAGE * k + INPUT_DIM]
        x_k1 = w[STAGE * k + INPUT_DIM : STAGE * (k + 1)]
        ref = x_ref[:, k + 1]
        scale = math.sqrt(params.terminal_factor) if k == n - 1 else 1.0
        res += [
            su * (u_k - u_ref[:, k]),
            scale * sp * (x_k1[0:3] - ref[0:3]),
            scale * sv * (x_k1[3:6] - ref[3:6]),
            scale * sq * _quat_error(x_k1[6:10], ref[6:10]),
        ]
        gaps.append(f(x_prev, u_k, theta) - x_k1)
        x_prev = x_k1
    return w, p, ca.vertcat(*res), ca.vertcat(*gaps)


_WARNED_NO_COMPILER: set[str] = set()


def _compiler_found(compiler: str) -> bool:
    """Whether expert.codegen can run: the compiler is on PATH. Warns once per compiler name when it is not."""
    if shutil.which(compiler):
        return True
    if compiler not in _WARNED_NO_COMPILER:
        _WARNED_NO_COMPILER.add(compiler)
        warnings.warn(f"expert.codegen: compiler '{compiler}' not found on PATH; the MPC runs on CasADi's virtual "
                      "machine (same solves, ~2.4x slower). Install it, or set expert.compiler / expert.codegen=false",
                      stacklevel=3)
    return False


def _compile(fn: ca.Function, params: MPCParams) -> ca.Function:
    """Generate C for fn, compile it into the cache (atomic rename) unless present, and load it."""
    cg = ca.CodeGenerator(fn.name(), {"with_header": False})
    cg.add(fn)
    source = cg.dump()
    key = hashlib.sha256("\n".join([ca.__version__, params.compiler, *params.codegen_flags, source]).encode())
    cache = Path(params.cache_dir or Path(tempfile.gettempdir()) / "singer_mpc_codegen")
    lib = cache / f"{fn.name()}_{key.hexdigest()[:20]}.so"
    if not lib.exists():
        cache.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=cache) as tmp:
            c_file = Path(tmp) / f"{fn.name()}.c"
            c_file.write_text(source)
            out = Path(tmp) / "lib.so"
            cmd = [params.compiler, *params.codegen_flags, "-fPIC", "-shared", str(c_file), "-o", str(out)]
            try:
                subprocess.run(cmd, check=True, capture_output=True, text=True)
            except (OSError, subprocess.CalledProcessError) as err:
                detail = " ".join((getattr(err, "stderr", "") or str(err)).split())[:200]
                raise MPCError(
                    f"expert.codegen: '{' '.join(cmd[:2])} ...' failed ({detail}); "
                    "fix expert.compiler/expert.codegen_flags or set expert.codegen=false"
                ) from err
            os.replace(out, lib)
    return ca.external(fn.name(), str(lib))


def _np(a: ca.DM) -> Array:
    """A dense CasADi column as a flat numpy array."""
    return a.full().ravel()


class _Outcome(NamedTuple):
    """What a solver returns to `MPCExpert.solve`."""

    w: Array  # [14N] primal iterate
    lam_g: Array | None  # [10N] dynamics multipliers
    ok: bool
    status: str
    iterations: int
    step_norm: float
    cost: float


class MPCExpert:
    """Privileged tracking MPC; holds only what is fixed for (params, drone): the built solver.

    CasADi functions keep per-call work memory: use one expert per thread (build one per worker).
    """

    def __init__(self, params: MPCParams, drone: DroneParams) -> None:
        self.params, self.drone = params, drone
        self.horizon = n = params.horizon_steps(drone)
        w, p, r, g = _build(params, drone, n)
        self._lbw = np.tile(np.r_[drone.u_min, np.full(STATE_DIM, -np.inf)], n)
        self._ubw = np.tile(np.r_[drone.u_max, np.full(STATE_DIM, np.inf)], n)
        self._lbw_dm, self._ubw_dm = ca.DM(self._lbw), ca.DM(self._ubw)
        cost = 0.5 * ca.sumsqr(r)
        self.compiled = False  # whether the QP data run as compiled C (expert.codegen, sqp_hpipm only)
        if params.solver == "sqp_hpipm":
            jac_r, jac_g = ca.jacobian(r, w), ca.jacobian(g, w)
            qp_data = ca.Function("mpc_qp_data", [w, p], [jac_r.T @ jac_r, jac_r.T @ r, jac_g, g, cost])
            self.compiled = params.codegen and _compiler_found(params.compiler)
            self._qp_data = _compile(qp_data, params) if self.compiled else qp_data
            opts = {
                "N": n, "nx": [0] + [STATE_DIM] * n, "nu": [INPUT_DIM] * n + [0], "ng": [0] * (n + 1),
                "inf": _HPIPM_INF, "hpipm": {"mode": params.qp_mode, "iter_max": params.qp_max_iter},
                "error_on_fail": False,
            }  # fmt: skip
            self._qp = ca.conic("mpc_qp", "hpipm", {"h": qp_data.sparsity_out(0), "a": jac_g.sparsity()}, opts)
            # the QP's inputs after (h, g, a, lba, uba, lbx, ubx): x0, lam_x0, lam_a0, ... at their defaults (zero)
            self._qp_rest = [ca.DM.zeros(self._qp.sparsity_in(i)) for i in range(7, self._qp.n_in())]
            self._qp_out = {k: self._qp.index_out(k) for k in ("x", "lam_a", "cost")}
        else:
            opts = {
                "expand": True, "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                "ipopt.max_iter": params.ipopt_max_iter, "ipopt.tol": params.ipopt_tol,
                "ipopt.mu_init": params.ipopt_mu_init, "ipopt.warm_start_init_point": "yes",
            }  # fmt: skip
            self._nlp = ca.nlpsol("mpc_nlp", "ipopt", {"x": w, "p": p, "f": cost, "g": g}, opts)

    def initialize_state(self) -> MPCState:
        """A cold controller: no warm start, no plan, zero counters."""
        return MPCState()

    def solve(
        self, state: MPCState, x: Array, x_ref: Array, u_ref: Array, theta: Array
    ) -> tuple[MPCState, Array, SolveInfo]:
        """One MPC step. x: [10] measured state; x_ref: [N+1, 10] (row 0 unused: x is given);
        u_ref: [N, 4]; theta: [2] (mass kg, k_th N) of the drone being flown.

        Returns the new state, u: [4] to hold over the next control period (within the input
        bounds) and SolveInfo. A failed solve returns the next input of the last accepted plan.
        """
        n = self.horizon
        x, x_ref, u_ref, theta = (np.asarray(a, dtype=np.float64) for a in (x, x_ref, u_ref, theta))
        shapes = {"x": (x, (STATE_DIM,)), "x_ref": (x_ref, (n + 1, STATE_DIM)), "u_ref": (u_ref, (n, INPUT_DIM)),
                  "theta": (theta, (THETA_DIM,))}  # fmt: skip
        for name, (a, shape) in shapes.items():
            if a.shape != shape:
                raise MPCError(f"MPCExpert.solve: {name} must have shape {list(shape)}, got {list(a.shape)}")
        p = np.concatenate([x, x_ref.ravel(), u_ref.ravel(), theta])
        cold = state.w is None
        w0 = self._guess(x_ref, u_ref) if cold else state.w.ravel()
        t0 = time.perf_counter()
        if not np.all(np.isfinite(p)):
            out = _Outcome(w0, None, False, "non-finite state, reference or theta", 0, math.nan, math.nan)
        elif self.params.solver == "sqp_hpipm":
            out = self._sqp(w0, p, self.params.sqp_cold_iter if cold else self.params.sqp_iter)
        else:
            out = self._ipopt(w0, p, state.lam_g)
        return self._finish(state, x, u_ref, out, time.perf_counter() - t0)

    def _guess(self, x_ref: Array, u_ref: Array) -> Array:
        """Cold start from the reference itself (inputs clipped to the bounds)."""
        u = np.clip(u_ref, self.drone.u_min, self.drone.u_max)
        return np.concatenate([u, x_ref[1:]], axis=1).ravel()

    def _sqp(self, w: Array, p: Array, iters: int) -> _Outcome:
        """Up to `iters` Gauss-Newton steps, each an HPIPM QP in the step d: A d = -gap, box bounds.

        The iterate, parameters and bounds stay CasADi DMs between the QP-data function and the QP (the same
        double arithmetic as on numpy arrays, without converting ~2,000 numbers each way per iteration), and both
        are called positionally (`Function.call`: CasADi's keyword wrapper costs ~0.1 ms a call)."""
        if iters == 0:
            return _Outcome(w, None, False, "no SQP iterations allowed (expert.sqp_iter)", 0, math.nan, math.nan)
        w, p, step_norm, lam, model_cost = ca.DM(w), ca.DM(p), math.inf, None, math.nan
        for it in range(1, iters + 1):
            h, g, a, gap, cost = self._qp_data.call([w, p])
            rhs = -gap
            try:
                sol = self._qp.call([h, g, a, rhs, rhs, self._lbw_dm - w, self._ubw_dm - w, *self._qp_rest])
            except RuntimeError as err:
                return _Outcome(_np(w), None, False, f"QP error: {str(err).splitlines()[-1][:120]}", it, math.nan,
                                math.nan)
            stats = self._qp.stats()
            d = sol[self._qp_out["x"]]
            if not stats.get("success", False) or not d.is_regular():
                status = f"QP failed: HPIPM status {stats.get('return_status', 'unknown')}"
                return _Outcome(_np(w), None, False, status, it, math.nan, math.nan)
            w += d
            lam = sol[self._qp_out["lam_a"]]
            step_norm = float(ca.mmax(ca.fabs(d)))
            model_cost = float(cost) + float(sol[self._qp_out["cost"]])  # Gauss-Newton model 1/2 |r + J d|² at the new w
            if step_norm < self.params.sqp_step_tol:
                return _Outcome(_np(w), _np(lam), True, "converged", it, step_norm, model_cost)
        ok = not self.params.sqp_require_convergence
        status = "iteration limit" if ok else "not converged (expert.sqp_require_convergence)"
        return _Outcome(_np(w), _np(lam), ok, status, iters, step_norm, model_cost)

    def _ipopt(self, w0: Array, p: Array, lam_g: Array | None) -> _Outcome:
        """The reference: IPOPT to convergence, warm-started from the shifted primal and dual."""
        args = {"x0": w0, "p": p, "lbx": self._lbw, "ubx": self._ubw, "lbg": 0.0, "ubg": 0.0}
        if lam_g is not None:
            args["lam_g0"] = lam_g
        sol = self._nlp(**args)
        stats = self._nlp.stats()
        w, lam = np.asarray(sol["x"]).ravel(), np.asarray(sol["lam_g"]).ravel()
        ok = bool(stats["success"]) and bool(np.all(np.isfinite(w)))
        iters = int(stats.get("iter_count", 0))
        return _Outcome(w, lam, ok, str(stats["return_status"]), iters, math.nan, float(sol["f"]))

    def _finish(
        self, state: MPCState, x: Array, u_ref: Array, out: _Outcome, elapsed: float
    ) -> tuple[MPCState, Array, SolveInfo]:
        """Apply the solution (or the fallback), shift warm start and plan, update the counters."""
        stages = out.w.reshape(self.horizon, STAGE)
        if out.ok:
            plan, warm = stages[:, :INPUT_DIM], np.vstack([stages[1:], stages[-1:]])
            lam = None if out.lam_g is None else np.concatenate([out.lam_g[STATE_DIM:], out.lam_g[-STATE_DIM:]])
        else:
            warm = None if state.w is None else np.vstack([state.w[1:], state.w[-1:]])
            lam, plan = None, state.plan
            if plan is None:  # nothing accepted yet: the reference input if finite, else hover
                hover = np.tile([self.drone.hover_thrust, 0.0, 0.0, 0.0], (self.horizon, 1))
                plan = u_ref if np.all(np.isfinite(u_ref)) else hover
        u = np.clip(plan[0], self.drone.u_min, self.drone.u_max)
        new_state = MPCState(
            w=warm, lam_g=lam, plan=np.vstack([plan[1:], plan[-1:]]), solves=state.solves + 1,
            failures=state.failures + (not out.ok), iterations=state.iterations + out.iterations,
            consecutive_failures=0 if out.ok else state.consecutive_failures + 1,
        )  # fmt: skip
        predicted = np.vstack([x, stages[:, INPUT_DIM:]])
        info = SolveInfo(out.ok, out.status, out.iterations, out.step_norm, out.cost if out.ok else math.nan,
                         elapsed, predicted)  # fmt: skip
        return new_state, u, info


# ----------------------------------------------------------------------------------------------
# Closed loop
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrackResult:
    """t: [K+1] s; x: [K+1, 10] flown states; u: [K, 4] applied inputs; x_ref: [K+1, 10] references;
    solve_times: [K] s; success: [K] bool; state: the controller state after the last step."""

    t: Array
    x: Array
    u: Array
    x_ref: Array
    solve_times: Array
    success: Array
    state: MPCState

    @property
    def position_error(self) -> Array:
        """[K+1] m, |p - p_ref|."""
        return np.linalg.norm(self.x[:, :3] - self.x_ref[:, :3], axis=1)


def track(
    expert: MPCExpert, drone: DroneParams, traj, x0: Array, theta: Array, duration: float | None = None
) -> TrackResult:
    """Fly `traj` (a planning.trajectory.Trajectory) in closed loop from x0: [10].

    The simulated drone has parameters theta: [2] (mass, k_th), which the expert also receives
    (privileged); dynamics are `step` (clipped inputs, RK4 at drone.physics_hz), batch of one.
    duration: s, default the trajectory's duration.
    """
    theta = np.asarray(theta, dtype=np.float64)
    steps = int(round((traj.duration if duration is None else duration) / drone.dt))
    state, x = expert.initialize_state(), np.asarray(x0, dtype=np.float64).copy()
    xs, us, x_refs, times, oks = [x], [], [], [], []
    for k in range(steps):
        x_ref, u_ref = traj.window(k, expert.horizon, theta)
        state, u, info = expert.solve(state, x, x_ref, u_ref, theta)
        x = step(drone, x[None], u[None], theta)[0]
        xs.append(x), us.append(u), x_refs.append(x_ref[0]), times.append(info.solve_time_s), oks.append(info.success)
    x_refs.append(traj.window(steps, 0)[0][0])
    return TrackResult(
        t=np.arange(steps + 1) * drone.dt,
        x=np.array(xs),
        u=np.array(us).reshape(-1, INPUT_DIM),
        x_ref=np.array(x_refs),
        solve_times=np.array(times),
        success=np.array(oks, dtype=bool),
        state=state,
    )
