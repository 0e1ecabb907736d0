"""Kill a training run at an arbitrary point, resume it, and get bitwise the uninterrupted result."""

import csv
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from safetensors.torch import load_file

from fwflock.cli import main

ARGS = ["--preset", "smoke", "--set", "episodes=40", "--set", "checkpoint_every=3", "--no-progress"]
ARGS += ["--seeds", "0", "1"]  # a population of two runs, so the stacked path is covered too


def _train(out: Path, extra: tuple[str, ...] = (), env: dict | None = None) -> subprocess.Popen:
    import os

    cmd = [sys.executable, "-m", "fwflock.cli", "train", "--out", str(out), *ARGS, *extra]
    env = {**os.environ, **(env or {})}
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _wait_for(path: Path, timeout: float = 120.0) -> None:
    t0 = time.time()
    while not path.exists():
        if time.time() - t0 > timeout:
            raise TimeoutError(path)
        time.sleep(0.02)


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        drop = {"charts/episodes_per_s", "charts/wall_s"}
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(fh)]


def _same_run(a: Path, b: Path) -> None:
    for run in ("semp__seed0", "semp__seed1"):
        for f in ("actor.safetensors", "critic.safetensors"):
            wa, wb = load_file(str(a / run / f)), load_file(str(b / run / f))
            assert wa.keys() == wb.keys()
            for k in wa:
                assert (wa[k] == wb[k]).all(), (run, f, k)  # bitwise
        assert _rows(a / run / "metrics.csv") == _rows(b / run / "metrics.csv")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "run"
    p = _train(out)
    assert p.wait(timeout=300) == 0, p.stderr.read()
    return out


@pytest.mark.parametrize("sig", [signal.SIGKILL, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)])  # ~25 s each
def test_killed_run_resumes_bitwise(tmp_path, reference, sig):
    out = tmp_path / "run"
    p = _train(out)
    _wait_for(out / "checkpoint.safetensors")
    time.sleep(0.15)  # somewhere mid-episode, past the first checkpoint
    p.send_signal(sig)
    rc = p.wait(timeout=120)
    if rc == 0:
        pytest.skip("the run finished before the signal arrived")
    assert rc == (-signal.SIGKILL if sig == signal.SIGKILL else 130), p.stderr.read()
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    _same_run(reference, out)


def test_a_resume_may_start_keeping_snapshots_and_learns_the_same(tmp_path, reference):
    """--snapshot-every on a resume changes which actors the run keeps from then on, not what it learns."""
    out = tmp_path / "run"
    p = _train(out)
    _wait_for(out / "checkpoint.safetensors")
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=120)
    assert main(["train", "--resume", str(out), "--snapshot-every", "6", "--no-progress"]) == 0
    _same_run(reference, out)
    kept = sorted(f.name for f in (out / "semp__seed1" / "snapshots").glob("*.safetensors"))
    assert kept and kept[-1] == "actor_ep000036.safetensors"
    assert all(int(f[len("actor_ep") : -len(".safetensors")]) % 6 == 0 for f in kept)
    assert main(["train", "--resume", str(out), "--snapshot-every", "-1", "--no-progress"]) == 2


@pytest.mark.slow
def test_killed_compiled_run_resumes_bitwise(tmp_path):
    """The same with the fused engine (--compile): each process compiles its graphs again."""
    ref = tmp_path / "ref"
    p = _train(ref, ("--compile",))
    assert p.wait(timeout=600) == 0, p.stderr.read()
    out = tmp_path / "run"
    p = _train(out, ("--compile",))
    _wait_for(out / "checkpoint.safetensors", timeout=600)
    time.sleep(0.5)
    p.send_signal(signal.SIGKILL)
    if p.wait(timeout=120) == 0:
        pytest.skip("the run finished before the signal arrived")
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    _same_run(ref, out)


def test_corrupt_and_mismatched_checkpoints_give_one_line(tmp_path, reference, capsys):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(reference, bad)
    for name in ("checkpoint.safetensors", "checkpoint.prev.safetensors"):  # both truncated
        ck = bad / name
        ck.write_bytes(ck.read_bytes()[: ck.stat().st_size // 2])
    assert main(["train", "--resume", str(bad), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "unreadable" in err and len(err.splitlines()) == 1

    other = tmp_path / "other"
    shutil.copytree(reference, other)
    cfg = (other / "config.json").read_text().replace('"semp"', '"cnnmp"', 1)
    (other / "config.json").write_text(cfg)
    assert main(["train", "--resume", str(other), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "holds runs" in err and len(err.splitlines()) == 1

    assert main(["train", "--resume", str(tmp_path / "nothing"), "--no-progress"]) == 2
    assert "no run to resume" in capsys.readouterr().err


def test_train_cli_rejects_bad_input(tmp_path, capsys):
    for args, needle in [
        (["--preset", "nope"], "--preset must be one of"),
        (["--embedding", "gru"], "--embedding must be one of"),
        (["--set", "gamma=1.5"], "TrainConfig.gamma"),
        (["--set", "d1=99"], "RewardConfig.d2"),
        (["--seeds", "1", "1"], "--seeds must be distinct"),
    ]:
        assert main(["train", "--out", str(tmp_path / "x"), "--no-progress", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1


def test_resume_rejects_settings_it_would_ignore(tmp_path, reference, capsys):
    assert main(["train", "--resume", str(reference), "--embedding", "sa", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "drop --embedding" in err and len(err.splitlines()) == 1


@pytest.mark.slow  # ~30 s: a training killed inside its checkpoint write, then resumed
def test_a_run_killed_while_writing_a_checkpoint_resumes_bitwise(tmp_path, reference):
    """kill -9 while the writer is paused between writing the new checkpoint and renaming it into
    place (the testing hook $FWFLOCK_CHECKPOINT_PAUSE), at the run's second checkpoint."""
    out = tmp_path / "run"
    p = _train(out, env={"FWFLOCK_CHECKPOINT_PAUSE": "2"})
    _wait_for(out / "checkpoint.safetensors")
    _wait_for(out / "checkpoint.safetensors.tmp")
    p.send_signal(signal.SIGKILL)
    assert p.wait(timeout=60) == -signal.SIGKILL
    assert (out / "checkpoint.safetensors.tmp").exists()  # the new one, written but not in place
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    _same_run(reference, out)


@pytest.fixture(scope="module")
def extended(reference, tmp_path_factory):
    """The reference run resumed to 43 episodes, undamaged."""
    import shutil

    out = tmp_path_factory.mktemp("extended") / "run"
    shutil.copytree(reference, out)
    assert main(["train", "--resume", str(out), "--episodes", "43", "--no-progress"]) == 0
    return out


def _damage(path: Path, how: str) -> None:
    if how == "delete":
        path.unlink()
    elif how == "truncate":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    else:  # flip the bits of one byte in the middle
        data = bytearray(path.read_bytes())
        data[len(data) // 2] ^= 0xFF
        path.write_bytes(bytes(data))


RUN_FILES = [
    "checkpoint.safetensors", "config.json", "semp__seed0/actor.safetensors", "semp__seed0/critic.safetensors",
    "semp__seed1/metrics.csv",
]  # fmt: skip


@pytest.mark.parametrize("how", ["delete", "truncate", "flip"])
@pytest.mark.parametrize("name", RUN_FILES)
def test_a_damaged_run_file_resumes_bitwise_or_refuses_in_one_line(tmp_path, reference, extended, name, how, capsys):
    import shutil

    out = tmp_path / "run"
    shutil.copytree(reference, out)
    _damage(out / name, how)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    code = main(["train", "--resume", str(out), "--episodes", "43", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    if code == 0:  # a correct resume: the same run as the undamaged one
        _same_run(extended, out)
    else:  # a refusal: one line, and nothing touched
        assert code == 2 and len([e for e in err if e.startswith("fwflock: error")]) == 1, err
        assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    expected = {"checkpoint.safetensors": 0, "config.json": 2, "semp__seed1/metrics.csv": 2}
    if name in expected and not (name == "config.json" and how == "flip"):
        assert code == expected[name], (name, how, err)
