#!/usr/bin/env python3
"""Independent Pinocchio oracle for the `models` crate (driven by models/tests/pinocchio.rs).

Usage: pinocchio_oracle.py INPUT.json OUTPUT.json

INPUT  = {"urdf": path, "joint_names": [2 n names in the order of our q[3..]],
          "foot_names": [2 frame names, foot 0 then foot 1],
          "states": [{"q": [3 + 2 n], "qd": [3 + 2 n], "qdd_j": [2 n], "lambda": [4]}, ...]}
OUTPUT = model-level facts plus, per state, every quantity in OUR coordinate order
         q = (x, z, pitch, joint_0..joint_3), lambda = (f_x0, f_z0, f_x1, f_z1), world frame.

Everything here comes from Pinocchio and the URDF, never from the Rust crate: the model is built by
Pinocchio's own URDF parser with a planar floating base (composite PX, PZ, RY), and the reflected rotor
inertia is read from the URDF <transmission> elements by this script.

Exit codes: 0 ok, 3 pinocchio or numpy missing, anything else an error (with a message on stderr).
"""

import json
import sys
import xml.etree.ElementTree as ET

try:
    import numpy as np
    import pinocchio as pin
except ImportError as e:  # The Rust side probes first; this is a second line of defence.
    sys.stderr.write(f"pinocchio_oracle.py: cannot import pinocchio/numpy: {e}\n")
    sys.exit(3)

GRAVITY = 9.81  # m/s^2 along -z, as the brief fixes it (not taken from the Rust model).
NB = 3
NQ, NJ = 7, 4  # set from the input's joint names in main(): any number of joints per leg


def fail(msg):
    sys.stderr.write(f"pinocchio_oracle.py: {msg}\n")
    sys.exit(1)


def reflected_rotor_inertia(urdf_path, joint_names):
    """N^2 * I_rotor per joint from <transmission><actuator> (0 for a joint without one)."""
    root = ET.parse(urdf_path).getroot()
    out = {}
    for t in root.findall("transmission"):
        joint = t.find("joint").get("name")
        act = t.find("actuator")
        n = float(act.findtext("mechanicalReduction", "1"))
        i_rotor = float(act.findtext("rotorInertia", "0"))
        out[joint] = n * n * i_rotor
    return [out.get(name, 0.0) for name in joint_names]


def build_model(urdf_path):
    root = pin.JointModelComposite(pin.JointModelPX())
    root.addJoint(pin.JointModelPZ())
    root.addJoint(pin.JointModelRY())
    model = pin.buildModelFromUrdf(urdf_path, root)
    model.gravity = pin.Motion(np.array([0.0, 0.0, -GRAVITY]), np.zeros(3))
    return model


def coordinate_map(model, joint_names):
    """idx[k] = Pinocchio's q/v index of our coordinate k (our order is checked by joint name)."""
    if model.nq != NQ or model.nv != NQ:
        fail(f"Pinocchio model has nq={model.nq}, nv={model.nv}; expected {NQ} and {NQ}")
    names = list(model.names)
    if names[1] != "root_joint":
        fail(f"Pinocchio joint 1 is '{names[1]}', expected the composite root_joint")
    rj = model.joints[1]
    if (rj.idx_q, rj.idx_v, rj.nq, rj.nv) != (0, 0, 3, 3):
        fail("the composite root joint does not occupy q[0..3]")
    idx = [0, 1, 2]
    for name in joint_names:
        if not model.existJointName(name):
            fail(f"Pinocchio model has no joint '{name}' (has {names})")
        j = model.joints[model.getJointId(name)]
        if j.nq != 1 or j.nv != 1 or j.idx_q != j.idx_v:
            fail(f"joint '{name}' is not a 1-dof joint with idx_q == idx_v")
        idx.append(j.idx_v)
    if sorted(idx) != list(range(NQ)):
        fail(f"coordinate map {idx} is not a permutation")
    return idx


def check_base_convention(model, data):
    """Our base coordinates (x, z, pitch about +y, turning +z towards +x) must be Pinocchio's."""
    q = np.zeros(NQ)
    q[:3] = [0.7, -1.3, 0.4]
    pin.forwardKinematics(model, data, q)
    m = data.oMi[1]
    c, s = np.cos(0.4), np.sin(0.4)
    r_expected = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    if not (np.allclose(m.translation, [0.7, 0.0, -1.3], atol=1e-15)
            and np.allclose(m.rotation, r_expected, atol=1e-15)):
        fail(f"base convention mismatch: placement of root_joint at q={q[:3]} is\n{m}")


def main():
    if len(sys.argv) != 3:
        fail("usage: pinocchio_oracle.py INPUT.json OUTPUT.json")
    with open(sys.argv[1]) as f:
        inp = json.load(f)
    urdf = inp["urdf"]
    joint_names = inp["joint_names"]
    foot_names = inp["foot_names"]
    global NQ, NJ
    NJ = len(joint_names)
    NQ = NB + NJ

    model = build_model(urdf)
    data = model.createData()
    idx = coordinate_map(model, joint_names)
    check_base_convention(model, data)
    # Pinocchio's URDF parser knows nothing of the rotor inertia: its armature must be zero, and we
    # add the reflected inertia N^2 I_rotor ourselves, below, to D's joint diagonal and to the
    # inverse dynamics (armature * qdd_j); h gets nothing (the rotor term has no velocity part).
    if np.any(np.asarray(model.armature) != 0.0):
        fail(f"Pinocchio model.armature is not zero ({model.armature}); it would be counted twice")
    armature = np.array(reflected_rotor_inertia(urdf, joint_names))
    arm_diag = np.concatenate([np.zeros(NB), armature])  # in our coordinate order

    frames = []
    for name in foot_names:
        if not model.existFrame(name, pin.BODY):
            fail(f"Pinocchio model has no BODY frame '{name}'")
        frames.append(model.getFrameId(name, pin.BODY))

    to_pin = np.argsort(idx)  # ours -> Pinocchio: v_pin = v_ours[to_pin]
    assert all(idx[to_pin[i]] == i for i in range(NQ))

    results = []
    worst_self = {"eq14_base_residual": 0.0, "impact_foot_velocity": 0.0}
    for st in inp["states"]:
        q = np.array(st["q"], dtype=float)
        qd = np.array(st["qd"], dtype=float)
        qdd_j = np.array(st["qdd_j"], dtype=float)
        lam = np.array(st["lambda"], dtype=float)
        q_p, v_p = q[to_pin], qd[to_pin]

        # Mass matrix (CRBA fills the upper triangle: symmetrize), permuted to our order, + armature.
        m_pin = pin.crba(model, data, q_p)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        d = m_pin[np.ix_(idx, idx)] + np.diag(arm_diag)
        # Bias forces h = RNEA(q, v, 0) with gravity.
        h = np.array(pin.nonLinearEffects(model, data, q_p, v_p))[idx]

        # Feet: world positions and LOCAL_WORLD_ALIGNED linear Jacobians, rows x and z.
        pin.forwardKinematics(model, data, q_p)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, q_p)
        feet, jac = [], []
        for fid in frames:
            t = data.oMf[fid].translation
            feet.append([t[0], t[2]])
            jf = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            jac.append(jf[0][idx])
            jac.append(jf[2][idx])
        jac = np.array(jac)  # 4 x NQ, rows (x0, z0, x1, z1)

        # Eq. 16: base rows of D qdd + h = J^T lambda with the joint accelerations given.
        jt_lam = jac.T @ lam
        rhs_b = jt_lam[:NB] - h[:NB] - d[:NB, NB:] @ qdd_j
        qdd_b = np.linalg.solve(d[:NB, :NB], rhs_b)
        qdd = np.concatenate([qdd_b, qdd_j])
        xdot = np.concatenate([qd, qdd])

        # Eq. 14: tau = [RNEA(q, v, qdd) + armature * qdd - J^T lambda]_joints (B_j = I).
        id_pin = np.array(pin.rnea(model, data, q_p, v_p, qdd[to_pin]))[idx]
        gen = id_pin + arm_diag * qdd - jt_lam
        tau = gen[NB:]
        worst_self["eq14_base_residual"] = max(worst_self["eq14_base_residual"],
                                               float(np.max(np.abs(gen[:NB]))))

        # Eqs. 6-8, impact of each foot: [D -J^T; J 0] [qd+; F] = [D qd-; 0].
        impacts = []
        for f in range(2):
            jf = jac[2 * f:2 * f + 2]
            kkt = np.zeros((NQ + 2, NQ + 2))
            kkt[:NQ, :NQ] = d
            kkt[:NQ, NQ:] = -jf.T
            kkt[NQ:, :NQ] = jf
            sol = np.linalg.solve(kkt, np.concatenate([d @ qd, np.zeros(2)]))
            impacts.append({"qd_plus": sol[:NQ].tolist(), "impulse": sol[NQ:].tolist()})
            worst_self["impact_foot_velocity"] = max(worst_self["impact_foot_velocity"],
                                                     float(np.max(np.abs(jf @ sol[:NQ]))))

        com = pin.centerOfMass(model, data, q_p)
        results.append({
            "D": d.tolist(),
            "h": h.tolist(),
            "feet": feet,
            "J": jac.tolist(),
            "xdot": xdot.tolist(),
            "tau": tau.tolist(),
            "qdd": qdd.tolist(),
            "impact": impacts,
            "com": [com[0], com[2]],
        })

    out = {
        "pinocchio_version": pin.__version__,
        "pin_joint_names": list(model.names),
        "coordinate_map": idx,
        "total_mass": float(pin.computeTotalMass(model)),
        "armature": armature.tolist(),
        "self_check": worst_self,
        "results": results,
    }
    with open(sys.argv[2], "w") as f:
        json.dump(out, f, allow_nan=False)  # non-finite numbers are an error, not data


if __name__ == "__main__":
    main()
