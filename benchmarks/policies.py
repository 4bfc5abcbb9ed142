"""Policy speed at the ``cpu`` preset on one thread: train step (batch of the preset) and one-env chunk latency.

Data: a synthetic dataset at the simulator's native resolutions (cameras 128×128, tactile 120×160),
so the in-model resize is part of the cost. Policies whose module is not importable are skipped.
Each train step is timed twice in every round: on today's speed paths (algorithms/common/fast.py) and
under ``plain()``, the paths they replaced; ``train_step_speedup`` is plain over fast, and
``loss_agreement`` compares the two paths' losses on one fixed batch (dropout off, same seed).
Goals: ViTacMotor's train step ≤ 1.3× TactileACT's; ≤ 30 ms per chunk on one core; ViTacMotor's and
DP's train steps ≥ 1.5× faster than the plain paths (issue 33).
"""
from __future__ import annotations

import contextlib
import copy
import os
import statistics
import tempfile
import time

import torch

from vitacbullet.algorithms import policy_class, policy_names
from vitacbullet.algorithms.common.fast import make_optimizer, plain
from vitacbullet.data.dataset import BatchSpec, ChunkSampler, dataset_info, load_dataset
from vitacbullet.data.synthetic import write_synthetic_dataset


# (label, policy, options); the *_no_magnitude rows give the cost of the touch magnitude features
# (algorithms/common/magnitude.py) against the same network without them
MAGNITUDE_PAIRS = {"vitacmotor": "vitacmotor_no_magnitude", "dp_tmc": "dp_tmc_no_magnitude"}


def _variants():
    out = [("act", "act", {}), ("act_t", "act_t", {}), ("tactile_act", "tactile_act", {}),
           ("vitacmotor", "vitacmotor", {}), ("vitacmotor_no_magnitude", "vitacmotor", {"touch_magnitude": False}),
           ("vitacmotor_concat", "vitacmotor", {"fusion": "concat"}),
           ("vitacmotor_cross_attn", "vitacmotor", {"fusion": "cross_attn"})]
    if "dp" in policy_names():
        out += [("dp", "dp", {}), ("dp_tmc", "dp", {"tactile_repr": "tmc"}),
                ("dp_tmc_no_magnitude", "dp", {"tactile_repr": "tmc", "touch_magnitude": False})]
    out += [(n, n, {}) for n in ("policy_consensus",) if n in policy_names()]
    return out


def run(quick: bool = False) -> dict:
    """Policies are built first and timed round-robin, so load drift on a shared machine hits all alike."""
    torch.set_num_threads(1)
    reps = 3 if quick else 10
    steps, predicts, agree, skipped = {}, {}, {}, []
    with tempfile.TemporaryDirectory() as tmp:
        path = write_synthetic_dataset(f"{tmp}/ds", episodes=2, steps=30, camera_hw=(128, 128),
                                       tactile_hw=(120, 160), flows=False)
        td, meta = load_dataset(path)
        info = dataset_info(td, meta)
        obs = td[:1].clone()
        for label, name, options in _variants():
            try:
                policy_class(name)
            except (ImportError, AttributeError):
                skipped.append(label)
                continue
            policy = build_policy(name, td, info, options)
            agree[label] = loss_agreement(policy, td)
            twin = copy.deepcopy(policy)  # the plain path trains its own copy: both start from equal weights
            steps[label] = _train_step(policy, td)
            steps[f"{label}/plain"] = _train_step(twin, td, plain_paths=True)
            if getattr(policy, "predict_chunk", None) is not None:
                predicts[label] = _predict(policy, obs)
        step_ms = {k: [] for k in steps}
        act_ms = {k: [] for k in predicts}
        for _ in range(reps + 1):  # the first round warms up and is dropped
            for k, fn in steps.items():
                step_ms[k].append(_time_ms(fn))
            for k, fn in predicts.items():
                act_ms[k].append(min(_time_ms(fn) for _ in range(2)))
    med = lambda d: {k: round(statistics.median(v[1:]), 1) for k, v in d.items()}
    fast = {k: v for k, v in step_ms.items() if not k.endswith("/plain")}
    out = {"train_step_ms": med(fast),
           "train_step_ms_plain": {k: v for k, v in med(step_ms).items() if k.endswith("/plain")},
           "act_latency_ms": med(act_ms)}
    # per-round ratios (the rows of a round ran back to back), warm-up round dropped
    ratio = lambda a, b: round(statistics.median(x / y for x, y in zip(step_ms[a][1:], step_ms[b][1:])), 3)
    out["train_step_ms_plain"] = {k.split("/")[0]: v for k, v in out["train_step_ms_plain"].items()}
    out["train_step_speedup"] = {k: ratio(f"{k}/plain", k) for k in fast}
    out["loss_agreement"] = agree
    if "vitacmotor" in steps and "tactile_act" in steps:
        out["vitacmotor_over_tactile_act_train_step"] = ratio("vitacmotor", "tactile_act")
    cost = {a: ratio(a, b) for a, b in MAGNITUDE_PAIRS.items() if a in steps and b in steps}
    if cost:
        out["touch_magnitude_train_step_ratio"] = cost
    if skipped:
        out["policies_skipped"] = skipped
    out.update(_breakdown_and_threads(td, info, reps))
    return out


BREAKDOWN = ("vitacmotor", "dp")


def _breakdown_and_threads(td, info, reps: int) -> dict:
    """Where the fast train step of ViTacMotor and DP goes (ms per phase, medians), and the whole step
    on 2 threads beside 1 (on a machine with 2 cores or more), timed round-robin."""
    phases, threads = {}, {}
    two = (os.cpu_count() or 1) >= 2
    for name in BREAKDOWN:
        if name not in policy_names():
            continue
        policy = build_policy(name, td, info)
        hp = policy.config["train"]
        sampler = batch_sampler(policy, td)
        opt = make_optimizer(policy.param_groups(), float(hp["lr"]), float(hp["weight_decay"]))
        policy.train()
        ms = {k: [] for k in ("sample", "forward", "backward", "clip", "optimizer")}
        whole = {1: [], 2: []}
        for r in range(reps + 1):
            for n_threads in ((1, 2) if two else (1,)):
                torch.set_num_threads(n_threads)
                t = [time.perf_counter()]
                batch = sampler.sample()
                t.append(time.perf_counter())
                loss = sum(v for k, v in policy.loss(batch).items() if k.startswith("loss_"))
                t.append(time.perf_counter())
                opt.zero_grad(set_to_none=True)
                loss.backward()
                t.append(time.perf_counter())
                torch.nn.utils.clip_grad_norm_(policy.parameters(), float(hp["grad_clip"]))
                t.append(time.perf_counter())
                opt.step()
                policy.on_step_end(1)
                t.append(time.perf_counter())
                if r:  # the first round warms up
                    whole[n_threads].append((t[-1] - t[0]) * 1e3)
                    if n_threads == 1:
                        for k, a, b in zip(ms, t, t[1:]):
                            ms[k].append((b - a) * 1e3)
        torch.set_num_threads(1)
        phases[name] = {k: round(statistics.median(v), 1) for k, v in ms.items()}
        if two:
            threads[name] = {"1_thread_ms": round(statistics.median(whole[1]), 1),
                             "2_threads_ms": round(statistics.median(whole[2]), 1),
                             "speedup": round(statistics.median(a / b for a, b in zip(whole[1], whole[2])), 3)}
    return {"train_step_breakdown_ms": phases, **({"train_step_threads": threads} if threads else {})}


def loss_agreement(policy, td) -> dict:
    """The loss of one fixed batch on the fast and the plain paths, dropout off (eval mode) and the same
    seed for the CVAE / diffusion noise: they differ only by the uint8 resize's rounding."""
    batch = batch_sampler(policy, td).sample()
    policy.eval()
    losses = []
    for plain_paths in (False, True):
        torch.manual_seed(1)
        with torch.no_grad(), (plain() if plain_paths else contextlib.nullcontext()):
            out = policy.loss(batch)
        losses.append(float(sum(v for k, v in out.items() if k.startswith("loss_"))))
    return {"fast": round(losses[0], 6), "plain": round(losses[1], 6),
            "relative_difference": round(abs(losses[0] - losses[1]) / max(abs(losses[1]), 1e-12), 8)}


def build_policy(name: str, td, info, options: dict | None = None):
    """A ``cpu``-preset policy ``name`` for dataset ``td`` (its ``info``), built from seed 0 and fitted."""
    torch.manual_seed(0)
    policy = policy_class(name).from_dataset(name, "cpu", info, options or {})
    policy.fit_stats(td)
    return policy


def batch_sampler(policy, td) -> ChunkSampler:
    """The training loop's batches of ``td`` for ``policy``, from a generator seeded 0."""
    return ChunkSampler(td, BatchSpec.from_config(policy.config), int(policy.config["train"]["batch_size"]),
                        torch.Generator().manual_seed(0))


def _time_ms(fn) -> float:
    t = time.perf_counter()
    fn()
    return (time.perf_counter() - t) * 1000


def _train_step(policy, td, plain_paths: bool = False):
    """One optimizer step of the training loop's kind (its optimizer, clipping and hook) on ``policy``;
    ``plain_paths``: everything, the optimizer included, on the paths algorithms/common/fast.py replaced."""
    hp = policy.config["train"]
    sampler = batch_sampler(policy, td)
    paths = plain if plain_paths else contextlib.nullcontext
    with paths():
        opt = make_optimizer(policy.param_groups(), float(hp["lr"]), float(hp["weight_decay"]))
    hook = getattr(policy, "on_step_end", None)

    def step():
        with paths():
            policy.train()
            out = policy.loss(sampler.sample())
            loss = sum(v for k, v in out.items() if k.startswith("loss_"))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), float(hp["grad_clip"]))
            opt.step()
            if hook is not None:
                hook(1)
    return step


def _predict(policy, obs):
    def predict():
        policy.eval()
        policy.predict_chunk(obs)
    return predict


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
