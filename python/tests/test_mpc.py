"""amber.Mpc against the Rust model: a plan starts at the measured state, follows eq. 16 by
semi-implicit Euler between contact switches, and is deterministic."""

import numpy as np
import pytest

import amber


def euler_defect(model, plan):
    """Largest |x_{k+1} - Euler(x_k, u_k)| over the intervals without a contact switch at either end."""
    x, u, t, c = plan.x, plan.u, plan.times, plan.contact
    worst = 0.0
    for k in range(len(u) - 1):
        if c[k] != c[k + 1] or (k > 0 and c[k - 1] != c[k]):
            continue
        dt = t[k + 1] - t[k]
        qdd = model.dynamics(x[k], u[k])[7:]
        qd = x[k][7:] + dt * qdd
        q = x[k][:7] + dt * qd
        worst = max(worst, np.abs(np.concatenate([q, qd]) - x[k + 1]).max())
    return worst


@pytest.mark.parametrize("reference", ["heuristic", "hzd"])
def test_plan_follows_the_model(model, library, reference):
    g = library.gait(0.5)
    x0 = g.evaluate(0.0)["x"]
    mpc = amber.Mpc(model, reference=reference, library=library, speed=0.5, horizon=1.0, start_walking=True)
    assert mpc.last_plan is None
    plan = mpc.solve(0.0, x0)
    n = len(plan.u)
    assert plan.x.shape == (n + 1, 14) and plan.u.shape == (n, 8) and plan.gains.shape == (n, 8, 14)
    assert plan.times.shape == (n + 1,) and abs(plan.times[-1] - 1.0) < 0.02
    assert np.array_equal(plan.x[0], x0)
    assert len(plan.contact) == n + 1 and all(len(c) == 2 for c in plan.contact)
    assert any(c != plan.contact[0] for c in plan.contact), "a walking plan switches contacts"
    st = plan.stats
    assert 1 <= st["iterations"] <= mpc.settings["sqp"]["max_iterations"]
    assert euler_defect(model, plan) < max(1e-6, 10 * st["max_defect"])
    # eq. 14 torques of the plan within the limits (the barrier keeps them there).
    for k in range(n):
        tau, _ = model.joint_torques(plan.x[k], plan.u[k])
        assert np.all(np.abs(tau) <= model.torque_limits + 1.0)
    xs, us = plan.sample(plan.times[0])
    assert np.allclose(xs, x0) and np.allclose(us, plan.u[0])
    assert mpc.last_plan.seq == plan.seq
    if reference == "hzd":
        assert mpc.gait_step_duration == g.step_duration
    else:
        assert mpc.gait_step_duration is None


def test_deterministic_and_settings(model, library):
    x0 = library.gait(0.5).evaluate(0.0)["x"]
    plans = []
    for _ in range(2):
        mpc = amber.Mpc(model, reference="hzd", library=library, speed=0.5, start_walking=True,
                        settings={"sqp": {"threads": 1}})
        plans.append(mpc.solve(0.0, x0))
    assert np.array_equal(plans[0].x, plans[1].x) and np.array_equal(plans[0].u, plans[1].u)
    mpc = amber.Mpc(model, horizon=0.2, settings='{"dt": 0.015}')
    assert mpc.settings["horizon"] == 0.2
    # Mode changes go to the schedule; a standing MPC plans both feet down.
    mpc.stand(0.0)
    plan = mpc.solve(0.0, x0)
    assert all(c == (True, True) for c in plan.contact)
    mpc.walk(0.3, 0.01)
    mpc.step_in_place(0.5)


def test_errors(model, library):
    with pytest.raises(amber.MpcError, match="library"):
        amber.Mpc(model, reference="hzd")
    with pytest.raises(amber.MpcError, match="reference"):
        amber.Mpc(model, reference="nope")
    with pytest.raises(amber.MpcError, match="settings"):
        amber.Mpc(model, settings={"no_such_field": 1})
    with pytest.raises(ValueError, match="horizon"):
        amber.Mpc(model, horizon=0.0)
    mpc = amber.Mpc(model)
    with pytest.raises(ValueError):
        mpc.solve(0.0, [0.0] * 13)
    with pytest.raises(ValueError, match="not finite"):
        mpc.solve(0.0, [float("nan")] * 14)
