import pytest
import torch

from fwflock.config import NetConfig
from fwflock.nets import Actor, Critic, Population

NAMES = ["semp", "cnnmp", "lstm", "sa"]


def _inputs(p, b=12, j=9, seed=0):
    g = torch.Generator().manual_seed(seed)
    s_e = torch.randn(p, b, 9, generator=g) * 30
    s_o = torch.randn(p, b, j, 5, generator=g) * 30
    mask = torch.rand(p, b, j, generator=g) < 0.6
    return s_e, s_o, mask


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("cls", [Actor, Critic])
def test_population_matches_members(name, cls):
    members = []
    for k in range(3):
        torch.manual_seed(k)
        members.append(cls(NetConfig(embedding=name)))
    pop = Population(members)
    s_e, s_o, mask = _inputs(3)
    out = pop(s_e, s_o, mask)
    for k, m in enumerate(members):
        torch.testing.assert_close(out[k], m(s_e[k], s_o[k], mask[k]), atol=1e-5, rtol=1e-5)
    # Gradients of the stacked weights equal each member's own gradients.
    out.pow(2).sum().backward()
    for k, m in enumerate(members):
        m(s_e[k], s_o[k], mask[k]).pow(2).sum().backward()
        for pname, p in m.named_parameters():
            torch.testing.assert_close(pop.stacked[pname.replace(".", "__")].grad[k], p.grad, atol=1e-4, rtol=1e-4)
    back = pop.member(1, members[0])
    torch.testing.assert_close(back(s_e[1], s_o[1], mask[1]), members[1](s_e[1], s_o[1], mask[1]))


def test_population_parameters_train_independently():
    members = [Actor(NetConfig(embedding="semp")) for _ in range(2)]
    pop = Population(members)
    opt = torch.optim.Adam(pop.parameters(), lr=1e-2)
    s_e, s_o, mask = _inputs(2)
    before = {k: v.detach().clone() for k, v in pop.stacked.items()}
    # Only copy 0 gets a loss: copy 1 must not move.
    loss = pop(s_e, s_o, mask)[0].pow(2).sum()
    loss.backward()
    opt.step()
    for k, v in pop.stacked.items():
        assert torch.equal(v[1], before[k][1]), k
    assert any(not torch.equal(v[0], before[k][0]) for k, v in pop.stacked.items())


def test_population_rejects_mixed_architectures():
    with pytest.raises(ValueError, match="same architecture"):
        Population([Actor(NetConfig(embedding="semp")), Actor(NetConfig(embedding="sa"))])
