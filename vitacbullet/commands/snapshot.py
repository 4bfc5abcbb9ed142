"""``vitacbullet snapshot``: a PNG of both gel sensor kinds under the same press (from the ProbeRig)."""
from __future__ import annotations

import cv2

from vitacbullet.commands import check_names, finite_float, nonneg_int, output_file
from vitacbullet.envs.base import VitacEnv
from vitacbullet.errors import VitacError
from vitacbullet.io import write_png_atomic
from vitacbullet.schema import SENSOR_KINDS
from vitacbullet.sim.probe import SHAPES, ProbeRig
from vitacbullet.tactile.panels import tactile_panels  # noqa: F401  (reused by other commands)
from vitacbullet.tasks import task_names

HELP = ("write a PNG of the dense and sparse tactile sensors under the same press (image, indentation, marker "
        "field), beside a third-view frame of a task")


def add_arguments(p):
    p.add_argument("--out", required=True, type=output_file("snapshot", ".png"), help="PNG file to write")
    p.add_argument("--shape", default="sphere", help="indenter: sphere, cylinder, box or ring (default sphere)")
    p.add_argument("--force", type=float, default=6.0, help="normal force in N (default 6)")
    p.add_argument("--slide", type=finite_float, default=0.0015,
                   help="slide along +x after pressing, in m, to show shear (default 0.0015; 0 = none)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="marker pattern / noise seed (default 0)")
    p.add_argument("--scale", type=int, default=2, help="pixel upscaling of the panels (default 2)")
    p.add_argument("--scene", default="whiteboard_erasing", help=" | ".join(task_names()) + ": the task whose third view is shown ('none' to omit)")
    p.add_argument("--scene-steps", type=nonneg_int, default=60, help="expert steps before the third-view frame")


def scene_frame(task: str, seed: int = 0, steps: int = 60, hw=(256, 256)):
    """A third-view frame of ``task`` after ``steps`` expert steps."""
    env = VitacEnv(task, expert=True, camera_hw=hw)
    try:
        obs, info = env.reset(seed=seed)
        for _ in range(steps):
            obs, _, term, trunc, info = env.step(info["privileged"]["expert_action"])
            if term or trunc:
                break
        return obs["pixels"]["third"]
    finally:
        env.close()


def press_frames(shape="sphere", force=6.0, slide=0.0015, seed=0) -> dict:
    """The last ProbeRig frame of press -> hold -> slide for each sensor kind, keyed by kind."""
    script = [("press", force, 0.5), ("hold", 0.1)]
    if slide:
        script.append(("slide", slide, 0.0, 0.3))
    frames = {}
    for kind in SENSOR_KINDS:
        with ProbeRig(kind=kind, shape=shape, seed=seed) as rig:
            frames[kind] = rig.run(script)[-1]
    return frames


def run(args) -> int:
    if args.shape not in SHAPES:
        raise VitacError(f"unknown indenter shape {args.shape!r}; choose one of: {', '.join(SHAPES)}")
    if not 0 < args.force <= 20:
        raise VitacError(f"--force {args.force} must be in (0, 20] N")
    if not 1 <= args.scale <= 8:
        raise VitacError(f"--scale {args.scale} must be between 1 and 8")
    check_names(args)
    frames = press_frames(args.shape, args.force, args.slide, args.seed)
    img = tactile_panels(frames, scale=args.scale)
    if args.scene != "none":
        import numpy as np

        third = scene_frame(args.scene, args.seed, args.scene_steps)
        h = img.shape[0]
        third = np.ascontiguousarray(cv2.resize(third, (int(third.shape[1] * h / third.shape[0]), h)))
        cv2.putText(third, f"{args.scene}: third view", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1,
                    cv2.LINE_AA)
        img = np.concatenate([third, img], 1)
    write_png_atomic(args.out, img)
    f = frames["dense"]
    print(f"wrote {args.out} ({img.shape[1]}x{img.shape[0]}): {args.shape} at {f['normal_force']:.2f} N, "
          f"max indentation {f['indentation'].max() * 1e3:.2f} mm")
    return 0
