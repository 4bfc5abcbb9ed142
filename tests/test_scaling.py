"""Beyond one process: devices (cpu, cuda, auto), bf16 autocast, and data-parallel training (torchrun)."""
import json
import os
import socket
import subprocess
import sys

import pytest
import torch
from tensordict import TensorDict

from vitacbullet.errors import VitacError
from vitacbullet.training.devices import resolve_device
from vitacbullet.training.distributed import Group, strip_nproc
from vitacbullet.training.loop import train

cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU here")


def test_auto_is_the_gpu_when_there_is_one_and_bad_devices_are_refused():
    assert resolve_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    for bad in ("tpu", "gpu0", f"cuda:{torch.cuda.device_count()}"):
        with pytest.raises(VitacError, match="--device"):
            resolve_device(bad)


def test_bf16_autocast_changes_the_numbers_and_is_kept_for_resume(tiny_demos, tmp_path):
    data = tiny_demos[0]
    full = train("act", data, tmp_path / "fp32", preset="tiny", steps=3, progress=False)
    half = train("act", data, tmp_path / "bf16", preset="tiny", steps=3, progress=False, amp="bf16")
    cfg = json.loads((tmp_path / "bf16" / "checkpoints" / "step_00000003" / "config.json").read_text())
    assert cfg["train"]["amp"] == "bf16"
    # bf16 rounding shows in the loss (a no-op autocast would give the float32 run's number exactly) ...
    assert half["train"]["loss"] != full["train"]["loss"]
    assert abs(half["train"]["loss"] - full["train"]["loss"]) < 0.1 * full["train"]["loss"]  # ... and only there
    with pytest.raises(VitacError, match="amp"):
        train("act", data, tmp_path / "bf16", preset="tiny", steps=4, progress=False, resume=True)


@cuda
def test_a_checkpoint_trained_on_the_gpu_evaluates_on_the_cpu_and_back(tiny_demos, tmp_path):
    from vitacbullet.evaluation.rollout import evaluate
    train("act", tiny_demos[0], tmp_path / "run", preset="tiny", steps=3, progress=False, device="cuda", amp="bf16")
    for dev in ("cpu", "cuda"):
        r = evaluate(tmp_path / "run", 1, tmp_path / f"eval_{dev}", max_steps=5, progress=False, device=dev)
        assert r["episodes"] == 1


class _Toy(torch.nn.Module):
    def __init__(self):
        super().__init__()
        torch.manual_seed(0)
        self.net = torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.Tanh(), torch.nn.Linear(8, 1))

    def loss(self, batch):
        return TensorDict({"loss_mse": ((self.net(batch["x"]) - batch["y"]) ** 2).mean()}, [])


def _toy_batch():
    g = torch.Generator().manual_seed(1)
    return TensorDict({"x": torch.randn(8, 3, generator=g), "y": torch.randn(8, 1, generator=g)}, [8])


def _total(out):
    return out["loss_mse"]


def _rank(rank, port, out):
    os.environ.update(RANK=str(rank), WORLD_SIZE="2", LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    group = Group("cpu")
    model = _Toy()
    ddp = group.wrap(model, _total)  # kept: its reducer's hooks do the all-reduce during backward
    loss, _ = ddp(group.shard(_toy_batch()))
    loss.backward()
    torch.save([p.grad for p in model.parameters()], f"{out}/grads_{rank}.pt")
    del ddp  # its reducer before the process group, as loop.py does: the other order can hang in gloo
    group.close()


def test_two_ranks_average_their_shards_gradients_into_the_full_batchs(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    torch.multiprocessing.spawn(_rank, args=(port, str(tmp_path)), nprocs=2, join=True)
    model = _Toy()
    _total(model.loss(_toy_batch())).backward()
    for rank in (0, 1):
        got = torch.load(tmp_path / f"grads_{rank}.pt", weights_only=True)
        for g, want in zip(got, (p.grad for p in model.parameters())):
            torch.testing.assert_close(g, want, rtol=1e-5, atol=1e-7)
    # one rank's shard alone is not the full batch's gradient: the check above needs the all-reduce
    alone = _Toy()
    _total(alone.loss(_toy_batch()[0::2])).backward()
    assert not torch.allclose(next(alone.parameters()).grad, next(model.parameters()).grad)


def test_strip_nproc_drops_only_the_launch_option():
    assert strip_nproc(["train", "--nproc", "2", "--out", "r", "--nproc=4", "--steps", "3"]) == \
        ["train", "--out", "r", "--steps", "3"]


def _cli(*args, cwd):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "vitacbullet.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_train_nproc_2_matches_one_process_and_resumes(tiny_demos, tmp_path):
    data = str(tiny_demos[0])
    base = ["train", "--policy", "act", "--preset", "tiny", "--data", data, "--no-progress"]
    one = _cli(*base, "--steps", "20", "--out", "one", cwd=tmp_path)
    two = _cli(*base, "--steps", "20", "--out", "two", "--nproc", "2", cwd=tmp_path)
    assert one.returncode == 0 and two.returncode == 0, two.stderr[-2000:]
    s1 = json.loads((tmp_path / "one" / "train_summary.json").read_text())
    s2 = json.loads((tmp_path / "two" / "train_summary.json").read_text())
    assert s2["ddp"] == {"world_size": 2, "backend": "gloo", "weight_spread": 0.0}
    assert "ddp" not in s1
    # the same global batch and initial weights: the losses differ only by the ranks' own CVAE noise
    # (other seeds move this loss by about 60 % on this tiny run)
    assert abs(s2["train"]["loss"] - s1["train"]["loss"]) < 0.15 * s1["train"]["loss"]
    more = _cli(*base, "--steps", "30", "--out", "two", "--nproc", "2", "--resume", cwd=tmp_path)
    assert more.returncode == 0, more.stderr[-2000:]
    s3 = json.loads((tmp_path / "two" / "train_summary.json").read_text())
    assert s3["steps_done"] == 30 and s3["ddp"]["weight_spread"] == 0.0
    odd = _cli(*base, "--steps", "2", "--out", "odd", "--nproc", "2", "--set", "batch_size=7", cwd=tmp_path)
    assert odd.returncode != 0 and "does not split over 2 processes" in odd.stderr


def test_a_lerobot_export_reads_back_frame_for_frame_and_trains(tiny_demos, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    from vitacbullet.cli import main
    from vitacbullet.data.dataset import load_dataset
    src, _ = tiny_demos
    assert main(["export", str(src), "--format", "lerobot", "--out", str(tmp_path / "lr"), "--no-progress"]) == 0
    info = json.loads((tmp_path / "lr" / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_episodes"] == 2
    assert info["features"]["observation.images.tactile_left"]["dtype"] == "image"
    frames = pq.read_table(tmp_path / "lr" / "data" / "chunk-000" / "file-000.parquet")
    assert {"observation.state", "action", "episode_index", "frame_index", "timestamp", "index",
            "task_index", "observation.tmc.left", "privileged.board_force"} <= set(frames.column_names)
    stats = json.loads((tmp_path / "lr" / "meta" / "stats.json").read_text())
    assert len(stats["observation.images.third"]["mean"]) == 3  # per channel
    a, meta_a = load_dataset(src)
    b, meta_b = load_dataset(tmp_path / "lr")
    assert meta_b["task"] == meta_a["task"] and b.batch_size == a.batch_size
    for k in a.keys(include_nested=True, leaves_only=True):  # PNG images and float arrays: exact
        assert b.get(k).dtype == a.get(k).dtype and torch.equal(b.get(k), a.get(k)), k
    s = train("act", tmp_path / "lr", tmp_path / "run", preset="tiny", steps=2, progress=False)
    assert s["steps_done"] == 2


def test_a_lerobot_dataset_we_did_not_export_is_refused_in_one_line(tiny_demos, tmp_path):
    pytest.importorskip("pyarrow")
    from vitacbullet.cli import main
    from vitacbullet.data.dataset import load_dataset
    main(["export", str(tiny_demos[0]), "--out", str(tmp_path / "lr"), "--no-progress"])
    info_file = tmp_path / "lr" / "meta" / "info.json"
    info = json.loads(info_file.read_text())
    info_file.write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    with pytest.raises(VitacError, match="codebase version 'v2.1'"):
        load_dataset(tmp_path / "lr")
    info.pop("vitacbullet")
    info_file.write_text(json.dumps(info))
    with pytest.raises(VitacError, match="not exported by vitacbullet"):
        load_dataset(tmp_path / "lr")
    assert main(["export", str(tiny_demos[0]), "--out", str(tmp_path / "lr")]) != 0  # not empty: refused


def test_a_plain_install_pulls_no_ray_and_no_lerobot_dependency():
    import configparser
    from pathlib import Path
    cfg = configparser.ConfigParser()
    cfg.read(Path(__file__).resolve().parents[1] / "setup.cfg")
    plain = cfg["options"]["install_requires"].lower()
    extras = cfg["options.extras_require"]
    for name in ("ray", "pyarrow", "lerobot", "pandas", "datasets"):
        assert name not in plain, name
    assert "ray" in extras["ray"] and "pyarrow" in extras["lerobot"]
