"""``--backend ray``: the same demos, evaluation outcomes and benchmark cells as a local run, on a local
Ray instance of 2 CPUs that the tests start (skipped where Ray is not installed)."""
import json

import pytest
import torch

ray = pytest.importorskip("ray")

from conftest import DEMO_KW  # noqa: E402
from vitacbullet.data.dataset import load_dataset  # noqa: E402
from vitacbullet.data.demos import DemoRecorder  # noqa: E402
from vitacbullet.evaluation.rollout import evaluate  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"OMP_NUM_THREADS": "1"}})
    yield
    ray.shutdown()


def test_ray_demos_are_the_local_demos_byte_for_byte(tiny_demos, tmp_path):
    local, meta_local = tiny_demos  # DemoRecorder("whiteboard_erasing", 2, seed=3, env_kwargs=DEMO_KW)
    meta = DemoRecorder("whiteboard_erasing", 2, tmp_path / "ray", seed=3, env_kwargs=DEMO_KW, progress=False,
                        workers=2, backend="ray").run()
    a, _ = load_dataset(local)
    b, _ = load_dataset(tmp_path / "ray")
    assert a.batch_size == b.batch_size
    for k in a.keys(include_nested=True, leaves_only=True):
        assert a.get(k).dtype == b.get(k).dtype and torch.equal(a.get(k), b.get(k)), k
    assert {k: v for k, v in meta.items() if k != "recorded"} == \
        {k: v for k, v in meta_local.items() if k != "recorded"}


def test_ray_evaluation_repeats_the_local_outcomes(tiny_checkpoint, tmp_path):
    kw = dict(max_steps=8, progress=False, video=1)
    here = evaluate(tiny_checkpoint, 3, tmp_path / "local", **kw)
    there = evaluate(tiny_checkpoint, 3, tmp_path / "ray", backend="ray", workers=2, **kw)
    assert there["per_episode"] == here["per_episode"] and len(there["per_episode"]) == 3
    assert [p.split("/")[-1] for p in there["videos"]] == ["episode_000.mp4"]
    # resumable as a local evaluation: a finished episode is kept, the others are run again
    (tmp_path / "ray" / "episodes" / "0002.json").unlink()
    again = evaluate(tiny_checkpoint, 3, tmp_path / "ray", backend="ray", workers=2, resume=True, **kw)
    assert again["per_episode"] == here["per_episode"]


def test_ray_benchmark_cells_repeat_the_sequential_run(tmp_path, monkeypatch):
    import vitacbullet.benchmark.cells as bm
    from vitacbullet.training.checkpoint import load_weights, resolve_checkpoint

    kw = dict(preset="tiny", episodes=2, tasks=["whiteboard_erasing"], methods=["act"], demo_episodes=1,
              tables=["table1"], steps=3, max_steps=4, progress=False, workers=1)
    monkeypatch.setattr(bm, "usable_cores", lambda: 1)  # one thread per training in both runs
    bm.Benchmark(tmp_path / "seq", **kw).run()
    rep = bm.Benchmark(tmp_path / "ray", backend="ray", jobs=2, **kw).run()
    assert [r["method"] for r in rep["table1"]] == ["act"]
    runs = [tmp_path / d / "runs" / "whiteboard_erasing" / "act" for d in ("seq", "ray")]
    a, b = (load_weights(resolve_checkpoint(r)) for r in runs)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    evals = [tmp_path / d / "evals" / "whiteboard_erasing" / "act" / "none-none" / "results.json" for d in ("seq", "ray")]
    ea, eb = (json.loads(f.read_text())["per_episode"] for f in evals)
    assert ea == eb and len(ea) == 2
