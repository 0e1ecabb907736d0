"""ONNX export of the actor: the same actions as PyTorch, for every embedding and any squad size."""

import pytest
import torch

from fwflock.cli import main
from fwflock.config import NetConfig
from fwflock.nets import Actor

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

from fwflock.deploy import OnnxActor, export_onnx


@pytest.mark.parametrize("embedding", ["semp", "cnnmp", "lstm", "sa"])
def test_onnx_actions_match_pytorch(tmp_path, embedding):
    torch.manual_seed(0)
    actor = Actor(NetConfig(embedding=embedding)).eval()
    onnx_actor = OnnxActor(export_onnx(actor, tmp_path / "a.onnx", others=9))
    gen = torch.Generator().manual_seed(1)
    for j in (9, 4, 0):  # fewer rows than the graph's 9 are padded by OnnxActor
        s_e = torch.randn(3, 5, 9, generator=gen) * 50  # [B, N, 9]: every follower of 3 flocks
        s_o = torch.randn(3, 5, j, 5, generator=gen) * 50
        mask = torch.rand(3, 5, j, generator=gen) > 0.3
        with torch.no_grad():
            ref = actor(s_e, s_o, mask)
        torch.testing.assert_close(onnx_actor(s_e, s_o, mask), ref, atol=1e-5, rtol=0)


def test_export_cli_reports_parity(tmp_path, capsys):
    from fwflock.config import RewardConfig, SimConfig
    from fwflock.eval.policy import save_policy

    actor = Actor(NetConfig())
    pol = save_policy(tmp_path / "p.safetensors", actor.state_dict(), actor.cfg, SimConfig(), RewardConfig(), {})
    assert main(["export", "--checkpoint", str(pol), "--out", str(tmp_path / "p.onnx")]) == 0
    assert "max |onnx - torch|" in capsys.readouterr().out


def test_onnx_actor_refuses_more_neighbours_than_it_was_exported_for(tmp_path):
    from fwflock.config import ConfigError

    path = export_onnx(Actor(), tmp_path / "a.onnx", others=3)
    actor = OnnxActor(path)
    with pytest.raises(ConfigError, match="at most 3 other followers"):
        actor(torch.zeros(1, 9), torch.zeros(1, 4, 5), torch.ones(1, 4, dtype=torch.bool))
