"""Bad input gets one line and exit 2, never a traceback; no command destroys a run or a user's file.

The catalogue of cases is in docs/testing.md. Each command line below runs in a folder holding a
user's files and a finished training run; afterwards every file there must be byte for byte as it
was, and nothing new may be left behind.
"""

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from fwflock.cli import main

BIG = "99999999999999999999999"


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A finished two-episode training run (the smoke preset)."""
    out = tmp_path_factory.mktemp("trained") / "run"
    argv = ["train", "--preset", "smoke", "--episodes", "2", "--set", "checkpoint_every=1", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    torch.set_num_threads(2)
    return out


@pytest.fixture()
def home(tmp_path, trained, monkeypatch) -> Path:
    """A working folder with a user's own files and a copy of the run; the commands run in it."""
    shutil.copytree(trained, tmp_path / "run")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("my notes\n")
    (tmp_path / "mine" / "MODEL_CARD.md").write_text("my own model card\n")
    (tmp_path / "mine" / "results.json").write_text('{"mine": true}\n')
    save_file({"w": torch.zeros(2)}, str(tmp_path / "mine" / "unrelated.safetensors"))
    monkeypatch.chdir(tmp_path)
    return tmp_path


CASES = [
    # seeds: integers in [0, 2^63) everywhere
    (["fly", "--seed", BIG], "--seed"),
    (["train", "--seed", BIG, "--out", "new"], "--seed"),
    (["compare", "--seed", BIG], "--seed"),
    (["robustness", "--seed", BIG], "--seed"),
    (["highfi", "--seed", "-1"], "--seed"),
    (["gcs", "--seed", BIG], "--seed"),
    (["evaluate", "--controller", "rule", "--seed", "-5"], "--seed"),
    # threads, devices, sizes
    (["evaluate", "--controller", "rule", "--threads", "0"], "--threads"),
    (["compare", "--threads", "-1"], "--threads"),
    (["squad", "--checkpoint", "semp", "--threads", "0"], "--threads"),
    (["train", "--device", "bogus", "--out", "new"], "--device"),
    (["export", "--checkpoint", "semp", "--others", "-1", "--out", "x.onnx"], "--others"),
    (["fly", "--followers", "1000000"], "at most 200"),
    (["evaluate", "--controller", "rule", "--followers", "100000"], "--followers must be integers in [1, 200]"),
    (["evaluate", "--controller", "rule", "--episodes", "1000000000"], "--episodes must be in [1, 100000]"),
    (["highfi", "--checkpoint", "semp", "--duration", "1e15"], "HighFiConfig.duration"),
    (["squad", "--checkpoint", "semp", "--initial", "500"], "at most 200"),
    (["robustness", "--followers", "100000"], "--followers must be integers in [1, 200]"),
    # --set that fights the command's own options
    (["fly", "--followers", "3", "--set", "max_followers=1"], "--set max_followers"),
    (["fly", "--steps", "3", "--set", "max_steps=1"], "--set max_steps"),
    # messages that name what was given
    (["train", "--set", "hidden=-4", "--out", "new"], "--set hidden: unknown setting; known: TrainConfig"),
    (["compare", "--leader", "bogus"], "'suite'"),
    # external services fail fast
    (["robustness", "--ray", "256.1.1.1:99999"], "--ray"),
    (["reproduce", "--preset", "smoke", "--seeds", "1", "1", "--out", "rep"], "--seeds must be distinct"),
    # outputs never clobber
    (
        [
            "evaluate",
            "--controller",
            "rule",
            "--episodes",
            "1",
            "--steps",
            "2",
            "--followers",
            "2",
            "--json",
            "mine/results.json",
        ],
        "mine/results.json exists",
    ),
    (["fly", "--steps", "2", "--out", "mine"], "holds files fwflock fly did not write"),
    (["package-policy", "run", "--out", "mine/policy.safetensors"], "MODEL_CARD.md exists"),
    (["package-policy", "run", "--out", "run/semp__seed0/actor.safetensors"], "semp__seed0/actor.safetensors"),
    (["export", "--checkpoint", "run", "--out", "run/semp__seed0/actor.safetensors"], "inputs"),
]


def _run(argv: list[str]) -> int:
    """``fwflock ARGV``'s exit code, whether argparse refused a value (SystemExit) or the command did."""
    try:
        return main(argv)
    except SystemExit as e:
        return e.code


@pytest.mark.parametrize(("argv", "needle"), CASES, ids=[" ".join(a)[:60] for a, _ in CASES])
def test_bad_input_is_one_line_and_touches_nothing(home, argv, needle, capsys):
    before = _tree(home)
    assert _run(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert _tree(home) == before


def test_package_policy_into_a_folder_with_a_bad_policy_file_writes_nothing(home, capsys):
    (home / "mine" / "MODEL_CARD.md").unlink()
    before = _tree(home)
    assert main(["package-policy", "run", "--out", "mine/policy.safetensors"]) == 2
    assert "unrelated.safetensors beside it is not a policy file" in capsys.readouterr().err
    assert _tree(home) == before


def test_a_command_may_write_over_its_own_outputs_and_force_over_others(home, capsys):
    assert main(["fly", "--steps", "3", "--out", "flown"]) == 0
    assert main(["fly", "--steps", "4", "--out", "flown"]) == 0  # its own files from before
    assert "flew 4 steps" in capsys.readouterr().out
    assert main(["fly", "--steps", "2", "--out", "mine", "--force"]) == 0
    assert (home / "mine" / "notes.txt").read_text() == "my notes\n"  # only the files it names
    assert (home / "mine" / "trajectory.csv").exists()


# --- resuming a run: never a silent restart ----------------------------------------------------


def test_resume_without_a_checkpoint_refuses_instead_of_starting_over(home, capsys):
    run = home / "run"
    (run / "checkpoint.safetensors").rename(home / "moved.safetensors")
    (run / "checkpoint.prev.safetensors").unlink(missing_ok=True)
    before = _tree(home)
    assert main(["train", "--resume", "run", "--episodes", "3", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "refusing to start it over" in err and len(err.strip().splitlines()) == 1
    assert _tree(home) == before  # config.json untouched too


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_a_damaged_checkpoint_falls_back_to_the_one_before_and_says_so(home, capsys, damage):
    run = home / "run"
    ck = run / "checkpoint.safetensors"
    assert (run / "checkpoint.prev.safetensors").exists()  # kept from the save before the last
    data = bytearray(ck.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    else:
        data[len(data) // 2 : len(data) // 2 + 64] = bytes(64)
        data[8:16] = b"\xff" * 8  # a header length no file has
    ck.write_bytes(bytes(data))
    assert main(["train", "--resume", "run", "--episodes", "3", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "checkpoint.prev.safetensors" in captured.err and "done: 3 episodes" in captured.out
    torch.set_num_threads(2)


def test_a_failed_resume_leaves_the_config_alone(home, capsys):
    run = home / "run"
    for ck in ("checkpoint.safetensors", "checkpoint.prev.safetensors"):
        p = run / ck
        if p.exists():
            p.write_bytes(p.read_bytes()[:100])
    before = _tree(home)
    assert main(["train", "--resume", "run", "--episodes", "4", "--no-progress"]) == 2
    assert "unreadable" in capsys.readouterr().err
    assert _tree(home) == before


def test_a_bad_config_names_the_config_not_an_option(home, capsys):
    cfg = home / "run" / "config.json"
    cfg.write_text(cfg.read_text().replace('"semp"', '"bogus"', 1))
    before = _tree(home)
    assert main(["train", "--resume", "run", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "config.json: embeddings must be one of" in err and "--embedding" not in err
    assert _tree(home) == before


def test_resume_refuses_to_shorten_a_run(home, capsys):
    before = _tree(home)
    assert main(["train", "--resume", "run", "--episodes", "1", "--no-progress"]) == 2
    assert "below the 2 episodes this run has done" in capsys.readouterr().err
    assert _tree(home) == before


def test_non_finite_weights_are_refused_at_load_with_the_tensor_named(home, capsys):
    from fwflock.config import ConfigError
    from fwflock.eval.policy import load_policy
    from fwflock.train.checkpoint import CheckpointError

    actor = home / "run" / "semp__seed0" / "actor.safetensors"
    weights = load_file(str(actor))
    name = sorted(weights)[0]
    weights[name] = weights[name].clone().fill_(float("nan"))
    from safetensors import safe_open

    with safe_open(str(actor), framework="pt") as fh:
        meta = fh.metadata()
    save_file(weights, str(actor), metadata=meta)
    with pytest.raises(CheckpointError, match=f"non-finite weights in {name}"):
        load_policy(actor)
    assert main(["evaluate", "--checkpoint", str(actor), "--episodes", "1", "--steps", "2"]) == 2
    assert "non-finite" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="file path"):
        load_policy(None)


# --- the Python API ----------------------------------------------------------------------------


def test_api_misuse_gets_a_clear_error():
    from fwflock.config import ConfigError
    from fwflock.eval.evaluate import evaluate_policy
    from fwflock.mdp.env import FlockEnv

    env = FlockEnv(2, seed=0)
    env.reset()
    n = env.flock.n_slots
    env.step(np.zeros((2, n, 2), dtype=np.float32))  # a NumPy array is accepted
    with pytest.raises(ValueError, match=r"actions must be a \[B, N, 2\]"):
        env.step(None)
    for bad in ("abc", 2**70, -1):
        with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\^63\)"):
            FlockEnv(1, seed=bad)
    with pytest.raises(ConfigError, match="episodes must be an integer >= 1"):
        evaluate_policy(None, 4, episodes=0)
