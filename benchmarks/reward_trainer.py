"""Throughput of one reward-training pass against the matmul roofline (not collected by pytest).

One pass = one epoch over 500 labelled pairs of length 50 (obs 24, act 6), 3 members, batch
128: the brief's reference size. Run: ``PYTHONPATH=src python benchmarks/reward_trainer.py``.

FLOPs count only the matrix products (forward of every layer, weight gradients of every
layer, input gradients of all but the first); two peaks are measured on the same machine in
the same process, interleaved with the passes so that a busy neighbour slows both alike:
``gemm`` = exactly this pass's batched products at the shapes the network runs them (members'
rows split into ``row_shards`` shards), run back to back: the best the pass could do if nothing
but its matmuls cost time; ``sgemm`` = one 4096^2 matmul, the machine's fp32 peak.
Every number is the best of ``--repeats`` runs (the machine is shared).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from reedrl.rewards import PreferenceRewardTrainer, RewardEnsemble, RewardModelConfig
from reedrl.rewards.ensemble import row_shards
from reedrl.rewards.trainer import CPU_MICRO_BATCH

MEMBERS, PAIRS, LENGTH, OBS, ACT, BATCH, HIDDEN = 3, 500, 50, 24, 6, 128, 256


def pass_flops() -> float:
    width = OBS + ACT
    macs = width * HIDDEN + 2 * HIDDEN * HIDDEN + HIDDEN  # per (s, a) row and member
    return 2.0 * MEMBERS * 2 * PAIRS * LENGTH * (3 * macs - width * HIDDEN)


def gemm_sequence(rows: int):
    """The pass's products for one micro-batch of ``rows`` rows per member, as a callable.

    Shaped as the network runs them: each member's rows split into ``row_shards`` shards.
    """
    shards = row_shards(MEMBERS, rows, torch.device("cpu"))
    e, n, h, w = MEMBERS * shards, rows // shards, HIDDEN, OBS + ACT
    x0, act, grad = torch.randn(e, n, w), torch.randn(e, n, h), torch.randn(e, n, h)
    w0, w1, w3, g3 = (
        torch.randn(e, w, h),
        torch.randn(e, h, h),
        torch.randn(e, h, 1),
        torch.randn(e, n, 1),
    )
    out, out3 = torch.empty(e, n, h), torch.empty(e, n, 1)
    dw0, dw1, dw3 = torch.empty(e, w, h), torch.empty(e, h, h), torch.empty(e, h, 1)

    def run() -> None:
        torch.bmm(x0, w0, out=out)
        torch.bmm(act, w1, out=out)
        torch.bmm(act, w1, out=out)
        torch.bmm(act, w3, out=out3)
        torch.bmm(g3, w3.transpose(1, 2), out=out)
        torch.bmm(act.transpose(1, 2), g3, out=dw3)
        for _ in range(2):
            torch.bmm(grad, w1.transpose(1, 2), out=out)
            torch.bmm(act.transpose(1, 2), grad, out=dw1)
        torch.bmm(x0.transpose(1, 2), grad, out=dw0)

    flops = 2.0 * MEMBERS * rows * (3 * (w * h + 2 * h * h + h) - w * h)
    return run, flops


def best_time(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--repeats", type=int, default=8)
    parser.add_argument(
        "--micro", default="auto,8,32,128", help="micro-batch sizes; auto = the trainer's default"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    arrays = [
        rng.standard_normal((PAIRS, LENGTH, d)).astype(np.float32) for d in (OBS, ACT, OBS, ACT)
    ]
    labels = rng.integers(0, 2, PAIRS).astype(np.float32)

    trainers = {}
    for name in args.micro.split(","):
        micro = None if name == "auto" else int(name)
        config = RewardModelConfig(max_epochs=1, stop_accuracy=1.0, micro_batch_size=micro)
        ensemble = RewardEnsemble(OBS, ACT, config, "cpu", torch.Generator().manual_seed(0))
        trainers[name] = (
            PreferenceRewardTrainer(ensemble, config, np.random.default_rng(1)),
            micro or CPU_MICRO_BATCH,
        )
    big_a, big_b = torch.randn(4096, 4096), torch.randn(4096, 4096)

    results = {name: float("inf") for name in trainers}
    peaks: dict[str, float] = {}
    for trainer, _ in trainers.values():
        trainer.train(*arrays, labels, batch_size=BATCH)  # warm up
    for _ in range(args.repeats):  # interleaved: noise from neighbours hits every measurement
        peaks["sgemm"] = max(
            peaks.get("sgemm", 0.0), 2 * 4096**3 / best_time(lambda: big_a @ big_b, 1)
        )
        for name, (trainer, micro) in trainers.items():
            run, flops = gemm_sequence(2 * micro * LENGTH)
            peaks[name] = max(peaks.get(name, 0.0), flops / best_time(run, 3))
            results[name] = min(
                results[name],
                best_time(lambda t=trainer: t.train(*arrays, labels, batch_size=BATCH), 1),
            )

    flops = pass_flops()
    print(
        f"threads={args.threads}  pass = {flops / 1e9:.1f} GFLOP  sgemm 4096 peak = {peaks['sgemm'] / 1e9:.0f} GFLOP/s"
    )
    for name, seconds in results.items():
        achieved = flops / seconds
        micro = trainers[name][1]
        print(
            f"micro {name:>4} ({micro:3d} pairs): {seconds:.3f} s/pass  {achieved / 1e9:5.0f} GFLOP/s  "
            f"{100 * achieved / peaks[name]:3.0f}% of its gemm peak ({peaks[name] / 1e9:.0f})  "
            f"{100 * achieved / peaks['sgemm']:3.0f}% of sgemm peak"
        )


if __name__ == "__main__":
    main()
