import math

import torch

from fwflock.mdp.observation import observe, others_index, select_others, unpad
from fwflock.sim.kinematics import PHI, PSI, STATE_DIM, V


def _random_flock(b=4, n=6, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    s = torch.zeros(b, 1 + n, STATE_DIM, dtype=dtype)
    s[..., :2] = torch.randn(b, 1 + n, 2, generator=g, dtype=dtype) * 80
    s[..., PSI] = (torch.rand(b, 1 + n, generator=g, dtype=dtype) * 2 - 1) * math.pi
    s[..., PHI] = (torch.rand(b, 1 + n, generator=g, dtype=dtype) * 2 - 1) * 0.5
    s[..., V] = 12 + 6 * torch.rand(b, 1 + n, generator=g, dtype=dtype)
    sp = torch.stack(
        ((torch.rand(b, generator=g, dtype=dtype) - 0.5), 12 + 6 * torch.rand(b, generator=g, dtype=dtype)), -1
    )
    active = torch.rand(b, n, generator=g) < 0.7
    active[:, 0] = True
    return s, sp, active


def test_hand_worked_case():
    # Leader at (10, 0) heading +90 deg; ego at (10, 50) heading +90 deg; other at (10, 80) heading 0.
    s = torch.zeros(1, 3, STATE_DIM, dtype=torch.float64)
    s[0, 0] = torch.tensor([10.0, 0.0, math.pi / 2, 0.1, 15.0, 0.0], dtype=torch.float64)
    s[0, 1] = torch.tensor([10.0, 50.0, math.pi / 2, -0.2, 14.0, 0.0], dtype=torch.float64)
    s[0, 2] = torch.tensor([10.0, 80.0, 0.0, 0.3, 16.0, 0.0], dtype=torch.float64)
    sp = torch.tensor([[0.25, 17.0]], dtype=torch.float64)
    obs = observe(s[:, 0], sp, s[:, 1:], torch.ones(1, 2, dtype=torch.bool))
    # eq. (2): in the leader's frame the ego is 50 m straight ahead.
    expect_e = torch.tensor([50.0, 0.0, 0.0, -0.2, 0.1, 0.25, 14.0, 15.0, 17.0], dtype=torch.float64)
    torch.testing.assert_close(obs.s_e[0, 0], expect_e, atol=1e-9, rtol=0)
    # eq. (3): the other follower is 30 m ahead of the ego, heading 90 deg to its right (-pi/2).
    expect_o = torch.tensor([30.0, 0.0, -math.pi / 2, 0.3, 16.0], dtype=torch.float64)
    torch.testing.assert_close(obs.s_o[0, 0, 0], expect_o, atol=1e-9, rtol=0)
    # ...and seen from the other follower, the ego is 30 m to its right.
    torch.testing.assert_close(
        obs.s_o[0, 1, 0, :3], torch.tensor([0.0, -30.0, math.pi / 2], dtype=torch.float64), atol=1e-9, rtol=0
    )


def test_rotation_translation_invariance():
    s, sp, active = _random_flock()
    a = 1.234
    rot = torch.tensor([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]], dtype=torch.float64)
    moved = s.clone()
    moved[..., :2] = s[..., :2] @ rot.T + torch.tensor([500.0, -321.0], dtype=torch.float64)
    moved[..., PSI] = torch.remainder(s[..., PSI] + a + math.pi, 2 * math.pi) - math.pi
    o1 = observe(s[:, 0], sp, s[:, 1:], active)
    o2 = observe(moved[:, 0], sp, moved[:, 1:], active)
    torch.testing.assert_close(o1.s_e, o2.s_e, atol=1e-9, rtol=0)
    torch.testing.assert_close(o1.s_o, o2.s_o, atol=1e-9, rtol=0)


def test_permuting_followers_permutes_observations():
    s, sp, active = _random_flock(n=7)
    perm = torch.tensor([3, 0, 6, 1, 5, 2, 4])
    o1 = observe(s[:, 0], sp, s[:, 1:], active)
    o2 = observe(s[:, 0], sp, s[:, 1:][:, perm], active[:, perm])
    torch.testing.assert_close(o2.s_e, o1.s_e[:, perm])
    # As sets, each ego's neighbour rows are the same (the order follows the slot order).
    for b in range(s.shape[0]):
        v1, v2 = unpad(o1, b), unpad(o2, b)
        for new_i, old_i in enumerate(perm.tolist()):
            if not active[b, old_i]:
                assert new_i not in v2
                continue
            r1 = torch.tensor(sorted(map(tuple, v1[old_i][1].tolist())))
            r2 = torch.tensor(sorted(map(tuple, v2[new_i][1].tolist())))
            torch.testing.assert_close(r1, r2)


def test_padding_mask_and_zeros():
    s, sp, active = _random_flock(b=3, n=5)
    obs = observe(s[:, 0], sp, s[:, 1:], active)
    assert obs.s_o.shape == (3, 5, 4, 5) and obs.s_o_mask.shape == (3, 5, 4)
    expect = active[:, others_index(5)] & active[..., None]
    assert torch.equal(obs.s_o_mask, expect)
    assert bool((obs.s_o[~obs.s_o_mask] == 0).all())
    assert bool((obs.s_e[~active] == 0).all())
    # An inactive follower's state never shows up in anyone's observation.
    s2 = s.clone()
    s2[:, 1:][~active] = 1e6
    obs2 = observe(s2[:, 0], sp, s2[:, 1:], active)
    torch.testing.assert_close(obs.s_o, obs2.s_o)


def test_unpadded_view_lengths():
    s, sp, active = _random_flock(b=2, n=6)
    obs = observe(s[:, 0], sp, s[:, 1:], active)
    for b in range(2):
        view = unpad(obs, b)
        assert sorted(view) == active[b].nonzero().flatten().tolist()
        for s_e, s_o in view.values():
            assert s_e.shape == (9,) and s_o.shape == (int(active[b].sum()) - 1, 5)


def test_angles_wrapped_and_single_follower():
    s, sp, active = _random_flock(b=8, n=4)
    obs = observe(s[:, 0], sp, s[:, 1:], active)
    for ang in (obs.s_e[..., 2], obs.s_o[..., 2]):
        assert bool(((ang >= -math.pi) & (ang < math.pi)).all())
    one = observe(s[:, 0], sp, s[:, 1:2], active[:, :1])
    assert one.s_o.shape == (8, 1, 0, 5) and one.s_o_mask.shape == (8, 1, 0)


def test_select_others_matches_gather():
    t = torch.randn(3, 6)
    torch.testing.assert_close(select_others(t), t[:, others_index(6)])
