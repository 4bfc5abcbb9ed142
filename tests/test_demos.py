"""Demonstration recording: collectors -> memmap dataset, determinism, resume after a kill, bad input."""
import json
import signal
import subprocess
import sys
import time

import pytest
import torch
from tensordict import TensorDict

from vitacbullet.data.demos import DemoRecorder
from vitacbullet.errors import VitacError

from conftest import DEMO_KW as KW


@pytest.fixture(scope="module")
def recorded(tiny_demos):
    return tiny_demos


def test_dataset_follows_the_contract(recorded):
    out, meta = recorded
    td = TensorDict.load_memmap(out / "data")
    assert meta["episodes"] == 2 and meta["frames"] == td.shape[0]
    assert set(td["episode"].unique().tolist()) == {0, 1}
    for key in [("pixels", "third"), ("tactile", "left"), ("tmc", "right"), "proprio", "action", "step",
                ("stage", "whole_task")]:
        assert key in td.keys(True), key
    assert td["tmc", "left"].dtype == torch.float32 and td["tmc", "left"].shape[1:] == (18, 24)
    # every default demo's label is one to imitate; the flag is no observation and no privileged entry
    assert td["action_valid"].dtype == torch.bool and bool(td["action_valid"].all())
    assert "action_valid" not in meta["obs_keys"] and not any(k.startswith("expert_action") for k in td["privileged"].keys())
    # only successful episodes are kept: the last frame of each episode reached the whole task
    for e in (0, 1):
        m = td["episode"] == e
        assert td["stage", "whole_task"][m][-1] and td["step"][m][0] == 0
        # TMC is zero on an episode's first frame (T0 is the reference)
        assert torch.count_nonzero(td["tmc", "left"][m][0]) == 0
    assert 0 < meta["expert_success_rate"] <= 1 and meta["attempted"] >= 2
    assert not (out / "episodes").exists()  # per-episode folders are folded into data/
    # corrective data by default: the task's DART level, and each demo goes on past its success
    from vitacbullet.tasks.whiteboard_erasing import WhiteboardErasing as WB
    assert meta["action_noise"] == WB.demo_action_noise > 0 and meta["after_success"] == WB.demo_after_success > 0
    for e in (0, 1):
        done = td["stage", "second_erase"][td["episode"] == e]
        assert int(done.sum()) == WB.demo_after_success + 1, "success, then demo_after_success more steps"


def test_action_noise_zero_records_the_clean_expert(tmp_path):
    import argparse

    from vitacbullet.commands.demos import add_arguments, env_kwargs_from

    p = argparse.ArgumentParser()
    add_arguments(p)
    base = ["--task", "whiteboard_erasing", "--out", str(tmp_path / "d")]
    assert "action_noise" not in env_kwargs_from(p.parse_args(base))  # the task's level, below
    kw = env_kwargs_from(p.parse_args(base + ["--action-noise", "0"]))
    assert kw["action_noise"] == 0.0
    assert DemoRecorder("whiteboard_erasing", 1, tmp_path / "d", env_kwargs=kw).env_kwargs["action_noise"] == 0.0
    assert DemoRecorder("whiteboard_erasing", 1, tmp_path / "e").env_kwargs["action_noise"] > 0


def test_two_workers_give_byte_identical_data(recorded, tmp_path):
    out, _ = recorded
    DemoRecorder("whiteboard_erasing", 2, tmp_path / "w2", seed=3, workers=2, env_kwargs=KW, progress=False).run()
    a, b = TensorDict.load_memmap(out / "data"), TensorDict.load_memmap(tmp_path / "w2" / "data")
    assert a.shape == b.shape
    for k in a.keys(True, True):
        assert torch.equal(a[k], b[k]), k


def test_consolidation_streams_episodes_in_order(tmp_path):
    """The kept episodes are copied one by one into data/ (not concatenated in RAM: the whiteboard's
    flow dataset is ~16 GB), in attempt order, each frame with its episode index; a failed attempt
    between them leaves no trace."""
    rec = DemoRecorder("whiteboard_erasing", 2, tmp_path / "d", env_kwargs=KW, progress=False)
    eps = {}
    for k, n in ((0, 3), (2, 5)):
        ep = TensorDict({"proprio": torch.randn(n, 4), "action": torch.randn(n, 2),
                         "step": torch.arange(n), "tactile": {"left": torch.randint(0, 255, (n, 6, 8, 3), dtype=torch.uint8)}},
                        batch_size=[n])
        ep.memmap_(tmp_path / "d" / "episodes" / f"{k:06d}")
        eps[k] = ep.clone()
    done = {0: {"success": True}, 1: {"success": False, "failure": "timeout"}, 2: {"success": True}}
    meta = rec._consolidate([0, 2], done)
    td = TensorDict.load_memmap(tmp_path / "d" / "data")
    assert td.shape == (8,) and meta["frames"] == 8 and meta["episode_lengths"] == [3, 5]
    assert td["episode"].tolist() == [0] * 3 + [1] * 5
    for key in ("proprio", "action", "step", ("tactile", "left")):
        assert torch.equal(td[key], torch.cat([eps[0][key], eps[2][key]])), key
    assert meta["attempted"] == 3 and not (tmp_path / "d" / "episodes").exists()


def test_existing_output_needs_resume(recorded):
    out, _ = recorded
    with pytest.raises(VitacError, match="new --out"):
        DemoRecorder("whiteboard_erasing", 2, out, seed=3, env_kwargs=KW, progress=False)


def test_resume_after_kill_keeps_finished_episodes(recorded, tmp_path):
    out_ref, _ = recorded
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "vitacbullet.cli", "demos", "--task", "whiteboard_erasing", "--episodes", "2",
           "--out", str(out), "--seed", "3", "--camera-hw", "24", "24", "--tactile-hw", "18", "24", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not list((out / "attempts").glob("*.json")):
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    first = sorted(p.name for p in (out / "attempts").glob("*.json"))
    assert first, "no attempt finished before the kill"
    assert not (out / "data").exists()
    r = subprocess.run(cmd[:-1] + ["--resume", "--no-progress"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    summary = next(line for line in r.stdout.splitlines() if line.startswith("{"))
    assert json.loads(summary)["episodes"] == 2
    assert "expected size on disk" in r.stdout
    a, b = TensorDict.load_memmap(out_ref / "data"), TensorDict.load_memmap(out / "data")
    for k in a.keys(True, True):
        assert torch.equal(a[k], b[k]), k


def test_bad_arguments_are_one_line_errors(tmp_path):
    r = subprocess.run([sys.executable, "-m", "vitacbullet.cli", "demos", "--task", "juggling", "--episodes", "1",
                        "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert r.returncode == 2 and "unknown task 'juggling'" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "vitacbullet.cli", "demos", "--task", "whiteboard_erasing",
                        "--episodes", "1", "--out", str(tmp_path / "y"), "--action-noise", "-1"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "action_noise must be" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "y").exists()  # refused before anything was written
    for task, option, says in (("lightbulb_insertion", "off_fit_share=2", "must be a number in [0.0, 1.0]"),
                               ("lightbulb_insertion", "off_fit_share", "write NAME=VALUE"),
                               ("tube_collection", "off_fit_share=0.5", "has no option 'off_fit_share'")):
        r = subprocess.run([sys.executable, "-m", "vitacbullet.cli", "demos", "--task", task, "--episodes", "1",
                            "--out", str(tmp_path / "z"), "--expert-option", option], capture_output=True, text=True)
        assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr, (option, r.stderr)
        assert not (tmp_path / "z").exists()
