"""Throughput of the hot paths, each against a matmul roofline measured in the same run.

Not a test: run ``python benchmarks/throughput.py`` (``--quick`` for fewer repetitions). It
prints a table and writes ``benchmarks/results/throughput.json`` with the machine
description. ``--only NAME [NAME ...]`` measures just those figures and merges them into the
existing file (the other figures keep their values; ``partial_updates`` records when).
Roofline = (matmul FLOPs of the operation) / (fp32 matmul peak measured here); "% roofline" =
roofline time / measured time. The peak is the best 2048^3 matmul (either operand layout) of
measurements taken before every section and at the end: on a shared machine it drifts by 20-30%,
and taking the best keeps the percentages conservative.

Reference (issue #2): B-Pref's code on this 2-core machine (peak ~82 GFLOP/s): 1.82 and 52 SAC
updates/s; 0.60 unsupervised updates/s at 20k states; relabel 100k in 1.58 s; 50 disagreement
queries in 0.83 s; one reward pass over 500 pairs in 1.9 s.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from reedrl.agents import SACAgent, SACConfig, StateEntropyReward
from reedrl.agents.sac import mlp_matmul_flops, sac_update_flops
from reedrl.data.replay import ReplayBuffer
from reedrl.data.segments import SegmentPairs
from reedrl.data.transitions import TransitionBatch
from reedrl.queries import make_sampler
from reedrl.rewards import PreferenceRewardTrainer, RewardEnsemble, RewardModelConfig
from reedrl.utils.device import resolve_device
from reedrl.utils.machine import describe_machine

OBS_DIM, ACT_DIM = 24, 6  # walker-walk
SEGMENT = 50
BPREF_REFERENCE = {
    "sac_update_paper": {"per_s": 1.82, "roofline_pct": 89},
    "sac_update_small": {"per_s": 52, "roofline_pct": 43},
    "unsup_update_20k": {"per_s": 0.60},
    "relabel_100k": {"seconds": 1.58, "roofline_pct": 64},
    "select_50_disagreement": {"seconds": 0.83, "roofline_pct": 61},
    "reward_pass_500": {"seconds": 1.9, "roofline_pct": 80},
}


def machine() -> dict:
    """The machine the figures were measured on (``reedrl.utils.machine``)."""
    return describe_machine()


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def seconds_per_call(fn: Callable[[], object], device: torch.device, min_time: float, rounds: int = 3) -> float:
    """Median over ``rounds`` of the mean time per call, each round at least ``min_time``."""
    fn()
    sync(device)
    results = []
    for _ in range(rounds):
        calls, start = 0, time.perf_counter()
        while True:
            fn()
            calls += 1
            sync(device)
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                break
        results.append(elapsed / calls)
    return statistics.median(results)


MATMUL_OPS = frozenset({"aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm"})


def interleaved_best_seconds(fns: list[Callable[[], object]], device: torch.device, rounds: int = 5) -> list[float]:
    """Seconds per call of each of ``fns``, called in turn for ``rounds`` rounds after one warm-up
    call each: the best (least loaded) time of each. Interleaving keeps a ratio of two figures
    honest on a shared machine whose load drifts between sections."""
    for fn in fns:
        fn()
    sync(device)
    best = [float("inf")] * len(fns)
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            start = time.perf_counter()
            fn()
            sync(device)
            best[i] = min(best[i], time.perf_counter() - start)
    return best


def matmul_seconds_per_call(fn: Callable[[], object], device: torch.device, calls: int = 3, repeats: int = 3) -> dict[str, float]:
    """Seconds per call spent inside the matmul kernels of ``fn`` (profiler self time) and the
    wall seconds per call of the same profiled calls, so a figure can say how close its matmuls
    alone come to the peak and what share of its time is outside them. Both come from one
    profile (the least loaded of ``repeats``): on this shared machine the speed drifts between
    moments, and a matmul time from one moment against a wall time from another once gave a
    paper-size SAC update 0.76 s of matmuls in a 0.36 s update."""
    from torch.profiler import ProfilerActivity, profile

    fn()
    sync(device)
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.type == "cuda" else [])
    attribute = "self_device_time_total" if device.type == "cuda" else "self_cpu_time_total"
    best: dict[str, float] | None = None
    for _ in range(repeats):
        with profile(activities=activities) as prof:
            start = time.perf_counter()
            for _ in range(calls):
                fn()
            sync(device)
            wall = (time.perf_counter() - start) / calls
        matmul = sum(getattr(e, attribute) for e in prof.key_averages() if e.key in MATMUL_OPS) / 1e6 / calls
        if best is None or wall < best["profiled_seconds"]:
            best = {"matmul_seconds": matmul, "profiled_seconds": wall}
    assert best is not None
    return best


def matmul_peak(device: torch.device, min_time: float) -> float:
    """fp32 GFLOP/s of a 2048^3 matmul, the faster of ``a @ b`` and ``a @ b.T`` (on CPU the
    transposed layout, nn.Linear's, runs up to ~10% faster)."""
    n = 2048
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    out = torch.empty(n, n, device=device)
    best = min(
        seconds_per_call(lambda: torch.mm(a, b, out=out), device, min_time / 2, rounds=3),
        seconds_per_call(lambda: torch.mm(a, b.t(), out=out), device, min_time / 2, rounds=3),
    )
    return 2 * n**3 / best / 1e9


def counted_flops(fn: Callable[[], object]) -> int:
    """Matmul FLOPs of one call of ``fn``, forward and backward, by torch's FLOP counter."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


def random_batch(batch: int, device: torch.device, rng: np.random.Generator) -> TransitionBatch:
    return TransitionBatch.from_numpy(
        rng.standard_normal((batch, OBS_DIM), dtype=np.float32),
        rng.uniform(-1, 1, (batch, ACT_DIM)).astype(np.float32),
        rng.standard_normal(batch, dtype=np.float32),
        rng.standard_normal((batch, OBS_DIM), dtype=np.float32),
        np.ones(batch, np.float32),
        device=device,
    )


def filled_buffer(size: int, rng: np.random.Generator, episode_length: int = 1000) -> ReplayBuffer:
    buffer = ReplayBuffer(OBS_DIM, ACT_DIM, size)
    buffer.obs[:] = rng.standard_normal((size, OBS_DIM), dtype=np.float32)
    buffer.next_obs[:] = rng.standard_normal((size, OBS_DIM), dtype=np.float32)
    buffer.actions[:] = rng.uniform(-1, 1, (size, ACT_DIM)).astype(np.float32)
    buffer.true_rewards[:] = rng.uniform(0, 1, size).astype(np.float32)
    # Record the episodes as the loop would, without paying for `add` per transition.
    buffer.total_added = size
    buffer._episodes = [(start, episode_length) for start in range(0, size - episode_length + 1, episode_length)]
    buffer._episode_start = size
    return buffer


def filled_frame_buffer(size: int, frame: tuple[int, int, int], rng: np.random.Generator, episode_length: int = 1000) -> ReplayBuffer:
    """A buffer of ``size`` transitions with random uint8 frames, added as the loop adds them."""
    buffer = ReplayBuffer(OBS_DIM, ACT_DIM, size, frame_shape=frame)
    frames = rng.integers(0, 256, size=(episode_length + 1, *frame), dtype=np.uint8)  # reused per episode
    obs = rng.standard_normal((size, OBS_DIM), dtype=np.float32)
    actions = rng.uniform(-1, 1, (size, ACT_DIM)).astype(np.float32)
    for i in range(size):
        t = i % episode_length
        end = t == episode_length - 1
        buffer.add(obs[i], actions[i], 0.0, 0.0, obs[i], False, end, frame=frames[t], next_frame=frames[t + 1])
    return buffer


def conv_encoder_flops(channels: int, hidden: int, embed: int, side: int = 50) -> int:
    """Forward multiply-add FLOPs of one member's listing conv encoder on one frame."""
    flops, c_in = 0, channels
    for _ in range(3):
        side = side - 2  # valid 3x3 conv
        flops += 2 * side * side * hidden * c_in * 9
        side //= 2  # 2x2 max pool
        c_in = hidden
    return flops + 2 * hidden * side * side * embed


def reward_flops_per_transition(config: RewardModelConfig, forward_only: bool = True) -> int:
    widths = [OBS_DIM + ACT_DIM, *[config.hidden_units] * config.hidden_layers, 1]
    if forward_only:
        return config.ensemble_size * mlp_matmul_flops(widths, 1)
    return config.ensemble_size * mlp_matmul_flops(widths, 1, weight_grad=True, input_grad=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter timings (noisier)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "throughput.json"))
    parser.add_argument("--only", nargs="+", metavar="NAME", help="measure only these figures (section names: "
                        "sac, unsup, relabel, select, reward_pass, reed, reed_image, checkpoint, baselines, end_to_end); merge into --out")
    args = parser.parse_args()
    sections = ("sac", "unsup", "relabel", "select", "reward_pass", "reed", "reed_image", "checkpoint", "baselines", "end_to_end")
    if args.only and not set(args.only) <= set(sections):
        parser.error(f"--only: unknown section(s) {sorted(set(args.only) - set(sections))}; valid: {', '.join(sections)}")

    def wanted(section: str) -> bool:
        return not args.only or section in args.only

    if args.threads:
        torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    min_time = 1.0 if args.quick else 3.0
    rng = np.random.default_rng(0)
    peaks = [matmul_peak(device, min_time)]
    # Every figure is printed (and stored) with the machine it was measured on: this machine
    # kind comes as AVX2 (~80 GFLOP/s) and AVX-512 (~330) CPUs, so figures of different kinds
    # must never be compared as if alike.
    cpu = machine()["cpu"] if device.type == "cpu" else torch.cuda.get_device_name(device)
    print(f"fp32 matmul peak: {peaks[0]:.1f} GFLOP/s on {device} ({cpu})")
    figures: dict[str, dict] = {}

    def record(name: str, seconds: float, flops: float, **extra: object) -> None:
        figures[name] = {"seconds": seconds, "per_s": 1.0 / seconds, "gflop": flops / 1e9, **extra,
                         "cpu": cpu, "peak_gflops_at_measurement": peaks[-1], "date": time.strftime("%Y-%m-%d %H:%M:%S")}
        rate = f"{flops / 1e9:8.2f} GFLOP  {flops / 1e9 / seconds:7.1f} GFLOP/s" if flops else ""
        print(f"{name:28s} {seconds * 1e3:10.2f} ms  {1 / seconds:9.2f}/s  {rate}  [{cpu}, peak {peaks[-1]:.0f} GFLOP/s]")

    def section(name: str) -> bool:
        """Whether to measure ``name``; if so the peak is measured again first."""
        if args.only and name not in args.only:
            return False
        if figures:
            peaks.append(matmul_peak(device, min_time))
        return True

    # ------------------------------------------------------------------ SAC updates
    generator = torch.Generator(device=device)
    generator.manual_seed(0)
    plain_seconds = {}
    # The unsupervised figures are relative to a plain update, so "unsup" measures those too.
    sac_cases = (("sac_update_paper", 1024, 1024), ("sac_update_small", 256, 256))
    for name, units, batch in sac_cases if section("sac") or wanted("unsup") else ():
        config = replace(SACConfig(), hidden_units=units, hidden_layers=2, batch_size=batch)
        agent = SACAgent(OBS_DIM, ACT_DIM, config, device=device, generator=generator)
        data = random_batch(batch, device, rng)
        step = iter(range(10**9))
        def update(a=agent, d=data, s=step) -> None:
            a.update(d, next(s), return_metrics=False)

        seconds = seconds_per_call(update, device, min_time)
        # Average over the update schedule: the actor steps every call (actor_update_every=1).
        record(name, seconds, sac_update_flops(OBS_DIM, ACT_DIM, config), units=units, batch=batch,
               **matmul_seconds_per_call(update, device))
        plain_seconds[name] = seconds

    # ------------------------------------------------------------------ unsupervised updates
    config = replace(SACConfig(), hidden_units=1024, hidden_layers=2, batch_size=1024)
    agent = SACAgent(OBS_DIM, ACT_DIM, config, device=device, generator=generator)
    entropy = StateEntropyReward(k=5, device=device)
    for states_count in (20_000, 100_000) if section("unsup") else ():
        buffer = filled_buffer(states_count, rng)
        states = torch.from_numpy(buffer.obs).to(device)
        step = iter(range(10**9))

        def unsup_update(buffer: ReplayBuffer = buffer, states: torch.Tensor = states, step=step) -> None:
            data = TransitionBatch.from_numpy(**buffer.sample(1024, rng), device=device)
            rewards = entropy(data.next_obs, states)
            agent.update(TransitionBatch(data.obs, data.actions, rewards, data.next_obs, data.not_terminated), next(step), return_metrics=False)

        seconds = seconds_per_call(unsup_update, device, min_time)
        matmul = matmul_seconds_per_call(unsup_update, device)
        knn_flops = 2 * 1024 * states_count * (OBS_DIM + 1)
        record(
            f"unsup_update_{states_count // 1000}k", seconds, sac_update_flops(OBS_DIM, ACT_DIM, config) + knn_flops,
            states=states_count, cost_vs_plain_update=seconds / plain_seconds["sac_update_paper"], **matmul,
        )

    # ------------------------------------------------------------------ relabel
    reward_config = RewardModelConfig()
    reward_gen = torch.Generator(device=device)
    reward_gen.manual_seed(0)
    ensemble = RewardEnsemble(OBS_DIM, ACT_DIM, reward_config, device=device, generator=reward_gen)
    for size, label in ((100_000, "100k"), (1_000_000, "1M")) if section("relabel") else ():
        buffer = filled_buffer(size, rng)
        seconds = seconds_per_call(lambda b=buffer: b.relabel(ensemble.predict), device, min_time, rounds=1 if size > 100_000 else 3)
        matmul = matmul_seconds_per_call(lambda b=buffer: b.relabel(ensemble.predict), device, calls=1) if size <= 100_000 else {}
        record(f"relabel_{label}", seconds, size * reward_flops_per_transition(reward_config), transitions=size,
               **matmul)

    # ------------------------------------------------------------------ query selection
    if section("select"):
        buffer = filled_buffer(100_000, rng)
        sampler = make_sampler("disagreement", candidate_multiplier=10)

        def select() -> None:
            segments = buffer.sample_segments(1000, SEGMENT, rng)
            pairs = SegmentPairs(segments.subset(np.arange(500)), segments.subset(np.arange(500, 1000)))
            sampler.select(pairs, 50, rng, ensemble.preference_probabilities, None)

        seconds = seconds_per_call(select, device, min_time)
        record("select_50_disagreement", seconds, 1000 * SEGMENT * reward_flops_per_transition(reward_config), candidates=500,
               **matmul_seconds_per_call(select, device))

    # ------------------------------------------------------------------ reward training pass
    if section("reward_pass"):
        pairs = 500
        obs = rng.standard_normal((2, pairs, SEGMENT, OBS_DIM), dtype=np.float32)
        act = rng.uniform(-1, 1, (2, pairs, SEGMENT, ACT_DIM)).astype(np.float32)
        labels = rng.integers(0, 2, pairs).astype(np.float32)
        one_pass = replace(reward_config, max_epochs=1, batch_size=128)
        trainer = PreferenceRewardTrainer(ensemble, one_pass, rng=np.random.default_rng(1))
        def reward_pass() -> None:
            trainer.train(obs[0], act[0], obs[1], act[1], labels)

        seconds = seconds_per_call(reward_pass, device, min_time)
        record("reward_pass_500", seconds, 2 * pairs * SEGMENT * reward_flops_per_transition(reward_config, forward_only=False),
               **matmul_seconds_per_call(reward_pass, device, calls=1),
               pairs=pairs, batch=128)

    # ------------------------------------------------------------------ REED (issue #3)
    if section("reed"):
        reed_state_figures(record, reward_config, device, rng, min_time)
    if section("reed_image"):
        reed_image_figures(record, reward_config, device, rng, min_time)
    if section("checkpoint"):
        checkpoint_figures(record, rng)
    if section("baselines"):
        baseline_figures(record, figures, reward_config, device, rng, min_time)
    if section("end_to_end"):
        # Whole-loop env steps/s per phase at the cpu-mini and paper walker settings (end_to_end.py)
        import end_to_end

        for name, figure in end_to_end.measure_all(args.quick).items():
            figures[f"end_to_end/{name}"] = {**figure, "date": time.strftime("%Y-%m-%d %H:%M:%S")}

    peaks.append(matmul_peak(device, min_time))
    peak = max(peaks)
    print(f"\nmatmul peak measurements: {', '.join(f'{p:.0f}' for p in peaks)} GFLOP/s; roofline uses the best, {peak:.0f}")
    for name, figure in figures.items():
        if figure.get("gflop") and not name.startswith("end_to_end/"):
            figure["roofline_seconds"] = figure["gflop"] / peak
            figure["roofline_pct"] = 100.0 * figure["roofline_seconds"] / figure["seconds"]
            split = ""
            if figure.get("matmul_seconds"):
                # The matmuls' own efficiency, and the share of time outside them (element-wise
                # work, optimiser, data movement): where the gap to the roofline comes from.
                figure["matmul_pct_of_peak"] = 100.0 * figure["roofline_seconds"] / figure["matmul_seconds"]
                # Both from the same profiled calls (profiler overhead included in the wall time,
                # so the share errs high); older results without it used the timed figure.
                profiled = figure.get("profiled_seconds", figure["seconds"])
                figure["non_matmul_share_pct"] = 100.0 * max(0.0, 1 - figure["matmul_seconds"] / profiled)
                split = (f"  [matmuls alone {figure['matmul_pct_of_peak']:5.1f}% of peak; "
                         f"{figure['non_matmul_share_pct']:4.1f}% of the time outside them]")
            ref = BPREF_REFERENCE.get(name)
            print(f"{name:28s} {figure['seconds'] * 1e3:10.2f} ms  {figure['roofline_pct']:5.1f}% roofline{split}"
                  + (f"  (B-Pref on another machine, 82 GFLOP/s peak, not a ratio: {ref})" if ref else "") + f"  [{cpu}, peak {peak:.0f} GFLOP/s]")
    write_results(Path(args.out), figures, args, device, peaks)


def reed_state_figures(record: Callable[..., None], reward_config: RewardModelConfig, device: torch.device,
                       rng: np.random.Generator, min_time: float) -> None:
    """relabel_1M_saf and reed_epoch_100k_walker (state observations)."""
    from reedrl.algorithms.hooks import SessionContext
    from reedrl.data.preferences import PreferenceDataset
    from reedrl.reed.config import REEDConfig
    from reedrl.reed.task import REEDHook

    saf_config = replace(reward_config, network="saf", state_embed_size=20, action_embed_size=10)
    saf_gen = torch.Generator(device=device)
    saf_gen.manual_seed(0)
    saf = RewardEnsemble(OBS_DIM, ACT_DIM, saf_config, device=device, generator=saf_gen)
    buffer = filled_buffer(1_000_000, rng)
    seconds = seconds_per_call(lambda: buffer.relabel(saf.predict), device, min_time, rounds=1)
    saf_widths = [saf_config.state_embed_size + saf_config.action_embed_size, *[256] * 3, 1]
    saf_flops = saf_config.ensemble_size * (
        mlp_matmul_flops(saf_widths, 1) + 2 * OBS_DIM * saf_config.state_embed_size + 2 * ACT_DIM * saf_config.action_embed_size
    )
    record("relabel_1M_saf", seconds, 1_000_000 * saf_flops, transitions=1_000_000)

    # One REED epoch over 100k transitions at the paper's walker settings (Table 5: SGD, lr 1e-3,
    # batch 12, contrastive): 80k training transitions -> 6667 SPR steps. The default
    # (hand-written step, reed.gradient=analytic) and the autograd reference, interleaved.
    reed_buffer = filled_buffer(100_000, rng)
    context = SessionContext(0, 0, reed_buffer, saf, PreferenceDataset.in_memory(OBS_DIM, ACT_DIM, SEGMENT), rng)
    hooks = [REEDHook(REEDConfig(epochs=1, gradient=gradient), "contrastive", saf, torch.Generator(device=device).manual_seed(1))
             for gradient in ("analytic", "autograd")]
    analytic, autograd = interleaved_best_seconds([lambda h=h: h.before_reward_update(context) for h in hooks], device, rounds=2)
    # per SPR step (batch 12): trunk fwd+bwd on s_t (3x), state encoder fwd on s_{t+1}, small heads
    spr_step = 3 * 12 * saf_flops
    note = "paper walker REED settings; FLOPs approximate (trunk and encoders, heads ignored)"
    record("reed_epoch_100k_walker", analytic, 80_000 / 12 * spr_step, transitions=100_000, batch=12, gradient="analytic",
           speedup_vs_autograd=autograd / analytic, note=note)
    record("reed_epoch_100k_walker_autograd", autograd, 80_000 / 12 * spr_step, transitions=100_000, batch=12,
           gradient="autograd", note=note)


def reed_image_figures(record: Callable[..., None], reward_config: RewardModelConfig, device: torch.device,
                       rng: np.random.Generator, min_time: float) -> None:
    """reed_epoch_10k_images_walker (paper image settings) and relabel_10k_frames_saf."""
    from reedrl.algorithms.hooks import SessionContext
    from reedrl.data.preferences import PreferenceDataset
    from reedrl.reed.config import REEDConfig
    from reedrl.reed.task import REEDHook

    frame = (3, 50, 50)  # DMC RGB, 50x50 (paper App. "Train Hyper-parameters")
    # Paper T6 image walker: state embed 20, action embed 10, 3 x 256 trunk; conv channels 32 (ml-reed).
    pixel_config = replace(reward_config, obs="pixels", network="saf", state_embed_size=20, action_embed_size=10)
    gen = torch.Generator(device=device).manual_seed(0)
    model = RewardEnsemble(frame, ACT_DIM, pixel_config, device=device, generator=gen)
    buffer = filled_frame_buffer(10_000, frame, rng)
    # Paper T5 image walker: Adam, lr 1e-4, batch 256, k 1, contrastive (tau 0.005); T6: 128 comparison units.
    reed_config = REEDConfig(epochs=1, batch_size=256, optimizer="adam", lr=1e-4, k=1, comparison_units=128)
    hook = REEDHook(reed_config, "contrastive", model, torch.Generator(device=device).manual_seed(1))
    context = SessionContext(0, 0, buffer, model, PreferenceDataset.in_memory(OBS_DIM, ACT_DIM, SEGMENT, frame), rng)
    seconds = seconds_per_call(lambda: hook.before_reward_update(context), device, min_time, rounds=1)
    encoder = pixel_config.ensemble_size * conv_encoder_flops(3, pixel_config.image_channels, pixel_config.state_embed_size)
    trunk = pixel_config.ensemble_size * (
        mlp_matmul_flops([pixel_config.state_embed_size + pixel_config.action_embed_size, *[256] * 3], 1)
        + 2 * ACT_DIM * pixel_config.action_embed_size
    )
    train_rows = 8000  # 80/20 split of the 10k transitions (frames of the in-progress episode excluded: none here)
    # per transition: online frame through encoder + trunk, forward and backward (3x); target frame forward (1x);
    # plus the held-out pass over min(2000, 1024) rows, forward only (2x encoder + trunk).
    flops = train_rows * (3 * (encoder + trunk) + encoder) + 1024 * (2 * encoder + trunk)
    record("reed_epoch_10k_images_walker", seconds, flops, transitions=10_000, batch=256, frames=list(frame),
           image_channels=pixel_config.image_channels,
           note="paper image REED settings (T5 walker: Adam 1e-4, batch 256, k 1; contrastive); "
                "FLOPs approximate (conv encoder and trunk, image heads ignored)")
    seconds = seconds_per_call(lambda: buffer.relabel(model.predict, frames=True), device, min_time, rounds=1)
    record("relabel_10k_frames_saf", seconds, 10_000 * (encoder + trunk + 2 * 256 * pixel_config.ensemble_size),
           transitions=10_000, frames=list(frame), note="pixel SAF reward over the buffer's uint8 frames")


def baseline_figures(record: Callable[..., None], figures: dict[str, dict], reward_config: RewardModelConfig,
                     device: torch.device, rng: np.random.Generator, min_time: float) -> None:
    """surf_iteration_walker and mrn_bilevel_walker at the paper's walker sizes (issue 12), each
    with its share of a whole paper run (500k steps, feedback 500 in 10 sessions of M = 50, K =
    20k), against that run's 500k SAC updates (2 x 1024, batch 512: Paper T3/T6).

    SURF: one iteration = 128 labelled + 512 unlabelled pairs of 60 steps (l 50 + 2 w), 3 members
    of 3 x 256; the run takes sum_k ceil(1000 * 50 k / 128) = 21,489 iterations ([SURF] README
    walker reward_update 1000), each costed at the full-pool size (an upper bound: the first
    sessions' batches are smaller); timed beside the same iteration as one whole batch and with
    r_hat on every stored step (``surf.rows=stored``, SURF's code; the default computes only the
    steps its losses read). MRN: one bilevel update (the outer loss through a
    differentiable SGD step of the critic, P = 50) plus the relabel of the buffer that follows it;
    the run takes one every 1000 steps from 11k while feedback remains (180, the last session at
    190k), the relabel costed at the mean buffer size then (100k)."""
    from reedrl.algorithms.config import PebbleConfig
    from reedrl.algorithms.mrn import BilevelUpdate, MRNConfig
    from reedrl.data.preferences import PreferenceDataset
    from reedrl.data.segments import Segments
    from reedrl.rewards.surf import SURFConfig
    from reedrl.rewards.trainer import micro_batch_pairs
    from reedrl.rewards.trainers import SURFRewardTrainer

    generator = torch.Generator(device=device)
    generator.manual_seed(0)
    sac = replace(SACConfig(), hidden_units=1024, hidden_layers=2, batch_size=512)
    agent = SACAgent(OBS_DIM, ACT_DIM, sac, device=device, generator=generator)
    batch = random_batch(512, device, rng)

    ensemble = RewardEnsemble(OBS_DIM, ACT_DIM, reward_config, device=device, generator=generator)
    surf = SURFConfig(reward_update=1000)
    stored = surf.stored_length(SEGMENT)
    trainer = SURFRewardTrainer(ensemble, reward_config, surf, SEGMENT, np.random.default_rng(0))
    # The same iteration in one pass over the whole batch (micro-batches of all 640 pairs), and
    # with r_hat on every stored step (surf.rows=stored, SURF's code): the default's ratios to
    # them are measured in the same interleaved rounds.
    whole_config = replace(reward_config, micro_batch_size=128 * surf.mu)
    whole_batch = SURFRewardTrainer(ensemble, whole_config, surf, SEGMENT, np.random.default_rng(0))
    stored_rows = SURFRewardTrainer(ensemble, reward_config, replace(surf, rows="stored"), SEGMENT, np.random.default_rng(0))

    def pairs(count: int) -> tuple[torch.Tensor, torch.Tensor]:
        obs = rng.standard_normal((2 * count, stored, OBS_DIM), dtype=np.float32)
        act = rng.uniform(-1, 1, (2 * count, stored, ACT_DIM)).astype(np.float32)
        return trainer._device_pairs(obs[:count], act[:count], obs[count:], act[count:])

    labelled, pool = pairs(500), pairs(5000)  # the last session: 500 labelled, 10 x 500 unlabelled
    targets = torch.as_tensor(rng.integers(0, 2, 500).astype(np.float32), device=device)
    preferences = PreferenceDataset.in_memory(OBS_DIM, ACT_DIM, SEGMENT)
    segments = Segments(rng.standard_normal((100, SEGMENT, OBS_DIM), dtype=np.float32),
                        rng.uniform(-1, 1, (100, SEGMENT, ACT_DIM)).astype(np.float32),
                        np.zeros((100, SEGMENT), np.float32), np.zeros(100, np.int64))
    preferences.append(SegmentPairs(segments.subset(np.arange(50)), segments.subset(np.arange(50, 100))),
                       rng.integers(0, 2, 50).astype(np.float32), 0, 0, "oracle")
    bt = PreferenceRewardTrainer(ensemble, reward_config, rng=np.random.default_rng(0))
    bilevel = BilevelUpdate(MRNConfig(num_meta_steps=1000), PebbleConfig(), sac, ensemble, bt, preferences)
    buffer = filled_buffer(100_000, rng)
    sac_seconds, surf_seconds, surf_whole_seconds, surf_stored_seconds, bilevel_seconds, relabel = interleaved_best_seconds([
        lambda: agent.update(batch, 0, return_metrics=False), lambda: trainer.iteration(labelled, targets, pool),
        lambda: whole_batch.iteration(labelled, targets, pool), lambda: stored_rows.iteration(labelled, targets, pool),
        lambda: bilevel.update(agent, batch), lambda: buffer.relabel(ensemble.predict),
    ], device, rounds=2 if min_time < 2 else 4)
    run_sac_seconds = 500_000 * sac_seconds

    # reward_flops_per_transition counts the 3 members. Every stored step, forward and backward:
    # the reference's work (surf.rows=stored). The default's: the expected crop steps (mean
    # length l) forward and backward, and the unlabelled pairs' centre steps outside their crop
    # forward only (expected count over the crop's length and start).
    train_flops, forward_flops = (reward_flops_per_transition(reward_config, forward_only=f) for f in (False, True))
    stored_flops = 2 * (128 + 512) * stored * train_flops
    outside = np.mean([len(set(range(surf.window, stored - surf.window)) - set(range(start, start + length)))
                       for length in range(SEGMENT - surf.crop_range, SEGMENT + surf.crop_range + 1)
                       for start in range(stored - length + 1)])
    needed_flops = 2 * (128 + 512) * SEGMENT * train_flops + 2 * 512 * outside * forward_flops
    iterations = sum(surf.num_iterations(50 * k) for k in range(1, 11))
    surf_total = iterations * surf_seconds
    record("surf_iteration_walker", surf_seconds, needed_flops,
           labelled_batch=128, unlabelled_batch=512, stored_steps=stored, run_iterations=iterations, run_seconds=surf_total,
           share_of_run_pct=100.0 * surf_total / (surf_total + run_sac_seconds), sac_update_seconds=sac_seconds,
           micro_batch_pairs=micro_batch_pairs(reward_config, device, 640), speedup_vs_whole_batch=surf_whole_seconds / surf_seconds,
           speedup_vs_stored_rows=surf_stored_seconds / surf_seconds, rows=surf.rows)
    record("surf_iteration_walker_whole_batch", surf_whole_seconds, needed_flops, labelled_batch=128, unlabelled_batch=512,
           stored_steps=stored, micro_batch_pairs=640, rows=surf.rows)
    record("surf_iteration_walker_stored_rows", surf_stored_seconds, stored_flops, labelled_batch=128, unlabelled_batch=512,
           stored_steps=stored, micro_batch_pairs=micro_batch_pairs(reward_config, device, 640), rows="stored")
    # bilevel_due: from step 11k while feedback remains; the 10th session, at 190k, spends the
    # budget before that step's update (total_feedback counts it), so 11k ... 189k.
    meta_steps = len(range(11_000, 190_000, 1000))
    # The bilevel step's matmuls (with the double backward through the inner SGD step) counted
    # by torch's FLOP counter on one untimed call, as the hand counts of SAC agree with it
    # (tests/agents/test_sac.py).
    bilevel_flops = counted_flops(lambda: bilevel.update(agent, batch))
    mrn_total = meta_steps * (bilevel_seconds + relabel)
    record("mrn_bilevel_walker", bilevel_seconds, bilevel_flops, batch=512, outer_pairs=50, cost_vs_sac_update=bilevel_seconds / sac_seconds,
           relabel_100k_seconds=relabel, run_meta_steps=meta_steps, run_seconds=mrn_total,
           share_of_run_pct=100.0 * mrn_total / (mrn_total + run_sac_seconds), sac_update_seconds=sac_seconds)


def checkpoint_figures(record: Callable[..., None], rng: np.random.Generator) -> None:
    """checkpoint_100k_frames: the first save of 100k image transitions and one 5k steps later."""
    import tempfile

    from reedrl.runs.presets import resolve_config
    from reedrl.runs.rundir import RunDirectory

    frame = (3, 50, 50)
    buffer = filled_frame_buffer(100_000, frame, rng)
    with tempfile.TemporaryDirectory(dir=Path(__file__).parent) as tmp:
        run_dir = RunDirectory.create(Path(tmp) / "run", resolve_config("dmc/walker-walk", algo="pebble"))
        start = time.perf_counter()
        run_dir.save_checkpoint(100_000, {}, buffer)
        first = time.perf_counter() - start
        step_frames = rng.integers(0, 256, size=(2, *frame), dtype=np.uint8)
        obs, action = np.zeros(OBS_DIM, np.float32), np.zeros(ACT_DIM, np.float32)
        for i in range(5000):
            buffer.add(obs, action, 0.0, 0.0, obs, False, i % 1000 == 999, frame=step_frames[0], next_frame=step_frames[1])
        start = time.perf_counter()
        run_dir.save_checkpoint(105_000, {}, buffer)
        incremental = time.perf_counter() - start
    gigabytes = buffer.frames.nbytes / 1e9
    for name, seconds in (("checkpoint_100k_frames_first", first), ("checkpoint_100k_frames_after_5k", incremental)):
        record(name, seconds, 0.0, transitions=100_000, frames=list(frame), frame_store_gb=gigabytes,
               note="RunDirectory.save_checkpoint with fsync; the second links unchanged chunks from the first")


def write_results(out: Path, figures: dict[str, dict], args: argparse.Namespace, device: torch.device,
                  peaks: list[float]) -> None:
    if args.only and out.is_file():
        # Merge: the other figures keep the values (and machine notes) of their own run.
        result = json.loads(out.read_text())
        result["figures"].update(figures)
        result.setdefault("partial_updates", []).append({
            "figures": sorted(figures), "date": time.strftime("%Y-%m-%d %H:%M:%S"), "device": str(device),
            "matmul_peak_gflops_measured": peaks, "machine": machine(), "quick": args.quick,
        })
    else:
        result = {
            "machine": machine(),
            "matmul_peak_gflops_measured": peaks,
            "device": str(device),
            "matmul_peak_gflops": max(peaks),
            "figures": figures,
            "bpref_reference": BPREF_REFERENCE,
            "targets": {
                "sac_update_paper": ">= 90% roofline",
                "sac_update_small": ">= 85 updates/s",
                "unsup_update_100k": "cost_vs_plain_update <= 1.5",
                "relabel / select / reward pass": ">= 85% roofline",
            },
            "quick": args.quick,
            "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"written: {out}")


if __name__ == "__main__":
    main()
