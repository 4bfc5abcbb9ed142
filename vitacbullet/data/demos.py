"""Recording expert demonstrations through torchrl collectors into the dataset contract (docs/dataset.md).

Layout while recording (everything written atomically, so a kill loses only episodes in flight):

    DIR/run.json                 the recording's settings; --resume refuses a mismatch
    DIR/attempts/000012.json     one per finished attempt: seed, success, steps, failure
    DIR/episodes/000012/         one memmap TensorDict per *successful* attempt (tmp dir + rename)

When the first N successful attempts (in attempt order) are all known, they are concatenated into
``DIR/data`` (memmap, batch [frames]) with ``episode``/``step`` indices, ``DIR/meta.json`` is written,
and the per-episode folders are removed. Attempt k is seeded by ``episode_seed(seed, k)``, so the
data is byte-identical for a seed whatever the worker count and however often the run was resumed.
"""
from __future__ import annotations

import functools
import os
import platform
import shutil
import time
from pathlib import Path

import cv2
import gymnasium
import numpy as np
import tensordict
import torch
import torchrl
from tensordict import TensorDict
from torchrl.collectors import Collector
from tqdm import tqdm

from vitacbullet import __version__
from vitacbullet.backends import check_backend, pool_for, run_all
from vitacbullet.data.dataset import load_memmap
from vitacbullet.envs.expert import ExpertPolicy
from vitacbullet.envs.torchrl_env import VitacTorchEnv, episode_seed
from vitacbullet.errors import VitacError
from vitacbullet.io import exclusive_dir, read_json, write_json_atomic
from vitacbullet.schema import CAMERA_HW, TACTILE_HW
from vitacbullet.tactile.config import SENSOR_REVISION
from vitacbullet.tasks import failure_counts, failure_names, task_class
from vitacbullet.tmc import tmc_episode


def default_episodes(task: str) -> int:
    """Demos recorded when no count is given: the task's ``default_demos`` (the paper's Table 1 counts)."""
    return task_class(task).default_demos


# privileged entries kept in the dataset (small; for analysis, never a policy input)
KEEP_PRIVILEGED_MAX = 16


def make_demo_env(task: str, schedule: dict, env_kwargs: dict):
    """Module-level so collectors can pickle it for worker processes."""
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    return VitacTorchEnv(task, expert=True, attempt_schedule=schedule,
                         after_success=task_class(task).demo_after_success, **env_kwargs)


def frame_bytes(env_kwargs: dict, flows: bool) -> int:
    h, w = env_kwargs.get("camera_hw", CAMERA_HW)
    th, tw = env_kwargs.get("tactile_hw", TACTILE_HW)
    per_pad = th * tw * 3 + th * tw * 4 + (th * tw * 2 * 4 * 2 if flows else 0)
    return 2 * h * w * 3 + 2 * per_pad + 4 * (14 + 7) + 64


class DemoRecorder:
    def __init__(self, task: str, episodes: int, out, seed: int = 0, workers: int = 1, resume: bool = False,
                 flows: bool = False, env_kwargs: dict | None = None, max_attempt_factor: float = 3.0,
                 progress: bool = True, backend: str = "local", address: str | None = None):
        task_class(task)  # an unknown name is a clear error naming the choices
        self.backend, self.address = check_backend(backend), address  # not in settings: the data is the same
        if episodes < 1:
            raise VitacError(f"--episodes must be at least 1 (got {episodes})")
        if workers < 1:
            raise VitacError(f"--workers must be at least 1 (got {workers})")
        self.task, self.n, self.out, self.seed = task, int(episodes), Path(out), int(seed)
        self.workers, self.flows, self.progress = int(workers), bool(flows), progress
        self.env_kwargs = dict(env_kwargs or {})
        if "action_noise" not in self.env_kwargs and task_class(task).demo_action_noise > 0:
            self.env_kwargs["action_noise"] = task_class(task).demo_action_noise  # corrective data by default
        self.max_attempts = int(max_attempt_factor * episodes + 10)
        self.settings = {"task": task, "episodes": self.n, "seed": self.seed, "flows": self.flows,
                         "env_kwargs": {k: list(v) if isinstance(v, tuple) else v for k, v in self.env_kwargs.items()}}
        self._prepare(resume)

    # ------------------------------------------------------------------ bookkeeping
    def _prepare(self, resume: bool) -> None:
        out = self.out
        if (out / "meta.json").exists() and (out / "data").exists():
            if resume:
                self.complete = True
                return
            raise VitacError(f"{out} already holds a finished dataset; choose a new --out")
        self.complete = False
        if out.exists() and any(out.iterdir()) and not resume:
            raise VitacError(f"{out} exists and is not empty; pass --resume to continue that recording "
                             "or choose a new --out")
        if resume and (out / "run.json").exists():
            old = read_json(out / "run.json", "recording settings")
            if old != self.settings:
                raise VitacError(f"--resume: {out / 'run.json'} was recorded with {old}, not {self.settings}; "
                                 "rerun with the same arguments or choose a new --out")
        (out / "attempts").mkdir(parents=True, exist_ok=True)
        (out / "episodes").mkdir(parents=True, exist_ok=True)
        write_json_atomic(out / "run.json", self.settings)
        for tmp in (out / "episodes").glob(".tmp-*"):  # debris of a kill mid-write
            shutil.rmtree(tmp, ignore_errors=True)

    def finished(self) -> dict:
        res = {}
        for f in sorted((self.out / "attempts").glob("*.json")):
            r = read_json(f, "attempt record")
            if r.get("success") and not (self.out / "episodes" / f"{r['attempt']:06d}").exists():
                continue  # record without its episode (should not happen): redo the attempt
            res[int(r["attempt"])] = r
        return res

    def _enough(self, done: dict):
        """The attempt indices of the first N successes, once every attempt before them is finished."""
        kept, k = [], 0
        while k in done:
            if done[k]["success"]:
                kept.append(k)
                if len(kept) == self.n:
                    return kept
            k += 1
        return None

    # ------------------------------------------------------------------ recording
    def run(self) -> dict:
        if self.complete:
            return read_json(self.out / "meta.json", "dataset metadata")
        with exclusive_dir(self.out, "a demo recording"):
            done = self.finished()
            if self._enough(done) is None:
                self._collect(done)
                done = self.finished()
            kept = self._enough(done)
            return self._consolidate(kept, done)

    def _collect(self, done: dict) -> None:
        est_steps = _max_steps(self.task)
        fb = frame_bytes(self.env_kwargs, self.flows)
        print(f"recording {self.n} {self.task} episodes to {self.out}: expected size on disk about "
              f"{self.n * 0.8 * est_steps * fb / 2**30:.2f} GiB (at most {self.n * est_steps * fb / 2**30:.2f} GiB; "
              f"{fb / 2**20:.2f} MiB per frame)", flush=True)
        successes = sum(1 for r in done.values() if r["success"])
        bar = tqdm(total=self.n, initial=min(successes, self.n), desc=f"demos {self.task}", unit="ep",
                   disable=not self.progress)
        pool = pool_for(self.backend, self.workers, self.address)
        if pool is not None:
            return self._collect_pool(pool, done, successes, bar)
        collector = Collector(functools.partial(make_demo_env, self.task, {"seed": self.seed, "first": 0,
                                                                          "stride": 1, "skip": sorted(done)},
                                                self.env_kwargs),
                              ExpertPolicy(), frames_per_batch=64, total_frames=-1,
                              auto_register_policy_transforms=False)
        buf: list = []
        try:
            for batch in collector:
                for ep in self._episodes_from(batch, buf):
                    r = self._write_attempt(ep)
                    done[r["attempt"]] = r
                    successes += r["success"]
                    bar.n = min(successes, self.n)
                    bar.set_postfix(attempted=len(done), success_rate=f"{successes / len(done):.2f}")
                    bar.refresh()
                if self._enough(done) is not None:
                    break
                if len(done) >= self.max_attempts:
                    raise VitacError(f"the {self.task} expert succeeded in only {successes} of {len(done)} "
                                     f"attempts; stopping (finished attempts are kept; --resume continues)")
        finally:
            collector.shutdown()
            bar.close()

    def _collect_pool(self, pool, done: dict, successes: int, bar) -> None:
        """The attempts as tasks of ``pool`` (vitacbullet/backends.py), ``workers`` at a time, in attempt order."""
        state = {"successes": successes}

        def on_result(job, r):
            done[r["attempt"]] = r
            state["successes"] += r["success"]
            bar.n = min(state["successes"], self.n)
            bar.set_postfix(attempted=len(done), success_rate=f"{state['successes'] / len(done):.2f}")
            bar.refresh()
            return self._enough(done) is not None

        jobs = [(self.task, self.seed, self.env_kwargs, self.flows, str(self.out), k)
                for k in range(self.max_attempts) if k not in done]
        try:
            run_all(pool, record_attempt, jobs, on_result, limit=self.workers)
        finally:
            bar.close()
        if self._enough(done) is None:
            raise VitacError(f"the {self.task} expert succeeded in only {state['successes']} of {len(done)} "
                             f"attempts; stopping (finished attempts are kept; --resume continues)")

    @staticmethod
    def _episodes_from(frames: TensorDict, buf: list):
        """Cut a worker's contiguous frames into finished episodes; unfinished tails wait in ``buf``."""
        done = frames["next", "done"].reshape(-1)
        start = 0
        for t in torch.nonzero(done).flatten().tolist():
            buf.append(frames[start:t + 1])
            yield torch.cat(buf, 0)
            buf.clear()
            start = t + 1
        if start < frames.shape[0]:
            buf.append(frames[start:])

    def _write_attempt(self, ep: TensorDict) -> dict:
        return write_attempt(self.out, self.task, self.seed, self.flows, ep)

    def _consolidate(self, kept: list, done: dict) -> dict:
        # Streamed episode by episode into a preallocated memmap: with flows the whiteboard's 50 demos
        # are ~16 GB, and reading them all into RAM to torch.cat them was killed for memory on a
        # 24 GB machine (fixed in commit c6c47ac).
        eps = [load_memmap(self.out / "episodes" / f"{k:06d}", "recorded episode",
                           "delete that folder and rerun with --resume to record it again") for k in kept]
        proto = eps[0][:1].clone()
        proto["episode"] = torch.zeros(1, dtype=torch.int64)
        tmp = self.out / ".tmp-data"
        shutil.rmtree(tmp, ignore_errors=True)
        data = proto.expand(sum(ep.shape[0] for ep in eps)).memmap_like(tmp)
        start = 0
        for i, ep in enumerate(eps):
            n = ep.shape[0]
            data[start:start + n].update_(ep)
            data["episode"][start:start + n] = i
            start += n
        del eps
        shutil.rmtree(self.out / "data", ignore_errors=True)
        os.replace(tmp, self.out / "data")
        attempted = max(kept) + 1  # attempts considered: everything up to the last kept one
        considered = [done[k] for k in range(attempted)]
        meta = self._meta(data, kept, considered)
        write_json_atomic(self.out / "meta.json", meta)
        shutil.rmtree(self.out / "episodes", ignore_errors=True)
        return meta

    def _meta(self, data, kept, considered) -> dict:
        import pybullet  # noqa: F401


        succ = sum(r["success"] for r in considered)
        fails = failure_counts(r for r in considered if not r["success"])
        return {
            "task": self.task, "task_revision": task_class(self.task).revision,
            "episodes": len(kept), "frames": int(data.shape[0]), "seed": self.seed,
            # "sensor" is the sensor kind's name (schema.SENSOR_KINDS; the key predates the word "kind"),
            # "sensor_revision" the version of the sensor model that rendered it (check_sensor_revision)
            "sensor": self.env_kwargs.get("sensor") or _task_sensor(self.task), "sensor_revision": SENSOR_REVISION,
            "resolutions": {"camera": list(self.env_kwargs.get("camera_hw", CAMERA_HW)),
                            "tactile": list(self.env_kwargs.get("tactile_hw", TACTILE_HW))},
            "control_hz": self.env_kwargs.get("control_hz", 20.0),
            "physics_hz": self.env_kwargs.get("physics_hz", 240.0),
            "proprio_dim": int(data["proprio"].shape[-1]), "action_dim": int(data["action"].shape[-1]),
            "obs_keys": sorted("/".join(k) if isinstance(k, tuple) else k
                               for k in data.keys(True, True) if not (isinstance(k, tuple) and k[0] in
                                                                       ("privileged", "stage"))
                               and k not in ("action", "action_valid", "episode", "step")),
            "flows": self.flows,
            "action_noise": self.env_kwargs.get("action_noise", 0.0),  # DART noise on executed actions (rad)
            "expert_options": self.env_kwargs.get("expert_options", {}),  # the task expert's own settings
            "after_success": task_class(self.task).demo_after_success,  # control steps kept past success
            "expert_success_rate": succ / len(considered), "attempted": len(considered),
            "kept": len(kept), "kept_attempts": kept, "failures": fails,
            "episode_lengths": [int((data["episode"] == i).sum()) for i in range(len(kept))],
            "versions": {"vitacbullet": __version__, "torch": torch.__version__, "torchrl": torchrl.__version__,
                         "tensordict": tensordict.__version__, "gymnasium": gymnasium.__version__,
                         "opencv": cv2.__version__, "numpy": np.__version__, "python": platform.python_version()},
            "recorded": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }


def write_attempt(out, task: str, seed: int, flows: bool, ep: TensorDict) -> dict:
    """Write one finished attempt ``ep`` into recording folder ``out``: its record, and for a success its
    episode (tmp dir + rename)."""
    out = Path(out)
    attempt = int(ep["privileged", "attempt"][0])
    last = ep[-1]["next"]
    success = bool(last["success"])
    failures = failure_names(task)
    rec = {"attempt": attempt, "seed": _episode_seed(seed, attempt), "success": success,
           "steps": int(ep.shape[0]), "failure": failures[int(last["failure"])]}
    if success:
        frames = TensorDict({}, batch_size=[ep.shape[0]])
        for k in ("pixels", "tactile"):
            frames[k] = ep[k].clone()
        frames["proprio"] = ep["proprio"].clone()
        frames["action"] = ep["action"].clone()
        frames["action_valid"] = ep["privileged", "expert_action_valid"].clone()  # a label to imitate
        frames["step"] = torch.arange(ep.shape[0], dtype=torch.int64)
        for pad in ep["tactile"].keys():
            res = tmc_episode(ep["tactile", pad].numpy(), flows=flows)
            frames["tmc", pad] = torch.from_numpy(res.tmc)
            if flows:
                frames["flow", pad, "cumulative"] = torch.from_numpy(res.cumulative)
                frames["flow", pad, "transient"] = torch.from_numpy(res.transient)
        # stage flags reached after each action, and small ground truth for analysis
        frames["stage"] = ep["next", "stage"].clone()
        priv = ep["next", "privileged"]
        frames["privileged"] = priv.select(*[k for k in priv.keys() if not k.startswith("expert_action")
                                             and priv[k][0].numel() <= KEEP_PRIVILEGED_MAX]).clone()
        final = out / "episodes" / f"{attempt:06d}"
        tmp = out / "episodes" / f".tmp-{attempt:06d}-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        frames.memmap_(tmp)
        shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
    write_json_atomic(out / "attempts" / f"{attempt:06d}.json", rec)
    return rec


def record_attempt(task: str, seed: int, env_kwargs: dict, flows: bool, out: str, attempt: int) -> dict:
    """Record attempt ``attempt`` alone, in a fresh env (a Ray task of ``demos --backend ray``): the same
    episode as the local collectors record for it, seeded by ``episode_seed(seed, attempt)``."""
    env = functools.partial(make_demo_env, task, {"seed": seed, "first": attempt, "stride": 1, "skip": []}, env_kwargs)
    collector = Collector(env, ExpertPolicy(), frames_per_batch=64, total_frames=-1,
                          auto_register_policy_transforms=False)
    buf: list = []
    try:
        for batch in collector:
            for ep in DemoRecorder._episodes_from(batch, buf):
                return write_attempt(out, task, seed, flows, ep)
    finally:
        collector.shutdown()
    raise VitacError(f"attempt {attempt} of {task} ended without an episode")  # pragma: no cover


def _episode_seed(seed, attempt):
    return episode_seed(seed, attempt)


def _max_steps(task):
    return task_class(task).max_steps


def _task_sensor(task):
    return task_class(task).sensor
