"""Side-by-side speed of rewardmux and the Python tools, in one run on one machine.

    scripts/bench/compare.sh            # makes the private venv, builds, runs this

Prints Markdown tables: environment steps/s against Gymnasium and EnvPool (one core), and gradient
updates/s against Python PyTorch on the same network, batch and optimiser (one thread).
Timings are noisy: compare the rows of one run, not runs of different days.
"""

import json
import subprocess
import sys
import time

import numpy as np

BINARY = sys.argv[1]
SECONDS = float(sys.argv[2]) if len(sys.argv) > 2 else 3.0


def median_rate(fn, units_per_call, seconds=SECONDS, rounds=5):
    fn()
    rates = []
    for _ in range(rounds):
        start = time.perf_counter()
        calls = 0
        while time.perf_counter() - start < seconds / rounds:
            fn()
            calls += 1
        rates.append(calls * units_per_call / (time.perf_counter() - start))
    return sorted(rates)[rounds // 2]


def rust(kind):
    out = subprocess.run([BINARY, "bench", kind, "--json", "--seconds", str(SECONDS)], check=True, capture_output=True, text=True)
    return {row["name"]: row["steps_per_s"] for row in json.loads(out.stdout)}


def gymnasium_rates():
    import gymnasium as gym

    rates = {}
    for env_id in ["CartPole-v1", "Pendulum-v1", "MountainCar-v0", "MountainCarContinuous-v0", "Reacher-v5"]:
        env = gym.make(env_id)
        env.reset(seed=0)
        env.action_space.seed(0)
        actions = [env.action_space.sample() for _ in range(1024)]

        def run():
            for a in actions:
                _, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    env.reset()

        rates[env_id] = median_rate(run, len(actions))
    return rates


def envpool_rates():
    try:
        import envpool
    except ImportError:
        return {}
    rates = {}
    for env_id in ["CartPole-v1", "Pendulum-v1", "MountainCar-v0", "MountainCarContinuous-v0", "Reacher-v4"]:
        try:
            env = envpool.make_gymnasium(env_id, num_envs=64, batch_size=64, num_threads=1)
        except Exception:
            continue
        env.reset()
        space = env.action_space
        if hasattr(space, "n"):
            action = np.random.default_rng(0).integers(0, space.n, 64)
        else:
            action = np.random.default_rng(0).uniform(space.low, space.high, (64,) + space.shape).astype(np.float32)

        def run():
            for _ in range(16):
                env.step(action)

        rates[env_id.replace("Reacher-v4", "Reacher-v5")] = median_rate(run, 16 * 64)
    return rates


def torch_rates():
    import torch
    import torch.nn as nn
    import torch.nn.functional as F

    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)
    rates = {}
    b = 64

    def mlp(sizes, out_tanh=False):
        layers = []
        for i in range(len(sizes) - 1):
            layers.append(nn.Linear(sizes[i], sizes[i + 1]))
            if i < len(sizes) - 2:
                layers.append(nn.ReLU())
        if out_tanh:
            layers.append(nn.Tanh())
        return nn.Sequential(*layers)

    for width in [64, 256]:
        q = mlp([4, width, width, 2])
        opt = torch.optim.Adam(q.parameters(), lr=1e-3)
        obs, nxt = torch.randn(b, 4), torch.randn(b, 4)
        act, rew, disc = torch.randint(0, 2, (b, 1)), torch.randn(b), torch.full((b,), 0.95)

        def dqn_update():
            with torch.no_grad():
                target = rew + disc * q(nxt).max(1).values
            pred = q(obs).gather(1, act).squeeze(1)
            loss = F.mse_loss(pred, target)
            opt.zero_grad()
            loss.backward()
            opt.step()

        rates[f"DQN 4-{width}-{width}-2 none"] = median_rate(dqn_update, 1)

    actor, critic = mlp([3, 256, 256, 1], out_tanh=True), mlp([4, 256, 256, 1])
    actor_t, critic_t = mlp([3, 256, 256, 1], out_tanh=True), mlp([4, 256, 256, 1])
    actor_t.load_state_dict(actor.state_dict())
    critic_t.load_state_dict(critic.state_dict())
    a_opt, c_opt = torch.optim.Adam(actor.parameters(), lr=1e-3), torch.optim.Adam(critic.parameters(), lr=2e-3)
    obs, nxt, act, rew = torch.randn(b, 3), torch.randn(b, 3), torch.rand(b, 1) * 4 - 2, torch.randn(b, 1)

    def ddpg_update():
        with torch.no_grad():
            y = rew + 0.99 * critic_t(torch.cat([nxt, 2 * actor_t(nxt)], 1))
        c_loss = F.mse_loss(critic(torch.cat([obs, act], 1)), y)
        c_opt.zero_grad()
        c_loss.backward()
        c_opt.step()
        a_loss = -critic(torch.cat([obs, 2 * actor(obs)], 1)).mean()
        a_opt.zero_grad()
        a_loss.backward()
        a_opt.step()
        with torch.no_grad():
            for t, s in zip(list(actor_t.parameters()) + list(critic_t.parameters()), list(actor.parameters()) + list(critic.parameters())):
                t.lerp_(s, 0.005)

    rates["DDPG 2x256 (Pendulum) none"] = median_rate(ddpg_update, 1)
    return rates, torch.__version__


def main():
    gym_rates = gymnasium_rates()
    pool_rates = envpool_rates()
    rust_envs = rust("envs")
    print("| environment | rewardmux steps/s | Gymnasium | ratio | EnvPool (64 envs, 1 thread) | ratio |")
    print("|---|---:|---:|---:|---:|---:|")
    for env_id, g in gym_rates.items():
        r = rust_envs[env_id]
        p = pool_rates.get(env_id)
        pool = f"{p:,.0f} | {r / p:.1f}x" if p else "n/a | n/a"
        print(f"| {env_id} | {r:,.0f} | {g:,.0f} | {r / g:.0f}x | {pool} |")
    raw = rust_envs["raw mj_step x2 (Reacher model)"]
    print(f"\nReacher-v5 against raw MuJoCo stepping of the same model: {rust_envs['Reacher-v5'] / raw:.1%}\n")
    torch_r, version = torch_rates()
    rust_updates = rust("updates")
    print(f"| network (batch 64, Adam, 1 thread) | rewardmux updates/s | PyTorch {version} | ratio |")
    print("|---|---:|---:|---:|")
    for name, t in torch_r.items():
        r = rust_updates[name]
        print(f"| {name} | {r:,.0f} | {t:,.0f} | {r / t:.2f}x |")


main()
