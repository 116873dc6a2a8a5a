"""Milliseconds per training step of each task's policy, --precision fp32 against bf16, per CPU instruction set.

    python -m bench.train_step_speed                        # this CPU as it is
    python -m bench.train_step_speed --isa AVX2,AVX512_CORE,ALL

bf16 (common/train.py) is fast only where the CPU has bfloat16 instructions (AVX512-BF16, AMX).
Each --isa entry times both precisions in a fresh process whose oneDNN, which runs torch's CPU
convolutions and its bfloat16 matrix products, may use no more than that instruction set
(ONEDNN_MAX_CPU_ISA, with torch's own kernels limited to match by ATEN_CPU_CAPABILITY). So a
server shows about what a laptop without those instructions would get (AVX2), and ALL is the CPU
as it is; the float32 matrix products of the dense layers, a small part of a step, may still use
the whole CPU. A round is one call of train_policy: --steps steps of a minibatch of 64 from a
dataset of random images (forward, backward and Adam, without image shifts) and the held-out
loss it measures at the end, with one torch thread; the median of --rounds rounds is kept.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a script, not imported: Ctrl-C while the imports load ends quietly
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # main() takes over
if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import multiprocessing
import os
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

from common.cli import arg, check_minimum, guarded, parse_config

PROG = "python -m bench.train_step_speed"
# ONEDNN_MAX_CPU_ISA's names, each with the ATEN_CPU_CAPABILITY of the same width; ALL: no limit.
ISA_LIMITS = {"AVX2": "avx2", "AVX512_CORE": "avx512", "AVX512_CORE_BF16": "avx512", "ALL": None}
ACTION_DIMS = {"path2d": 2, "franka_pick": 4}


@dataclass
class Config:
    """Time a training step of each task's policy in fp32 and bf16, on this CPU or a narrower one."""

    isa: str = arg("ALL", f"comma-separated instruction sets to time, of {', '.join(ISA_LIMITS)}")
    steps: int = arg(100, "timed steps per round")
    rounds: int = arg(3, "rounds per task and precision; the median is kept")
    dataset: int = arg(1800, "samples in the random dataset (path2d's default run ends with 1800)")

    def __post_init__(self) -> None:
        check_minimum(self, 1, "steps", "rounds", "dataset")
        unknown = sorted(set(self.isas()) - set(ISA_LIMITS))
        if unknown:
            raise ValueError(f"--isa: unknown {', '.join(unknown)}; choose from {', '.join(ISA_LIMITS)}")

    def isas(self) -> list[str]:
        return [name.strip() for name in self.isa.split(",") if name.strip()]


def time_steps(cfg: Config) -> dict[tuple[str, str], float]:
    """Median milliseconds per step, by (task, precision), with whatever instruction set this process may use."""
    import numpy as np
    import torch

    from common.dataset import AggregatedDataset
    from common.train import PRECISIONS, train_policy, trainable
    from franka_pick.task import TASK as FRANKA
    from path2d.task import TASK as PATH2D

    torch.set_num_threads(1)
    torch.set_flush_denormal(True)  # as every training run does
    cpu = torch.device("cpu")
    medians = {}
    with tempfile.TemporaryDirectory() as scratch:
        for task in (PATH2D, FRANKA):
            rng = np.random.default_rng(0)
            dataset = AggregatedDataset(Path(scratch) / task.name, task.name, (1, 64, 64), ACTION_DIMS[task.name])
            dataset.aggregate(
                1,
                rng.integers(0, 256, (cfg.dataset, 1, 64, 64), dtype=np.uint8),
                rng.uniform(-1, 1, (cfg.dataset, ACTION_DIMS[task.name])).astype(np.float32),
            )
            for precision in PRECISIONS:
                torch.manual_seed(0)
                policy = task.make_policy(image_size=64)
                optimizer = trainable(policy, cpu, 1e-4, precision)
                generator = torch.Generator().manual_seed(0)
                seconds = []
                for steps in [10] + [cfg.steps] * cfg.rounds:  # the first, short, round only warms up
                    start = time.perf_counter()
                    train_policy(
                        policy,
                        optimizer,
                        dataset,
                        steps=steps,
                        batch_size=64,
                        generator=generator,
                        device=cpu,
                        progress=False,
                        precision=precision,
                    )
                    seconds.append((time.perf_counter() - start) / steps)
                medians[task.name, precision] = statistics.median(seconds[1:]) * 1e3
    return medians


def time_steps_limited(cfg: Config, isa: str) -> dict[tuple[str, str], float]:
    """time_steps in a fresh process limited to instruction set `isa` (ISA_LIMITS)."""
    # oneDNN and torch read these when the process starts using them; this one never does.
    for name in ("ONEDNN_MAX_CPU_ISA", "ATEN_CPU_CAPABILITY"):
        os.environ.pop(name, None)
    if ISA_LIMITS[isa]:
        os.environ.update(ONEDNN_MAX_CPU_ISA=isa, ATEN_CPU_CAPABILITY=ISA_LIMITS[isa])
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(time_steps, cfg).result()


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)
    print(f"ms per training step (batch 64, one thread), median of {cfg.rounds} rounds of {cfg.steps} steps")
    print(f"{'instruction set':18} {'task':12} {'fp32':>8} {'bf16':>8} {'bf16 / fp32':>12}")
    for isa in cfg.isas():
        medians = time_steps_limited(cfg, isa)
        for task in ACTION_DIMS:
            fp32, bf16 = medians[task, "fp32"], medians[task, "bf16"]
            print(f"{isa:18} {task:12} {fp32:8.2f} {bf16:8.2f} {bf16 / fp32:12.2f}", flush=True)


if __name__ == "__main__":
    guarded(main, (ValueError, OSError), PROG)
