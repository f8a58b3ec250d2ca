"""MPC expert: tracking, recovery, privileged theta, failure fallback, agreement with IPOPT and codegen."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from singer_core.control import MPCError, MPCExpert, MPCParams, MPCState, track
from singer_core.dynamics.quadrotor import DroneParams, step
from singer_core.errors import ConfigError
from singer_core.geometry import quat_from_euler, quat_mul
from singer_core.planning.trajectory import Trajectory, TrajectoryParams, shape_trajectory
from tests.configs import load_group as load

CONF = Path(__file__).resolve().parents[2] / "conf"
PATH = np.array([[0.0, 0.0, -1.5], [2.0, 0.5, -1.5], [3.0, 2.0, -1.5], [2.5, 4.0, -1.5], [4.0, 5.0, -1.5]])
CENTROID = np.array([5.0, 5.5, -0.8])




@pytest.fixture(scope="module")
def drone() -> DroneParams:
    return load(DroneParams, CONF / "drone" / "default.yaml")


@pytest.fixture(scope="module")
def params() -> MPCParams:
    return dataclasses.replace(load(MPCParams, CONF / "expert" / "mpc.yaml"), codegen=False)


@pytest.fixture(scope="module")
def traj(drone: DroneParams) -> Trajectory:
    return shape_trajectory(PATH, CENTROID, load(TrajectoryParams, CONF / "trajectory" / "default.yaml"), drone)


@pytest.fixture(scope="module")
def expert(params: MPCParams, drone: DroneParams) -> MPCExpert:
    return MPCExpert(params, drone)


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def test_yaml_defaults(params: MPCParams, drone: DroneParams, expert: MPCExpert) -> None:
    assert params.solver == "sqp_hpipm" and expert.horizon == 40  # 2 s at 20 Hz
    assert params.horizon_steps(drone) == round(params.horizon_s * drone.control_hz)


@pytest.mark.parametrize(
    ("change", "key"),
    [({"solver": "snopt"}, "expert.solver"), ({"w_input": [1.0, 0.0, 1.0, 1.0]}, "expert.w_input"),
     ({"w_position": [1.0, 1.0]}, "expert.w_position"), ({"horizon_s": -1.0}, "expert.horizon_s"),
     ({"qp_mode": "fast"}, "expert.qp_mode"), ({"sqp_iter": -1}, "expert.sqp_iter")],
)  # fmt: skip
def test_params_validation_names_the_key(params: MPCParams, change: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        dataclasses.replace(params, **change)


def test_horizon_must_be_whole_periods(params: MPCParams, drone: DroneParams) -> None:
    with pytest.raises(ConfigError, match="expert.horizon_s"):
        dataclasses.replace(params, horizon_s=1.01).horizon_steps(drone)


def test_nominal_tracking(expert: MPCExpert, drone: DroneParams, traj: Trajectory) -> None:
    res = track(expert, drone, traj, traj.x_ref[0], drone.theta, duration=traj.duration + 1.0)
    assert rms(res.position_error) < 0.05
    assert res.state.failures == 0 and res.state.solves == len(res.u) and np.all(res.success)
    assert np.all(res.u >= drone.u_min) and np.all(res.u <= drone.u_max)
    assert np.linalg.norm(res.x[-1, :3] - PATH[-1]) < 0.02 and np.linalg.norm(res.x[-1, 3:6]) < 0.02


def test_recovers_from_perturbed_start(expert: MPCExpert, drone: DroneParams, traj: Trajectory) -> None:
    rng = np.random.default_rng(3)
    for _ in range(2):
        x0 = traj.x_ref[0].copy()
        x0[:3] += rng.choice([-0.4, 0.4], 3)
        x0[3:6] += rng.choice([-0.4, 0.4], 3)
        x0[6:10] = quat_mul(quat_from_euler(*rng.uniform(-0.3, 0.3, 3)), x0[6:10])  # tilted and turned
        res = track(expert, drone, traj, x0, drone.theta)
        tube = res.t >= 3.0  # after 3 s the drone flies inside a 5 cm tube around the nominal
        assert res.position_error[0] > 0.6
        assert res.position_error[tube].max() < 0.05
        assert np.linalg.norm(res.x[tube, 3:6] - res.x_ref[tube, 3:6], axis=1).max() < 0.1
        assert res.state.failures == 0


def test_randomised_mass_and_thrust_with_privileged_theta(
    expert: MPCExpert, drone: DroneParams, traj: Trajectory
) -> None:
    rng = np.random.default_rng(0)
    for scale in [(1.3, 0.7), (0.7, 1.3), *rng.uniform(0.7, 1.3, (2, 2))]:
        theta = drone.theta * np.asarray(scale)
        res = track(expert, drone, traj, traj.x_ref[0], theta)
        assert rms(res.position_error) < 0.05 and res.state.failures == 0


def test_theta_is_a_parameter_that_matters(expert: MPCExpert, drone: DroneParams, traj: Trajectory) -> None:
    """Same expert, no rebuild: telling it the true theta beats telling it the nominal one."""
    heavy = drone.theta * np.array([1.3, 0.7])
    errors = {}
    for name, told in (("privileged", heavy), ("nominal", drone.theta)):
        state, x, err = expert.initialize_state(), traj.x_ref[0].copy(), []
        for k in range(60):
            x_ref, u_ref = traj.window(k, expert.horizon, told)
            state, u, _ = expert.solve(state, x, x_ref, u_ref, told)
            x = step(drone, x[None], u[None], heavy)[0]
            err.append(np.linalg.norm(x[:3] - traj.window(k + 1, 0)[0][0, :3]))
        errors[name] = rms(np.array(err))
    assert errors["privileged"] < 0.01 < errors["nominal"]


def test_failed_solve_keeps_shifted_plan(params: MPCParams, drone: DroneParams, traj: Trajectory) -> None:
    ex = MPCExpert(dataclasses.replace(params, horizon_s=0.5, sqp_iter=0), drone)  # cold solve only
    x_ref, u_ref = traj.window(0, ex.horizon)
    state, u0, info = ex.solve(ex.initialize_state(), traj.x_ref[0], x_ref, u_ref, drone.theta)
    assert info.success and state.failures == 0
    plan = state.plan.copy()  # already shifted: plan[0] is the input planned for the next step
    x1 = step(drone, traj.x_ref[:1], u0[None])[0]
    state, u1, info = ex.solve(state, x1, *traj.window(1, ex.horizon), drone.theta)
    assert not info.success and "sqp_iter" in info.status
    assert np.allclose(u1, plan[0]) and state.failures == 1 and state.consecutive_failures == 1
    state, u2, info = ex.solve(state, x1, *traj.window(2, ex.horizon), drone.theta)
    assert np.allclose(u2, plan[1]) and state.failures == 2 and state.consecutive_failures == 2
    assert state.solves == 3


def test_nan_reference_is_a_counted_failure(expert: MPCExpert, drone: DroneParams, traj: Trajectory) -> None:
    x_ref, u_ref = traj.window(0, expert.horizon)
    state, _, _ = expert.solve(expert.initialize_state(), traj.x_ref[0], x_ref, u_ref, drone.theta)
    plan = state.plan.copy()
    bad = x_ref.copy()
    bad[5, 1] = np.nan
    state, u, info = expert.solve(state, traj.x_ref[1], bad, u_ref, drone.theta)
    assert not info.success and np.isnan(info.cost) and np.allclose(u, plan[0]) and state.failures == 1
    state, u, info = expert.solve(state, traj.x_ref[1], *traj.window(1, expert.horizon), drone.theta)
    assert info.success and state.consecutive_failures == 0 and state.failures == 1 and np.all(np.isfinite(u))


def test_first_solve_failure_falls_back_to_reference(params: MPCParams, drone: DroneParams, traj: Trajectory) -> None:
    ex = MPCExpert(dataclasses.replace(params, horizon_s=0.5, solver="ipopt", ipopt_max_iter=0), drone)
    x_ref, u_ref = traj.window(0, ex.horizon)
    state, u, info = ex.solve(MPCState(), traj.x_ref[0] + 0.1, x_ref, u_ref, drone.theta)
    assert not info.success and state.failures == 1 and np.allclose(u, u_ref[0])


def test_bad_shapes_raise(expert: MPCExpert, drone: DroneParams, traj: Trajectory) -> None:
    x_ref, u_ref = traj.window(0, expert.horizon)
    with pytest.raises(MPCError, match="x_ref"):
        expert.solve(expert.initialize_state(), traj.x_ref[0], x_ref[:-1], u_ref, drone.theta)
    with pytest.raises(MPCError, match="theta"):
        expert.solve(expert.initialize_state(), traj.x_ref[0], x_ref, u_ref, drone.theta[:1])


def test_converged_sqp_agrees_with_ipopt(params: MPCParams, drone: DroneParams, traj: Trajectory) -> None:
    small = dataclasses.replace(
        params, horizon_s=0.5, sqp_cold_iter=50, sqp_step_tol=1e-9, sqp_require_convergence=True
    )
    sqp, ipopt = MPCExpert(small, drone), MPCExpert(dataclasses.replace(small, solver="ipopt", ipopt_tol=1e-10), drone)
    x0 = traj.x_ref[20].copy()
    x0[:3] += [0.2, -0.1, 0.1]  # off the reference, so input bounds and nonlinearity matter
    x_ref, u_ref = traj.window(20, sqp.horizon)
    _, u_a, info_a = sqp.solve(sqp.initialize_state(), x0, x_ref, u_ref, drone.theta)
    _, u_b, info_b = ipopt.solve(ipopt.initialize_state(), x0, x_ref, u_ref, drone.theta)
    assert info_a.success and info_b.success and info_a.status == "converged"
    assert np.allclose(u_a, u_b, atol=1e-5)
    assert np.allclose(info_a.predicted, info_b.predicted, atol=1e-5)
    assert info_a.cost == pytest.approx(info_b.cost, rel=1e-6)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc for code generation")
def test_codegen_agrees_with_virtual_machine_and_caches(
    params: MPCParams, drone: DroneParams, traj: Trajectory, tmp_path: Path
) -> None:
    small = dataclasses.replace(params, horizon_s=0.25, cache_dir=str(tmp_path))
    plain, compiled = MPCExpert(small, drone), MPCExpert(dataclasses.replace(small, codegen=True), drone)
    assert compiled.compiled and not plain.compiled
    libs = sorted(tmp_path.glob("*.so"))
    assert len(libs) == 1
    x_ref, u_ref = traj.window(10, plain.horizon)
    x0 = traj.x_ref[10] + 0.05
    _, u_a, info_a = plain.solve(plain.initialize_state(), x0, x_ref, u_ref, drone.theta)
    _, u_b, info_b = compiled.solve(compiled.initialize_state(), x0, x_ref, u_ref, drone.theta)
    assert np.allclose(u_a, u_b, atol=1e-10) and np.allclose(info_a.predicted, info_b.predicted, atol=1e-10)
    mtime = libs[0].stat().st_mtime_ns
    MPCExpert(dataclasses.replace(small, codegen=True), drone)  # same problem: loaded, not rebuilt
    assert sorted(tmp_path.glob("*.so")) == libs and libs[0].stat().st_mtime_ns == mtime


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc for code generation")
def test_codegen_failure_says_what_to_do(params: MPCParams, drone: DroneParams, tmp_path: Path) -> None:
    bad = dataclasses.replace(params, horizon_s=0.1, codegen=True, codegen_flags=["-fno-such-flag"],
                              cache_dir=str(tmp_path))
    with pytest.raises(MPCError, match="expert.codegen=false"):
        MPCExpert(bad, drone)


def test_codegen_without_the_compiler_warns_and_solves_on_the_vm(
    params: MPCParams, drone: DroneParams, traj: Trajectory, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """expert.codegen is on by default: a machine without the compiler still flies, on CasADi's virtual machine,
    with one warning that names the compiler and what to do."""
    from singer_core.control import mpc

    monkeypatch.setattr(mpc, "_WARNED_NO_COMPILER", set())  # warned once per process: this test may not be first
    small = dataclasses.replace(params, horizon_s=0.25, cache_dir=str(tmp_path))
    no_cc = dataclasses.replace(small, codegen=True, compiler="no-such-cc")
    with pytest.warns(UserWarning, match="'no-such-cc' not found.*expert.codegen=false"):
        fallback = MPCExpert(no_cc, drone)
    plain = MPCExpert(small, drone)
    assert not fallback.compiled and not plain.compiled and not list(tmp_path.glob("*.so"))
    x_ref, u_ref = traj.window(10, plain.horizon)
    x0 = traj.x_ref[10] + 0.05
    _, u_a, _ = plain.solve(plain.initialize_state(), x0, x_ref, u_ref, drone.theta)
    _, u_b, _ = fallback.solve(fallback.initialize_state(), x0, x_ref, u_ref, drone.theta)
    np.testing.assert_array_equal(u_a, u_b)
