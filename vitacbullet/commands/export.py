"""``vitacbullet export``: a demo dataset in another format (LeRobot v3.0), or a checkpoint in half precision."""
from __future__ import annotations

from vitacbullet.commands import input_path, output_dir

HELP = ("export a demo dataset as a LeRobot v3.0 dataset (parquet, PNG images, meta/info.json, stats), "
        "or a checkpoint in half precision (--format half)")
FORMATS = ("lerobot", "half")


def add_arguments(p):
    p.add_argument("src", type=input_path("dataset or checkpoint", "folder"),
                   help="dataset directory (from `vitacbullet demos`), or with --format half a checkpoint "
                        "(a `vitacbullet train --out` directory or one of its steps)")
    p.add_argument("--format", default="lerobot", choices=FORMATS,
                   help='lerobot (v3.0; needs pyarrow: pip install -e ".[lerobot]") | half (a checkpoint\'s '
                        "weights in float16, about half the size; it evaluates, it does not resume)")
    p.add_argument("--out", required=True, type=output_dir("the export"), help="the new directory")
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    if args.format == "half":
        from vitacbullet.training.checkpoint import export_half
        out = export_half(args.src, args.out)
        size = (out / "model.safetensors").stat().st_size / 2 ** 20
        print(f"wrote a half-precision checkpoint ({size:.1f} MiB of weights) to {out}; evaluate it with "
              f"`vitacbullet eval --checkpoint {out} --episodes 15 --out DIR`")
        return 0
    from vitacbullet.data.dataset import load_dataset
    from vitacbullet.data.lerobot import export_lerobot
    td, meta = load_dataset(args.src)
    info = export_lerobot(td, meta, args.out, source=args.src.resolve(), progress=not args.no_progress)
    print(f"wrote a LeRobot {info['codebase_version']} dataset of {info['total_episodes']} episodes "
          f"({info['total_frames']} frames, {len(info['features'])} features) to {args.out}; "
          f"train on it with `vitacbullet train --data {args.out} ...`")
    return 0
