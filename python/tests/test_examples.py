"""examples/walk_gait.py runs end to end: a gait synthesized, plotted, walked without a fall."""

import importlib.util

import pytest

from conftest import ROOT


def test_walk_gait_example(tmp_path, monkeypatch, capsys):
    pytest.importorskip("matplotlib", reason="the example plots with matplotlib")
    spec = importlib.util.spec_from_file_location("walk_gait", ROOT / "examples" / "walk_gait.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.chdir(ROOT)
    assert mod.main(["--duration", "7", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "no fall" in out and "max |eig|" in out
    for f in ["gait.png", "walk.png"]:
        assert (tmp_path / f).stat().st_size > 10_000
