import json
import subprocess
import sys

import pytest

from fwflock.cli import main


def test_fly_writes_plot_csv_and_config(tmp_path, capsys):
    out = tmp_path / "fly"
    assert main(["fly", "--followers", "2", "--join", "1", "--join-at", "5", "--steps", "10", "--out", str(out)]) == 0
    assert (out / "flight.png").stat().st_size > 10_000
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == "step,uav,role,active,x,y,psi,phi,v"
    assert len(lines) == 1 + 11 * 4  # (steps + 1) x (leader + 3 slots)
    assert lines[1].split(",")[2] == "leader"
    assert json.loads((out / "config.json").read_text())["scenario"]["max_followers"] == 3
    assert "figure:" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["fly", "--set", "d1=70"], "RewardConfig.d2"),
        (["fly", "--set", "v_min=20"], "SimConfig.v_max"),
        (["fly", "--set", "noise_xy=-1"], "SimConfig.noise_xy"),
        (["fly", "--followers", "0"], "--followers"),
        (["fly", "--set", "bogus=1"], "unknown environment setting"),
        (["fly", "--leader", "nobody"], "leader must be one of"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, args, needle):
    proc = subprocess.run(
        [sys.executable, "-m", "fwflock.cli", *args, "--out", str(tmp_path / "x")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert needle in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_nets_lists_parameter_counts(capsys):
    assert main(["nets"]) == 0
    out = capsys.readouterr().out
    for name in ("semp", "cnnmp", "lstm", "sa"):
        assert f"| {name} |" in out
    assert main(["nets", "--embedding", "gru"]) == 2
