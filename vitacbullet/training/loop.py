"""The one training loop for every policy (ACT family, Diffusion Policy, Policy Consensus).

It trains any registered policy through the ``Policy`` contract (algorithms/common/base.py):
``Cls.from_dataset`` (a new run) or ``Cls.from_config`` + the saved weights (``--resume``), then
``fit_stats`` once on the TRAINING split, ``loss`` (its ``loss_*`` entries summed), ``param_groups``
for AdamW and ``on_step_end`` after every step. ``policy.config["train"]`` holds the hyperparameters
(the loop's TRAIN_PRESETS, the family's preset entries, then the user's options); batches come from the
``ChunkSampler`` with the config's ``chunk_size``, ``action_offset`` and ``obs_horizon``.

Run directory (``--out``): ``checkpoints/step_<N>/{model.safetensors, config.json, train_state.pt}`` and
``checkpoints/latest.json`` (see vitacbullet/training/checkpoint.py; ``load_policy(out)`` follows latest.json),
``logs/scalars/{train,val}/*.csv`` (torchrl CSVLogger; tensorboard too when installed), ``train_summary.json``,
and with an ``evaluator`` (closed-loop rollouts every K steps, vitacbullet/evaluation/during_training.py)
``train_eval.json``, ``train_eval.png`` and ``best/``, the checkpoint that acted best.
config.json = ``policy.config`` + {"checkpoint": {step, format_version, versions}} and, set by this loop,
``data`` (path, episodes, train/val frames) and ``seed``; ``fit_stats``'s summary goes in ``normalization``.

Randomness: the global torch RNG (seeded once with ``seed``; used by init, dropout, CVAE noise, diffusion
noise) and the replay buffer's own ``torch.Generator`` are both saved in train_state.pt, so ``--resume``
continues bit-exactly. Use ``torch.*`` random draws inside policies, or seed another generator from one
(as the CPU ``Dropout`` of algorithms/common/fast.py seeds NumPy's PCG64).
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.record import CSVLogger
from tqdm import tqdm

from vitacbullet.algorithms.common.base import policy_class
from vitacbullet.algorithms.common.fast import make_optimizer
from vitacbullet.algorithms.common.train_presets import PRESETS
from vitacbullet.data.dataset import (BatchSpec, ChunkSampler, dataset_info, fixed_batches, load_dataset,
                                      split_by_episode)
from vitacbullet.errors import VitacError, check_choice
from vitacbullet.io import holds_dir, read_json, write_json_atomic
from vitacbullet.tactile.config import check_sensor_revision
from vitacbullet.tasks import check_task_revision
from vitacbullet.training import checkpoint as ckpt
from vitacbullet.training.devices import autocast, check_amp
from vitacbullet.training.distributed import Group


# the steps a budgeted run times (inside the warm-up, clipped to it): after the first ones' allocations
BUDGET_PROBE = (5, 30)


def probe_clock(device) -> tuple:
    """(name, clock) the budget probe times steps with. On the CPU with one torch thread every step runs on
    this thread, so its CPU time is the step's cost whatever else the machine runs (a wall clock beside
    another job measured 1.5-25x slower steps, and the cell trained that much less); elsewhere the wall."""
    if str(device) == "cpu" and torch.get_num_threads() == 1:
        return "thread", time.thread_time
    return "wall", time.perf_counter


def cosine_with_warmup(warmup: int, total: int, floor: float = 0.0):
    def f(step: int) -> float:
        if step < warmup:
            return (step + 1) / max(1, warmup)
        p = min(1.0, (step - warmup) / max(1, total - warmup))
        return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * p))
    return f


def _sum_losses(out: TensorDict) -> torch.Tensor:
    terms = [v for k, v in out.items() if isinstance(k, str) and k.startswith("loss_")]
    if not terms:
        raise RuntimeError("policy.loss() returned no 'loss_*' entry")
    return sum(terms)


@torch.no_grad()
def validate(policy, val_td, spec, batch_size: int, max_batches: int, device) -> dict:
    was = policy.training
    policy.eval()
    sums, n = {}, 0
    for b in fixed_batches(val_td, spec, batch_size, max_batches):
        out = policy.loss(b.to(device))
        w = b.batch_size[0]
        for k, v in out.items():
            sums[k] = sums.get(k, 0.0) + float(v) * w
        sums["loss"] = sums.get("loss", 0.0) + float(_sum_losses(out)) * w
        n += w
    policy.train(was)
    return {k: v / max(1, n) for k, v in sums.items()}


@holds_dir("out", "a training")
def train(policy: str, data, out, preset: str = "cpu", steps: int | None = None, resume: bool = False,
          options: dict | None = None, seed: int = 0, device: str = "cpu", progress: bool = True,
          stop_after: int | None = None, val_fraction: float = 0.1, position: int | None = None,
          evaluator=None, budget_s: float | None = None, amp: str = "none") -> dict:
    """Train ``policy`` on dataset ``data`` into run directory ``out``; returns a summary dict.

    ``budget_s`` (a new run without ``steps``): train for about this many seconds of optimizer steps. The
    loop times steps ``BUDGET_PROBE`` of the run itself (``probe_clock``), inside the learning-rate warm-up (whose
    schedule does not depend on the total), then sets the total to ``budget_s / step_seconds``, rounded to 10. So the
    weights equal those of a ``steps=<that total>`` run, and the total and the measured step time are kept
    in the config (``train.budget``) and the summary; a resumed run keeps its total.

    ``evaluator``: a ``TrainEval(every, episodes, ...)`` (vitacbullet/evaluation/during_training.py), called
    with the policy every ``every`` steps and at the end to score it in closed loop; it leaves the
    training's RNG untouched, so the weights are those of the same run without it. It is passed in, not
    built here, because evaluation imports training's checkpoints (no cycle between the packages).

    ``position``: the progress bar's line (the benchmark's parallel jobs each draw on their own).

    ``amp``: ``"bf16"`` runs the loss under bf16 autocast (devices.py); kept in the config (``train.amp``).
    Under torchrun (``WORLD_SIZE`` > 1) the run is data-parallel over the processes (distributed.py).

    ``stop_after``: stop (with a checkpoint) after this many total steps, as if the job were killed
    there; a later ``resume=True`` call finishes the run (used by the bit-exact resume test).
    """
    check_choice("preset", preset, PRESETS)
    check_amp(amp)
    if budget_s is not None and (steps is not None or not budget_s > 0):
        raise VitacError("a training budget needs no --steps and a positive number of seconds")
    out = Path(out)
    options = dict(options or {})
    if ckpt.has_checkpoint(out) and not resume:
        raise VitacError(f"{out} already holds a checkpoint; pass --resume to continue it, or choose a new --out")
    if resume and not ckpt.has_checkpoint(out):
        raise VitacError(f"--resume: {out} holds no checkpoint to resume; drop --resume to start a new run")
    td, meta = load_dataset(data)
    check_task_revision(meta.get("task"), meta.get("task_revision", 1), f"dataset {data}", "record the demos again")
    check_sensor_revision(meta.get("sensor_revision"), f"dataset {data}", "record the demos again")
    info = dataset_info(td, meta)
    train_td, val_td = split_by_episode(td, val_fraction)

    torch.manual_seed(seed)
    cls = policy_class(policy)
    if resume:
        step_dir = ckpt.resolve_checkpoint(out)
        saved = ckpt.read_config(step_dir)
        saved_amp = saved.get("train", {}).get("amp", "none")
        for k, have, want in (("policy", saved.get("policy"), policy), ("preset", saved.get("preset"), preset),
                              ("options", saved.get("options"), options), ("amp", saved_amp, amp)):
            if have != want:
                raise VitacError(f"--resume: {out} was trained with {k}={have!r}, not {want!r}; "
                                 "pass the same arguments, or train into a new --out")
        model = cls.from_config(saved)
        model.load_state_dict(ckpt.load_weights(step_dir), strict=True)
        model.config.update({k: v for k, v in saved.items() if k != "checkpoint"})
        state = ckpt.load_train_state(step_dir)
    else:
        model = cls.from_dataset(policy, preset, info, options)
        model.config["data"] = {"path": str(Path(data).resolve()), "episodes": info["episodes"],
                                "train_frames": train_td.batch_size[0],
                                "val_frames": 0 if val_td is None else val_td.batch_size[0],
                                "resolutions": meta.get("resolutions"),  # evaluation makes its env with these
                                "task_revision": meta.get("task_revision", 1),
                                "sensor_revision": meta.get("sensor_revision")}  # None: not recorded
        model.config["seed"] = seed
        model.config["train"]["amp"] = amp
        model.fit_stats(train_td)
        state = None
    group = Group(device)
    device = group.device
    model.to(device)
    if group.world > 1:
        model.config["train"]["ddp"] = group.record()
        torch.manual_seed(seed + 7919 * group.rank)  # the ranks' own dropout and CVAE noise (rank 0: seed's)
    forward = group.wrap(model, _sum_losses)
    main = group.main
    evaluator = evaluator if main else None
    progress = progress and main
    if evaluator is not None:
        evaluator.start(out, model.config, resume)  # before any step: a dataset without a task fails here
    hp = model.config["train"]
    total = int(steps if steps is not None else (state["total_steps"] if state else hp["steps"]))
    probe = None  # (first, end) steps timed to set the total from budget_s
    if budget_s is not None and state is None:
        end_p = max(1, min(BUDGET_PROBE[1], int(hp["warmup_steps"])))
        probe = (min(BUDGET_PROBE[0], end_p - 1), end_p)
    model.config["train"]["steps"] = total
    spec = BatchSpec.from_config(model.config)
    gen = torch.Generator().manual_seed(seed + 1)
    group.shard_size(int(hp["batch_size"]))
    sampler = ChunkSampler(train_td, spec, int(hp["batch_size"]), gen)
    opt = make_optimizer(model.param_groups(), float(hp["lr"]), float(hp["weight_decay"]))
    sched = torch.optim.lr_scheduler.LambdaLR(opt, cosine_with_warmup(int(hp["warmup_steps"]), total))
    start = 0
    if state is not None:
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        ranks = state.get("rng_torch_ranks")
        torch.set_rng_state(ranks[group.rank] if ranks and len(ranks) == group.world else state["rng_torch"])
        gen.set_state(state["rng_sampler"])
        if "rng_cuda" in state and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["rng_cuda"])
        start = int(state["step"])
        if int(state["total_steps"]) != total:
            print(f"note: resuming a {state['total_steps']}-step schedule as a {total}-step one (not bit-exact)")

    # wall time of earlier invocations, kept in every checkpoint: a run killed before it wrote its
    # summary still counts the time up to its last checkpoint when resumed
    earlier = read_json(out / "train_summary.json", "training summary") if (out / "train_summary.json").exists() else {}
    prior = 0.0
    if state is not None:
        prior = float(state.get("seconds_elapsed", earlier.get("seconds_total", earlier.get("seconds", 0.0))))

    def save(step):
        ranks = group.gather(torch.get_rng_state())  # every rank calls it: a collective
        if not main:
            return None
        ts = {"step": step, "total_steps": total, "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
              "rng_torch": torch.get_rng_state(), "rng_sampler": gen.get_state(),
              "seconds_elapsed": prior + time.perf_counter() - t0}
        if group.world > 1:
            ts["rng_torch_ranks"] = ranks
        if torch.cuda.is_available():
            ts["rng_cuda"] = torch.cuda.get_rng_state_all()
        return ckpt.save_checkpoint(out, model, step, ts, keep_last=int(hp.get("keep_last", 2)))

    logger = _make_logger(out) if main else None
    end = total if stop_after is None else min(total, int(stop_after))
    bar = tqdm(initial=start, total=end, desc=f"train {policy}", disable=not progress, dynamic_ncols=True,
               position=position)
    model.train()
    last, t0, val = {}, time.perf_counter(), None
    t_probe, step = t0, start - 1
    while step + 1 < end:
        step += 1
        batch = group.shard(sampler.sample()).to(device)
        with autocast(device, amp):
            loss, out_td = forward(batch)
        mean_loss = group.mean(loss)
        if not torch.isfinite(mean_loss):
            raise VitacError(f"training loss became {float(mean_loss)} at step {step}; lower the learning rate "
                             "(--set lr=...) or check the dataset for NaN values")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        # grad_clip <= 0 means "no clipping" (clip_grad_norm_ with 0 would zero every gradient)
        clip = float(hp["grad_clip"]) if float(hp["grad_clip"]) > 0 else float("inf")
        gnorm = torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
        opt.step()
        sched.step()
        model.on_step_end(step + 1)
        done = step + 1
        if probe is not None and done == probe[0]:
            clock_name, clock = probe_clock(device)
            t_probe = clock()
        if probe is not None and done == probe[1]:
            per_step = group.max((clock() - t_probe) / (probe[1] - probe[0]))  # one total for all ranks
            total = max(probe[1], int(round(budget_s / per_step / 10.0)) * 10)
            end = total if stop_after is None else min(total, int(stop_after))
            sched.lr_lambdas[0] = cosine_with_warmup(int(hp["warmup_steps"]), total)
            model.config["train"].update(steps=total, budget={"seconds": float(budget_s), "step_seconds":
                                                              round(per_step, 4), "probe_steps": list(probe),
                                                              "probe_clock": clock_name})
            bar.total = end
            bar.refresh()
            probe = None
        if main and (done % int(hp["log_every"]) == 0 or done == end):
            last = {k: float(v.detach()) for k, v in out_td.items()}  # rank 0's shard; "loss": all ranks'
            last.update(loss=float(mean_loss), grad_norm=float(gnorm), lr=sched.get_last_lr()[0])
            for k, v in last.items():
                logger.log_scalar(f"train/{k}", v, step=done)
            bar.set_postfix(loss=f"{last['loss']:.4f}")
        if main and val_td is not None and (done % int(hp["val_every"]) == 0 or done == total):
            val = validate(model, val_td, spec, int(hp["batch_size"]), int(hp["val_batches"]), device)
            for k, v in val.items():
                logger.log_scalar(f"val/{k}", v, step=done)
        if evaluator is not None and evaluator.due(done, total):
            evaluator(model, done)
        if done % int(hp["save_every"]) == 0 or done == end:
            save(done)
        bar.update(1)
    bar.close()
    if start >= end and not ckpt.has_checkpoint(out):
        save(end)
    spread = group.weight_spread(model)
    del forward  # DDP's reducer before its process group: the other order hangs in gloo's teardown
    group.close()
    if not main:
        return {}
    if evaluator is not None and end == total and evaluator.due(total, total):
        evaluator(model, total)  # the last one, where a run killed after its last checkpoint missed it
    seconds = time.perf_counter() - t0
    evals = evaluator.summary() if evaluator is not None else {}
    if start >= end and earlier.get("steps_done") == end:
        if evals:
            earlier = {**earlier, **evals}
            write_json_atomic(out / "train_summary.json", earlier)
        return earlier  # a finished run resumed again: nothing trained, keep its record (and its times)
    summary = {"policy": policy, "preset": preset, "options": options, "steps_done": max(start, end),
               "total_steps": total, **({"budget": hp["budget"]} if "budget" in hp else {}),
               "train": last or earlier.get("train"), "val": val or earlier.get("val"),
               "seconds": seconds,
               # wall time over every invocation of this run (a killed and resumed run adds up)
               "seconds_total": seconds + prior,
               "checkpoint": str(ckpt.resolve_checkpoint(out)), **evals,
               **({"ddp": {**group.record(), "weight_spread": spread}} if group.world > 1 else {})}
    write_json_atomic(out / "train_summary.json", summary)
    return summary


def _make_logger(out: Path):
    try:  # tensorboard if installed, else CSV (always available)
        import tensorboard  # noqa: F401
        from torchrl.record import TensorboardLogger
        return _Both(CSVLogger(exp_name="logs", log_dir=str(out)), TensorboardLogger(exp_name="tb", log_dir=str(out)))
    except ImportError:
        return CSVLogger(exp_name="logs", log_dir=str(out))


class _Both:
    def __init__(self, *loggers):
        self.loggers = loggers

    def log_scalar(self, name, value, step=None):
        for lg in self.loggers:
            lg.log_scalar(name, value, step=step)
