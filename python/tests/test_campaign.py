"""Campaign trials from Python against `amber eval robust`: the same rows, header and
campaign.json; and a campaign on a local Ray cluster of two workers giving the CLI's CSV."""

import importlib.util
import json

import pytest

import amber
from conftest import ROOT, cli

ARGS = dict(trials=4, controllers=["hzd-pd", "mpc-hzd:0.5"], seed=3, duration=2.0)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli")
    cli("eval", "robust", "--trials", str(ARGS["trials"]), "--controllers", ",".join(ARGS["controllers"]),
        "--seed", str(ARGS["seed"]), "--duration", str(ARGS["duration"]), "--jobs", "1", "--out", str(out))
    return out


def test_rows_equal_the_cli(cli_run):
    c = amber.RobustCampaign(duration=ARGS["duration"])
    lines = (cli_run / "trials.csv").read_text().splitlines()
    assert c.header() == lines[0]
    assert c.identity_json(ARGS["seed"]) == (cli_run / "campaign.json").read_text()
    # Two rows here (the rest come through Ray below): trial 1 of each controller.
    for k, ctrl in enumerate(ARGS["controllers"]):
        want = lines[1 + len(ARGS["controllers"]) * 1 + k]
        assert c.row(ARGS["seed"], 1, ctrl) == want
    r = c.result(ARGS["seed"], 1, "hzd-pd")
    assert r["trial"] == "1" and r["controller"] == "hzd-pd"
    assert int(r["seed"]) == amber.trial_seed(ARGS["seed"], 1)
    d = c.draw(ARGS["seed"], 1)
    assert float(r["ground_friction"]) == d["ground_friction"]
    assert c.spec["duration"] == ARGS["duration"]
    assert c.default_controllers() == ["mpc-hzd:0.5", "mpc-hzd:0.2", "mpc-heuristic:1", "hzd-pd"]
    assert '"shard": "1/2"' in c.identity_json(ARGS["seed"], "1/2")


def test_bad_campaigns():
    with pytest.raises(amber.CampaignError):
        amber.RobustCampaign({"no_such_field": 1})
    with pytest.raises(amber.CampaignError):
        amber.RobustCampaign(duration=-1.0)
    with pytest.raises(amber.CampaignError):
        amber.RobustCampaign(gait="/nonexistent.json")
    c = amber.RobustCampaign(duration=1.0)
    with pytest.raises(amber.CampaignError, match="controller"):
        c.row(1, 0, "mpc-foo:1")
    with pytest.raises(amber.CampaignError):
        c.identity_json(1, "2/2")
    # A spec as JSON text or a dict: the same campaign.
    spec = json.dumps({"duration": 1.5})
    assert amber.RobustCampaign(spec).identity_json(1) == amber.RobustCampaign({"duration": 1.5}).identity_json(1)


def test_ray_campaign_gives_the_cli_files(cli_run, tmp_path, monkeypatch):
    ray = pytest.importorskip("ray", reason="ray is installed by make test (target/venv)")
    assert ray
    spec = importlib.util.spec_from_file_location("ray_campaign", ROOT / "examples" / "ray_campaign.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.chdir(ROOT)
    from conftest import amber_bin

    csv = mod.run_campaign(tmp_path, ARGS["trials"], ARGS["controllers"], ARGS["seed"], ARGS["duration"],
                           workers=2, amber_bin=amber_bin(), gallery=8)
    for f in ["trials.csv", "campaign.json", "summary.json", "success.svg", "failures.svg"]:
        assert (tmp_path / f).read_bytes() == (cli_run / f).read_bytes(), f"{f} differs from the CLI's"
    assert csv == tmp_path / "trials.csv"
