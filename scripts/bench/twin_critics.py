"""PyTorch twins of rewardmux's TD3 and SAC updates for `compare.py`: CleanRL's updates
(td3_continuous_action.py, sac_continuous_action.py) on Pendulum's shapes (3 observations, 1 action in
[-2, 2]), 2x256 networks, batch 64, one Adam over both critics as CleanRL has it.

TD3 updates the actor and the targets every second update (policy_delay 2), as rewardmux's `td3` does.
SAC steps every part at every update and takes one sample per state for the actor's loss and the
temperature's, as Stable-Baselines3 and rewardmux's `sac` do (CleanRL samples twice).
"""

import math

B, OBS, ACT, SCALE = 64, 3, 1, 2.0


def _critics(mlp):
    import torch

    pairs = [mlp([OBS + ACT, 256, 256, 1]) for _ in range(4)]
    online, target = pairs[:2], pairs[2:]
    for t, o in zip(target, online):
        t.load_state_dict(o.state_dict())
    params = [p for q in online for p in q.parameters()]
    return online, target, params, torch


def _batch(torch):
    obs, nxt = torch.randn(B, OBS), torch.randn(B, OBS)
    act, rew = torch.rand(B, ACT) * 2 * SCALE - SCALE, torch.randn(B, 1)
    return obs, nxt, act, rew


def soft_update(torch, targets, online, fused):
    """Polyak targets at tau 0.005 (fused: one _foreach_lerp_ over all of them)."""
    with torch.no_grad():
        if fused:
            torch._foreach_lerp_(targets, online, 0.005)
        else:
            for t, s in zip(targets, online):
                t.lerp_(s, 0.005)


def td3_updater(mlp, fused):
    """One TD3 update per call."""
    import torch.nn.functional as F

    (q1, q2), (q1_t, q2_t), q_params, torch = _critics(mlp)
    actor, actor_t = mlp([OBS, 256, 256, ACT], out_tanh=True), mlp([OBS, 256, 256, ACT], out_tanh=True)
    actor_t.load_state_dict(actor.state_dict())
    q_opt = torch.optim.Adam(q_params, lr=3e-4, fused=fused)
    a_opt = torch.optim.Adam(actor.parameters(), lr=3e-4, fused=fused)
    targets = [p for m in (q1_t, q2_t, actor_t) for p in m.parameters()]
    online = [p for m in (q1, q2, actor) for p in m.parameters()]
    obs, nxt, act, rew = _batch(torch)
    count = [0]

    def update():
        with torch.no_grad():
            noise = (torch.randn_like(act) * 0.2).clamp(-0.5, 0.5) * SCALE
            a_next = (SCALE * actor_t(nxt) + noise).clamp(-SCALE, SCALE)
            x_next = torch.cat([nxt, a_next], 1)
            y = rew + 0.99 * torch.min(q1_t(x_next), q2_t(x_next))
        x = torch.cat([obs, act], 1)
        q_loss = F.mse_loss(q1(x), y) + F.mse_loss(q2(x), y)
        q_opt.zero_grad()
        q_loss.backward()
        q_opt.step()
        count[0] += 1
        if count[0] % 2 == 0:
            a_loss = -q1(torch.cat([obs, SCALE * actor(obs)], 1)).mean()
            a_opt.zero_grad()
            a_loss.backward()
            a_opt.step()
            soft_update(torch, targets, online, fused)

    return update


def _sample(torch, actor, obs):
    """CleanRL's tanh-Gaussian: means and log sigma squashed into [-5, 2], a reparameterised sample."""
    mean, log_std = actor(obs).chunk(2, dim=1)
    log_std = -5 + 0.5 * (2 - -5) * (torch.tanh(log_std) + 1)
    std = log_std.exp()
    x = mean + std * torch.randn_like(mean)
    y = torch.tanh(x)
    log_prob = -0.5 * ((x - mean) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)
    log_prob = (log_prob - torch.log(SCALE * (1 - y.pow(2)) + 1e-6)).sum(1, keepdim=True)
    return SCALE * y, log_prob


def sac_updater(mlp, fused):
    """One SAC update per call (α tuned toward the target entropy -|A|)."""
    import torch.nn.functional as F

    (q1, q2), (q1_t, q2_t), q_params, torch = _critics(mlp)
    actor = mlp([OBS, 256, 256, 2 * ACT])
    log_alpha = torch.zeros(1, requires_grad=True)
    q_opt = torch.optim.Adam(q_params, lr=1e-3, fused=fused)
    a_opt = torch.optim.Adam(actor.parameters(), lr=3e-4, fused=fused)
    alpha_opt = torch.optim.Adam([log_alpha], lr=1e-3, fused=fused)
    targets = [p for m in (q1_t, q2_t) for p in m.parameters()]
    online = [p for m in (q1, q2) for p in m.parameters()]
    obs, nxt, act, rew = _batch(torch)

    def update():
        alpha = log_alpha.exp().detach()
        with torch.no_grad():
            a_next, log_pi_next = _sample(torch, actor, nxt)
            x_next = torch.cat([nxt, a_next], 1)
            y = rew + 0.99 * (torch.min(q1_t(x_next), q2_t(x_next)) - alpha * log_pi_next)
        x = torch.cat([obs, act], 1)
        q_loss = F.mse_loss(q1(x), y) + F.mse_loss(q2(x), y)
        q_opt.zero_grad()
        q_loss.backward()
        q_opt.step()
        pi, log_pi = _sample(torch, actor, obs)
        x_pi = torch.cat([obs, pi], 1)
        a_loss = (alpha * log_pi - torch.min(q1(x_pi), q2(x_pi))).mean()
        a_opt.zero_grad()
        a_loss.backward()
        a_opt.step()
        alpha_loss = (-log_alpha.exp() * (log_pi.detach() + -ACT)).mean()
        alpha_opt.zero_grad()
        alpha_loss.backward()
        alpha_opt.step()
        soft_update(torch, targets, online, fused)

    return update
