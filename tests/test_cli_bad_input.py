"""Every sub-command refuses bad input in one line, ``vitacbullet <cmd>: error: ...``, with exit status 2,
before any work starts: nothing is written, and an existing file given where a folder goes is kept.

Each case runs ``vitacbullet.cli.main`` in-process. A case that got past its check would start real
work (recording, training ...); an alarm turns that into a failure instead of a long run.
"""
import signal
import subprocess
import sys

import pytest

from vitacbullet.cli import COMMANDS, main

# {out}: a path that does not exist; {file}: an existing file; {dir}: an existing empty folder;
# {missing}: a path that does not exist, given as an input
DEMOS = ["demos", "--task", "whiteboard_erasing", "--out", "{out}"]
VIEW = ["view", "--task", "whiteboard_erasing", "--out", "{out}.mp4"]
TRAIN = ["train", "--policy", "act", "--data", "{dir}", "--out", "{out}", "--preset", "tiny"]
EVAL = ["eval", "--checkpoint", "{dir}", "--out", "{out}"]
BENCHMARK = ["benchmark", "--preset", "tiny", "--out", "{out}", "--tasks", "whiteboard_erasing"]
TMC_VIDEO = ["tmc-video", "{file}", "--out", "{out}.mp4"]
SNAPSHOT = ["snapshot", "--out", "{out}.png"]
EXECUTOR_CHECK = ["executor-check", "--task", "whiteboard_erasing", "--out", "{out}.json"]

CASES = {
    # zero and negative counts, bad sizes, non-numbers
    "quickstart-demos-0": (["quickstart", "--out", "{out}", "--demos", "0"], "--demos"),
    "quickstart-steps-neg": (["quickstart", "--out", "{out}", "--steps", "-1"], "--steps"),
    "quickstart-episodes-0": (["quickstart", "--out", "{out}", "--episodes", "0"], "--episodes"),
    "quickstart-workers-0": (["quickstart", "--out", "{out}", "--workers", "0"], "--workers"),
    "quickstart-jobs-neg": (["quickstart", "--out", "{out}", "--jobs", "-2"], "--jobs"),
    "demos-episodes-0": (DEMOS + ["--episodes", "0"], "--episodes"),
    "demos-episodes-neg": (DEMOS + ["--episodes", "-3"], "--episodes"),
    "demos-episodes-text": (DEMOS + ["--episodes", "many"], "--episodes"),
    "demos-workers-0": (DEMOS + ["--workers", "0"], "--workers"),
    "demos-seed-neg": (DEMOS + ["--seed", "-1"], "--seed"),
    "demos-camera-hw": (DEMOS + ["--camera-hw", "0", "-4"], "--camera-hw"),
    "demos-tactile-hw": (DEMOS + ["--tactile-hw", "24", "0"], "--tactile-hw"),
    "view-max-steps-0": (VIEW + ["--max-steps", "0"], "--max-steps"),
    "view-seed-neg": (VIEW + ["--seed", "-2"], "--seed"),
    "train-steps-0": (TRAIN + ["--steps", "0"], "--steps"),
    "train-budget-0": (TRAIN + ["--budget-minutes", "0"], "--budget-minutes"),
    "train-budget-and-steps": (TRAIN + ["--budget-minutes", "5", "--steps", "10"], "--budget-minutes and --steps"),
    "train-seed-neg": (TRAIN + ["--seed", "-1"], "--seed"),
    "train-threads-0": (TRAIN + ["--threads", "0"], "--threads"),
    "train-eval-every-0": (TRAIN + ["--eval-every", "0", "--eval-episodes", "1"], "--eval-every"),
    "train-eval-episodes-neg": (TRAIN + ["--eval-every", "5", "--eval-episodes", "-2"], "--eval-episodes"),
    "train-eval-every-text": (TRAIN + ["--eval-every", "often", "--eval-episodes", "1"], "--eval-every"),
    "train-eval-every-alone": (TRAIN + ["--eval-every", "5"], "--eval-every and --eval-episodes go together"),
    "train-eval-episodes-alone": (TRAIN + ["--eval-episodes", "3"], "--eval-every and --eval-episodes go together"),
    "eval-episodes-0": (EVAL + ["--episodes", "0"], "--episodes"),
    "eval-workers-neg": (EVAL + ["--workers", "-1"], "--workers"),
    "eval-video-neg": (EVAL + ["--video", "-1"], "--video"),
    "eval-max-steps-0": (EVAL + ["--max-steps", "0"], "--max-steps"),
    "eval-n-action-steps-0": (EVAL + ["--n-action-steps", "0"], "--n-action-steps"),
    "eval-ensemble-coeff-nan": (EVAL + ["--ensemble-coeff", "nan"], "--ensemble-coeff"),
    "eval-scene-option-malformed": (EVAL + ["--scene-option", "board_height_mm"], "--scene-option 'board_height_mm': write NAME=VALUE"),
    "executor-check-episodes-0": (EXECUTOR_CHECK + ["--episodes", "0"], "--episodes"),
    "executor-check-max-steps-0": (EXECUTOR_CHECK + ["--episodes", "1", "--max-steps", "0"], "--max-steps"),
    "benchmark-episodes-0": (BENCHMARK + ["--episodes", "0"], "--episodes"),
    "benchmark-steps-0": (BENCHMARK + ["--steps", "0"], "--steps"),
    "benchmark-budget-nan": (BENCHMARK + ["--budget-minutes", "nan"], "--budget-minutes"),
    "benchmark-budget-and-steps": (BENCHMARK + ["--budget-minutes", "5", "--steps", "10"], "--steps, --budget-minutes and --steps-from"),
    "benchmark-demo-episodes-0": (BENCHMARK + ["--demo-episodes", "0"], "--demo-episodes"),
    "benchmark-max-steps-neg": (BENCHMARK + ["--max-steps", "-5"], "--max-steps"),
    "benchmark-workers-0": (BENCHMARK + ["--workers", "0"], "--workers"),
    "benchmark-jobs-0": (BENCHMARK + ["--jobs", "0"], "--jobs"),
    "benchmark-select-every-0": (BENCHMARK + ["--select-every", "0", "--select-episodes", "2"], "--select-every"),
    "benchmark-select-alone": (BENCHMARK + ["--select-every", "100"], "go together"),
    "compare-resamples-0": (["compare", "{dir}", "{dir}", "--resamples", "0"], "--resamples"),
    "tmc-video-reference-neg": (TMC_VIDEO + ["--reference-frame", "-1"], "--reference-frame"),
    "tmc-video-fps-0": (TMC_VIDEO + ["--fps", "0"], "--fps"),
    "tmc-video-max-frames-0": (TMC_VIDEO + ["--max-frames", "0"], "--max-frames"),
    "tmc-video-flow-scale-neg": (TMC_VIDEO + ["--flow-scale", "-1"], "--flow-scale"),
    "tmc-video-tmc-scale-inf": (TMC_VIDEO + ["--tmc-scale", "inf"], "--tmc-scale"),
    "snapshot-scene-steps-neg": (SNAPSHOT + ["--scene-steps", "-1"], "--scene-steps"),
    "snapshot-scale-0": (SNAPSHOT + ["--scale", "0"], "--scale"),
    "snapshot-force-0": (SNAPSHOT + ["--force", "0"], "--force"),
    "snapshot-slide-nan": (SNAPSHOT + ["--slide", "nan"], "--slide"),
    # a file where a folder goes, and outputs that cannot be written (under an existing file)
    "quickstart-out-file": (["quickstart", "--out", "{file}"], "is a file, not a folder"),
    "quickstart-out-under-file": (["quickstart", "--out", "{file}/q"], "cannot be written"),
    "demos-out-file": (["demos", "--task", "whiteboard_erasing", "--out", "{file}"], "is a file, not a folder"),
    "demos-out-under-file": (["demos", "--task", "whiteboard_erasing", "--out", "{file}/d"], "cannot be written"),
    "view-out-under-file": (["view", "--task", "whiteboard_erasing", "--out", "{file}/v.mp4"], "cannot be written"),
    "view-out-suffix": (["view", "--task", "whiteboard_erasing", "--out", "{out}.avi"], "must end in .mp4"),
    "view-png-under-file": (VIEW + ["--png", "{file}/f.png"], "cannot be written"),
    "view-png-suffix": (VIEW + ["--png", "{out}.jpg"], "must end in .png"),
    "train-out-file": (["train", "--policy", "act", "--data", "{dir}", "--out", "{file}"], "is a file, not a folder"),
    "train-out-under-file": (["train", "--policy", "act", "--data", "{dir}", "--out", "{file}/r/s"],
                             "cannot be written"),
    "eval-out-file": (["eval", "--checkpoint", "{dir}", "--out", "{file}"], "is a file, not a folder"),
    "benchmark-out-file": (["benchmark", "--preset", "tiny", "--out", "{file}"], "is a file, not a folder"),
    "benchmark-out-under-file": (["benchmark", "--preset", "tiny", "--out", "{file}/b"], "cannot be written"),
    "executor-check-out-suffix": (EXECUTOR_CHECK[:3] + ["--episodes", "1", "--out", "{out}.txt"], "must end in .json"),
    "executor-check-out-under-file": (EXECUTOR_CHECK[:3] + ["--episodes", "1", "--out", "{file}/c.json"],
                                      "cannot be written"),
    "bench-out-folder": (["bench", "--out", "{dir}"], "is a folder"),
    "bench-out-under-file": (["bench", "--out", "{file}/b.json"], "cannot be written"),
    "tmc-video-out-under-file": (["tmc-video", "{file}", "--out", "{file}/t.mp4"], "cannot be written"),
    "tmc-video-out-suffix": (["tmc-video", "{file}", "--out", "{out}.gif"], "must end in .mp4"),
    "tmc-analysis-out-file": (["tmc-analysis", "--out", "{file}"], "is a file, not a folder"),
    "tmc-analysis-out-under-file": (["tmc-analysis", "--out", "{file}/a"], "cannot be written"),
    "snapshot-out-under-file": (["snapshot", "--out", "{file}/sub/out.png"], "cannot be written"),
    "snapshot-out-suffix": (["snapshot", "--out", "{out}.jpg"], "must end in .png"),
    # missing or wrong-kind inputs
    "train-data-missing": (["train", "--policy", "act", "--data", "{missing}", "--out", "{out}"], "does not exist"),
    "train-data-file": (["train", "--policy", "act", "--data", "{file}", "--out", "{out}"], "give a folder"),
    "train-data-not-a-dataset": (TRAIN, "meta.json does not exist"),
    "eval-checkpoint-missing": (["eval", "--checkpoint", "{missing}", "--out", "{out}"], "does not exist"),
    "eval-checkpoint-empty": (EVAL, "holds no checkpoint"),
    "compare-missing": (["compare", "{missing}", "{dir}"], "does not exist"),
    "compare-no-results": (["compare", "{dir}", "{dir}"], "results.json does not exist"),
    "export-data-missing": (["export", "{missing}", "--out", "{out}"], "does not exist"),
    "export-not-a-dataset": (["export", "{dir}", "--out", "{out}"], "meta.json does not exist"),
    "tmc-video-input-missing": (["tmc-video", "{missing}", "--out", "{out}.mp4"], "does not exist"),
    "tmc-video-input-folder": (["tmc-video", "{dir}", "--out", "{out}.mp4"], "give a file"),
    # unknown names
    "demos-task": (["demos", "--task", "juggling", "--out", "{out}"], "unknown task 'juggling'"),
    "demos-lighting": (DEMOS + ["--lighting", "dark"], "unknown lighting mode 'dark'"),
    "view-task": (["view", "--task", "juggling", "--out", "{out}.mp4"], "unknown task 'juggling'"),
    "view-lighting": (VIEW + ["--lighting", "dark"], "unknown lighting mode 'dark'"),
    "view-variation": (VIEW + ["--variation", "color"], "unknown variation 'color'"),
    "train-policy": (["train", "--policy", "gpt", "--data", "{dir}", "--out", "{out}"], "unknown policy 'gpt'"),
    "train-preset": (TRAIN + ["--preset", "huge"], "unknown preset 'huge'"),
    "train-fusion": (TRAIN + ["--fusion", "sum"], "unknown fusion 'sum'"),
    "train-tactile-repr": (TRAIN + ["--tactile-repr", "depth"], "unknown tactile representation 'depth'"),
    "train-device": (TRAIN + ["--device", "gpu"], "unknown --device 'gpu'"),
    "train-set": (TRAIN + ["--set", "lr"], "not KEY=VALUE"),
    "train-amp": (TRAIN + ["--amp", "fp8"], "unknown --amp mode 'fp8'"),
    "train-nproc-0": (TRAIN + ["--nproc", "0"], "--nproc"),
    "eval-device": (EVAL + ["--device", "tpu"], "unknown --device 'tpu'"),
    "benchmark-device": (BENCHMARK + ["--device", "npu"], "unknown --device 'npu'"),
    "demos-backend": (DEMOS + ["--backend", "spark"], "unknown backend 'spark'"),
    "eval-backend": (EVAL + ["--backend", "dask"], "unknown backend 'dask'"),
    "benchmark-backend": (BENCHMARK + ["--backend", "slurm"], "unknown backend 'slurm'"),
    "export-format": (["export", "{dir}", "--format", "rlds", "--out", "{out}"], "invalid choice: 'rlds'"),
    "export-half-not-a-checkpoint": (["export", "{dir}", "--format", "half", "--out", "{out}"], "checkpoint"),
    "eval-task": (EVAL + ["--task", "juggling"], "unknown task 'juggling'"),
    "eval-lighting": (EVAL + ["--lighting", "dark"], "unknown lighting mode 'dark'"),
    "eval-variation": (EVAL + ["--variation", "color"], "unknown variation 'color'"),
    "eval-executor": (EVAL + ["--executor", "stack"], "invalid choice: 'stack'"),
    "executor-check-spec": (EXECUTOR_CHECK + ["--episodes", "1", "--executor", "ensemble:x"],
                            "bad executor spec 'ensemble:x'"),
    "executor-check-family": (EXECUTOR_CHECK + ["--episodes", "1", "--family", "gpt"], "unknown policy 'gpt'"),
    "executor-check-task": (["executor-check", "--task", "juggling", "--episodes", "1"], "unknown task 'juggling'"),
    "benchmark-preset": (["benchmark", "--preset", "huge", "--out", "{out}"], "unknown preset 'huge'"),
    "benchmark-task": (["benchmark", "--preset", "tiny", "--out", "{out}", "--tasks", "juggling"],
                       "unknown task 'juggling'"),
    "benchmark-method": (BENCHMARK + ["--methods", "gpt"], "unknown method 'gpt'"),
    "benchmark-table": (BENCHMARK + ["--tables", "table9"], "unknown table 'table9'"),
    "benchmark-expert-option": (BENCHMARK + ["--expert-option", "speed"], "write NAME=VALUE"),
    "bench-suite": (["bench", "--out", "{out}.json", "--only", "warp"], "unknown benchmark suite 'warp'"),
    "tmc-video-dis": (TMC_VIDEO + ["--dis", "fast"], "invalid choice: 'fast'"),
    "tmc-analysis-sensor": (["tmc-analysis", "--out", "{out}", "--sensor", "optical"], "invalid choice: 'optical'"),
    "snapshot-scene": (SNAPSHOT + ["--scene", "juggling"], "unknown task 'juggling'"),
    "snapshot-shape": (SNAPSHOT + ["--shape", "blob"], "unknown indenter shape 'blob'"),
    # the command line itself
    "demos-missing-required": (["demos", "--task", "whiteboard_erasing"], "required: --out"),
    "demos-unknown-flag": (DEMOS + ["--frobnicate", "2"], "unrecognized arguments: --frobnicate"),
}


def test_every_command_has_cases():
    assert {args[0] for args, _ in CASES.values()} == set(COMMANDS)


@pytest.fixture
def paths(tmp_path):
    (tmp_path / "file").write_text("keep me")
    (tmp_path / "folder").mkdir()
    return {"out": tmp_path / "out", "file": tmp_path / "file", "dir": tmp_path / "folder",
            "missing": tmp_path / "missing"}


def _alarm(signum, frame):
    raise TimeoutError("the command started real work instead of refusing its input")


@pytest.mark.parametrize("case", CASES)
def test_bad_input_is_refused_in_one_line_and_nothing_is_written(case, paths, tmp_path, capsys):
    argv, says = CASES[case]
    argv = [a.format(**paths) for a in argv]
    before = sorted(tmp_path.rglob("*"))
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(20)
    try:
        rc = main(argv)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith(f"vitacbullet {argv[0]}: error: "), err
    assert says in lines[0] and "Traceback" not in err, err
    assert sorted(tmp_path.rglob("*")) == before  # nothing written, not even an empty folder
    assert paths["file"].read_text() == "keep me"


@pytest.mark.parametrize("argv", [["demos", "--task", "whiteboard_erasing", "--episodes", "0", "--out", "{out}"],
                                  ["snapshot", "--out", "{file}/sub/out.png"]], ids=["demos", "snapshot"])
def test_a_real_process_refuses_in_one_last_line(argv, paths, tmp_path):
    """As a user runs it: the last line of stderr is the error (pybullet may print its banner first)."""
    argv = [a.format(**paths) for a in argv]
    r = subprocess.run([sys.executable, "-m", "vitacbullet.cli", *argv], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith(f"vitacbullet {argv[0]}: error: argument --"), r.stderr
    assert "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "folder"]
