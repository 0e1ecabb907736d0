"""The shield's research variants (experiments/shield_research.py): tiered, agreed, doubt step, right turns."""

import math
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

from fwflock.config import ConfigError, ShieldConfig, SimConfig
from fwflock.mdp.observation import observe
from fwflock.safety.shield import Shield
from shield_research import PLAN_QUANTUM, RESEARCH_REACTS, ResearchShield, ResearchShieldConfig, main
from test_safety import _pair

SIM = SimConfig()


def test_build_picks_the_research_shield_and_its_config_widens_react_only():
    assert type(Shield.build(SIM, ShieldConfig())) is Shield
    assert type(Shield.build(SIM, ResearchShieldConfig(react="agreed"))) is ResearchShield
    for react in ("tiered", "agreed"):
        with pytest.raises(ConfigError, match=r"ShieldConfig\.react"):
            ShieldConfig(react=react)
    assert set(RESEARCH_REACTS) == {"off", "fallback", "always", "tiered", "agreed"}
    with pytest.raises(ConfigError, match=r"ResearchShieldConfig\.manoeuvre"):
        ResearchShieldConfig(manoeuvre="left")
    # The default research config flies exactly as the package's shield.
    obs, a = _pair((30.0, -10.0, 2.0, 0.0, 15.0)), torch.zeros(1, 1, 2)
    assert torch.equal(Shield(SIM)(obs, a)[0], ResearchShield(SIM)(obs, a)[0])


def test_manoeuvre_right_turns_right_where_nearest_turns_left():
    # Head-on from 120 m, the policy drifting left, the other holding (react off): `nearest` turns
    # left (the least change), `right` turns right (+a_r: psi falls under eq. 1), which the other,
    # deciding alone, does too.
    ahead, drift, off = _pair((120.0, 0.0, math.pi, 0.0, 15.0)), torch.tensor([[[-0.05, 0.0]]]), "off"
    assert float(ResearchShield(SIM, ResearchShieldConfig(react=off))(ahead, drift)[0][0, 0, 0]) == pytest.approx(
        -SIM.max_roll_action
    )
    out, over = ResearchShield(SIM, ResearchShieldConfig(manoeuvre="right", react=off))(ahead, drift)
    assert bool(over[0, 0]) and float(out[0, 0, 0]) == pytest.approx(SIM.max_roll_action)


def test_doubt_step_doubts_one_action_whatever_the_age():
    obs, a = _pair((40.0, 25.0, 3.1, 0.0, 15.0)), torch.zeros(1, 1, 1, 2)  # passing 25 m off, head-on
    by_age, by_step = ResearchShield(SIM), ResearchShield(SIM, ResearchShieldConfig(doubt="step"))
    fresh, old = torch.zeros(1, 1, 1), torch.full((1, 1, 1), 2.0)
    one = float(by_age.closest_approach(obs, a, fresh, react=True))
    assert float(by_step.closest_approach(obs, a, fresh, react=True)) == pytest.approx(one)
    # Two steps old: only the stale margin (2 m a step) comes off; `age` also doubts three actions.
    assert float(by_step.closest_approach(obs, a, old, react=True)) == pytest.approx(one - 4.0, abs=1e-5)
    assert float(by_age.closest_approach(obs, a, old, react=True)) < one - 4.0 - 2.0
    with pytest.raises(ConfigError, match=r"ShieldConfig\.doubt"):
        ResearchShieldConfig(doubt="sometimes")
    with pytest.raises(ConfigError, match=r"ShieldConfig\.agree_age"):
        ResearchShieldConfig(agree_age=-1)


def test_tiered_prefers_a_manoeuvre_safe_if_the_others_hold_to_the_widest_worst_case():
    zero = torch.zeros(1, 1, 2)
    fallback, tiered = (
        ResearchShield(SIM, ResearchShieldConfig(react="fallback")),
        ResearchShield(SIM, ResearchShieldConfig(react="tiered")),
    )
    cands = torch.cat((torch.zeros(1, 2), tiered.grid)).view(1, 1, -1, 2)

    def flown(shield, obs):
        out, over = shield(obs, zero)
        assert bool(over[0, 0])
        c = out.view(1, 1, 1, 2)
        return float(shield.closest_approach(obs, c)), float(shield.closest_approach(obs, c, react=True))

    # Converging from 29 m: no candidate keeps 8 m against every reply, some do if the other holds.
    obs = _pair((17.0, -23.0, 0.9, 0.3, 13.0))
    worst = tiered.closest_approach(obs, cands, react=True)[0, 0]
    held = tiered.closest_approach(obs, cands)[0, 0]
    assert float(worst.max()) < 8.0 and bool((held >= 8.0).any())
    # `fallback` flies the widest worst case, which the other holding brings under 8 m; `tiered` the
    # widest worst case among the candidates that keep 8 m if the other holds.
    f_held, f_worst = flown(fallback, obs)
    assert f_worst == pytest.approx(float(worst.max())) and f_held < 8.0
    t_held, t_worst = flown(tiered, obs)
    assert t_held >= 8.0 and t_worst == pytest.approx(float(worst[held >= 8.0].max()))
    # (3.4 m), not the safe-if-held candidate nearest the policy's a = 0: -a_r alone, 1.7 m.
    assert bool(held[2] >= 8.0) and t_worst > float(worst[2]) + 1.0
    # 6 m apart: none keeps 8 m even if the other holds; `tiered` flies the widest if it holds.
    close = _pair((0.0, -6.0, 0.4, -0.1, 15.0))
    held = tiered.closest_approach(close, cands)[0, 0]
    assert float(held.max()) < 8.0 and flown(tiered, close)[0] == pytest.approx(float(held.max()))


def _squad(others, turn=0.7):
    """The truth of a squad of followers ``[(x, y, psi)]`` at 15 m/s, wings level, the whole scene
    turned by ``turn`` (so that each follower's frame is not the world's), and both views of it."""
    f = torch.zeros(1, len(others), 6, dtype=torch.float64)
    for k, (x, y, psi) in enumerate(others):
        f[0, k, 0] = math.cos(turn) * x - math.sin(turn) * y
        f[0, k, 1] = math.sin(turn) * x + math.cos(turn) * y
        f[0, k, 2], f[0, k, 4] = psi + turn, 15.0
    lead = torch.tensor([[-200.0, 0.0, 0.0, 0.0, 15.0, 0.0]], dtype=torch.float64)
    command = torch.tensor([[0.0, 15.0]], dtype=torch.float64)
    return observe(lead, command, f, torch.ones(1, len(others), dtype=torch.bool))


def test_agreed_pairs_fly_both_halves_of_one_plan():
    sh = {r: ResearchShield(SIM, ResearchShieldConfig(react=r)) for r in ("fallback", "agreed")}
    grid = sh["agreed"].grid.double()

    def flown(react, obs):
        out, over = sh[react](obs, torch.zeros(1, 2, 2, dtype=torch.float64))
        assert bool(over.all())
        return [int((grid - out[0, k]).abs().sum(-1).argmin()) for k in range(2)]  # grid indices

    # Head-on from 80 m: alone, each flies its widest worst case, and the two together pass 1.8 m
    # apart; agreed, they fly the best plan of the pair (9.2 m) but for a quantum.
    obs = _squad([(0.0, 0.0, 0.0), (80.0, 0.0, math.pi)])
    d = sh["agreed"].joint(obs, torch.zeros(1, 2, dtype=torch.long))[0, 0]  # [follower 0's, follower 1's]
    alone, agreed = flown("fallback", obs), flown("agreed", obs)
    assert float(d[alone[0], alone[1]]) < 2.0 and float(d[agreed[0], agreed[1]]) >= float(d.max()) - PLAN_QUANTUM
    # The views of a symmetric pair differ only by rounding in their frames: both turn right,
    # which the pair's plan prefers among plans equal to a quantum, and slow down.
    for gap in (45.0, 60.0):
        picks = flown("agreed", _squad([(0.0, 0.0, 0.0), (gap, 0.0, math.pi)]))
        assert all(grid[k, 0] > 0 and grid[k, 1] < 0 for k in picks), picks
    assert agreed[0] == agreed[1] and grid[agreed[0], 0] > 0  # from 80 m too: both turn right
    # A state of the partner that leaves a step to guess: no plan unless `agree_age` allows it.
    zero2, guessed = torch.zeros(1, 2, 2, dtype=torch.float64), torch.ones(1, 2, 1)
    assert torch.equal(sh["agreed"](obs, zero2, guessed)[0], sh["fallback"](obs, zero2, guessed)[0])
    lenient = ResearchShield(SIM, ResearchShieldConfig(react="agreed", agree_age=1))(obs, zero2, guessed)[0]
    assert not torch.equal(lenient, sh["fallback"](obs, zero2, guessed)[0])
    # A third follower 10 m off follower 0's right wing: the plan keeps each of the pair clear of
    # everyone else as well, so 0 turns left (away from it) and 1 holds; both views give that plan.
    obs = _squad([(0.0, 0.0, 0.0), (80.0, 0.0, math.pi), (0.0, -10.0, 0.0)])
    out, over = sh["agreed"](obs, torch.zeros(1, 3, 2, dtype=torch.float64))
    picks = [int((grid - out[0, k]).abs().sum(-1).argmin()) for k in range(2)]
    assert over[0].tolist() == [True, True, False] and grid[picks[0], 0] < 0 and picks[1] == 4  # 4: a = 0
    sep = sh["agreed"].separation(obs, out[:, :, None], react=True)[0, 0, 0]  # follower 0 from 1 and 2
    assert float(sep[1]) >= 8.0 and float(d[picks[0], picks[1]]) > float(d[alone[0], alone[1]])
    # Only a pair each of whom is the other's closest (all holding) agrees: 0's closest is 1, whose
    # closest is 2, 3.9 m off; 0 flies its widest worst case as with `fallback`, 1 and 2 their plan.
    obs = _squad([(0.0, 5.0, 0.0), (60.0, 0.0, math.pi), (63.0, -2.5, math.pi)])
    assert sh["agreed"].held_pairs(obs)[0, 1, 0].argmin() == 2  # 1's view: itself, then 0, then 2
    zero3 = torch.zeros(1, 3, 2, dtype=torch.float64)
    (by_itself, _), (paired, over) = (sh[r](obs, zero3) for r in ("fallback", "agreed"))
    assert bool(over.all()) and torch.equal(paired[0, 0], by_itself[0, 0])
    assert not torch.equal(paired[0, 1:], by_itself[0, 1:])
    # Far apart, the shield stays silent.
    far = _squad([(0.0, 0.0, 0.0), (0.0, 200.0, 0.0)])
    assert not bool(sh["agreed"](far, torch.zeros(1, 2, 2, dtype=torch.float64))[1].any())


def test_the_script_flies_a_fwflock_command_with_a_variant(tmp_path, capsys):
    out = tmp_path / "t.json"
    args = ["--react", "agreed", "--agree-age", "30", "--", "evaluate", "--checkpoint", "semp", "--followers", "3"]
    args += ["--episodes", "2", "--steps", "20", "--leader", "random", "--shield", "--json", str(out)]
    assert main(args) == 0
    import json

    shield = json.loads(out.read_text())["shield"]
    assert shield["react"] == "agreed" and shield["agree_age"] == 30
    assert main(["--agree-age", "99", "--", "compare"]) == 2
    assert "agree_age" in capsys.readouterr().err
