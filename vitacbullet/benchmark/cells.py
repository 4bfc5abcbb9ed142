"""The paper's tables from our own runs: demos -> training of every method -> evaluation, cell by cell.

A *cell* is one unit of work with its own output folder: ``demos/<task>``, ``runs/<task>/<method>``,
``evals/<task>/<method>/<lighting>-<variation>``; a second training seed (Table 1's long rows) is
``runs/<task>/<method>-seed1`` and its evaluations ``evals/<task>/<method>-seed1/...``, and an evaluation
on another episode count than the benchmark's ends in ``-<N>ep``. A finished cell leaves ``cell.json`` (with its wall
time); ``--resume`` skips finished cells and resumes unfinished ones through their own ``--resume``
(demos, training and evaluation each keep their finished work), so a killed benchmark loses at most
the work in flight. Tables are rebuilt from the cell files at the end of every run.

``jobs`` > 1 runs that many training and evaluation cells at once, each in its own process on
``cores // jobs`` torch threads with ``workers // jobs`` env processes (demos are recorded first, in
this process, with all ``workers``). Why: on a 2-core machine neither gains from its own parallelism
(a 2-thread training step is ~1.2x faster than a 1-thread one; a 2-worker ``ParallelEnv`` evaluation is
no faster than one env in-process, as torchrl's parent spin-waits on its workers and takes a core), so
two cells side by side do about twice the work (docs/results_log.md, entry 14).
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import shutil
import time
from pathlib import Path

import torch

from vitacbullet.backends import RayPool, check_backend
from vitacbullet.benchmark.report import write_report
from vitacbullet.benchmark.tables import METHODS, TABLES, plan
from vitacbullet.data.demos import DemoRecorder, default_episodes
from vitacbullet.envs.base import check_expert_options
from vitacbullet.errors import VitacError, check_choice
from vitacbullet.evaluation.during_training import TrainEval
from vitacbullet.evaluation.results import compare_outcomes
from vitacbullet.evaluation.rollout import evaluate
from vitacbullet.io import exclusive_dir, read_json, write_json_atomic
from vitacbullet.tasks import check_task_revision, task_class
from vitacbullet.training.checkpoint import has_checkpoint, read_config, resolve_checkpoint
from vitacbullet.training.devices import resolve_device
from vitacbullet.training.loop import train

# demo recording per preset: camera resolution follows the policies' input size; tactile stays native
DEMO_SETTINGS = {
    "tiny": dict(episodes=2, env_kwargs=dict(camera_hw=(24, 24), tactile_hw=(18, 24))),
    "cpu": dict(episodes=None, env_kwargs=dict(camera_hw=(64, 64))),
    "paper": dict(episodes=None, env_kwargs=dict()),
}


# Each training cell's budget of optimizer-step time per preset (None: the preset's step counts): the
# cell's total steps come from its own measured step time (training/loop.py, budget_s), so methods are
# compared at equal cost, not at equal steps. 30 min on one core (--jobs 2 on 2 cores) keeps the cpu tables
# near 20 h of cell time (38 trainings; the former fixed counts took 4 to 80 min).
TRAIN_BUDGET_S = {"tiny": None, "cpu": 1800.0, "paper": None}


class Benchmark:
    def __init__(self, out, preset: str = "cpu", episodes: int = 15, tasks=None, methods=None, tables=None,
                 resume: bool = False, steps: int | None = None, workers: int = 1, seed: int = 0,
                 progress: bool = True, demo_episodes: int | None = None, max_steps: int | None = None,
                 jobs: int = 1, expert_options: dict | None = None, budget_minutes: float | None = None,
                 report_only: bool = False, select: tuple | None = None, device: str = "cpu",
                 backend: str = "local", address: str | None = None, steps_from=None):
        check_choice("preset", preset, DEMO_SETTINGS)
        if sum(x is not None for x in (steps, budget_minutes, steps_from)) > 1:
            raise VitacError("--steps, --budget-minutes and --steps-from each set the trainings' length; give one of them")
        # each training trains for the steps the same cell of another benchmark did: equal training on any
        # machine (a time budget buys other step counts on other CPUs or under load)
        self.steps_from = None if steps_from is None else Path(steps_from)
        if self.steps_from is not None and not (self.steps_from / "settings.json").exists():
            raise VitacError(f"--steps-from {steps_from} holds no benchmark (no settings.json); give a "
                             "`vitacbullet benchmark` --out whose training cells are finished")
        if int(jobs) < 1 or int(workers) < 1:
            raise VitacError("--jobs and --workers must be at least 1")
        # torch threads per training cell, set explicitly: the thread count changes a run's numerics,
        # and before commit 10f9ea2 a training ran on whatever the cell before it had left (evaluation sets
        # 1; torchrl's ParallelEnv adds its worker count back when it closes, up to the start value)
        self.jobs, self.threads = int(jobs), max(1, usable_cores() // int(jobs))
        self.position = None  # this process's progress-bar line (a parallel job sets its own)
        self.out, self.preset, self.episodes, self.steps = Path(out), preset, int(episodes), steps
        self.workers, self.seed, self.progress, self.max_steps = workers, seed, progress, max_steps
        self.demo_episodes = demo_episodes
        self.budget_s = (None if steps is not None or steps_from is not None else
                         60.0 * budget_minutes if budget_minutes is not None else TRAIN_BUDGET_S[preset])
        self.report_only = bool(report_only)
        self.device = resolve_device(device)  # trainings and evaluations; outcomes can differ by device
        # where the cells run (vitacbullet/backends.py); not a setting: a cell's result does not depend on it
        self.backend, self.address = check_backend(backend), address
        # (K, M): every K training steps roll the policy out on M episodes of seeds disjoint from the
        # evaluation's (train --eval-every K --eval-episodes M) and evaluate the best of them, RUN/best
        self.select = None if select is None else (int(select[0]), int(select[1]))
        if self.select is not None and min(self.select) < 1:
            raise VitacError("--select-every and --select-episodes must be at least 1")
        self.cells = plan(tasks, methods, tables)
        if not self.cells:
            raise VitacError("nothing to run: the chosen --tasks/--methods/--tables share no table cell")
        self.expert_options = self._check_expert_options(dict(expert_options or {}))
        settings = {"preset": preset, "episodes": self.episodes, "steps": steps, "seed": seed,
                    "demo_episodes": demo_episodes, "max_steps": max_steps}
        if self.expert_options:  # only when set, so that benchmarks from before the option still resume
            settings["expert_options"] = self.expert_options
        if self.budget_s is not None:
            settings["train_budget_s"] = self.budget_s
        if self.device != "cpu":  # only when set, so that benchmarks from before the option still resume
            settings["device"] = self.device
        if self.select is not None:  # only when set, so that benchmarks from before the option still resume
            settings["select"] = {"every": self.select[0], "episodes": self.select[1]}
        if self.steps_from is not None:  # only when set, so that benchmarks from before the option still resume
            settings["steps_from"] = str(self.steps_from)
        if self.report_only:  # it only reads finished cells, whatever settings made them (each records its own)
            return
        if (self.out / "settings.json").exists():
            if not resume:
                raise VitacError(f"{self.out} holds a benchmark already; pass --resume to continue it "
                                 "or choose a new --out")
            old = read_json(self.out / "settings.json", "benchmark settings")
            # --steps-from on a resume only sets the length of the trainings still to run (each records its
            # source): the benchmark keeps its own length settings, so a later plain --resume matches them
            length = ("steps", "train_budget_s", "steps_from")
            rest = lambda s: {k: v for k, v in s.items() if k not in length}
            if old != settings and self.steps_from is not None and rest(old) == rest(settings):
                settings = old
            if old != settings:
                raise VitacError(f"--resume: {self.out} was run with {old}, not {settings}; use the same "
                                 "--preset/--episodes/--steps/--seed or a new --out")
        self.out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(self.out / "settings.json", settings)

    def _check_expert_options(self, options: dict) -> dict:
        """``--expert-option NAME=VALUE`` applies to each planned task whose expert has NAME; one that no
        planned task's expert has is an error (a typo must not silently record the usual demos)."""
        tasks = sorted({c[0] for cs in self.cells.values() for c in cs})
        checked = {}
        for name in options:
            owners = [t for t in tasks if name in task_class(t).expert_options]
            if not owners:
                raise VitacError(f"--expert-option {name}: no chosen task's expert has it ({', '.join(tasks)})")
            for t in owners:
                checked.update(check_expert_options(t, {name: options[name]}))
        return checked

    def demo_env_kwargs(self, task: str) -> dict:
        kw = dict(DEMO_SETTINGS[self.preset]["env_kwargs"])
        mine = {k: v for k, v in self.expert_options.items() if k in task_class(task).expert_options}
        if mine:
            kw["expert_options"] = mine
        return kw

    # ---------------------------------------------------------------- cells
    def _cell(self, path: Path, fn, task: str, recipe: bool = True):
        """A cell: its record if finished, else ``fn(path)`` run and recorded. ``recipe``: the cell's result
        depends on the policies' recipe (trainings and evaluations; not demos)."""
        marker = path / "cell.json"
        if marker.exists():
            rec = _finished_cell(marker, task)
            if recipe:
                check_recipe_revision(rec, marker.parent)
            return rec
        t = time.time()
        result = fn(path)
        rec = {"seconds": round(time.time() - t, 1), "result": result, "task_revision": task_class(task).revision}
        if recipe:
            rec["recipe_revision"] = RECIPE_REVISION
        write_json_atomic(marker, rec)
        return rec

    def demos(self, task: str, flows: bool = False) -> Path:
        """The task's demos; ``flows``: the copy that also stores both DIS flows (the cumulative
        representation reads them). It is its own folder, so a finished flow-less dataset is never
        reused where flows are needed; the same seed records the same episodes in both."""
        s = DEMO_SETTINGS[self.preset]
        n = self.demo_episodes or s["episodes"] or default_episodes(task)
        path = self.out / "demos" / (f"{task}-flows" if flows else task)

        def run(p):
            meta = DemoRecorder(task, n, p, seed=self.seed, workers=self.workers, resume=True, flows=flows,
                                env_kwargs=self.demo_env_kwargs(task), progress=self.progress,
                                backend=self.backend, address=self.address).run()
            return {k: meta[k] for k in ("episodes", "frames", "expert_success_rate", "attempted")}

        marker = path / "cell.json"
        if marker.exists() and not (path / "data" / "meta.json").exists():
            # finished, but its data is gone (deleted for disk, or a copy of the small files): the same seed
            # records the same episodes (data/demos.py), checked against the record
            old = _finished_cell(marker, task)["result"]
            print(f"{path}: demo data missing; recording its {old.get('episodes')} episodes again")
            new = run(path)
            if any(new[k] != old.get(k) for k in ("episodes", "frames")):
                raise VitacError(f"demos {path} recorded again hold {new['episodes']} episodes and {new['frames']} "
                                 f"frames, not the {old.get('episodes')} and {old.get('frames')} its cell.json "
                                 "records; this machine records other demos, so start a new --out")
        self._cell(path, run, task, recipe=False)
        return path

    def demos_for(self, task: str, method: str) -> Path:
        """The demos ``method`` trains on: the flows copy for the cumulative representation."""
        return self.demos(task, flows=METHODS[method][1].get("tactile_repr") == "cumulative")

    def train_dir(self, task: str, method: str, seed: int = 0) -> Path:
        return self.out / "runs" / task / (f"{method}-seed{seed}" if seed else method)

    def eval_dir(self, task: str, method: str, lighting: str, variation: str, seed: int = 0,
                 episodes: int | None = None) -> Path:
        name = f"{lighting}-{variation}" + (f"-{episodes}ep" if episodes else "")
        return self.out / "evals" / task / (f"{method}-seed{seed}" if seed else method) / name

    def train(self, task: str, method: str, seed: int = 0) -> Path:
        """The training cell of ``method`` on ``task`` with the benchmark's seed plus ``seed`` (the same demos
        and evaluation episodes for every training seed, so its evaluations pair with the others')."""
        policy, options = METHODS[method]
        data = self.demos_for(task, method)
        path = self.train_dir(task, method, seed)

        def run(p, steps=self.steps, budget_s=self.budget_s):
            torch.set_num_threads(self.threads)
            evaluator = None if self.select is None else TrainEval(*self.select, seed=self.seed,
                                                                   max_steps=self.max_steps)
            # a resumed training keeps the total its budget set (train ignores budget_s then)
            s = train(policy, data, p, preset=self.preset, steps=steps, resume=has_checkpoint(p),
                      options=dict(options), seed=self.seed + seed, progress=self.progress, position=self.position,
                      budget_s=None if steps is not None else budget_s, evaluator=evaluator, device=self.device)
            keep = ("steps_done", "val", "budget", "best_step", "best_success")
            return {**{k: s[k] for k in keep if k in s}, "threads": self.threads}

        if (path / "cell.json").exists() and not has_checkpoint(path):
            self._retrain(path, run, task)
        made = sorted((self.out / "evals" / task / path.name).glob("*/cell.json"))
        if made and not (path / "cell.json").exists():  # evaluations of a training whose record is lost
            raise VitacError(f"{made[0].parent} is a finished evaluation of {path}, but that training's cell.json "
                             "is missing, so a new training would put another policy's episodes in its rows; "
                             "restore the cell.json (for results/benchmark_r4, from git) or move the evaluations away")
        fixed = None  # (steps, budget record) where this cell's steps come from a finished one
        if self.steps_from is not None and not (path / "cell.json").exists():
            src = self.steps_from / "runs" / task / path.name / "cell.json"
            if not src.exists():
                raise VitacError(f"--steps-from {self.steps_from} has no finished training {src.parent} to take "
                                 f"{path.name}'s steps from; finish it there or drop --steps-from")
            fixed = (_finished_cell(src, task)["result"]["steps_done"],
                     {"steps_from": str(src.parent), "from_benchmark": str(self.steps_from)})
        elif seed and self.steps is None and self.budget_s is not None and not (path / "cell.json").exists():
            # a later training seed trains for the steps the first one's budget set, so the spread between
            # seeds is the seeds' alone, not also the machine's load during two budget probes
            first = self.train_dir(task, method, 0) / "cell.json"
            if not first.exists():
                self.train(task, method, 0)
            fixed = (_finished_cell(first, task)["result"]["steps_done"],
                     {"seconds": self.budget_s, "steps_from": f"{task}/{method}"})

        def run_fixed(p):
            return {**run(p, steps=fixed[0]), "budget": fixed[1]}

        self._cell(path, run if fixed is None else run_fixed, task)
        return path

    def _retrain(self, path: Path, run, task: str) -> None:
        """A finished training cell whose checkpoint is gone (deleted to save disk, or a copy of the
        benchmark's small files such as results/benchmark_r4) is trained again for the steps it records:
        a budgeted run's weights equal those of a run of its total steps (training/loop.py), so this gives the
        same checkpoint, which its finished evaluations were made with. It is trained in ``RUN.retrain``
        (resumable) and moved in only if its validation losses equal the record's; otherwise this machine
        does not reproduce that training and mixing the two in one table would be wrong."""
        marker = path / "cell.json"
        rec = _finished_cell(marker, task)
        check_recipe_revision(rec, path)
        old = rec.get("result", {})
        if not isinstance(old.get("steps_done"), int):
            raise VitacError(f"training cell {path} has no checkpoint and its cell.json records no steps_done to "
                             "retrain it for; move the cell (and its evaluations) away to train it anew")
        want = old.get("val") or {}
        if not want:
            raise VitacError(f"training cell {path} has no checkpoint and its cell.json records no validation loss to "
                             "check a retraining against; move the cell (and its evaluations) away to train it anew")
        tmp = path.with_name(path.name + ".retrain")
        print(f"{path}: checkpoint missing; retraining its recorded {old['steps_done']} steps in {tmp}")
        t = time.time()
        new = run(tmp, steps=old["steps_done"])
        got = new.get("val") or {}
        differ = {k: (want[k], got.get(k)) for k in want
                  if got.get(k) is None or abs(got[k] - want[k]) > 1e-6 * max(1.0, abs(want[k]))}
        if differ:
            raise VitacError(f"training cell {path} retrained for its {old['steps_done']} steps in {tmp} does not "
                             f"reproduce its recorded validation losses (recorded, retrained: {differ}); this "
                             "machine trains differently, so start a new --out (or move the cell and its "
                             "evaluations away)")
        for f in sorted(tmp.iterdir(), key=lambda f: f.name == "checkpoints"):  # the checkpoint last
            dest = path / f.name
            if dest.is_dir():
                shutil.rmtree(dest)
            os.replace(f, dest)
        tmp.rmdir()
        rec["retrained"] = {"seconds": round(time.time() - t, 1), "val": got, "threads": new.get("threads")}
        write_json_atomic(marker, rec)

    def evaluate(self, task, method, lighting, variation, seed: int = 0, episodes: int | None = None) -> dict:
        ckpt = self.train(task, method, seed)
        path = self.eval_dir(task, method, lighting, variation, seed, episodes)

        if self.select is not None:
            ckpt = ckpt / "best"  # the training cell's best checkpoint by rollouts (train_eval.json)

        def run(p):
            if episodes:
                self._reuse_episodes(self.eval_dir(task, method, lighting, variation, seed), p, episodes)
            r = evaluate(ckpt, episodes or self.episodes, p, lighting=lighting, variation=variation, video=2,
                         workers=max(1, self.workers // self.jobs), seed=self.seed, resume=True,
                         progress=self.progress, max_steps=self.max_steps, position=self.position,
                         device=self.device)
            return {"stages": r["stages"], "failures": r["failures"], "episodes": r["episodes"]}

        return self._cell(path, run, task)

    @staticmethod
    def _reuse_episodes(cell: Path, path: Path, episodes: int) -> None:
        """A longer evaluation starts from the episodes a finished cell of the same checkpoint already ran:
        episode k's seed does not depend on the count and an evaluation is deterministic per episode
        (tests/test_evaluate.py), so they are the episodes it would run; copied, not moved. Without its
        ``episodes/`` folder (a copy of the benchmark's small files) they come from its ``results.json``.
        Its checkpoint is the same one even if it was retrained (``_retrain`` checks that)."""
        if not (cell / "cell.json").exists() or (path / "episodes").exists():
            return
        (path / "episodes").mkdir(parents=True)
        if (cell / "episodes").is_dir():
            for f in sorted((cell / "episodes").glob("*.json")):
                if int(f.stem) < episodes:
                    shutil.copy2(f, path / "episodes" / f.name)
        elif (cell / "results.json").exists():  # a copy of the small files: the records are in results.json
            for rec in read_json(cell / "results.json", "evaluation results").get("per_episode", []):
                if int(rec["episode"]) < episodes:
                    write_json_atomic(path / "episodes" / f"{int(rec['episode']):04d}.json", rec)

    # ---------------------------------------------------------------- the whole run
    def run(self, report_only: bool = False) -> dict:
        """Run every cell not finished yet, then write the tables; ``report_only``: tables from the
        finished cells alone (the rest are listed under "missing"), e.g. while a long run is going."""
        t0 = time.time()
        cells = list(dict.fromkeys(c for cs in self.cells.values() for c in cs))  # unique, in plan order
        report_only = report_only or self.report_only
        if not report_only:  # one benchmark per --out at a time (a report-only run only reads the cells)
            with exclusive_dir(self.out, "a benchmark"):
                if self.jobs > 1 or self.backend == "ray":
                    self._run_parallel(cells)
                else:
                    for cell in cells:
                        self.evaluate(*cell)
        report = self.report()
        report["wall_seconds_this_run"] = round(time.time() - t0, 1)
        write_json_atomic(self.out / "benchmark.json", report)

        write_report(self.out, report)
        return report

    def _pool(self):
        if self.backend == "ray":
            return RayPool(self.address)
        return cf.ProcessPoolExecutor(self.jobs, mp_context=mp.get_context("spawn"), initializer=_die_with_parent)

    def _submit(self, pool, kind: str, key: tuple, line: int):
        if self.backend != "ray":
            return pool.submit(_job, self, kind, key, line)
        # a training cell asks for its threads (and a GPU on cuda), an evaluation for one CPU
        train = kind == "train"
        return pool.submit(_job, self, kind, key, line, num_cpus=self.threads if train else 1,
                           num_gpus=1 if train and self.device.startswith("cuda") else 0)

    def _run_parallel(self, cells: list) -> None:
        """Training and evaluation cells, ``jobs`` at a time, each in a fresh (spawned) process or Ray
        task; an evaluation starts once its training cell is finished. A job's error stops the run
        (the running jobs finish their cells first)."""
        for cell in cells:  # all demos first, here, with every worker
            self.demos_for(cell.task, cell.method)
        pending = [c for c in cells if not (self.eval_dir(*c) / "cell.json").exists()]
        running = {}  # future -> (kind, key, progress-bar line)
        with self._pool() as pool:
            try:
                while pending or running:
                    busy = {(kind, key) for kind, key, _ in running.values()}
                    for cell in list(pending):
                        if len(running) >= self.jobs:
                            break
                        key = cell.training
                        if cell.seed and not (self.train_dir(cell.task, cell.method, 0) / "cell.json").exists():
                            key = (cell.task, cell.method, 0)  # a later seed takes its steps from the first one's
                        if ("train", key) in busy:
                            continue  # that training is running: its evaluations (and later seeds) wait for it
                        trained = key == cell.training and (self.train_dir(*key) / "cell.json").exists()
                        job = ("eval", cell) if trained else ("train", key)
                        if job[0] == "eval":
                            pending.remove(cell)
                        line = min(set(range(self.jobs)) - {ln for *_, ln in running.values()})
                        running[self._submit(pool, *job, line)] = (*job, line)
                        busy.add(job)
                    finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
                    for f in finished:
                        running.pop(f)
                        f.result()  # a job's VitacError (or crash) reaches the user from here
            except BaseException:
                pool.shutdown(wait=True, cancel_futures=True)
                raise

    def report(self) -> dict:
        rep = {"preset": self.preset, "episodes_per_cell": self.episodes}
        # only the benchmark's own cell folders: results/ also keeps old revisions' cells in other folders
        cell_seconds = sum(read_json(f, "benchmark cell")["seconds"]
                           for pattern in ("demos/*/cell.json", "runs/*/*/cell.json", "evals/*/*/*/cell.json")
                           for f in self.out.glob(pattern))
        for name, cells in self.cells.items():
            rows = []
            labels = {m: lab for lab, m in TABLES[name]["rows"].items()}
            for c in cells:
                task, method = c.task, c.method
                marker = self.eval_dir(*c) / "cell.json"
                if not marker.exists():  # only with report_only: a cell not run (yet)
                    extra = [f"training seed +{c.seed}", f"{c.episodes} episodes"] if c.episodes else []
                    rep.setdefault("missing", []).append([name, task, method, c.lighting, c.variation, *extra])
                    continue
                cell = _finished_cell(marker, task)
                rec = cell["result"]
                label = labels[method] + (f", training seed {self.seed + c.seed}" if "train_seeds" in TABLES[name] else "")
                row = {"task": task, "method": method, "label": label, "episodes": rec["episodes"],
                       "eval_dir": str(self.eval_dir(*c).relative_to(self.out)),
                       "recipe_revision": cell.get("recipe_revision", 1),
                       "stages": {s: {"success": v["success"], "ci95": v["ci95"]} for s, v in rec["stages"].items()},
                       "failures": rec["failures"]}
                if name == "robustness":
                    row.update(lighting=c.lighting, variation=c.variation)
                if "train_seeds" in TABLES[name]:
                    row["train_seed"] = self.seed + c.seed
                rows.append(row)
            rep[name] = rows
        rep["paired"] = paired_comparisons(self.out, rep)
        trainings = {}  # each finished training cell's length: its budget (equal cost) or a fixed count
        for task, method, seed in dict.fromkeys(c.training for cs in self.cells.values() for c in cs):
            marker = self.train_dir(task, method, seed) / "cell.json"
            if marker.exists():
                res = read_json(marker, "benchmark cell")["result"]
                budget = res.get("budget") or {}
                trainings[str(self.train_dir(task, method, seed).relative_to(self.out / "runs"))] = {
                    "steps": res.get("steps_done"), "budget_s": budget.get("seconds"), "best_step": res.get("best_step"),
                    **{k: budget[k] for k in ("steps_from", "from_benchmark") if k in budget}}
        rep["trainings"] = trainings
        demos = {}
        for d in sorted((self.out / "demos").glob("*/cell.json")):
            demos[d.parent.name] = read_json(d, "benchmark cell")
        rep["demos"] = demos
        rep["cell_seconds_total"] = round(cell_seconds, 1)
        return rep


# The policies' recipe (their preset defaults) that trainings and evaluations are made with, recorded in each
# such cell.json; a resumed benchmark refuses a finished cell of another recipe, so one table never mixes
# recipes (--report-only still reads them, and the report names the revisions it holds).
# 1: every cell up to commit 6a4df94 (touch encoders blind to magnitude); 2: touch_magnitude on (68b78ea);
# 3: an equal time budget per cpu training cell (TRAIN_BUDGET_S); 4: the ACT family's relative actions at
# both presets and 10-step chunks at the cpu preset (algorithms/act/configuration_act.py).
RECIPE_REVISION = 4


def check_recipe_revision(rec: dict, cell: Path) -> None:
    made = rec.get("recipe_revision", 1) if isinstance(rec, dict) else 1
    if made != RECIPE_REVISION:
        raise VitacError(f"benchmark cell {cell} was made with recipe revision {made}, but this version trains "
                         f"with recipe revision {RECIPE_REVISION} (docs/policies.md: recipe revisions); use a new "
                         "--out (or move that cell away to run it again)")


def _finished_cell(marker: Path, task: str) -> dict:
    """A finished cell's record, refused if it was made with another revision of the task's scene: a
    resumed benchmark must not put an old scene's result in a table beside new ones (nor train on its
    demos). The revision is in ``cell.json`` since commit fa3ec96; older cells are read from what they made
    (demo or evaluation metadata, a checkpoint's config; no revision there = revision 1)."""
    rec = read_json(marker, "benchmark cell")
    rev = rec.get("task_revision") if isinstance(rec, dict) else None
    if rev is None:
        rev = _made_revision(marker.parent)
    if rev is not None:
        check_task_revision(task, rev, f"benchmark cell {marker.parent}",
                            "use a new --out for the new revision (or move that cell away to run it again)")
    return rec


def _made_revision(path: Path):
    """The task revision in what a cell made before commit fa3ec96, or None if nothing it made is there."""
    for name in ("meta.json", "results.json"):
        if (path / name).exists():
            return read_json(path / name, "benchmark cell output").get("task_revision", 1)

    if has_checkpoint(path):
        return read_config(resolve_checkpoint(path)).get("data", {}).get("task_revision", 1)
    return None


# ---------------------------------------------------------------- parallel jobs
def usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _die_with_parent() -> None:
    """A job process ends when the benchmark's process does (killed or not), so that a ``--resume``
    never races an orphan still writing into the same cell (Linux; elsewhere a no-op)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _job(bench: "Benchmark", kind: str, key: tuple, line: int) -> None:
    bench.position = line
    if kind == "train":
        bench.train(*key)
    else:
        bench.evaluate(*key)


# the method every paired comparison of a table's rows is made against, where the table has it
REFERENCE = "vitacmotor"


def paired_comparisons(out: Path, rep: dict) -> list:
    """ViTacMotor against every other row of Table 1 and of its long rows, task by task (and training seed by
    seed), on the same episodes: ``evaluation.results.compare_stages``, and the erased fraction's paired
    difference where the task records one."""
    pairs = []
    for name in ("table1", "table1_long"):
        rows = rep.get(name) or []
        for ref in (r for r in rows if r["method"] == REFERENCE):
            for other in rows:
                if other["method"] == REFERENCE or other["task"] != ref["task"] \
                        or other.get("train_seed") != ref.get("train_seed"):
                    continue
                pairs.append({"table": name, "task": ref["task"], "a": ref["label"], "b": other["label"],
                              **compare_outcomes(out / ref["eval_dir"], out / other["eval_dir"])})
    return pairs
