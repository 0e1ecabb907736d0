import math

import pytest
import torch
from torch import nn

from fwflock.config import ConfigError, NetConfig
from fwflock.nets import EMBEDDINGS, Actor, Critic, Embedding, ObsNormalizer, build_embedding, register_embedding
from fwflock.nets.base import masked_mean
from fwflock.nets.lstm import LSTMCell, LSTMEmbedding
from fwflock.nets.semp import SEMP

NAMES = ["semp", "cnnmp", "lstm", "sa"]


def _batch(b=16, j=9, seed=0, p_valid=0.7):
    g = torch.Generator().manual_seed(seed)
    s_o = torch.randn(b, j, 5, generator=g)
    mask = torch.rand(b, j, generator=g) < p_valid
    return s_o, mask


def _emb(name, seed=0):
    torch.manual_seed(seed)
    return build_embedding(NetConfig(embedding=name)).eval()


def test_registry_has_the_four_baselines():
    assert set(NAMES) <= set(EMBEDDINGS)
    with pytest.raises(ConfigError, match=r"NetConfig\.embedding must be one of"):
        build_embedding(NetConfig(embedding="transformer"))


@pytest.mark.parametrize("name", NAMES)
def test_permutation_invariance(name):
    emb = _emb(name)
    s_o, mask = _batch()
    perm = torch.randperm(9, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        torch.testing.assert_close(emb(s_o, mask), emb(s_o[:, perm], mask[:, perm]), atol=1e-6, rtol=0)


@pytest.mark.parametrize("name", NAMES)
def test_padding_never_changes_the_result(name):
    emb = _emb(name)
    s_o, mask = _batch(j=6)
    # Insert 5 padded rows full of garbage (NaN, inf, huge values) at scattered positions.
    b = s_o.shape[0]
    junk = torch.tensor([math.nan, math.inf, -1e9, 1e9, 3.0]).expand(b, 5, 5)
    big = torch.cat((s_o, junk), 1)
    big_mask = torch.cat((mask, torch.zeros(b, 5, dtype=torch.bool)), 1)
    order = torch.tensor([6, 0, 7, 1, 2, 8, 3, 9, 4, 5, 10])
    with torch.no_grad():
        out = emb(big[:, order], big_mask[:, order])
        torch.testing.assert_close(out, emb(s_o, mask), atol=1e-6, rtol=0)
        assert bool(torch.isfinite(out).all())


@pytest.mark.parametrize("name", NAMES)
def test_variable_lengths_zero_to_nineteen(name):
    emb = _emb(name)
    g = torch.Generator().manual_seed(2)
    full = torch.randn(4, 19, 5, generator=g)
    with torch.no_grad():
        empty = emb(full[:, :0], torch.zeros(4, 0, dtype=torch.bool))
        for j in range(20):
            exact = emb(full[:, :j], torch.ones(4, j, dtype=torch.bool))
            padded = emb(full, torch.arange(19)[None].expand(4, 19) < j)
            assert exact.shape == (4, emb.out_dim)
            torch.testing.assert_close(exact, padded, atol=1e-6, rtol=0)
        # No other followers at all: padded-to-19 with an all-false mask equals J = 0.
        torch.testing.assert_close(emb(full, torch.zeros(4, 19, dtype=torch.bool)), empty)
        assert bool(torch.isfinite(empty).all())


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("cls", [Actor, Critic])
def test_gradients_reach_every_parameter(name, cls):
    torch.manual_seed(0)
    net = cls(NetConfig(embedding=name))
    g = torch.Generator().manual_seed(3)
    s_e = torch.randn(32, 9, generator=g) * torch.tensor([60, 60, 2, 0.4, 0.4, 0.4, 3, 3, 3]) + torch.tensor(
        [0, 0, 0, 0, 0, 0, 15, 15, 15.0]
    )
    s_o = torch.randn(32, 9, 5, generator=g) * 50
    mask = torch.rand(32, 9, generator=g) < 0.6
    mask[:, :2] = True
    out = net(s_e, s_o, mask)
    (out**2).sum().backward()
    for pname, p in net.named_parameters():
        assert p.grad is not None and bool(torch.isfinite(p.grad).all()), pname
        assert float(p.grad.abs().sum()) > 0, pname


@pytest.mark.parametrize("name", NAMES)
def test_actor_within_action_bounds_and_leading_dims(name):
    torch.manual_seed(0)
    actor = Actor(NetConfig(embedding=name))
    s_e = torch.randn(3, 8, 9) * 1e3
    s_o = torch.randn(3, 8, 7, 5) * 1e3
    mask = torch.rand(3, 8, 7) < 0.5
    with torch.no_grad():
        a = actor(s_e, s_o, mask)
        flat = actor(s_e.reshape(24, 9), s_o.reshape(24, 7, 5), mask.reshape(24, 7))
    assert a.shape == (3, 8, 2)
    torch.testing.assert_close(a.reshape(24, 2), flat)
    assert float(a[..., 0].abs().max()) <= math.pi / 18 + 1e-6
    assert float(a[..., 1].abs().max()) <= 1.0 + 1e-6


def test_semp_dense_layers_are_the_papers_strided_convolutions():
    emb = _emb("semp")
    x = torch.randn(4, 9, 5)
    conv1 = nn.Conv1d(1, 64, kernel_size=5, stride=5)  # Conv1: filter = stride = len(s_j^o)
    conv1.weight.data = emb.conv1.weight.data[:, None, :]
    conv1.bias.data = emb.conv1.bias.data
    via_conv = conv1(x.reshape(4, 1, 45)).transpose(1, 2)  # [4, 9 followers, 64]
    torch.testing.assert_close(via_conv, emb.conv1(x))


def test_cnnmp_is_semp_without_se():
    semp, cnnmp = _emb("semp"), _emb("cnnmp")
    assert semp.se1 is not None and cnnmp.se1 is None and cnnmp.se2 is None
    names = {n for n, _ in cnnmp.named_parameters()}
    assert names == {n for n, _ in semp.named_parameters() if not n.startswith("se")}


def test_lstm_cell_matches_torch_and_order_is_farthest_first():
    torch.manual_seed(0)
    mine, ref = LSTMCell(5, 8), nn.LSTMCell(5, 8)
    ref.weight_ih.data, ref.bias_ih.data = mine.ih.weight.data, mine.ih.bias.data
    ref.weight_hh.data, ref.bias_hh.data = mine.hh.weight.data, mine.hh.bias.data
    x, h, c = torch.randn(3, 5), torch.randn(3, 8), torch.randn(3, 8)
    h1, c1 = mine(x, h, c)
    h2, c2 = ref(x, (h, c))
    torch.testing.assert_close(h1, h2)
    torch.testing.assert_close(c1, c2)

    emb: LSTMEmbedding = _emb("lstm")
    s_o = torch.zeros(1, 4, 5)
    s_o[0, :, 0] = torch.tensor([10.0, 40.0, 5.0, 25.0])  # distances 10, 40, 5, 25
    mask = torch.tensor([[True, True, True, False]])
    assert LSTMEmbedding.order(s_o, mask)[0].tolist() == [3, 1, 0, 2]  # pad, 40, 10, 5
    lstm = nn.LSTM(5, 64, batch_first=True)
    lstm.weight_ih_l0.data, lstm.bias_ih_l0.data = emb.cell.ih.weight.data, emb.cell.ih.bias.data
    lstm.weight_hh_l0.data, lstm.bias_hh_l0.data = emb.cell.hh.weight.data, emb.cell.hh.bias.data
    _, (h_ref, _) = lstm(s_o[:, [1, 0, 2]])
    with torch.no_grad():
        torch.testing.assert_close(emb(s_o, mask), h_ref[0])


def test_sa_weights_sum_to_one_over_present_followers():
    emb = _emb("sa")
    s_o, mask = _batch(b=4, j=6)
    mask[:, 0] = True
    x = s_o.masked_fill(~mask[..., None], 0)
    e = emb.mlp1(x)
    g = masked_mean(e, mask)[:, None].expand_as(e)
    from fwflock.nets.base import masked_softmax

    w = masked_softmax(emb.attention(torch.cat((e, g), -1)).squeeze(-1), mask)
    torch.testing.assert_close(w.sum(-1), torch.ones(4))
    assert bool((w[~mask] == 0).all())


def test_sa_equals_the_attention_on_the_concatenation_alone_and_stacked():
    """The split first attention layer is Chen et al.'s mlp_att([e_j, mean_k e_k]), also for populations."""
    from fwflock.nets import Population
    from fwflock.nets.base import masked_softmax

    def literal(emb, s_o, mask):
        x = s_o.masked_fill(~mask[..., None], 0)
        e = emb.mlp1(x)
        g = masked_mean(e, mask)[..., None, :].expand_as(e)
        w = masked_softmax(emb.attention(torch.cat((e, g), -1)).squeeze(-1), mask)
        return (w[..., None] * emb.mlp2(e)).sum(-2)

    s_o, mask = _batch(b=5, j=7)
    embs = [_emb("sa") for _ in range(3)]
    with torch.no_grad():
        torch.testing.assert_close(embs[0](s_o, mask), literal(embs[0], s_o, mask))
        pop = Population(embs)
        stacked = pop(s_o.expand(3, *s_o.shape), mask.expand(3, *mask.shape))
        for i, emb in enumerate(embs):
            torch.testing.assert_close(stacked[i], literal(emb, s_o, mask))


def test_a_new_embedding_plugs_in_from_one_place():
    @register_embedding("test_meanpool")
    class MeanPool(Embedding):
        def __init__(self, cfg, in_dim=5):
            super().__init__(cfg, in_dim)
            self.lin = nn.Linear(in_dim, 16)
            self.out_dim = 16

        def forward(self, s_o, mask):
            return masked_mean(torch.relu(self.lin(s_o.masked_fill(~mask[..., None], 0))), mask)

    try:
        actor = Actor(NetConfig(embedding="test_meanpool"))
        assert actor(torch.zeros(2, 9), torch.zeros(2, 3, 5), torch.ones(2, 3, dtype=torch.bool)).shape == (2, 2)
    finally:
        EMBEDDINGS.pop("test_meanpool")


def test_normalizer_values():
    n = ObsNormalizer()
    s_e = torch.tensor([65.0, -65.0, math.pi, 0.0, 0.0, -math.pi, 18.0, 12.0, 15.0])
    s_o = torch.tensor([[32.5, 0.0, -math.pi / 2, 0.0, 18.0]])
    e, o = n(s_e, s_o)
    torch.testing.assert_close(e, torch.tensor([1.0, -1.0, 1.0, 0.0, 0.0, -1.0, 1.0, -1.0, 0.0]))
    torch.testing.assert_close(o, torch.tensor([[0.5, 0.0, -0.5, 0.0, 1.0]]))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"trunk": (256, 128)}, "trunk_activations"),
        ({"conv_channels": (64,)}, "conv_channels"),
        ({"se_reduction": 0}, "se_reduction"),
        ({"lstm_hidden": 0}, "lstm_hidden"),
        ({"trunk_activations": ("relu", "relu", "swish")}, "trunk_activations"),
    ],
)
def test_bad_net_config(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        NetConfig(**kwargs)


def test_parameter_counts_match_a_hand_count():
    """Counts from the layer widths of Figs. 2-3 and NetConfig's defaults, worked by hand."""
    from fwflock.nets import parameter_count

    def dense(i, o):
        return i * o + o

    conv = dense(5, 64) + dense(64, 64)  # Conv1 (kernel = len(s_j^o) = 5), Conv2 (kernel = 64 filters)
    se = dense(64, 64 // 4) + dense(64 // 4, 64)  # squeeze-excitation, reduction 4
    lstm = 4 * 64 * (5 + 64) + 2 * 4 * 64  # four gates; input and hidden weights, two biases as nn.LSTM
    trunk = dense(9, 64) + dense(64 + 64, 256) + dense(256, 128) + dense(128, 64)  # s^e layer, 3 dense
    for name, emb in (("semp", conv + 2 * se), ("cnnmp", conv), ("lstm", lstm)):
        a, c = Actor(NetConfig(embedding=name)), Critic(NetConfig(embedding=name))
        assert parameter_count(a.embedding) == emb, name
        assert parameter_count(a) == emb + trunk + dense(64, 2), name  # tanh head (a_r, a_v)
        assert parameter_count(c) == emb + trunk + dense(64, 1), name  # linear head V(s)
    assert isinstance(_emb("semp"), SEMP) and _emb("semp").out_dim == 64
