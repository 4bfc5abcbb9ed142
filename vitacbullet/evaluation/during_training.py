"""Closed-loop evaluation during training (``vitacbullet train --eval-every K --eval-episodes M``).

Validation loss is a poor guide to which checkpoint acts best. So every K optimizer steps, and at the
end, the training loop hands its policy to a ``TrainEval``. It rolls the policy out (eval mode, executor
reset) on M fixed episodes of the dataset's task, in the env layout of its data (``evaluate_policy``).
Episode k starts from ``episode_seed(TRAIN_EVAL_BASE + seed, k)``, apart from the demos' seeds and from
``vitacbullet eval``'s. It writes into the run directory:

    RUN/train_eval.json  {"settings": {...}, "every": K, "evaluations": [{step, success, mean_stage,
                         stages (rates + Wilson intervals), failures, final (means), seconds}, ...],
                         "best_step": N}  (rewritten atomically after each evaluation)
    RUN/train_eval.png   whole-task and per-stage success against training steps, with the validation
                         loss (RUN/logs/scalars/val/loss.csv) on a twin axis
    RUN/best/            the checkpoint of the best whole-task success (ties: the best mean of the other
                         stages' rates, then the later step), in the layout of vitacbullet/training/checkpoint.py:
                         ``load_policy(RUN/best)`` loads it; ``load_policy(RUN)`` is still the latest step

On ``--resume`` the entries are kept and the next evaluation is the next multiple of K past the last one.
An evaluation leaves the training untouched (RNG states, thread counts, train/eval mode): a run with it
ends on the same weights as without it.

Why here and not in vitacbullet/training/: evaluation reads checkpoints (training.checkpoint), so the
training loop takes a ``TrainEval`` as an argument instead of importing it; the packages stay acyclic.
"""
from __future__ import annotations

import contextlib
import os
import random
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from vitacbullet.errors import VitacError
from vitacbullet.evaluation.rollout import TRAIN_EVAL_BASE, evaluate_policy, summarize
from vitacbullet.io import read_json, write_json_atomic
from vitacbullet.tasks import failure_counts, task_class
from vitacbullet.training.checkpoint import save_checkpoint

WHOLE = "whole_task"


@contextlib.contextmanager
def untouched(policy):
    """Run a rollout without changing what the training sees next: the global RNGs (torch, CUDA, numpy,
    random), torch's and OpenCV's thread counts (the in-process eval env sets both to 1) and the
    policy's train/eval mode are restored afterwards."""
    torch_rng, np_rng, py_rng = torch.get_rng_state(), np.random.get_state(), random.getstate()
    cuda_rng = torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None
    threads, cv_threads, was_training = torch.get_num_threads(), cv2.getNumThreads(), policy.training
    try:
        yield
    finally:
        torch.set_rng_state(torch_rng)
        if cuda_rng is not None:
            torch.cuda.set_rng_state_all(cuda_rng)
        np.random.set_state(np_rng)
        random.setstate(py_rng)
        torch.set_num_threads(threads)
        cv2.setNumThreads(cv_threads)
        policy.train(was_training)


def rank(entry: dict) -> tuple:
    """The order that picks RUN/best: whole-task success, then the mean stage rate, then the later step."""
    return entry["success"], entry["mean_stage"], entry["step"]


class TrainEval:
    """Closed-loop evaluation every ``every`` optimizer steps on ``episodes`` fixed episodes (module docstring).

    ``max_steps``: shorter episodes than the task's own limit (quick checks); ``workers``: parallel envs
    (1 runs the env in the training process).
    """

    def __init__(self, every: int, episodes: int, seed: int = 0, max_steps: int | None = None, workers: int = 1):
        for what, v, low in (("eval_every", every, 1), ("eval_episodes", episodes, 1), ("eval_seed", seed, 0),
                             ("eval max_steps", 1 if max_steps is None else max_steps, 1), ("eval workers", workers, 1)):
            if not isinstance(v, int) or isinstance(v, bool) or v < low:
                raise VitacError(f"{what} must be a whole number >= {low}, got {v!r}")
        self.every, self.episodes, self.seed, self.max_steps, self.workers = every, episodes, seed, max_steps, workers
        self.entries, self.best_step, self.out, self.task, self.seconds = [], None, None, None, 0.0

    # ---- called by the training loop ------------------------------------------------------------
    def start(self, out, config: dict, resume: bool) -> None:
        """Check the task before any training; on ``resume`` take over the run's earlier evaluations."""
        task = config.get("task")
        if task is None:
            raise VitacError("the dataset records no task, so its policy cannot be rolled out during training; "
                             "drop --eval-every/--eval-episodes, or record the demos with `vitacbullet demos`")
        try:
            self.stages = task_class(task).stages
        except VitacError as e:
            raise VitacError(f"--eval-every: {e}; drop --eval-every/--eval-episodes to train without "
                             "rollouts") from None
        self.task, self.out = task, Path(out)
        f = self.json_path
        if resume and f.exists():
            old = read_json(f, "evaluations during training")
            if old.get("settings") != self.settings:
                raise VitacError(f"--resume: {f} was evaluated with {old.get('settings')}, not {self.settings}; "
                                 "pass the same --eval-episodes, or train into a new --out")
            self.entries, self.best_step = list(old["evaluations"]), old.get("best_step")
        elif not resume:
            # a run started afresh: what a killed run before its first checkpoint left is stale
            shutil.rmtree(self.out / "best", ignore_errors=True)
            for p in (f, self.png_path):
                p.unlink(missing_ok=True)

    def due(self, step: int, total: int) -> bool:
        last = self.entries[-1]["step"] if self.entries else 0
        return step > last and (step % self.every == 0 or step == total)

    def __call__(self, policy, step: int) -> dict:
        """Roll ``policy`` out now, record the entry, keep RUN/best, redraw the PNG; returns the entry."""
        t0 = time.perf_counter()
        with untouched(policy):
            policy.eval()
            records = evaluate_policy(policy, self.task, self.episodes, TRAIN_EVAL_BASE + self.seed,
                                      max_steps=self.max_steps, workers=self.workers, progress=False)
        stages = summarize(records, self.stages)
        parts = [v["success"] for s, v in stages.items() if s != WHOLE] or [stages[WHOLE]["success"]]
        finals = [r["final"] for r in records if r.get("final")]
        entry = {"step": int(step), "episodes": len(records), "success": stages[WHOLE]["success"],
                 "mean_stage": round(sum(parts) / len(parts), 6), "stages": stages,
                 "failures": failure_counts(records),
                 "final": {k: round(float(np.mean([f[k] for f in finals if k in f])), 6)
                           for k in sorted(set().union(*finals))} if finals else {},
                 "seconds": round(time.perf_counter() - t0, 3)}
        best = next((e for e in self.entries if e["step"] == self.best_step), None)
        if best is None or rank(entry) >= rank(best):
            # written before train_eval.json names it, so best_step never points at a missing checkpoint
            save_checkpoint(self.out / "best", policy, int(step), None, keep_last=1)
            self.best_step = int(step)
        self.entries.append(entry)
        self.seconds += entry["seconds"]
        write_json_atomic(self.json_path, {"settings": self.settings, "every": self.every,
                                           "evaluations": self.entries, "best_step": self.best_step})
        self.draw()
        return entry

    def summary(self) -> dict:
        last = self.entries[-1] if self.entries else {}
        best = next((e for e in self.entries if e["step"] == self.best_step), {})
        return {"train_eval": str(self.json_path), "train_eval_plot": str(self.png_path),
                "best_step": self.best_step, "best": str(self.out / "best") if best else None,
                "best_success": best.get("success"), "eval_success": last.get("success"),
                "eval_seconds": round(self.seconds, 3)}

    # ---- files ----------------------------------------------------------------------------------
    @property
    def settings(self) -> dict:
        return {"task": self.task, "episodes": self.episodes, "seed": self.seed, "seed_base": TRAIN_EVAL_BASE,
                "max_steps": self.max_steps}

    @property
    def json_path(self) -> Path:
        return self.out / "train_eval.json"

    @property
    def png_path(self) -> Path:
        return self.out / "train_eval.png"

    def draw(self) -> Path:
        """RUN/train_eval.png: success rates against steps, the validation loss on a twin axis if logged."""
        fig = Figure(figsize=(7, 4), dpi=100)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        steps = [e["step"] for e in self.entries]
        for s in self.stages:
            ax.plot(steps, [e["stages"][s]["success"] for e in self.entries], marker="o",
                    lw=2.5 if s == WHOLE else 1.2, ls="-" if s == WHOLE else "--", label=s)
        if self.best_step is not None:
            ax.axvline(self.best_step, color="0.6", lw=0.8, ls=":", label=f"best (step {self.best_step})")
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel("optimizer step")
        ax.set_ylabel(f"success over {self.episodes} episodes")
        ax.set_title(f"{self.task}: closed-loop success during training")
        val = _logged(self.out / "logs" / "scalars" / "val" / "loss.csv")
        if val:
            ax2 = ax.twinx()
            ax2.plot(*zip(*val), color="k", alpha=0.5, lw=1, marker="x", label="validation loss")
            ax2.set_ylabel("validation loss")
            ax2.legend(loc="upper right", fontsize=7)
        ax.legend(loc="upper left", fontsize=7)
        fig.tight_layout()
        tmp = self.png_path.with_name(f".{self.png_path.name}.{os.getpid()}.png")
        fig.savefig(tmp, format="png")
        os.replace(tmp, self.png_path)
        return self.png_path


def _logged(csv: Path) -> list:
    """(step, value) rows of a scalar the training loop logged (torchrl CSVLogger: "step,value" lines)."""
    if not csv.exists():
        return []
    rows = {}
    for line in csv.read_text().splitlines():
        try:
            step, value = line.split(",")
            rows[int(step)] = float(value)  # a resumed run may log a step twice: keep the last
        except ValueError:
            continue
    return sorted(rows.items())
