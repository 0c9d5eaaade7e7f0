"""Gait libraries, evaluation, synthesis and stability against the library file and `amber synth`."""

import json

import numpy as np
import pytest

import amber
from conftest import ROOT, cli


@pytest.fixture(scope="module")
def file_gaits():
    return json.loads((ROOT / "gaits" / "amber3m.json").read_text())["gaits"]


def test_library_reads_the_file(library, file_gaits):
    assert len(library) == len(file_gaits)
    assert library.speeds == sorted(g["speed"] for g in file_gaits)
    for g, f in zip(library.gaits, file_gaits):
        assert (g.speed, g.step_length, g.step_duration, g.stance_leg) == (
            f["speed"], f["step_length"], f["step_duration"], f["stance_leg"])
        assert g.peak_torque == f["peak_torque"]
        assert np.array_equal(g.alpha, f["alpha"])
        s = g.samples
        assert np.array_equal(s["t"], f["samples"]["t"])
        assert np.array_equal(s["x"], f["samples"]["x"])
        assert np.array_equal(s["tau"], f["samples"]["tau"])
        assert g.stability == f["stability"]
        assert g.outputs == f["outputs"]
    assert "gait" in repr(library.gait(0.5)).lower()


def test_blend_and_errors(library, tmp_path):
    g = library.gait(0.55)
    a, b = library.gait(0.5), library.gait(0.6)
    assert a.step_length < g.step_length < b.step_length
    with pytest.raises(amber.GaitError):
        library.gait(3.0)
    with pytest.raises(amber.GaitError):
        amber.GaitLibrary.load(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{\"format\": 1}")
    with pytest.raises(amber.GaitError):
        amber.GaitLibrary.load(tmp_path / "bad.json")
    # Written and read back unchanged.
    library.save(tmp_path / "copy.json")
    again = amber.GaitLibrary.load(tmp_path / "copy.json")
    assert again.speeds == library.speeds
    assert np.array_equal(again.gait(0.5).samples["x"], a.samples["x"])


def test_evaluate_reproduces_the_samples(library, model):
    g = library.gait(0.5)
    s = g.samples
    base = [0, 1, 2, 7, 8, 9]
    # Within the step (its end, t = T, is the next step's start).
    for k in range(0, len(s["t"]) - 1, 7):
        r = g.evaluate(s["t"][k], model)
        # The base by a quintic Hermite through the samples, the joints from the Bezier virtual
        # constraints (which the collocation fits to the samples).
        assert np.allclose(r["x"][base], s["x"][k][base], rtol=0, atol=1e-12)
        assert np.allclose(r["x"][3:7], g.outputs_at(r["phase"])[0], rtol=0, atol=1e-12)
        assert np.allclose(r["x"][3:7], s["x"][k][3:7], rtol=0, atol=1e-5)
        assert np.allclose(r["tau"], s["tau"][k], rtol=0, atol=1e-9)
        assert r["stance_leg"] == g.stance_leg and r["step"] == 0
        # The feet come from the model's kinematics at the reference's configuration.
        assert np.allclose(r["feet_pos"], model.feet(r["x"][:7]), atol=1e-12)
    # The next step: the other leg in stance, one step length on.
    r = g.evaluate(g.step_duration + 1e-3)
    assert r["step"] == 1 and r["stance_leg"] == 1 - g.stance_leg
    # The virtual constraints at the ends of the phase are the Bezier end coefficients.
    y0, _, _ = g.outputs_at(0.0)
    y1, _, _ = g.outputs_at(1.0)
    assert np.allclose(y0, g.alpha[:, 0]) and np.allclose(y1, g.alpha[:, -1])
    with pytest.raises(ValueError):
        g.evaluate(float("inf"))


def test_synthesize_equals_amber_synth(tmp_path):
    out = tmp_path / "cli.json"
    cli("synth", "--speeds", "0.5", "--jobs", "1", "-o", str(out))
    want = amber.GaitLibrary.load(out).gait(0.5)
    got = amber.synthesize([0.5]).gait(0.5)
    # The same NLP by the same code: bit for bit against a release CLI; against the debug CLI of
    # `make test` the rounding differs and Ipopt stops at another point within its tolerance
    # (1e-8): measured 3e-16 to 1e-8 apart, depending on the build.
    close = dict(rtol=1e-6, atol=1e-6)
    assert np.isclose(got.step_duration, want.step_duration, **close)
    assert np.isclose(got.step_length, want.step_length, **close)
    assert np.allclose(got.alpha, want.alpha, **close)
    assert np.allclose(got.samples["x"], want.samples["x"], **close)
    assert np.allclose(got.stability["hzd"]["eigenvalues"], want.stability["hzd"]["eigenvalues"], rtol=1e-5, atol=1e-5)
    assert got.stability["hzd"]["stable"]
    with pytest.raises(ValueError):
        amber.synthesize([])
    with pytest.raises(ValueError):
        amber.synthesize([0.5], intervals=1)


def test_stability_equals_the_library_analysis(library, model):
    g = library.gait(0.5)
    st = amber.stability(g, model)
    assert st["hzd"]["stable"]
    assert st["zero_dynamics_eigenvalue"] == pytest.approx(g.stability["zero_dynamics_eigenvalue"], abs=1e-4)
    assert st["hzd"]["max_abs_eigenvalue"] == pytest.approx(g.stability["hzd"]["max_abs_eigenvalue"], abs=1e-4)
    # As `amber stability` prints it.
    text = cli("stability", str(ROOT / "gaits" / "amber3m.json")).stdout
    assert f"{st['hzd']['max_abs_eigenvalue']:.3f}" in text
