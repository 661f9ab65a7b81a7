# The run config the learner trains (workers receive it from the learner when they register).
# The same text as configs/default.toml (a test keeps the two equal); edit both, or point the
# kustomization at your own config.
apiVersion: v1
kind: ConfigMap
metadata:
  name: rewardmux-config
  labels:
    app.kubernetes.io/name: rewardmux
data:
  run.toml: |
    # The embedded default of `rewardmux run`: the paper's CartPole with the selection method (DQN without a
    # target network, Table 1 signals, Appendix hyperparameters, 1000-step episodes), cut to 300 episodes so
    # that it finishes in minutes on two cores. configs/paper/cartpole-select.toml has the full 1000.
    signals = "paper-cartpole"

    [env]
    id = "CartPole-v1"
    max_episode_steps = 1000

    [agent]
    kind = "dqn"
    hidden = [64, 64]
    lr = 0.001
    gamma = 0.95
    batch_size = 64
    replay_capacity = 50000
    epsilon_start = 0.9
    epsilon_decay = 0.95
    epsilon_min = 0.01

    [strategy]
    kind = "select"
    lr = 0.002
    hidden = [64]

    [train]
    seed = 0
    budget = { episodes = 300 }
