"""The load-sharing QP core: closed form, limits, n agents and CoG uncertainty."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import LinearConstraint, NonlinearConstraint, minimize

from loadshare_ros.core.agents import GRAVITY, Agent, lift_wrench
from loadshare_ros.core.limited_qp import cost_matrix, equality_matrix
from loadshare_ros.core.loadshare import PostPlannerConfig, RankingError, rank, rank_about, solve_qp

HUMAN, ROBOT = Agent(1.0, 5.0), Agent(1.0, 5.0)


def dense_optimum(positions, agents, wrench):
    """Reference: the KKT system of min x^T Q x s.t. E x = w, solved densely."""
    q, e = cost_matrix(agents), equality_matrix(np.asarray(positions, dtype=float))
    n = q.shape[0]
    kkt = np.block([[2 * q, e.T], [e, np.zeros((6, 6))]])
    x = np.linalg.solve(kkt, np.concatenate([np.zeros(n), wrench]))[:n]
    return float(x @ q @ x), x


def test_symmetric_grasps_share_a_lift_equally_without_torque():
    r = rank([[0.25, 0.1, 0.05]], [[-0.25, -0.1, -0.05]], lift_wrench(2.0), [HUMAN], ROBOT)
    f_h, f_r = r.wrenches[0, 0], r.wrenches[0, 1]
    np.testing.assert_allclose(f_h[:3], [0, 0, GRAVITY], atol=1e-12)
    np.testing.assert_allclose(f_r[:3], [0, 0, GRAVITY], atol=1e-12)
    np.testing.assert_allclose(f_h[3:], 0, atol=1e-12)
    np.testing.assert_allclose(f_r[3:], 0, atol=1e-12)
    assert r.robot_share[0] == pytest.approx(0.5, abs=1e-12)
    assert r.internal_force[0] == pytest.approx(0.0, abs=1e-12)


def test_epsilon_below_one_shifts_load_to_the_robot():
    human, cands = [[0.3, 0.0, 0.0]], [[-0.3, 0.0, 0.0], [-0.1, 0.05, 0.0], [0.0, 0.2, 0.0]]
    shares = [
        rank(human, cands, lift_wrench(1.0), [HUMAN], dataclasses.replace(ROBOT, effort=e)).robot_share
        for e in (2.0, 1.0, 0.5, 0.25)
    ]
    assert np.all(np.diff(np.array(shares), axis=0) > 0)
    # Co-located grasps and no torque lever: the robot carries 1 / (1 + epsilon^2).
    for e in (0.5, 1.0, 2.0):
        r = rank(
            [[0.0, 0.0, 0.0]],
            [[0.0, 0.0, 0.0]],
            lift_wrench(1.0),
            [HUMAN],
            dataclasses.replace(ROBOT, effort=e),
        )
        assert r.robot_share[0] == pytest.approx(1 / (1 + e**2), rel=1e-12)


def test_equilibrium_residuals_and_closed_form_against_the_dense_kkt():
    rng = np.random.default_rng(0)
    human = rng.uniform(-0.4, 0.4, 3)
    cands = rng.uniform(-0.4, 0.4, (500, 3))
    wrenches = rng.normal(size=(5, 6))
    robot = Agent(0.7, 8.0)
    r = rank(human, cands, wrenches, [Agent(1.0, 3.0)], robot)
    for j in range(0, 500, 25):
        positions = np.vstack([human, cands[j]])
        x = r.wrenches[j].ravel()
        residual = equality_matrix(positions) @ x - wrenches[0]
        assert np.max(np.abs(residual)) < 1e-9
        cost = sum(dense_optimum(positions, [Agent(1.0, 3.0), robot], w)[0] for w in wrenches)
        assert r.costs[j] == pytest.approx(cost, rel=1e-10)
        np.testing.assert_allclose(
            x, dense_optimum(positions, [Agent(1.0, 3.0), robot], wrenches[0])[1], atol=1e-10
        )


def test_closed_form_agrees_with_osqp_on_1000_random_instances():
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(1000):
        agents = [Agent(1.0, rng.uniform(1, 10)), Agent(rng.uniform(0.3, 3), rng.uniform(1, 10))]
        positions = rng.uniform(-0.5, 0.5, (2, 3))
        wrench = rng.normal(size=6) * [5, 5, 10, 1, 1, 1]
        closed = rank(positions[:1], positions[1:], wrench, agents[:1], agents[1])
        cost, x = solve_qp(positions, agents, wrench)
        worst = max(worst, abs(closed.costs[0] - cost) / cost)
    assert worst < 1e-8


def test_ranking_is_invariant_to_the_mass_and_costs_scale_with_its_square():
    rng = np.random.default_rng(2)
    human, cands = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, (200, 3))
    light = rank(human, cands, lift_wrench(1.0), [HUMAN], ROBOT)
    heavy = rank(human, cands, lift_wrench(37.0), [HUMAN], ROBOT)
    np.testing.assert_array_equal(light.order, heavy.order)
    np.testing.assert_allclose(heavy.costs, 37.0**2 * light.costs, rtol=1e-12)
    np.testing.assert_allclose(heavy.robot_share, light.robot_share, rtol=1e-9)


def test_task_of_many_poses_costs_the_sum_of_its_poses():
    rng = np.random.default_rng(3)
    human, cands = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, (50, 3))
    poses = rng.normal(size=(100, 6))
    total = rank(human, cands, poses, [HUMAN], ROBOT).costs
    summed = sum(rank(human, cands, w, [HUMAN], ROBOT).costs for w in poses)
    np.testing.assert_allclose(total, summed, rtol=1e-10)


def test_three_agents_sequential_protocol_agrees_with_a_direct_osqp_solve():
    rng = np.random.default_rng(4)
    agents = [Agent(1.0, 5.0), Agent(0.8, 6.0), Agent(1.3, 4.0)]
    placed = rng.uniform(-0.4, 0.4, (2, 3))
    cands = rng.uniform(-0.4, 0.4, (30, 3))
    wrenches = np.vstack([lift_wrench(3.0), rng.normal(size=(2, 6))])
    r = rank(placed, cands, wrenches, agents[:2], agents[2])
    assert r.wrenches.shape == (30, 3, 6)
    for j in range(30):
        positions = np.vstack([placed, cands[j]])
        cost = sum(solve_qp(positions, agents, w)[0] for w in wrenches)
        assert r.costs[j] == pytest.approx(cost, rel=1e-8)
        assert np.max(np.abs(equality_matrix(positions) @ r.wrenches[j].ravel() - wrenches[0])) < 1e-9
    # The best third agent's optimum beats every other candidate's.
    assert r.costs[r.order[0]] == pytest.approx(min(r.costs))


def test_expected_cost_under_cog_noise_agrees_with_monte_carlo():
    rng = np.random.default_rng(5)
    human, cands = np.array([0.3, 0.05, 0.1]), rng.uniform(-0.3, 0.3, (5, 3))
    sigma = 0.05
    expected = rank(human, cands, lift_wrench(1.0), [HUMAN], ROBOT, cog_sigma=sigma).costs
    # Monte Carlo the other way round: move the true CoG, i.e. every grasp position by -delta.
    deltas = rng.normal(scale=sigma, size=(4000, 3))
    for j in range(len(cands)):
        costs = [rank(human - d, cands[j] - d, lift_wrench(1.0), [HUMAN], ROBOT).costs[0] for d in deltas]
        assert np.mean(costs) == pytest.approx(expected[j], rel=0.02)
    nominal = rank(human, cands, lift_wrench(1.0), [HUMAN], ROBOT).costs
    assert np.all(expected > nominal)


def constrained_reference(positions, agents, wrench):
    """An independent reference: SciPy's trust-constr with the norm limits as smooth
    constraints |v|^2 <= L^2, started from the unconstrained optimum."""
    q, e = cost_matrix(agents), equality_matrix(positions)
    cons = [LinearConstraint(e, wrench, wrench)]
    for i, a in enumerate(agents):
        for col, lim in ((6 * i, a.max_force), (6 * i + 3, a.max_torque)):
            if lim > 0:
                cons.append(NonlinearConstraint(lambda x, c=col: x[c : c + 3] @ x[c : c + 3], 0, lim**2))
    x0 = dense_optimum(positions, agents, wrench)[1]
    res = minimize(
        lambda x: x @ q @ x,
        x0,
        jac=lambda x: 2 * q @ x,
        hess=lambda x: 2 * q,
        constraints=cons,
        method="trust-constr",
        options={"gtol": 1e-10, "xtol": 1e-12, "maxiter": 3000},
    )
    return res.fun


def test_force_limits_are_met_and_match_an_independent_solver():
    rng = np.random.default_rng(6)
    human = Agent(1.0, 5.0, max_force=4.0)
    robot = Agent(1.0, 5.0, max_force=8.0, max_torque=0.5)
    p_h, cands = np.array([0.3, 0.0, 0.0]), rng.uniform(-0.3, 0.3, (40, 3))
    w = lift_wrench(1.0)
    free = rank(p_h, cands, w, [HUMAN], ROBOT)
    limited = rank(p_h, cands, w, [human], robot)
    assert limited.limited.any()
    for j in np.flatnonzero(~limited.infeasible):
        f = np.linalg.norm(limited.wrenches[j, :, :3], axis=1)
        assert f[0] <= 4.0 * (1 + 1e-4) and f[1] <= 8.0 * (1 + 1e-4)
        assert np.linalg.norm(limited.wrenches[j, 1, 3:]) <= 0.5 * (1 + 1e-4)
        assert limited.costs[j] >= free.costs[j] * (1 - 1e-9)
    checked = np.flatnonzero(limited.limited & ~limited.infeasible)[:6]
    assert len(checked)
    for j in checked:
        ref = constrained_reference(np.vstack([p_h, cands[j]]), [human, robot], w[0])
        assert limited.costs[j] == pytest.approx(ref, rel=1e-3)


def test_candidates_that_cannot_meet_the_limits_are_dropped_and_counted():
    weak = Agent(1.0, 5.0, max_force=3.0)
    r = rank([[0.3, 0, 0]], [[-0.3, 0, 0], [0.0, 0.1, 0]], lift_wrench(1.0), [weak], weak)
    assert r.infeasible.all() and len(r.order) == 0 and np.all(np.isinf(r.costs))


def test_clearance_drops_candidates_near_the_human():
    r = rank([[0.3, 0, 0]], [[0.25, 0, 0], [-0.3, 0, 0]], lift_wrench(1.0), [HUMAN], ROBOT, clearance=0.1)
    assert r.too_close.tolist() == [True, False] and r.order.tolist() == [1]


def test_osqp_solver_ranks_like_the_closed_form():
    rng = np.random.default_rng(7)
    p_h, cands = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, (20, 3))
    w = np.vstack([lift_wrench(1.0), rng.normal(size=(3, 6))])
    closed = rank(p_h, cands, w, [HUMAN], ROBOT, cog_sigma=0.02)
    generic = rank(p_h, cands, w, [HUMAN], ROBOT, cog_sigma=0.02, solver="osqp")
    np.testing.assert_array_equal(closed.order, generic.order)
    np.testing.assert_allclose(generic.costs, closed.costs, rtol=1e-8)


@pytest.mark.parametrize(
    "bad",
    [
        dict(human=[np.nan, 0, 0]),
        dict(cands=[[0, np.inf, 0]]),
        dict(wrenches=np.zeros((0, 6))),
    ],
)
def test_bad_inputs_raise_a_typed_error(bad):
    args = dict(human=[0.3, 0, 0], cands=[[-0.3, 0, 0]], wrenches=lift_wrench(1.0)) | bad
    with pytest.raises(RankingError):
        rank(args["human"], args["cands"], args["wrenches"], [HUMAN], ROBOT)


@pytest.mark.parametrize("where", ["origin", "human", "candidates"])
def test_coordinates_beyond_max_coordinate_raise_a_typed_error(where):
    """Finite but no measurement (1e300: its squares overflow): the costs and wrenches came out NaN
    and were published."""
    args = dict(
        origin=np.zeros(3),
        human=np.array([0.3, 0.0, 0.0]),
        candidates=np.array([[-0.3, 0.0, 0.0], [0.0, 0.2, 0.0]]),
    )
    args[where] = np.full_like(args[where], 1e300)
    with pytest.raises(RankingError, match="MAX_COORDINATE"):
        rank_about(PostPlannerConfig(), args["origin"], np.eye(3), args["human"], args["candidates"])


@pytest.mark.parametrize(
    "field,value",
    [
        ("epsilon", -1.0),
        ("epsilon", 0.0),
        ("mass", -2.0),
        ("task", "dance"),
        ("solver", "magic"),
        ("omega_robot", float("nan")),
    ],
)
def test_config_rejects_invalid_values(field, value):
    with pytest.raises(ValueError, match=field.split("_")[0]):
        PostPlannerConfig(**{field: value})


def test_custom_task_wrenches_must_be_six_vectors():
    with pytest.raises(ValueError, match="multiple of 6"):
        PostPlannerConfig(task="custom", task_wrenches=(1.0, 2.0, 3.0))
    cfg = PostPlannerConfig(task="custom", task_wrenches=(0, 0, 9.81, 0, 0, 0, 1, 0, 9.81, 0, 0, 0))
    assert cfg.wrenches().shape == (2, 6)
    np.testing.assert_allclose(PostPlannerConfig(mass=2.0).wrenches(), lift_wrench(2.0))
