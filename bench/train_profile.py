"""Where one training step's time goes: torch.profiler's table by operation, and the FLOP rate reached.

    python -m bench.train_profile                          # path2d's default CNN and minibatch
    python -m bench.train_profile --task franka_pick --steps 50
    python -m bench.train_profile --training "--no-channels-last"   # under other training settings

The step is the one `common.train.train_policy` takes under the task's default settings, or
those of --training (its policy, minibatch size, image shift, precision and memory layout), on
random images of the task's observation shape, with one torch thread unless --threads says
otherwise. The FLOPs are the profiler's count for the convolutions and matrix products of the
forward pass, and the backward pass, which it does not count, is taken as twice the forward
pass; the peak is one core's: its fp32 FLOPs per cycle (32 with two 256-bit FMA units, as AVX2 and
AMD's AVX-512 have; 64 with Intel's AVX-512) times its clock in /proc/cpuinfo.
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

import shlex
import time
from dataclasses import dataclass
from typing import Any

import torch
from torch.profiler import ProfilerActivity, profile

from common.cli import arg, check_range, guarded, parse_config
from common.process import tune_thread
from common.task import load_task
from common.train import adam_step, random_shift, trainable

PROG = "python -m bench.train_profile"
BACKWARD_PER_FORWARD = 2  # a backward pass costs about two forward passes (inputs' and weights' gradients)


@dataclass
class Config:
    """Where one training step's time goes, by operation, and its FLOP rate against one core's peak."""

    task: str = arg("path2d", "the task (its package's name) whose default CNN and minibatch are profiled")
    training: str = arg("", 'training flags on top of the task\'s defaults, e.g. "--no-channels-last"')
    steps: int = arg(100, "profiled training steps, after as many unprofiled ones to warm up")
    threads: int = arg(1, "torch threads")
    rows: int = arg(12, "operations in the table, by their own (self) CPU time")

    def __post_init__(self) -> None:
        check_range(self, 1, 100_000, "steps")
        check_range(self, 1, 256, "threads", "rows")


def core_peak_gflops() -> tuple[float, str]:
    """One core's nominal fp32 peak, GFLOP/s, and how it was reckoned (Linux's /proc/cpuinfo; 0 elsewhere)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return 0.0, "no /proc/cpuinfo"
    mhz = next((float(line.split(":")[1]) for line in info.splitlines() if line.startswith("cpu MHz")), 0.0)
    flags = next((line.split(":")[1].split() for line in info.splitlines() if line.startswith("flags")), [])
    # Two FMA units of 512 bits (Intel's server cores) or 256 bits (AVX2; AMD's Zen 4 runs AVX-512 on them).
    wide = "avx512f" in flags and "AuthenticAMD" not in info
    per_cycle = 64 if wide else 32 if "fma" in flags else 8
    return per_cycle * mhz / 1000, f"{per_cycle} FLOP/cycle x {mhz:.0f} MHz"


def profile_steps(cfg: Config) -> tuple[Any, float, str]:
    """Profile `cfg.steps` training steps of the task's default policy after as many to warm up.

    Returns:
        the profiler's averages by operation, the seconds of a step, and a line naming what ran.
    """
    torch.set_num_threads(cfg.threads)
    tune_thread()  # as a run's training does: denormal floats flushed to zero
    task = load_task(cfg.task)
    run = parse_config(task.config(), "", shlex.split(cfg.training), prog=f"{PROG} --training")
    kwargs = run.task_kwargs()
    env = task.make_env(**kwargs.env)
    shape, action_dim = env.observation_space.shape, env.action_space.shape[0]
    env.close()
    policy = task.make_policy(**kwargs.policy)
    cpu = torch.device("cpu")
    optimizer = trainable(policy, cpu, run.lr, run.precision, run.channels_last)
    generator = torch.Generator().manual_seed(0)
    images = torch.randint(0, 256, (run.batch_size, *shape), dtype=torch.uint8, generator=generator)
    labels = torch.randn(run.batch_size, action_dim, generator=generator)

    def step() -> None:
        x = random_shift(images, run.augment_shift, generator) if run.augment_shift else images
        adam_step(policy, optimizer, x, labels, cpu, run.precision == "bf16", run.channels_last)

    policy.train()
    for _ in range(cfg.steps):
        step()
    with profile(activities=[ProfilerActivity.CPU], with_flops=True) as prof:
        start = time.perf_counter()
        for _ in range(cfg.steps):
            step()
        seconds = (time.perf_counter() - start) / cfg.steps
    what = f"{task.name}: {type(policy).__name__}, minibatch {run.batch_size} x {tuple(shape)}, {cfg.threads} thread(s)"
    return prof.key_averages(), seconds, what


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)
    events, seconds, what = profile_steps(cfg)
    total_self = sum(e.self_cpu_time_total for e in events)
    print(what)
    print(f"{'operation':<44}{'self ms/step':>13}{'share':>8}")
    for e in sorted(events, key=lambda e: -e.self_cpu_time_total)[: cfg.rows]:
        ms = e.self_cpu_time_total / 1000 / cfg.steps
        print(f"{e.key[:43]:<44}{ms:>13.3f}{e.self_cpu_time_total / total_self:>8.1%}")
    forward = sum(e.flops for e in events) / cfg.steps
    flops = forward * (1 + BACKWARD_PER_FORWARD)
    rate = flops / seconds / 1e9
    print(f"step: {seconds * 1000:.2f} ms (profiled); forward {forward / 1e6:.1f} MFLOP, all ~{flops / 1e6:.1f}")
    peak, how = core_peak_gflops()
    share = f", {rate / (peak * cfg.threads):.1%} of {cfg.threads} x {peak:.1f} ({how})" if peak else ""
    print(f"rate: {rate:.2f} GFLOP/s{share}")


if __name__ == "__main__":
    guarded(main, (ValueError,), PROG)
