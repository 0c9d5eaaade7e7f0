"""amber.run_mujoco against `amber run --robot sim` (lock-step, so the same run bit for bit)."""

import json

import numpy as np
import pytest

import amber
from conftest import ROOT, cli


def test_walk_equals_amber_run(library, tmp_path):
    out = tmp_path / "run.json"
    cli("run", "--robot", "sim", "--duration", "4", "--speed", "0.5", "--summary-json", str(out))
    want = json.loads(out.read_text())
    r = amber.run_mujoco(library, speed=0.5, duration=4.0)
    s, tr = r["summary"], r["traces"]
    assert s["duration_s"] == pytest.approx(want["duration_s"], abs=1e-9)
    assert s["distance_m"] == pytest.approx(want["distance_m"], abs=1e-9)
    assert s["peak_torque_nm"] == want["peak_torque_nm"]
    assert s["mpc_rate_hz"] == pytest.approx(want["mpc_rate_hz"], rel=1e-9)
    assert s["lowest_hip_m"] == pytest.approx(want["lowest_hip_m"], abs=1e-9)
    assert s["fell"] == want["fell"] is False
    assert s["faults"] == want["faults"] == []
    n = len(tr["t"])
    assert n == pytest.approx(400, abs=2)
    assert tr["q"].shape == (n, 7) and tr["qd"].shape == (n, 7) and tr["tau"].shape == (n, 4)
    assert np.all(np.diff(tr["t"]) > 0)
    assert np.all(np.abs(tr["tau"]) <= 100.0)
    # Walked forward after the 1 s stand.
    assert tr["q"][-1, 0] - tr["q"][0, 0] == pytest.approx(s["distance_m"], abs=0.01)
    assert s["distance_m"] > 0.8


def test_push_and_errors(library):
    calm = amber.run_mujoco(library, duration=3.0, trace_every=100)
    pushed = amber.run_mujoco(library, duration=3.0, pushes=[(30.0, 1.5, 0.5)], trace_every=100)
    assert pushed["summary"]["distance_m"] > calm["summary"]["distance_m"]
    with pytest.raises(amber.SimulationError, match="library"):
        amber.run_mujoco(None, reference="hzd")
    with pytest.raises(amber.SimulationError, match="reference"):
        amber.run_mujoco(library, reference="x")
    with pytest.raises(ValueError):
        amber.run_mujoco(library, duration=-1.0)
    with pytest.raises(amber.SimulationError):
        amber.run_mujoco(library, duration=1.0, mjcf=str(ROOT / "no_such.xml"))
