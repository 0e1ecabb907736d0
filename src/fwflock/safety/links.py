"""Imperfect radio links: what each follower receives of the others' and the leader's broadcasts.

Every UAV broadcasts its state (the leader: with its setpoints, s_6^e and s_9^e) once per decision
step. Over each link (sender j, receiver i), independently:

- the packet arrives ``LinkConfig.delay`` steps after it was sent;
- it is lost with probability ``LinkConfig.loss``, and the receiver holds the last value it got;
- each received x and y carries Gaussian noise of s.d. ``LinkConfig.position_noise``.

Packets carry their send time. With ``LinkConfig.dead_reckoning`` (the default) the receiver carries
each received state forward by its age under eq. (1) without disturbance, the sender holding its
roll and airspeed (the leader: its broadcast setpoints). With ``LinkConfig.intent`` a follower's
packet also carries the setpoints it chose when it left, and dead reckoning flies those instead.
:attr:`Links.age` is each link's age in steps, which the shield turns into extra margin. Before
take-off (:meth:`Links.reset`) the squad exchanges states once; until a link's first packet arrives
(``delay`` steps), or while later ones are lost, the receiver holds that exchange, as old as the
time since the reset and with no intent in it.

With ``LinkConfig.commands`` the station also sends each leader command to every follower, which
receives it as the leader starts to fly it (each copy lost with probability ``loss``, the last one
held): the followers see the leader's setpoints as flown, and dead reckoning flies the leader on
its packet's setpoints for the step they were sent in and on the latest command after that.

A follower knows its own state exactly. A follower that joins introduces itself: its first packet
to each receiver arrives at once, and a new follower receives everyone's current broadcast. The
randomness comes from the links' own generator, so a seed gives the same packets for every policy,
and the flock's generator (initial states, leader, disturbances) draws exactly as without links.
"""

from __future__ import annotations

from collections import deque
from types import SimpleNamespace

import torch
from torch import Tensor

from fwflock.config import ConfigError, LinkConfig, SimConfig
from fwflock.mdp.observation import Observation, observe_received, others_index
from fwflock.sim.flock import Flock
from fwflock.sim.kinematics import FixedWingKinematics

MAX_RECKONING = 30
"""Most steps a received state is carried forward; older ones are used as they are."""


class Links:
    """The links of a batch of flocks; :meth:`observe` gives each follower's observation."""

    def __init__(self, cfg: LinkConfig | None = None, seed: int = 0) -> None:
        self.cfg = cfg or LinkConfig()
        self.generator = torch.Generator().manual_seed(seed)
        self.history: deque = deque(maxlen=self.cfg.delay + 1)
        self.recv: Tensor | None = None  # [B, N receivers, 1+N senders, 8]: state and intent as received
        self.recv_sp: Tensor | None = None  # [B, N, 2]: the leader's setpoints as received
        self.recv_cmd: Tensor | None = None  # [B, N, 2]: the station's latest command as received (`commands`)
        self.cmd_at: Tensor | None = None  # [B, N]: the step each follower received that command at
        self.member: Tensor | None = None  # [B, N]: who was in the squad at the last step
        self.age: Tensor | None = None  # [B, N, 1+N]: steps since each received value was measured
        self.intent_known: Tensor | None = None  # [B, N, 1+N]: its packet carries the sender's intent
        self.sent_at: Tensor | None = None  # [B, N, 1+N]: the step each held value was sent (0: the reset)
        self.clock = 0

    @staticmethod
    def _broadcast(flock: Flock) -> tuple[Tensor, Tensor, Tensor]:
        """What every UAV sends now: ``[B, 1+N, 8]`` its state and, in the last two columns, the
        setpoints it will fly from now (held roll and airspeed until they are known, one step later),
        the leader's setpoints, and who is in the squad."""
        state = flock.state
        return torch.cat((state, state[..., [3, 4]]), -1), flock.leader_command.clone(), flock.active.clone()

    def reset(self, flock: Flock) -> None:
        """Start every link from the current truth (the squad exchanged states before take-off).

        The first :meth:`observe` (or :meth:`deliver`) is at the same time, and each later one a
        decision step after the one before: the pre-flight exchange is as old as the time since
        the reset, never the link's full delay before it."""
        truth = self._broadcast(flock)
        self.history.clear()
        for _ in range(self.cfg.delay + 1):
            self.history.append((*(t.clone() for t in truth), 0, False))  # sent at the reset, no intent
        self.clock = 0  # decision steps since the reset, at the next delivery
        b, n = flock.active.shape
        self.recv = truth[0][:, None].expand(b, n, -1, -1).clone()
        self.recv_sp = truth[1][:, None].expand(b, n, -1).clone()
        self.recv_cmd = self.recv_sp.clone()
        self.cmd_at = torch.zeros(b, n, dtype=torch.long)
        self.member = truth[2].clone()
        self.sent_at = torch.zeros(b, n, 1 + n, dtype=torch.long)  # all heard in the pre-flight exchange
        self.age = torch.zeros_like(self.sent_at)
        self.intent_known = torch.zeros(b, n, 1 + n, dtype=torch.bool)  # the held packet carries a sent intent
        self.kinematics = FixedWingKinematics(flock.sim_cfg)

    def observe(self, flock: Flock) -> Observation:
        """Send this step's broadcasts, deliver what arrives, and build eqs. (2)-(3) from it."""
        self.deliver(flock)
        return self.view(flock.active)

    def observe_squad(
        self, state: Tensor, command: Tensor, active: Tensor, sim: SimConfig, setpoints: Tensor | None = None
    ) -> Observation:
        """:meth:`observe` for one squad flown outside the batched env (JSBSim, the station):
        ``state [1+N, 6]`` with the leader first, its broadcast setpoints ``command [2]``,
        ``active [N]`` and ``setpoints [1+N, 2]``, those flown in the step just ended (needed with
        ``intent``). The first call starts the links from this truth."""
        squad = SimpleNamespace(state=state[None], leader_command=command[None], active=active[None], sim_cfg=sim)
        if setpoints is not None:
            squad.setpoint = setpoints[None]
        if self.recv is None:
            self.reset(squad)
        return self.observe(squad)

    def deliver(self, flock: Flock) -> None:
        """Send this step's broadcasts and deliver what arrives (once per decision step)."""
        if self.recv is None:
            self.reset(flock)
        cfg = self.cfg
        if cfg.intent and self.history[-1][4]:  # the setpoints chosen when it left are flown now: it carries them
            self.history[-1][0][:, 1:, 6:] = self._setpoints(flock)
        truth, sp, active = self._broadcast(flock)
        self.history.append((truth, sp, active, self.clock, cfg.intent))
        sent, sent_sp, sent_active, sent_at, with_intent = self.history[0]  # left `delay` steps ago, or at the reset
        b, n = active.shape
        value = sent.clone()
        fresh = active & ~sent_active  # joined since that packet left: it introduces itself now
        value[:, 1:][fresh] = truth[:, 1:][fresh]
        pkt = value[:, None].expand(b, n, -1, -1).clone()  # [B, N, 1+N, 8]
        new_member = active & ~self.member  # a receiver that just joined hears everyone's broadcast now
        pkt = torch.where(new_member[:, :, None, None], truth[:, None], pkt)
        pkt_sp = torch.where(new_member[..., None], sp[:, None], sent_sp[:, None])  # [B, N, 2]
        if cfg.position_noise > 0:
            noise = torch.randn(b, n, 1 + n, 2, generator=self.generator, dtype=pkt.dtype) * cfg.position_noise
            pkt[..., :2] += noise
        lost = torch.rand(b, n, 1 + n, generator=self.generator) < cfg.loss if cfg.loss > 0 else None
        now = torch.zeros_like(self.sent_at, dtype=torch.bool)  # [B, N, 1+N]: measured at this step
        now[:, :, 1:] = fresh[:, None, :]
        now |= new_member[..., None]
        sent_at_pkt = torch.where(now, self.clock, sent_at)
        intent_pkt = ~now & with_intent  # one that introduced itself, or was heard at once: no intent yet
        if lost is not None:
            lost &= ~now
            self.recv = torch.where(lost[..., None], self.recv, pkt)
            self.recv_sp = torch.where(lost[..., 0, None], self.recv_sp, pkt_sp)
            self.sent_at = torch.where(lost, self.sent_at, sent_at_pkt)
            self.intent_known = torch.where(lost, self.intent_known, intent_pkt)
        else:
            self.recv, self.recv_sp, self.sent_at, self.intent_known = pkt, pkt_sp, sent_at_pkt, intent_pkt
        if cfg.commands:  # the station's copy of the command flown from now, to each follower
            got = torch.ones(b, n, dtype=torch.bool)
            if cfg.loss > 0:
                got = (torch.rand(b, n, generator=self.generator) >= cfg.loss) | new_member
            self.recv_cmd = torch.where(got[..., None], sp[:, None], self.recv_cmd)
            self.cmd_at = torch.where(got, self.clock, self.cmd_at)
        self.age = self.clock - self.sent_at
        self.member = active.clone()
        self.clock += 1
        self._own = truth[:, 1:, :6]
        self._view = self._reckon() if cfg.dead_reckoning else self.recv[..., :6]

    @staticmethod
    def _setpoints(flock: Flock) -> Tensor:
        """``[B, N, 2]`` the setpoints the followers fly in the coming step (chosen a step ago)."""
        sp = getattr(flock, "setpoint", None)
        if sp is None:
            raise ConfigError("LinkConfig.intent needs the followers' setpoints, which this squad does not give")
        return sp[:, 1:]

    def view(self, mask: Tensor) -> Observation:
        """Eqs. (2)-(3) of the followers in ``mask [B, N]`` from what was delivered last (each
        follower's own state exactly): ``flock.active`` for the next decision, or, in training, the
        followers that acted for s'."""
        v = self._view
        return observe_received(self._own, v[:, :, 0], self._leader_setpoint(), v[:, :, 1:], mask)

    def _leader_setpoint(self) -> Tensor:
        """``[B, N, 2]`` the latest leader setpoints each follower has: its leader packet's, or with
        ``commands`` the station's command when that arrived later."""
        if not self.cfg.commands:
            return self.recv_sp
        return torch.where((self.cmd_at > self.sent_at[:, :, 0])[..., None], self.recv_cmd, self.recv_sp)

    def _reckon(self) -> Tensor:
        """Every received state ``[B, N, 1+N, 6]`` carried forward by its age under eq. (1): the
        leader flies its broadcast setpoints (with ``commands``, after their step the station's latest
        command), a follower its sent intent (``intent``) or else its roll and airspeed held."""
        state = self.recv[..., :6].clone()
        age = self.age.clamp(max=MAX_RECKONING)
        top = int(age.max()) if age.numel() else 0
        if top == 0:
            return state
        setpoint = (self.recv[..., 6:] if self.cfg.intent else state[..., [3, 4]]).clone()
        setpoint[:, :, 0] = self.recv_sp  # the leader flies its broadcast setpoints
        eta = torch.zeros((*state.shape[:-1], 3), dtype=state.dtype)
        for k in range(top):
            if k == 1 and self.cfg.commands:
                setpoint[:, :, 0] = self._leader_setpoint()
            state = torch.where((age > k)[..., None], self.kinematics.step(state, setpoint, eta), state)
        return state

    def others_age(self) -> Tensor:
        """``[B, N, N-1]`` in the s^o layout (eq. 3), the steps of each other follower's flight that
        the receiver has to guess: the age of its state, less the step its sent intent covers."""
        n = self.age.shape[1]
        rows = torch.arange(n)[:, None].expand(n, n - 1)
        pick = (slice(None), rows, others_index(n))
        age = self.age[:, :, 1:][pick]
        if not self.cfg.dead_reckoning:
            return age
        return torch.where(self.intent_known[:, :, 1:][pick], (age - 1).clamp(min=0), age)


__all__ = ["Links"]
