"""Datasets handed over by someone else: loading never unpickles, and data of another sensor revision is
refused by training and evaluation (``SENSOR_REVISION``), each as a one-line error."""
import json
import os
import shutil

import pytest
from tensordict import TensorDict

import vitacbullet.data.dataset as dataset
from vitacbullet.cli import main
from vitacbullet.data.dataset import load_dataset
from vitacbullet.data.demos import DemoRecorder
from vitacbullet.data.synthetic import write_synthetic_dataset
from vitacbullet.errors import VitacError
from vitacbullet.tactile import config

SMALL = dict(episodes=2, steps=4, camera_hw=(16, 16), tactile_hw=(12, 16))


class _WritesMarker:
    """A non-tensor value whose pickle, when loaded, runs a shell command: what a hostile dataset holds."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch '{self.marker}'",)


def _hostile_dataset(tmp_path):
    """A valid synthetic dataset plus a pickled NonTensorData leaf that creates ``marker`` when unpickled."""
    path = write_synthetic_dataset(tmp_path / "hostile", **SMALL)
    marker = tmp_path / "marker"
    td = TensorDict.load_memmap(path / "data").clone()  # trusted here: written just above
    td.set_non_tensor("note", _WritesMarker(marker))
    shutil.rmtree(path / "data")
    td.memmap_(path / "data")
    assert (path / "data" / "note" / "other.pickle").exists() and not marker.exists()
    return path, marker


def test_a_pickled_leaf_is_refused_without_running_it(tmp_path, capsys):
    path, marker = _hostile_dataset(tmp_path)
    with pytest.raises(VitacError, match=r"dataset memmap .*hostile/data holds pickled non-tensor data "
                                         r"\(note/other\.pickle\).*re-record the dataset") as e:
        load_dataset(path)
    assert "\n" not in str(e.value) and not marker.exists()

    out = tmp_path / "run"
    rc = main(["train", "--policy", "act", "--data", str(path), "--out", str(out), "--preset", "tiny",
               "--steps", "1", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and not marker.exists()
    assert err.startswith("vitacbullet train: error: dataset memmap ") and "pickled" in err and "\n" not in err
    assert not (out / "checkpoints").exists()


def test_the_refusal_does_not_depend_on_knowing_the_pickle_file_names(tmp_path, monkeypatch):
    """``allow_pickle=False`` is what keeps the code from running: with the file-name scan blinded, the
    load still refuses the pickle (tensordict's own check) and the marker is still not written."""
    path, marker = _hostile_dataset(tmp_path)
    monkeypatch.setattr(dataset, "_PICKLE_FILES", ())
    with pytest.raises(VitacError, match=r"holds pickled non-tensor data \(a pickled entry\)"):
        load_dataset(path)
    assert not marker.exists()


def test_recording_refuses_a_pickled_episode_left_in_the_folder(tmp_path):
    """``--resume`` folds episodes found in the output folder into the dataset: those are loaded without
    pickle too (one planted there is refused, naming the episode folder)."""
    out = tmp_path / "rec"
    rec = DemoRecorder("whiteboard_erasing", 1, out, seed=3, env_kwargs={"camera_hw": (24, 24)}, progress=False)
    ep = out / "episodes" / "000000"
    marker = tmp_path / "marker"
    td = TensorDict({"action": TensorDict.load_memmap(write_synthetic_dataset(tmp_path / "s", **SMALL) / "data")
                     ["action"].clone()}, batch_size=[9])
    td.set_non_tensor("note", _WritesMarker(marker))
    td.memmap_(ep)
    with pytest.raises(VitacError, match=r"recorded episode .*episodes/000000 holds pickled.*delete that folder"):
        rec._consolidate([0], {0: {"attempt": 0, "success": True}})
    assert not marker.exists()


def _with_sensor_revision(path, revision):
    meta = json.loads((path / "meta.json").read_text())
    if revision is None:
        meta.pop("sensor_revision", None)
    else:
        meta["sensor_revision"] = revision
    (path / "meta.json").write_text(json.dumps(meta))
    return path


def test_training_refuses_demos_of_another_sensor_revision_and_accepts_unrecorded_ones(tmp_path, capsys):
    other = _with_sensor_revision(write_synthetic_dataset(tmp_path / "other", **SMALL), config.SENSOR_REVISION + 1)
    out = tmp_path / "run"
    rc = main(["train", "--policy", "act", "--data", str(other), "--out", str(out), "--preset", "tiny",
               "--steps", "1", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and not (out / "checkpoints").exists()
    assert err.startswith(f"vitacbullet train: error: dataset {other} was made with revision "
                          f"{config.SENSOR_REVISION + 1} of the gel sensor") and err.endswith("record the demos again")

    # no key (a user's own recording, the synthetic datasets): loads, trains, and the checkpoint says so
    plain = write_synthetic_dataset(tmp_path / "plain", **SMALL)
    assert "sensor_revision" not in load_dataset(plain)[1]
    assert main(["train", "--policy", "act", "--data", str(plain), "--out", str(out), "--preset", "tiny",
                 "--steps", "1", "--no-progress"]) == 0
    cfg = json.loads(next((out / "checkpoints").glob("step_*/config.json")).read_text())
    assert cfg["data"]["sensor_revision"] is None


def test_demos_record_the_sensor_revision_and_checkpoints_carry_it(tiny_demos, tiny_checkpoint, tmp_path,
                                                                   monkeypatch):
    """Recorded demos say which sensor made them; after a sensor change (SENSOR_REVISION bumped) training on
    them and evaluating a checkpoint trained on them are one-line errors that say what to redo."""
    from vitacbullet.evaluation.rollout import evaluate
    from vitacbullet.training.checkpoint import read_config, resolve_checkpoint
    from vitacbullet.training.loop import train

    assert tiny_demos[1]["sensor_revision"] == config.SENSOR_REVISION == 1
    assert tiny_demos[1]["sensor"] == "dense"  # the sensor kind's name, under its original key
    assert read_config(resolve_checkpoint(tiny_checkpoint))["data"]["sensor_revision"] == 1
    monkeypatch.setattr(config, "SENSOR_REVISION", 2)
    refused = {  # what is refused, the fix its error names, and how to ask for it
        "dataset": ("record the demos again",
                    lambda: train("act", tiny_demos[0], tmp_path / "run", preset="tiny", steps=1, progress=False)),
        "checkpoint": ("train it again on demos of this version",
                       lambda: evaluate(tiny_checkpoint, 1, tmp_path / "eval", progress=False)),
    }
    for what, (fix, call) in refused.items():
        with pytest.raises(VitacError, match=rf"^{what} .* was made with revision 1 of the gel sensor, but this "
                                             rf"version's sensor is revision 2 .*; {fix}$"):
            call()
    assert not (tmp_path / "run").exists() and not (tmp_path / "eval" / "episodes").exists()
