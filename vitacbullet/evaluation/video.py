"""MP4 writing (imageio-ffmpeg ships its own ffmpeg binary, so this works offline)."""
from __future__ import annotations

import argparse
from pathlib import Path

import imageio.v2 as imageio
import numpy as np

from vitacbullet.errors import VitacError, run_script
from vitacbullet.io import write_png_atomic


def write_mp4(path, frames, fps: float = 20.0) -> Path:
    """Write uint8 (H, W, 3) frames as H.264; odd sizes are padded to even (yuv420p needs them)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:  # frames may be a generator doing real work: a failure must not leave a half-written file
        with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=1,
                                ffmpeg_log_level="error", pixelformat="yuv420p") as w:
            for f in frames:
                f = np.asarray(f, np.uint8)
                h, wd = f.shape[:2]
                if h % 2 or wd % 2:
                    f = np.pad(f, ((0, h % 2), (0, wd % 2), (0, 0)))
                w.append_data(np.ascontiguousarray(f))
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def stack_frames(video, steps, out) -> Path:
    """Stack the frames at ``steps`` of an MP4 written by ``write_mp4`` into one PNG, top to bottom.

    For looking at a failure without scrubbing a video: e.g. an evaluation episode at a few steps.
        python -m vitacbullet.evaluation.video VIDEO.mp4 --steps 100 160 470 --out FRAMES.png
    """
    video = Path(video)
    if not video.is_file():
        raise VitacError(f"no video at {video}; evaluation writes them under OUT/videos/ with --video K")
    wanted, n = {}, 0
    try:
        with imageio.get_reader(video) as r:
            for n, f in enumerate(r, 1):  # keep only the requested frames: a whole episode is hundreds of MB
                if n - 1 in steps:
                    wanted[n - 1] = f
    except (OSError, RuntimeError, ValueError) as e:
        raise VitacError(f"cannot read {video} as a video ({type(e).__name__}); is it a complete MP4?") from None
    bad = [s for s in steps if s not in wanted]
    if bad:
        raise VitacError(f"steps {bad} are outside {video}'s {n} frames (0..{n - 1})")
    write_png_atomic(out, np.concatenate([wanted[s] for s in steps], 0))
    return Path(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="stack frames of an episode video into one PNG")
    p.add_argument("video")
    p.add_argument("--steps", type=int, nargs="+", required=True, help="frame indices (control steps)")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    return run_script(lambda: print(f"wrote {stack_frames(a.video, a.steps, a.out)}"), "video")


if __name__ == "__main__":
    raise SystemExit(main())
