"""``vitacbullet tmc-video IN --out OUT.mp4``: raw | cumulative | transient | TMC panels for any tactile video.

Frame K (``--reference-frame``, default 0) is the no-contact frame T0: cumulative(t) = DIS(T_K -> T_t),
transient(t) = DIS(T_t-1 -> T_t) (zero at t = 0), TMC = their per-pixel dot product. The video is read
twice: the first pass fixes robust colour scales (99.5th percentile of each panel over the whole video)
unless ``--flow-scale``/``--tmc-scale`` are given; the second renders. A JSON with the scales and DIS
settings is written next to the MP4.
"""
from __future__ import annotations

import math
from pathlib import Path

import imageio
import numpy as np
from tqdm import tqdm

from vitacbullet.commands import input_path, nonneg_int, output_file, positive_float, positive_int
from vitacbullet.errors import VitacError
from vitacbullet.evaluation.video import write_mp4
from vitacbullet.io import write_json_atomic
from vitacbullet.tmc import DEFAULT_DIS, PAPER_DIS, TMC, check_rgb
from vitacbullet.viz import panels, robust_scale

HELP = "render raw | cumulative | transient | TMC panels from a tactile video into an MP4"


def add_arguments(p):
    p.add_argument("input", type=input_path("video", "file"),
                   help="tactile video (anything ffmpeg reads: mp4, avi, mov, ...)")
    p.add_argument("--out", required=True, type=output_file("tmc-video", ".mp4"), help="output MP4 (H.264)")
    p.add_argument("--reference-frame", type=nonneg_int, default=0, metavar="K",
                   help="index of the no-contact frame T0 (default 0)")
    p.add_argument("--flow-style", choices=("hsv", "arrows"), default="hsv",
                   help="flow as an HSV colour wheel (hue = direction) or as arrows (default hsv)")
    p.add_argument("--flow-scale", type=positive_float, default=None,
                   help="px of flow at full brightness for both flow panels (default: robust, per panel)")
    p.add_argument("--tmc-scale", type=positive_float, default=None,
                   help="|TMC| (px²) at full colour (default: robust, 99.5th percentile over the video)")
    p.add_argument("--dis", choices=("default", "paper"), default="default",
                   help="DIS settings: 'paper' = Table 5 exactly, 'default' = finest scale 1 (see vitacbullet.tmc)")
    p.add_argument("--fps", type=positive_float, default=None, help="output frame rate (default: the input's)")
    p.add_argument("--max-frames", type=positive_int, default=None, help="stop after this many frames")


class _Video:
    """Frames of a video file as uint8 RGB, with VitacErrors instead of ffmpeg's messages."""

    def __init__(self, path: Path):
        self.path = path
        if not path.exists():
            raise VitacError(f"video {path} does not exist; check the path")
        if path.is_dir():
            raise VitacError(f"{path} is a directory; give a video file")
        if path.stat().st_size == 0:
            raise VitacError(f"video {path} is empty (0 bytes); re-record or re-export it")
        self.meta = self._open().get_meta_data()

    def _open(self):
        try:
            return imageio.get_reader(str(self.path), format="FFMPEG")
        except Exception as e:  # imageio/ffmpeg raise OSError, RuntimeError, ValueError ...
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise VitacError(f"cannot read video {self.path} ({first}); is it a complete video file?") from None

    def frames(self, limit=None):
        r = self._open()
        try:
            for i, f in enumerate(r):
                if limit is not None and i >= limit:
                    break
                f = np.asarray(f)
                if f.ndim == 2:
                    f = np.repeat(f[..., None], 3, -1)
                yield np.ascontiguousarray(f[..., :3]).astype(np.uint8, copy=False)
        finally:
            r.close()


def _process(video: _Video, tmc, ref_pre, limit):
    """Yield (raw, cumulative, transient, tmc) per frame."""
    prev = None
    for raw in video.frames(limit):
        pre = tmc.preprocess(raw)
        if pre.shape != ref_pre.shape:
            raise VitacError(f"frame size changed within {video.path} ({pre.shape} vs {ref_pre.shape}); "
                             "re-export the video at a single resolution")
        out = tmc.from_preprocessed(ref_pre, pre if prev is None else prev, pre, flows=True)
        prev = pre
        yield raw, out.cumulative, out.transient, out.tmc.astype(np.float32)


def run(args) -> int:
    video = _Video(args.input)
    tmc = TMC(dis=PAPER_DIS if args.dis == "paper" else DEFAULT_DIS)

    ref = None
    n = 0
    for i, f in enumerate(video.frames(args.max_frames)):
        n = i + 1
        if i == args.reference_frame:
            ref = f
    if n == 0:
        raise VitacError(f"video {args.input} has no frames; re-record or re-export it")
    if ref is None:
        raise VitacError(f"--reference-frame {args.reference_frame} is past the end of {args.input} "
                         f"({n} frames); choose 0..{n - 1}")

    ref_pre = tmc.preprocess(check_rgb(ref, f"frame {args.reference_frame} of {args.input}"))

    scales = {"cumulative": args.flow_scale, "transient": args.flow_scale, "tmc": args.tmc_scale}
    if None in scales.values():
        samples = {k: [] for k in scales}
        for raw, cum, tra, c in tqdm(_process(video, tmc, ref_pre, args.max_frames), total=n,
                                     desc="tmc-video: scales", unit="frame"):
            for k, v in (("cumulative", np.linalg.norm(cum, axis=-1)), ("transient", np.linalg.norm(tra, axis=-1)),
                         ("tmc", c)):
                samples[k].append(v[::2, ::2].ravel())
        for k in scales:
            if scales[k] is None:
                scales[k] = robust_scale(np.concatenate(samples[k]))
    h, w = ref.shape[:2]
    upscale = max(1, int(math.ceil(240 / h)))
    fps = args.fps or float(video.meta.get("fps") or 30.0)

    def rendered():
        for raw, cum, tra, c in tqdm(_process(video, tmc, ref_pre, args.max_frames), total=n,
                                     desc="tmc-video: render", unit="frame"):
            img = panels(raw, cum, tra, c, scales["cumulative"], scales["transient"], scales["tmc"],
                         style=args.flow_style, upscale=upscale)
            H, W = img.shape[:2]
            yield img[: H - H % 2, : W - W % 2]  # crop odd sizes (as before), so write_mp4 never pads

    write_mp4(args.out, rendered(), fps=fps)
    meta = {"input": str(args.input), "output": str(args.out), "frames": n, "fps": fps,
            "reference_frame": args.reference_frame, "input_hw": [h, w], "upscale": upscale,
            "flow_style": args.flow_style, "scales": scales,
            "scale_source": {"flow": "given" if args.flow_scale is not None else "robust p99.5",
                             "tmc": "given" if args.tmc_scale is not None else "robust p99.5"},
            "dis": tmc.dis.to_dict(), "background_sigma": tmc.preprocess.background_sigma,
            "panels": ["raw", "cumulative", "transient", "tmc"]}
    write_json_atomic(args.out.with_suffix(".json"), meta)
    print(f"wrote {args.out} ({n} frames, panels raw|cumulative|transient|tmc, "
          f"tmc scale ±{scales['tmc']:.3g} px², flow scale {scales['cumulative']:.3g}/{scales['transient']:.3g} px)")
    return 0
