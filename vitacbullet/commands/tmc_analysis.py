"""``vitacbullet tmc-analysis --out DIR``: the paper's Fig. 2 in simulation (see vitacbullet.diagnostics.fig2)."""
from __future__ import annotations

import json

from tqdm import tqdm

from vitacbullet.commands import output_dir
from vitacbullet.diagnostics import fig2
from vitacbullet.io import write_json_atomic
from vitacbullet.tmc import DEFAULT_DIS, PAPER_DIS

HELP = "reproduce the paper's TMC analysis (Fig. 2) with the probe rig: figures and DIR/metrics.json"


def add_arguments(p):
    p.add_argument("--out", required=True, type=output_dir("tmc-analysis"),
                   help="output directory (figures + metrics.json)")
    p.add_argument("--sensor", choices=("dense", "sparse"), action="append", default=None,
                   help="sensor kind; repeat for several (default: both)")
    p.add_argument("--quick", action="store_true", help="3 episodes per sensor instead of 30 (smoke test)")


def run(args) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    sensors = args.sensor or ["dense", "sparse"]
    n = sum(len(fig2.episode_specs(s)) for s in ((fig2.QUICK_TRAIN, fig2.QUICK_TEST) if args.quick
                                                 else (fig2.TRAIN, fig2.TEST)))
    result = {"quick": bool(args.quick), "dis_default": DEFAULT_DIS.to_dict(), "dis_paper": PAPER_DIS.to_dict(),
              "sensors": {}}
    with tqdm(total=n * len(sensors), desc="tmc-analysis", unit="episode") as bar:
        for s in sensors:
            bar.set_postfix(sensor=s)
            result["sensors"][s] = fig2.analyse(s, args.out, quick=args.quick, progress=bar.update)
    write_json_atomic(args.out / "metrics.json", result)
    for s, m in result["sensors"].items():
        acc, mvr = m["contact_state_accuracy"], m["making_vs_releasing_accuracy"]
        print(f"[{s}] held-out contact-state accuracy raw {acc['raw']:.3f}  cumulative {acc['cumulative']:.3f}  "
              f"tmc {acc['tmc']:.3f}  tmc+cumulative {acc['tmc_cumulative']:.3f}")
        print(f"[{s}] making vs releasing: raw {mvr['raw']:.3f}  cumulative {mvr['cumulative']:.3f}  "
              f"tmc {mvr['tmc']:.3f}")
        fc, epe = m["force_correlation"], m["flow_epe_px"]
        print(f"[{s}] |TMC| vs force (making): r={fc['pearson_r']:.3f} rho={fc['spearman_rho']:.3f}; "
              f"sliding sign separation {m['sliding_sign_separation']['fraction']:.3f}; "
              f"EPE in contact cumulative {epe['cumulative']['contact']:.3f} px, "
              f"transient {epe['transient']['contact']:.3f} px")
        print(f"[{s}] claims: " + json.dumps({k: v["met"] for k, v in m["claims"].items()}))
    print(f"wrote {args.out / 'metrics.json'} and fig2a/b/c_<sensor>.png")
    return 0
