"""Push trials from Python against `amber eval push`: the same trials.csv rows (but the wall
time) for the same controller, horizon, force and options; the errors as exceptions."""

import pytest

import amber
from conftest import cli

# Short trials: 1 s of walking, a 0.5 s push, 1 s of watch.
SPEC = dict(push_at=1.0, push_duration=0.5, watch=1.0)
FORCES = [40.0]


def without_wall(row: str) -> str:
    return row.rsplit(",", 1)[0]


@pytest.fixture(scope="module")
def cli_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("push")
    cli("eval", "push", "--controllers", "hzd-pd,hzd", "--horizons", "0.2", "--push-at", "1",
        "--push-duration", "0.5", "--watch", "1", "--forces", ",".join(str(f) for f in FORCES),
        "--jobs", "1", "--out", str(out))
    lines = (out / "trials.csv").read_text().splitlines()
    return lines[0], {tuple(line.split(",")[:3]): line for line in lines[1:]}


def test_trials_equal_the_cli(cli_rows):
    header, rows = cli_rows
    e = amber.PushExperiment(**SPEC)
    assert e.header() == header
    # 40 N: HZD + PD falls, the MPC with the HZD reference at 0.2 s survives.
    mpc = e.trial("hzd", 0.2, 40.0)
    pd = amber.push_trial("hzd-pd", None, 40.0, **SPEC)
    for t, h in [(mpc, "0.2"), (pd, "")]:
        want = rows[(t["controller"], h, "40")]
        assert without_wall(t["row"]) == without_wall(want)
        assert t["survived"] == (want.split(",")[3] == "true")
        assert t["step_min"] <= t["step_max"] and len(t["steps"]) >= 1
    assert mpc["survived"] and mpc["reason"] is None and mpc["horizon"] == 0.2
    assert not pd["survived"] and pd["reason"].startswith("fell") and pd["horizon"] is None
    assert amber.PushExperiment.controllers() == ["lumped", "no_terminal", "heuristic", "hzd", "hzd_pd"]


def test_bad_push_trials():
    e = amber.PushExperiment(**SPEC)
    with pytest.raises(amber.CampaignError, match="unknown push controller"):
        e.trial("mpc-foo", 0.2, 10.0)
    with pytest.raises(amber.CampaignError, match="horizon"):
        e.row("hzd", None, 10.0)
    with pytest.raises(amber.CampaignError, match="must be positive"):
        amber.PushExperiment(watch=-1.0)
    with pytest.raises(amber.CampaignError):
        amber.PushExperiment(gait="/nonexistent.json")
    with pytest.raises(amber.CampaignError, match="force"):
        e.row("hzd_pd", None, float("nan"))
