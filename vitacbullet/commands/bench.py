"""``vitacbullet bench``: run the speed benchmarks under benchmarks/ and write one JSON file."""
from __future__ import annotations

import importlib
import json
import platform
import time

import cv2
import torch
from tqdm import tqdm

from vitacbullet.benchmarks import SUITES
from vitacbullet.commands import output_file
from vitacbullet.errors import check_choice
from vitacbullet.io import write_json_atomic

HELP = "run speed benchmarks (one thread) and write them to a JSON file"


def add_arguments(p):
    p.add_argument("--out", required=True, type=output_file("bench"), help="JSON file to write")
    p.add_argument("--only", nargs="*", default=None, help="suites to run (default: all available)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (smoke run, noisier)")


def run(args) -> int:
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    suites = SUITES if args.only is None else args.only
    for s in suites:
        check_choice("benchmark suite", s, SUITES)
    result = {"machine": {"python": platform.python_version(), "processor": platform.processor(),
                          "torch": torch.__version__, "opencv": cv2.__version__, "threads": 1},
              "started": time.strftime("%Y-%m-%dT%H:%M:%S")}
    for s in tqdm(suites, desc="bench"):
        try:
            mod = importlib.import_module(f"vitacbullet.benchmarks.{s}")
        except ModuleNotFoundError as e:
            if e.name == f"vitacbullet.benchmarks.{s}":
                result.setdefault("skipped", []).append(s)
                continue
            raise
        result.update(mod.run(quick=args.quick))
    write_json_atomic(args.out, result)
    print(json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return 0
