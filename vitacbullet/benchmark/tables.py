"""The paper's tables as data: which methods (a policy and its options) fill which rows, on which tasks
and conditions; ``plan`` lists the cells a benchmark run needs."""
from __future__ import annotations

from typing import NamedTuple

from vitacbullet.errors import check_choice
from vitacbullet.tasks import task_names

# Table 1's tasks: the paper's four, in the registry's order (tasks.task_names())
PAPER_TASKS = ("tube_collection", "lightbulb_insertion", "whiteboard_erasing", "pencil_sharpening")
ABLATION_TASKS = ("whiteboard_erasing", "tube_collection")
NOMINAL = ("none", "none")  # (lighting, variation) of Table 1's cells

# method name -> (policy, options). Names are what tables and --methods use.
METHODS = {
    "act": ("act", {}),
    "dp": ("dp", {}),
    "act_t": ("act_t", {}),
    "policy_consensus": ("policy_consensus", {}),
    "tactile_act": ("tactile_act", {}),
    "vitacmotor": ("vitacmotor", {}),  # TMC + MoT
    "vitacmotor_base": ("vitacmotor", {"tactile_repr": "raw", "fusion": "concat"}),
    "vitacmotor_tmc": ("vitacmotor", {"tactile_repr": "tmc", "fusion": "concat"}),
    "vitacmotor_mot": ("vitacmotor", {"tactile_repr": "raw", "fusion": "mot"}),
    "vitacmotor_cross_attn": ("vitacmotor", {"tactile_repr": "tmc", "fusion": "cross_attn"}),
    "act_raw": ("act", {"tactile_repr": "raw"}),
    "act_cumulative": ("act", {"tactile_repr": "cumulative"}),
    "act_tmc": ("act", {"tactile_repr": "tmc"}),
    "dp_raw": ("dp", {"tactile_repr": "raw"}),
    "dp_cumulative": ("dp", {"tactile_repr": "cumulative"}),
    "dp_tmc": ("dp", {"tactile_repr": "tmc"}),
}
TABLES = {
    "table1": {"tasks": PAPER_TASKS, "rows": {"ACT*": "act", "DP*": "dp", "ACT + T": "act_t",
                                             "Policy Consensus": "policy_consensus", "TactileACT": "tactile_act",
                                             "ViTacMotor": "vitacmotor"}},
    # the rows the paper's claim rests on (ViTacMotor against TactileACT and ACT*), on the two tasks it rests
    # on, with enough episodes to tell 40 % from 70 % and a second training seed for the spread between
    # trainings: each training (seed offset 0 = Table 1's own) on 50 episodes, the first 15 Table 1's
    "table1_long": {"tasks": ABLATION_TASKS, "rows": {"ACT*": "act", "TactileACT": "tactile_act",
                                                      "ViTacMotor": "vitacmotor"},
                    "episodes": 50, "train_seeds": (0, 1)},
    "table2": {"tasks": ABLATION_TASKS, "rows": {"Base": "vitacmotor_base", "+TMC": "vitacmotor_tmc",
                                                 "+MoT": "vitacmotor_mot", "+TMC +MoT (ViTacMotor)": "vitacmotor"}},
    "table3": {"tasks": ("whiteboard_erasing",), "rows": {
        "ACT + raw": "act_raw", "ACT + cumulative": "act_cumulative", "ACT + TMC": "act_tmc",
        "DP + raw": "dp_raw", "DP + cumulative": "dp_cumulative", "DP + TMC": "dp_tmc"}},
    "table4": {"tasks": ABLATION_TASKS, "rows": {"concat": "vitacmotor_tmc", "cross-attention": "vitacmotor_cross_attn",
                                                 "MoT": "vitacmotor"}},
    "robustness": {"tasks": ABLATION_TASKS, "rows": {"ViTacMotor": "vitacmotor", "TactileACT": "tactile_act"},
                   # the nominal row first (the same cell as Table 1's), so each condition reads against it
                   "conditions": (NOMINAL, ("uniform", "none"), ("nonuniform", "none"),
                                  ("temporal", "none"), ("none", "object"))},
}

class Cell(NamedTuple):
    """One evaluation cell: a method trained with seed offset ``seed`` (0: the benchmark's own seed), evaluated
    under (lighting, variation) on ``episodes`` episodes (None: the benchmark's count)."""

    task: str
    method: str
    lighting: str
    variation: str
    seed: int = 0
    episodes: int | None = None

    @property
    def training(self) -> tuple:
        """The training cell it evaluates: (task, method, seed)."""
        return self.task, self.method, self.seed


def plan(tasks=None, methods=None, tables=None) -> dict:
    """{table: [Cell, ...]} restricted to the chosen tasks/methods/tables."""
    for t in tasks or ():
        check_choice("task", t, task_names())
    for m in methods or ():
        check_choice("method", m, METHODS)
    for t in tables or ():
        check_choice("table", t, TABLES)
    out = {}
    for name, spec in TABLES.items():
        if tables and name not in tables:
            continue
        conds = spec.get("conditions", (NOMINAL,))
        cells = [Cell(task, m, *c, seed, spec.get("episodes")) for task in spec["tasks"] if not tasks or task in tasks
                 for m in spec["rows"].values() if not methods or m in methods
                 for seed in spec.get("train_seeds", (0,)) for c in conds]
        if cells:
            out[name] = cells
    return out
