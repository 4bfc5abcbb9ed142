"""How much execution error does a task tolerate? The scripted expert's success under action noise.

The expert runs closed loop with privileged feedback (e.g. the true board force), while the env
perturbs the joint targets it executes by the correlated noise of ``--action-noise`` (the DART noise
of ``vitacbullet demos``). A task whose expert fails at a noise level far below a learned policy's
error cannot show which policy senses better: success there is decided by precision. ``--constant``
overrides a task module's constant for the probe (e.g. ``BOARD_K=500``), to see which parameter
sets the tolerance; it changes nothing on disk. ``--blind`` runs the task's touch-blind expert (the
whiteboard's: it plans on the nominal board and cannot feel), whose success is what a task grants
without touch.

    python -m vitacbullet.diagnostics.expert_tolerance --task whiteboard_erasing --noise 0 0.001 0.002
        [--episodes 6] [--seed 1000] [--constant BOARD_K=500] [--max-steps N] [--blind] [--out FILE.json]

The JSON goes to ``--out`` (pybullet prints to stdout, so stdout carries a summary line per level).
"""
from __future__ import annotations

import argparse
import importlib

from vitacbullet.envs.base import VitacEnv
from vitacbullet.errors import VitacError, run_script
from vitacbullet.io import write_json_atomic
from vitacbullet.tasks import failure_counts, task_class


def expert_tolerance(task: str, noises, episodes: int = 6, seed: int = 1000, constants: dict | None = None,
                     max_steps: int | None = None, blind: bool = False) -> dict:
    module = importlib.import_module(task_class(task).__module__)
    saved = {}
    try:
        for name, value in (constants or {}).items():
            if not hasattr(module, name):
                raise VitacError(f"{module.__name__} has no constant {name!r}; see the task's module for its names")
            if not isinstance(getattr(module, name), (int, float)):
                raise VitacError(f"{module.__name__}.{name} is not a number; --constant overrides scalar constants only")
            saved[name] = getattr(module, name)
            setattr(module, name, type(saved[name])(value))
        rows = []
        for noise in noises:
            env = VitacEnv(task, expert="blind" if blind else True, action_noise=float(noise), camera_hw=(32, 32),
                           tactile_hw=(30, 40), max_steps=max_steps)
            try:
                outcomes = []
                for k in range(episodes):  # the same seeds at every noise level: same initial states
                    _, info = env.reset(seed=seed + k)
                    for _ in range(env.max_steps):
                        _, _, term, trunc, info = env.step(info["privileged"]["expert_action"])
                        if term or trunc:
                            break
                    outcomes.append({"success": bool(info["success"]), "failure": info["failure"],
                                     "stages": dict(info["stage"])})
            finally:
                env.close()
            stages = {s: sum(bool(o["stages"][s]) for o in outcomes) for s in outcomes[0]["stages"]}
            rows.append({"noise_rad": float(noise), "successes": sum(o["success"] for o in outcomes),
                         "episodes": episodes, "stages": stages, "failures": failure_counts(outcomes)})
    finally:
        for name, value in saved.items():
            setattr(module, name, value)
    return {"task": task, "seed": seed, "blind": blind, "constants": dict(constants or {}), "results": rows}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", required=True)
    p.add_argument("--noise", type=float, nargs="+", required=True, help="action-noise std(s) in rad")
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--constant", action="append", default=[], metavar="NAME=VALUE",
                   help="override a task module constant for this probe (repeatable)")
    p.add_argument("--blind", action="store_true",
                   help="run the task's touch-blind expert instead (plans on the nominal scene, cannot feel)")
    p.add_argument("--out", default=None, help="write the results JSON here")
    a = p.parse_args(argv)

    return run_script(lambda: _report(a), "expert_tolerance")


def _report(a) -> None:
    constants = {}
    for item in a.constant:
        if "=" not in item:
            raise VitacError(f"--constant wants NAME=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        try:
            constants[k] = float(v)
        except ValueError:
            raise VitacError(f"--constant {item!r}: {v!r} is not a number") from None
    out = expert_tolerance(a.task, a.noise, a.episodes, a.seed, constants, a.max_steps, a.blind)
    if a.out:
        write_json_atomic(a.out, out)
    for r in out["results"]:
        who = "blind expert" if out["blind"] else "expert"
        print(f"noise {r['noise_rad']:g} rad: {r['successes']}/{r['episodes']} {who} successes, stages {r['stages']}, "
              f"failures {r['failures']}")
    if a.out:
        print(f"wrote {a.out}")


if __name__ == "__main__":
    raise SystemExit(main())
