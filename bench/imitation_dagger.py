"""path2d DAgger in HumanCompatibleAI's imitation library, the reference to time ours against.

    python -m venv ~/venv-imitation        # outside the repository
    ~/venv-imitation/bin/pip install imitation==1.0.1 pygame==2.6.1 matplotlib tqdm imageio
    OMP_NUM_THREADS=1 ~/venv-imitation/bin/python -m bench.imitation_dagger --seed 0

imitation pins gymnasium 0.29, so it lives in an environment of its own and this script reads
the project from the repository root (it needs none of the project's other requirements than
those above). It trains imitation's `DAggerTrainer` on our path2d env, APF expert and CNN with
the settings of `python -m path2d.dagger_path2d`: rounds of T labelled steps (each round's last
episode cut short where its T run out, so every round adds exactly T labels), beta_i = b^(i-1),
and per round N minibatches of B samples with Adam at lr. imitation's BC minimises the negative
log-likelihood of a Gaussian policy; here its mean is the CNN and its standard deviation is
fixed at 1, so the loss is half the squared error plus a constant, the loss ours minimises up to
a factor that Adam does not see. imitation mixes by switching (the expert acts with probability
beta at each step), where the path2d default blends. The last round's policy then plays the
test episodes, seeds 0..N-1, as `bench.run` plays ours. Prints the process's CPU seconds for
collection and training, and the successes.
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

import tempfile
import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from common.cli import arg, guarded, parse_config
from common.collection import COLLECTION_SEED
from common.rollout import evaluate, policy_actor
from path2d.dagger_path2d import Config as Path2DConfig
from path2d.task import TASK

PROG = "python -m bench.imitation_dagger"
DEFAULTS = Path2DConfig()


@dataclass
class Config:
    """path2d DAgger in imitation's DAggerTrainer, with the settings of the path2d default."""

    seed: int = arg(0, "seed of the collection, the CNN's initialisation and the minibatches")
    rounds: int = arg(DEFAULTS.iterations, "DAgger rounds (our --iterations)")
    steps_per_round: int = arg(DEFAULTS.steps_per_iter, "labelled steps per round (our --steps-per-iter)")
    batches: int = arg(DEFAULTS.train_steps, "minibatches per round (our --train-steps)")
    batch_size: int = arg(DEFAULTS.batch_size, "minibatch size")
    lr: float = arg(DEFAULTS.lr, "Adam learning rate")
    beta_base: float = arg(DEFAULTS.beta_base, "b: beta_i = b^(i-1), imitation's ExponentialBetaSchedule")
    test_episodes: int = arg(200, "test episodes of the last round's policy, seeds 0..N-1")


class RoundBudget(gym.Wrapper):
    """Cuts the episode short once the round's labelled steps are spent, so that imitation saves it."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.left = 0
        self.info: dict[str, Any] = {}  # the latest state's, which the privileged expert reads

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, self.info = self.env.reset(**kwargs)
        return obs, self.info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, self.info = self.env.step(action)
        self.left -= 1
        return obs, reward, terminated, truncated or self.left <= 0, self.info


def gaussian_cnn(observation_space: gym.Space, action_space: gym.Space, cnn: torch.nn.Module) -> Any:
    """`cnn` as the mean of a Gaussian policy with unit standard deviation, the policy type imitation's BC trains."""
    from stable_baselines3.common import policies  # imitation's dependency, in its environment only

    class GaussianCNN(policies.ActorCriticPolicy):
        def __init__(self) -> None:
            super().__init__(observation_space, action_space, lr_schedule=lambda _: 0.0)
            self.cnn = cnn

        def _build(self, lr_schedule: Any) -> None:
            """No actor-critic heads: the CNN is the whole policy."""

        def evaluate_actions(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[None, torch.Tensor, torch.Tensor]:
            log_prob = torch.distributions.Normal(self.cnn(obs), 1.0).log_prob(actions).sum(dim=1)
            return None, log_prob, torch.zeros_like(log_prob)

        def _predict(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
            return self.cnn(observation)

    return GaussianCNN()


def train(cfg: Config, scratch: Path) -> tuple[torch.nn.Module, float]:
    """imitation's DAgger on path2d: the last round's CNN, and the CPU seconds its collection and training took."""
    try:
        import datasets
        from imitation.algorithms import bc, dagger
        from stable_baselines3.common.vec_env import DummyVecEnv
    except ModuleNotFoundError as e:
        raise ValueError(f"needs {e.name}: pip install imitation==1.0.1, in an environment of its own") from None
    datasets.disable_progress_bars()  # imitation saves every episode as a dataset, each with a bar
    kwargs = DEFAULTS.task_kwargs()
    env = RoundBudget(TASK.make_env(**kwargs.env))
    expert = TASK.make_expert(env.unwrapped, **kwargs.expert)
    venv = DummyVecEnv([lambda: env])
    venv.seed(COLLECTION_SEED + cfg.seed)
    torch.manual_seed(cfg.seed)
    cnn = TASK.make_policy(**kwargs.policy)
    trainer = dagger.DAggerTrainer(
        venv=venv,
        scratch_dir=scratch,
        rng=np.random.default_rng(cfg.seed),
        beta_schedule=dagger.ExponentialBetaSchedule(cfg.beta_base),
        bc_trainer=bc.BC(
            observation_space=env.observation_space,
            action_space=env.action_space,
            rng=np.random.default_rng(cfg.seed),
            policy=gaussian_cnn(env.observation_space, env.action_space, cnn),
            batch_size=cfg.batch_size,
            optimizer_kwargs={"lr": cfg.lr},
        ),
    )
    start = time.process_time()
    for _ in range(cfg.rounds):
        collector = trainer.create_trajectory_collector()
        env.left = cfg.steps_per_round
        collector.reset()
        for _ in range(cfg.steps_per_round):
            collector.step(expert(env.info)[None])
        trainer.extend_and_update({"n_batches": cfg.batches, "progress_bar": False})
    return cnn, time.process_time() - start


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory(prefix="imitation-dagger-") as scratch:
        cnn, cpu_seconds = train(cfg, Path(scratch))
    env = TASK.make_env(**DEFAULTS.task_kwargs().env)
    episodes = evaluate(env, TASK, policy_actor(cnn.eval(), torch.device("cpu")), range(cfg.test_episodes))
    won = sum(e.success for e in episodes)
    print(
        f"imitation DAggerTrainer, path2d, seed {cfg.seed}: {cfg.rounds} rounds of {cfg.steps_per_round} labels, "
        f"{cfg.batches} minibatches of {cfg.batch_size}: {cpu_seconds:.1f} CPU s (collection and training), "
        f"{won}/{cfg.test_episodes} test successes (seeds 0-{cfg.test_episodes - 1}, the last round's policy)"
    )


if __name__ == "__main__":
    guarded(main, (ValueError, OSError), PROG)
