"""Analyses: TMC helpers (synthetic marker images with known motion, a small numpy classifier, the
paper's Fig. 2 experiment, ``vitacbullet tmc-analysis``) and checks of trained policies and datasets
(``python -m vitacbullet.analysis.<name>``; the README's command table lists them)."""


def print_json(result: dict, out=None) -> None:
    """An analysis's result to stdout as JSON and, with ``out``, atomically to that file."""
    import json

    print(json.dumps(result, indent=1))
    if out:
        from vitacbullet.io import write_json_atomic

        write_json_atomic(out, result)
