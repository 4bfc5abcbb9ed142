"""Speed and memory measurements (not tests). ``vitacbullet bench`` runs them and writes JSON.

Each module listed in ``SUITES`` defines ``run(quick: bool) -> dict`` returning flat or nested
metrics (e.g. ``{"tactile_fps": {"dense": 310.0}}``). Everything runs on one thread so that
numbers compare across machines (``evaluation`` compares one process with two); report ratios measured within one run where possible.
"""
SUITES = ("tactile", "env", "tmc", "policies", "demos", "evaluation")
