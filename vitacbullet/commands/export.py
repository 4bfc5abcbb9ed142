"""``vitacbullet export``: write a demo dataset in another format (LeRobot v3.0)."""
from __future__ import annotations

from vitacbullet.commands import input_path, output_dir

HELP = "export a demo dataset as a LeRobot v3.0 dataset (parquet, PNG images, meta/info.json, stats)"
FORMATS = ("lerobot",)


def add_arguments(p):
    p.add_argument("data", type=input_path("dataset", "folder"), help="dataset directory (from `vitacbullet demos`)")
    p.add_argument("--format", default="lerobot", choices=FORMATS, help="lerobot (v3.0; needs pyarrow: "
                                                                        'pip install -e ".[lerobot]")')
    p.add_argument("--out", required=True, type=output_dir("the export"), help="the new dataset's directory")
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    from vitacbullet.data.dataset import load_dataset
    from vitacbullet.data.lerobot import export_lerobot
    td, meta = load_dataset(args.data)
    info = export_lerobot(td, meta, args.out, source=args.data.resolve(), progress=not args.no_progress)
    print(f"wrote a LeRobot {info['codebase_version']} dataset of {info['total_episodes']} episodes "
          f"({info['total_frames']} frames, {len(info['features'])} features) to {args.out}; "
          f"train on it with `vitacbullet train --data {args.out} ...`")
    return 0
