"""rewardmux's Python rollout worker: any Gymnasium environment, with shaping signals written as
Python functions of the observation, feeding the Rust learner over gRPC.

    from rewardmux_worker import WorkerOptions, run_worker
    run_worker(WorkerOptions(learner="http://127.0.0.1:50051", env="Acrobot-v1",
                             signals=[("height", lambda o: -o[0] - (o[0] * o[2] - o[1] * o[3]))]))
"""

import os

# One BLAS thread, as the learner's one libtorch thread: the policy's products are tiny, and a pool of
# threads per worker process only fights the environments and the learner for the cores.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

from .environment import Signal  # noqa: E402
from .signals import load_signals  # noqa: E402
from .worker import Counters, EnvironmentFailed, Refused, WorkerOptions, run_worker  # noqa: E402

__all__ = ["Counters", "EnvironmentFailed", "Refused", "Signal", "WorkerOptions", "load_signals", "run_worker"]
