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


def _out_cases(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    return {
        "a file where a folder is expected": str(a_file),
        "a parent that is a file": str(a_file / "sub"),
        "/proc": "/proc/fwflock-out",
    }


@pytest.mark.parametrize(
    "argv",
    [
        ["fly", "--steps", "2"],
        ["train", "--preset", "smoke", "--no-progress"],
        ["squad", "--controller", "rule", "--steps", "2", "--no-gif"],
        ["reproduce", "--preset", "smoke"],
        ["highfi", "--checkpoint", "rule", "--duration", "2"],
        ["highfi-check"],
        ["highfi-fit"],
    ],
)
def test_output_folders_that_cannot_be_written_exit_2_before_any_work(argv, tmp_path, capsys):
    for case, out in _out_cases(tmp_path).items():
        assert main([*argv, "--out", out]) == 2, case
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--out" in err[0] and "cannot be written" in err[0], (case, err)


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["package-policy", "somerun"], "--out"),
        (["export", "--checkpoint", "semp"], "--out"),
        (["evaluate", "--controller", "zero", "--episodes", "1", "--steps", "1"], "--json"),
        (["compare", "--checkpoint", "rule", "--episodes", "1", "--steps", "1"], "--json"),
    ],
)
def test_output_files_that_cannot_be_written_exit_2(argv, flag, tmp_path, capsys):
    cases = {**_out_cases(tmp_path), "a folder where a file is expected": str(tmp_path)}
    cases.pop("a file where a folder is expected")
    for case, out in cases.items():
        assert main([*argv, flag, out]) == 2, case
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and flag in err[0], (case, err)


@pytest.mark.parametrize(
    "argv",
    [["evaluate", "--shield", "--shield-react", "sometimes"], ["compare", "--followers", "many"], ["nonsense"]],
)
def test_a_usage_mistake_is_one_line_with_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    err = capsys.readouterr().err.strip()
    assert stop.value.code == 2 and len(err.splitlines()) == 1 and "error:" in err


def test_import_registers_a_users_leader_before_the_command(tmp_path, capsys):
    from fwflock.sim.leaders import LEADERS

    plugin = tmp_path / "my_leader.py"
    plugin.write_text(
        "import torch\n"
        "from fwflock.sim.leaders import Leader, register_leader\n\n\n"
        "@register_leader('test_level')\n"
        "class Level(Leader):\n"
        "    def setpoints(self, flock):\n"
        "        return torch.stack((torch.zeros_like(flock.t, dtype=flock.dtype),\n"
        "                            torch.full_like(flock.t, 15.0, dtype=flock.dtype)), -1)\n"
    )
    try:
        args = ["compare", "--checkpoint", "rule", "--leader", "test_level", "--followers", "3", "--episodes", "2"]
        assert main(["--import", str(plugin), *args, "--steps", "5", "--no-progress"]) == 0
        assert "test_level" in capsys.readouterr().out
    finally:
        LEADERS.pop("test_level", None)
        sys.modules.pop("my_leader", None)
    assert main(["--import", str(tmp_path / "missing.py"), "nets"]) == 2
    assert main(["--import", "no_such_module_here", "nets"]) == 2
    err = capsys.readouterr().err
    assert "--import" in err and "missing.py: no such file" in err and "ModuleNotFoundError" in err
