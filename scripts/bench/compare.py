"""Side-by-side speed of rewardmux and the Python tools, in one run on one machine.

    scripts/bench/compare.sh            # makes the private venv, builds, runs this

Prints Markdown tables: environment steps/s against Gymnasium and EnvPool (one core), gradient
updates/s against Python PyTorch on the same network, batch and optimiser (one thread; PyTorch's
default Adam and its fastest variant, fused Adam with `_foreach_lerp_` targets), and training end to
end against Stable-Baselines3 (the same networks, one update per environment step). TD3 and SAC are
CleanRL's updates (twin_critics.py) and Stable-Baselines3's TD3 and SAC.
Timings are noisy: compare the rows of one run, not runs of different days.

Each side runs its own default arithmetic, as a user gets it: rewardmux REWARDMUX_ARITHMETIC's
(portable unless it says compatible or native: its switches are set in its own processes,
crates/learn/src/arithmetic.rs), PyTorch and Stable-Baselines3 theirs (native). PYTORCH_SWITCHES=portable
runs PyTorch under rewardmux's portable switches instead (MKL's compatible branch; PyTorch reads them at
its first use, so they are set here before torch loads), for a comparison in one arithmetic when
rewardmux runs REWARDMUX_ARITHMETIC=compatible.
"""

import json
import os
import subprocess
import sys
import time

import numpy as np
from arithmetic import PORTABLE

BINARY = sys.argv[1]
SECONDS = float(sys.argv[2]) if len(sys.argv) > 2 else 3.0
ARITHMETIC = os.environ.get("REWARDMUX_ARITHMETIC") or "portable"
if ARITHMETIC not in ("portable", "compatible", "native"):
    sys.exit(f"REWARDMUX_ARITHMETIC={ARITHMETIC!r}: wanted portable, compatible or native")
PYTORCH_SWITCHES = os.environ.get("PYTORCH_SWITCHES") or "native"
if PYTORCH_SWITCHES == "portable":
    # One set already is kept, as rewardmux keeps it.
    for variable, value in PORTABLE.items():
        os.environ.setdefault(variable, value)
elif PYTORCH_SWITCHES != "native":
    sys.exit(f"PYTORCH_SWITCHES={PYTORCH_SWITCHES!r}: wanted native or portable")
# rewardmux's processes set their own switches: PyTorch's are not handed down to them.
RUST_ENV = {k: v for k, v in os.environ.items() if k not in PORTABLE}
RUST_ENV["REWARDMUX_ARITHMETIC"] = ARITHMETIC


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
    command = [BINARY, "bench", kind, "--json", "--seconds", str(SECONDS)]
    out = subprocess.run(command, check=True, capture_output=True, text=True, env=RUST_ENV)
    return {row["name"]: row.get("steps_per_s", row.get("updates_per_s")) for row in json.loads(out.stdout)}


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


def mlp(sizes, out_tanh=False):
    """The PyTorch twin of a rewardmux MLP: Linear/ReLU layers, tanh at the end for an actor."""
    import torch.nn as nn

    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if out_tanh:
        layers.append(nn.Tanh())
    return nn.Sequential(*layers)


def torch_rates():
    import torch
    import torch.nn.functional as F

    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)
    rates = {}
    b = 64

    for width, fused in [(64, False), (256, False), (64, True), (256, True)]:
        q = mlp([4, width, width, 2])
        opt = torch.optim.Adam(q.parameters(), lr=1e-3, fused=fused)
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

        rates[(f"DQN 4-{width}-{width}-2 none", fused)] = median_rate(dqn_update, 1)

    from twin_critics import sac_updater, td3_updater

    for fused in [False, True]:
        rates[("DDPG 2x256 (Pendulum) none", fused)] = median_rate(ddpg_updater(fused), 1)
        rates[("TD3 2x256 (Pendulum) none", fused)] = median_rate(td3_updater(mlp, fused), 1)
        rates[("SAC 2x256 (Pendulum) none", fused)] = median_rate(sac_updater(mlp, fused), 1)
    return rates, torch.__version__


def ddpg_updater(fused):
    import torch
    import torch.nn.functional as F
    from twin_critics import soft_update

    b = 64

    actor, critic = mlp([3, 256, 256, 1], out_tanh=True), mlp([4, 256, 256, 1])
    actor_t, critic_t = mlp([3, 256, 256, 1], out_tanh=True), mlp([4, 256, 256, 1])
    actor_t.load_state_dict(actor.state_dict())
    critic_t.load_state_dict(critic.state_dict())
    a_opt = torch.optim.Adam(actor.parameters(), lr=1e-3, fused=fused)
    c_opt = torch.optim.Adam(critic.parameters(), lr=2e-3, fused=fused)
    targets = list(actor_t.parameters()) + list(critic_t.parameters())
    online = list(actor.parameters()) + list(critic.parameters())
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
        soft_update(torch, targets, online, fused)

    return ddpg_update


def sb3_rates():
    """Stable-Baselines3 end to end: environment steps (= updates, one per step) per second after
    learning starts, with the networks and batch of `rewardmux bench train`'s configs."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import DDPG, DQN, SAC, TD3
    from stable_baselines3.common.noise import NormalActionNoise

    torch.set_num_threads(1)
    rates = {}
    steps = int(600 * SECONDS)
    twin_settings = dict(learning_starts=64, batch_size=64, train_freq=1, gradient_steps=1, buffer_size=1_000_000,
                         policy_kwargs={"net_arch": [256, 256]}, device="cpu", seed=0)
    dqn = DQN("MlpPolicy", gym.make("CartPole-v1"), learning_starts=64, batch_size=64, train_freq=1,
              gradient_steps=1, buffer_size=50_000, policy_kwargs={"net_arch": [64, 64]}, device="cpu", seed=0)
    dqn.learn(200)
    start = time.perf_counter()
    dqn.learn(steps, reset_num_timesteps=False)
    rates["CartPole DQN none"] = steps / (time.perf_counter() - start)
    ddpg = DDPG("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=64, batch_size=64, train_freq=1,
                gradient_steps=1, buffer_size=50_000, policy_kwargs={"net_arch": [256, 256]}, device="cpu", seed=0)
    ddpg.learn(200)
    start = time.perf_counter()
    ddpg.learn(steps // 4, reset_num_timesteps=False)
    rates["Pendulum DDPG none"] = (steps // 4) / (time.perf_counter() - start)
    # configs/pendulum-td3.toml and pendulum-sac.toml: CleanRL's settings but a batch of 64.
    noise = NormalActionNoise(np.zeros(1), np.full(1, 0.1 * 2.0))
    for name, model in [
        ("Pendulum TD3 none", TD3("MlpPolicy", gym.make("Pendulum-v1"), action_noise=noise, learning_rate=3e-4,
                                  **twin_settings)),
        ("Pendulum SAC none", SAC("MlpPolicy", gym.make("Pendulum-v1"), learning_rate=3e-4, **twin_settings)),
    ]:
        model.learn(200)
        start = time.perf_counter()
        model.learn(steps // 4, reset_num_timesteps=False)
        rates[name] = (steps // 4) / (time.perf_counter() - start)
    return rates


def main():
    switches = ", ".join(f"{v}={os.environ[v]}" for v in PORTABLE if v in os.environ)
    print(f"rewardmux: {ARITHMETIC} arithmetic; PyTorch: {switches or 'native, no switches'}\n")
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
    print(f"| network (batch 64, Adam, 1 thread) | rewardmux updates/s | PyTorch {version} | ratio | PyTorch fused Adam | ratio |")
    print("|---|---:|---:|---:|---:|---:|")
    for name in ["DQN 4-64-64-2 none", "DQN 4-256-256-2 none", "DDPG 2x256 (Pendulum) none", "TD3 2x256 (Pendulum) none",
                 "SAC 2x256 (Pendulum) none"]:
        r, t, f = rust_updates[name], torch_r[(name, False)], torch_r[(name, True)]
        print(f"| {name} | {r:,.0f} | {t:,.0f} | {r / t:.2f}x | {f:,.0f} | {r / f:.2f}x |")
    sb3 = sb3_rates()
    rust_train = rust("train")
    print("\n| end to end (one update per step) | rewardmux train updates/s | Stable-Baselines3 steps/s | ratio |")
    print("|---|---:|---:|---:|")
    for name, v in sb3.items():
        r = rust_train[name]
        print(f"| {name} | {r:,.0f} | {v:,.0f} | {r / v:.2f}x |")


main()
