"""Train-step variants of one policy at the cpu preset on one thread, timed round-robin (issue 33's first look).

    python -m studies.train_step_variants vitacmotor [compile] [profile]

Variants: base (the training loop's AdamW(foreach=True)), fused (AdamW(fused=True), clip_grad_norm_ with
foreach), fused_cl (+ the model's weights in channels-last), fused_compile (+ torch.compile of the loss;
its warm-up is printed). Data: a synthetic dataset at the simulator's native resolutions, as ``vitacbullet
bench --only policies``. Measured on 2026-12-22 on the 2-core machine with other jobs running, so only the
ratios within one run mean anything (docs/results_log.md, entry 23). Not a benchmark suite: the variants'
losses are not compared here. ``profile``: first the base step's split into sampling, forward, backward
and optimizer (medians of 10) and torch.profiler's top operators over 3 steps.
"""
from __future__ import annotations

import statistics
import sys
import tempfile
import time

import torch

from vitacbullet.benchmarks.policies import batch_sampler, build_policy
from vitacbullet.data.dataset import dataset_info, load_dataset
from vitacbullet.data.synthetic import write_synthetic_dataset


def make_step(name, td, info, fused: bool, channels_last: bool = False, compiled: bool = False):
    policy = build_policy(name, td, info)
    if channels_last:
        policy = policy.to(memory_format=torch.channels_last)
    sampler = batch_sampler(policy, td)
    opt = torch.optim.AdamW(policy.param_groups(), lr=1e-4, **(dict(fused=True) if fused else dict(foreach=True)))
    loss_fn = torch.compile(policy.loss) if compiled else policy.loss

    def step():
        policy.train()
        out = loss_fn(sampler.sample())
        loss = sum(v for k, v in out.items() if k.startswith("loss_"))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0, foreach=True if fused else None)
        opt.step()
        policy.on_step_end(1)
    return step


def profile(name, td, info) -> None:
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    policy = build_policy(name, td, info)
    sampler = batch_sampler(policy, td)
    opt = torch.optim.AdamW(policy.param_groups(), lr=1e-4, foreach=True)
    parts = {"sample": [], "forward": [], "backward": [], "optimizer": []}

    def step(times=None):
        t0 = time.perf_counter()
        batch = sampler.sample()
        t1 = time.perf_counter()
        policy.train()
        loss = sum(v for k, v in policy.loss(batch).items() if k.startswith("loss_"))
        t2 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t3 = time.perf_counter()
        opt.step()
        t4 = time.perf_counter()
        if times is not None:
            for k, a, b in zip(parts, (t0, t1, t2, t3), (t1, t2, t3, t4)):
                times[k].append((b - a) * 1000)
    for i in range(12):
        step(parts if i >= 2 else None)
    print("base step split, median ms", {k: round(statistics.median(v), 1) for k, v in parts.items()})
    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(3):
            step()
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))


def main(argv) -> None:
    torch.set_num_threads(1)
    name = argv[0] if argv else "vitacmotor"
    path = write_synthetic_dataset(f"{tempfile.mkdtemp()}/ds", episodes=2, steps=30, camera_hw=(128, 128),
                                   tactile_hw=(120, 160), flows=False)
    td, meta = load_dataset(path)
    info = dataset_info(td, meta)
    if "profile" in argv:
        profile(name, td, info)
    variants = {"base": make_step(name, td, info, False), "fused": make_step(name, td, info, True),
                "fused_cl": make_step(name, td, info, True, channels_last=True)}
    if "compile" in argv:
        variants["fused_compile"] = make_step(name, td, info, True, compiled=True)
    for k, step in variants.items():  # warm-up (and compilation)
        t = time.perf_counter()
        step()
        step()
        print(k, "warm-up s", round(time.perf_counter() - t, 1), flush=True)
    ms = {k: [] for k in variants}
    for _ in range(8):
        for k, step in variants.items():
            t = time.perf_counter()
            step()
            ms[k].append((time.perf_counter() - t) * 1000)
    med = {k: statistics.median(v) for k, v in ms.items()}
    print("median ms", {k: round(v, 1) for k, v in med.items()})
    print("speed-up over base", {k: round(med["base"] / v, 3) for k, v in med.items()})


if __name__ == "__main__":
    main(sys.argv[1:])
