"""amber.Model against `amber model eval` (the CLI's JSON) and against its own derivatives."""

import numpy as np
import pytest

import amber
from conftest import ROOT, cli, cli_json

Q = [0.1, 0.85, 0.05, -0.2, 0.4, 0.25, 0.35]
QD = [0.5, -0.1, 0.2, 1.0, -0.5, -1.0, 0.3]
U = [0.3, -0.2, 0.1, 0.4, 5.0, 105.0, -3.0, 100.0]


def csv(v):
    return ",".join(repr(float(x)) for x in v)


@pytest.fixture(scope="module")
def oracle():
    return cli_json("model", "eval", "--q", csv(Q), "--qd", csv(QD), "--u", csv(U))


def test_identity_and_masses(model):
    info = cli_json("model", "info", "--json")
    assert model.hash == info["identity"]["hash"]
    assert model.total_mass == pytest.approx(info["total_mass"], rel=0, abs=0)
    assert model.leg_mass == pytest.approx(info["leg_mass"], rel=0, abs=0)
    assert model.name == info["model"]["name"]
    assert model.joint_names == [j["name"] for j in info["model"]["joints"]]
    assert np.array_equal(model.torque_limits, [j["torque_limit"] for j in info["model"]["joints"]])
    assert "kg" in repr(model)


def test_dynamics_terms_equal_the_cli(model, oracle):
    x = amber.Model.state(Q, QD)
    assert x.shape == (14,)
    checks = [
        (model.mass_matrix(Q), oracle["D"]),
        (model.bias_forces(Q, QD), oracle["h"]),
        (model.gravity_forces(Q), oracle["gravity_forces"]),
        (model.feet(Q), oracle["feet"]),
        (model.contact_jacobian(Q), oracle["Jc"]),
        (model.contact_jacobian_dot_times_v(Q, QD), oracle["Jc_dot_qd"]),
        (model.center_of_mass(Q), oracle["com"]),
        (model.dynamics(x, U), oracle["xdot_eq16"]),
        (model.dynamics_jacobians(x, U)[0], oracle["xdot_eq16"]),
        (model.dynamics_jacobians(x, U)[1], oracle["A"]),
        (model.dynamics_jacobians(x, U)[2], oracle["B"]),
        (model.joint_torques(x, U)[0], oracle["tau_eq14"]),
        (model.joint_torques(x, U)[1], oracle["qdd"]),
    ]
    # The closed-form node linearization's torques: the same eq. 14 by other arithmetic.
    tau = model.joint_torque_jacobians(x, U)[0]
    assert np.allclose(tau, oracle["tau_eq14"], rtol=1e-12, atol=1e-12)
    for got, want in checks:
        want = np.asarray(want, dtype=float)
        assert isinstance(got, np.ndarray) and got.dtype == np.float64
        assert got.shape == want.shape
        # The same Rust functions: equal to the last bit (JSON prints shortest round-trip floats).
        assert np.array_equal(got, want), (got, want)
    assert model.kinetic_energy(Q, QD) == oracle["kinetic_energy"]
    assert model.potential_energy(Q) == oracle["potential_energy"]
    for f in range(2):
        qd_plus, impulse = model.impact_map(Q, QD, f)
        assert np.array_equal(qd_plus, oracle["impact"][f]["qd_plus"])
        assert np.array_equal(impulse, oracle["impact"][f]["impulse"])


def fd(fun, x, h=1e-6):
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def test_derivatives_against_finite_differences(model):
    x = amber.Model.state(Q, QD)
    u = np.asarray(U)
    _, a, b = model.dynamics_jacobians(x, u)
    assert np.allclose(a, fd(lambda y: model.dynamics(y, u), x), rtol=1e-6, atol=1e-5)
    assert np.allclose(b, fd(lambda v: model.dynamics(x, v), u), rtol=1e-6, atol=1e-5)
    tau, dtx, dtu = model.joint_torque_jacobians(x, u)
    assert dtx.shape == (4, 14) and dtu.shape == (4, 8)
    assert np.allclose(dtx, fd(lambda y: model.joint_torques(y, u)[0], x), rtol=1e-6, atol=1e-5)
    assert np.allclose(dtu, fd(lambda v: model.joint_torques(x, v)[0], u), rtol=1e-6, atol=1e-5)
    qd_plus, impulse, jac = model.impact_map_jacobian(Q, QD, 1)
    assert np.allclose(qd_plus, model.impact_map(Q, QD, 1)[0], rtol=0, atol=1e-12)
    assert jac.shape == (7, 14)
    assert np.allclose(jac, fd(lambda y: model.impact_map(y[:7], y[7:], 1)[0], x), rtol=1e-6, atol=1e-5)


def test_reset_map_is_impact_then_relabel(model):
    x = amber.Model.state(Q, QD)
    r = model.reset_map(x, 1)
    qd_plus, _ = model.impact_map(Q, QD, 1)
    swap = [0, 1, 2, 5, 6, 3, 4]
    assert np.array_equal(r[:7], np.asarray(Q)[swap])
    assert np.array_equal(r[7:], qd_plus[swap])


def test_urdf_loading_and_variants(model, tmp_path):
    m = amber.Model.from_urdf(ROOT / "models" / "amber3m.urdf")
    assert m.hash == model.hash
    nor = model.with_rotor_inertia(False)
    info = cli_json("model", "info", "--json", "--no-rotor-inertia")
    assert nor.hash == info["identity"]["hash"]
    assert not np.array_equal(nor.mass_matrix(Q), model.mass_matrix(Q))
    assert np.array_equal(model.with_torque_limit(50.0).torque_limits, [50.0] * 4)
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/></robot>")
    with pytest.raises(amber.ModelError):
        amber.Model.from_urdf(bad)
    with pytest.raises(amber.ModelError):
        amber.Model.from_urdf(tmp_path / "missing.urdf")
    assert issubclass(amber.ModelError, amber.AmberError)


def test_bad_input_is_a_value_error(model):
    with pytest.raises(ValueError, match="needs 7"):
        model.mass_matrix([0.0] * 6)
    with pytest.raises(ValueError, match="not finite"):
        model.bias_forces([0.0] * 6 + [float("nan")], [0.0] * 7)
    with pytest.raises(ValueError, match="foot"):
        model.impact_map(Q, QD, 2)
    with pytest.raises(ValueError):
        model.with_torque_limit(-1.0)
    with pytest.raises(TypeError):
        model.mass_matrix("0,0,0,0,0,0,0")
    # numpy arrays and lists alike.
    assert np.array_equal(model.mass_matrix(np.asarray(Q)), model.mass_matrix(Q))


def test_a_robot_of_three_joints_per_leg():
    """The heron (models/tests/heron.urdf): every algorithm at its size, eq. 16's Jacobians (dual
    numbers for this leg length) against finite differences, the two-joint-only methods refused."""
    m = amber.Model.from_urdf(ROOT / "models" / "tests" / "heron.urdf")
    assert (m.nq, m.joints_per_leg, len(m.joint_names)) == (9, 3, 6)
    assert m.torque_limits.shape == (6,)
    q = [0.1, 0.7, 0.05, 0.2, 0.4, -0.1, -0.3, 0.6, 0.2]
    qd = [0.4, -0.1, 0.2, 0.5, -0.3, 0.1, 0.2, 0.6, -0.4]
    d = m.mass_matrix(q)
    assert d.shape == (9, 9) and np.allclose(d, d.T, atol=1e-14)
    assert np.all(np.linalg.eigvalsh(d) > 0)
    assert m.bias_forces(q, qd).shape == (9,) and m.contact_jacobian(q).shape == (4, 9)
    assert np.isclose(m.bias_forces(q, [0.0] * 9)[1], m.total_mass * 9.81, rtol=0, atol=1e-10)
    x = amber.Model.state(q, qd)
    u = np.array([1.0, -2.0, 0.5, 3.0, 0.0, -1.0, 5.0, 60.0, -3.0, 70.0])
    f, a, b = m.dynamics_jacobians(x, u)
    assert f.shape == (18,) and a.shape == (18, 18) and b.shape == (18, 10)
    assert np.array_equal(f, m.dynamics(x, u))
    assert np.allclose(a, fd(lambda y: m.dynamics(y, u), x), rtol=1e-6, atol=1e-5)
    assert np.allclose(b, fd(lambda v: m.dynamics(x, v), u), rtol=1e-6, atol=1e-5)
    tau, qdd = m.joint_torques(x, u)
    assert tau.shape == (6,) and np.allclose(qdd, f[9:], rtol=0, atol=1e-12)
    qd_plus, _ = m.impact_map(q, qd, 1)
    r = m.reset_map(x, 1)
    swap = [0, 1, 2, 6, 7, 8, 3, 4, 5]
    assert np.array_equal(r[:9], np.asarray(q)[swap]) and np.array_equal(r[9:], qd_plus[swap])
    with pytest.raises(ValueError, match="supports 2 joints per leg; robot 'heron' has 3"):
        m.joint_torque_jacobians(x, u)
    with pytest.raises(ValueError, match="x needs 18 numbers"):
        m.dynamics(x[:14], u)


def test_the_mpc_of_a_robot_of_three_joints_per_leg():
    """The heron's MPC with its HZD gaits (models/tests/heron-gaits.json): sized for it, walking
    in its own prediction from the gait's start; the heuristic reference (two joints per leg) is
    refused with the reason."""
    m = amber.Model.from_urdf(ROOT / "models" / "tests" / "heron.urdf")
    with pytest.raises(amber.MpcError, match="heuristic reference is built for two joints per leg"):
        amber.Mpc(m)
    lib = amber.GaitLibrary.load(ROOT / "models" / "tests" / "heron-gaits.json", m)
    gait = lib.gait(0.5)
    y, dy, ddy = gait.outputs_at(0.3)
    assert y.shape == dy.shape == ddy.shape == (6,)
    start = gait.evaluate(0.0, m, 0)
    assert start["x"].shape == (18,) and start["u"].shape == (10,) and start["tau"].shape == (6,)
    with pytest.raises(ValueError, match="pass the gait's model"):
        gait.evaluate(0.0)
    mpc = amber.Mpc(m, reference="hzd", library=lib, speed=0.5, horizon=0.5, start_walking=True)
    assert mpc.sizes == (18, 10)
    x, t = start["x"], 0.0
    for _ in range(25):
        plan = mpc.solve(t, x)
        assert plan.stats["max_defect"] < 1e-6
        t += 0.02
        x, u = plan.sample(t)
    assert plan.x.shape[1] == 18 and plan.u.shape[1] == 10 and plan.gains.shape[1:] == (10, 18)
    # 0.5 s walked at 0.5 m/s in the MPC's prediction (within 10 %).
    assert abs((x[0] - start["x"][0]) / t - 0.5) < 0.05
    with pytest.raises(ValueError, match="x needs 18 numbers"):
        mpc.solve(t, x[:14])
    compass = amber.Model.from_urdf(ROOT / "models" / "tests" / "compass.urdf")
    with pytest.raises(amber.MpcError, match="two or three joints per leg; compass has 1"):
        amber.Mpc(compass, reference="hzd", library=lib)
