import pytest
import torch

from fwflock.config import ScenarioConfig
from fwflock.mdp.env import FlockEnv
from fwflock.sim.kinematics import batch_fastest, stack_features


def _run(compile_, steps=6):
    sc = ScenarioConfig(min_followers=2, max_followers=5)
    env = FlockEnv(16, scenario=sc, seed=7, compile=compile_)
    env.reset(join_step=torch.tensor([0, 0, 0, 3, 3]))
    g = torch.Generator().manual_seed(0)
    out = []
    for _ in range(steps):
        a = (torch.rand(16, 5, 2, generator=g) * 2 - 1) * env.flock.action_high
        r = env.step(a)
        out.append((env.flock.state.clone(), r.obs.s_o.clone(), r.reward.total.clone()))
    return out


def test_compiled_matches_eager():
    eager, comp = _run(False), _run(True)
    for (s1, o1, r1), (s2, o2, r2) in zip(eager, comp):
        torch.testing.assert_close(s1, s2, rtol=1e-4, atol=1e-3)
        torch.testing.assert_close(o1, o2, rtol=1e-4, atol=1e-3)
        torch.testing.assert_close(r1, r2, rtol=1e-4, atol=1e-3)


def test_step_result_masks_and_truncation():
    env = FlockEnv(3, scenario=ScenarioConfig(max_steps=4), seed=0)
    env.reset()
    with pytest.raises(RuntimeError, match="reset"):
        FlockEnv(1).step(torch.zeros(1, 10, 2))
    a = torch.zeros(3, 10, 2)
    for t in range(1, 5):
        r = env.step(a)
        assert r.next_obs is r.obs  # the squad did not change
        assert bool(r.truncated.all()) == (t == 4)


def test_layout_helpers_keep_values():
    t = torch.randn(4, 3, 2)
    f = batch_fastest(t)
    assert torch.equal(f, t) and f.stride() == (1, 4, 12)
    s = stack_features((t[..., 0], t[..., 1]))
    assert torch.equal(s, t) and s.stride()[0] == 1


@pytest.mark.skipif(
    not torch.cuda.is_available(), reason="needs a CUDA device; none here (torch.cuda.is_available() is False)"
)
def test_cuda_rollout_is_deterministic_and_stays_on_device():
    def run():
        env = FlockEnv(64, seed=1, device="cuda")
        env.reset()
        for _ in range(5):
            r = env.step(torch.zeros(64, env.n_slots, 2, device="cuda"))
        return env.flock.state, r

    (s1, r1), (s2, _) = run(), run()
    assert s1.device.type == "cuda" and r1.obs.s_o.device.type == "cuda"
    assert torch.equal(s1, s2)
