"""The shipped policies: each must fly far better than any constant action, on held-out flocks.

Replacing a file with an untrained actor, a constant-action policy or a clearly worse training
run fails here. Flocks: n = 6, 30 flocks x 120 steps, seed 777 (not used by the docs' tables).
"""

import itertools
import math

import pytest
import torch

from fwflock.eval.evaluate import evaluate_policy
from fwflock.eval.policy import SHIPPED, load_policy

N, FLOCKS, STEPS, SEED = 6, 30, 120, 777


def _constant(a_r: float, a_v: float):
    def act(obs):
        return torch.tensor([a_r, a_v]).expand(*obs.s_e.shape[:2], 2) * obs.ego_mask[..., None]

    return act


@pytest.fixture(scope="module")
def best_constant() -> float:
    """The best of a grid of constant actions on the same flocks (a policy that ignores the state)."""
    grid = itertools.product([k * math.pi / 36 for k in (-2, -1, 0, 1, 2)], (-1.0, 0.0, 1.0))
    return max(float(evaluate_policy(_constant(r, v), N, FLOCKS, STEPS, SEED).reward.mean()) for r, v in grid)


@pytest.mark.parametrize("name", sorted(p.stem for p in SHIPPED.glob("*.safetensors")))
def test_shipped_policy_beats_any_constant_action_and_rarely_collides(name, best_constant):
    pol = load_policy(name)
    res = evaluate_policy(pol.actor, N, FLOCKS, STEPS, SEED, pol.sim, pol.reward)
    reward, coll = float(res.reward.mean()), float(res.collision_rate.mean())
    # Today's files: -8.6 (LSTM) to -12.6 (SA) per follower-step, against about -256 for the best
    # constant action and -785 for a = 0; collision rates 0-0.01 %.
    assert reward > best_constant + 150 and reward > -35, f"{name}: {reward:.1f} (best constant {best_constant:.1f})"
    assert coll < 0.1, f"{name}: collision rate {coll:.3f} %"
    assert float(res.mean_rho.mean()) < 110, name


def test_the_shipped_files_give_their_committed_table_ii_digits():
    """The shipped files predate wind (their scenario has no wind_max or gust_sigma): they load with
    today's configs and fly Table II's n = 4 row exactly as committed in
    experiments/results/semp_robust/compare_table2.json (200 flocks of 180 steps, seed 10000)."""
    import json
    from pathlib import Path

    doc = json.loads((Path(__file__).parents[1] / "experiments/results/semp_robust/compare_table2.json").read_text())
    for name in sorted(p.stem for p in SHIPPED.glob("*.safetensors")):
        pol = load_policy(name)
        assert "wind_max" not in json.dumps(pol.info), name
        (row,) = [r for r in doc["results"][name] if r["followers"] == 4]
        got = evaluate_policy(pol.actor, 4, row["episodes"], row["steps"], doc["seed"], pol.sim, pol.reward)
        # Table II prints two decimals
        assert float(got.reward.mean()) == pytest.approx(row["reward_mean"], abs=1e-3), name
        assert float(got.collision_rate.mean()) == pytest.approx(row["collision_rate_mean"], abs=1e-9), name
