"""Atomic writes: the old file survives a failed write, and new files get the usual permissions."""
import json
import os
import stat

import pytest

from vitacbullet.io import write_bytes_atomic, write_json_atomic


def test_atomic_write_keeps_old_file_and_uses_umask_mode(tmp_path):
    p = tmp_path / "r.json"
    write_json_atomic(p, {"a": 1})
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask  # not mkstemp's 0600
    with pytest.raises(TypeError):
        write_json_atomic(p, {"a": object()})  # fails while encoding: nothing written
    assert json.loads(p.read_text()) == {"a": 1}

    with pytest.raises(TypeError):
        write_bytes_atomic(p, None)  # fails inside the write: the temp file is removed, the old file kept
    assert json.loads(p.read_text()) == {"a": 1}
    assert [f.name for f in tmp_path.iterdir()] == ["r.json"]


HOLDER = """
import sys, time
from vitacbullet.io import exclusive_dir
with exclusive_dir(sys.argv[1], "a test holder"):
    print("held", flush=True)
    time.sleep(120)
"""


def _hold_in_another_process(path):
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(path)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_an_output_folder_is_written_by_one_process_at_a_time(tmp_path, tiny_demos, tiny_checkpoint):
    """A second training, evaluation or benchmark into a folder another process is writing to is
    refused with an error that says so; once that process is killed, the folder is free again (the
    kernel drops the lock), and a resume goes on."""
    from vitacbullet.benchmark.cells import Benchmark
    from vitacbullet.evaluation.rollout import evaluate
    from vitacbullet.training.loop import train
    from vitacbullet.errors import VitacError

    run, ev, bench = tmp_path / "run", tmp_path / "ev", tmp_path / "bench"
    holders = [_hold_in_another_process(d) for d in (run, ev, bench)]
    try:
        with pytest.raises(VitacError, match="in use by another process"):
            train("act", tiny_demos[0], run, preset="tiny", steps=1, progress=False)
        with pytest.raises(VitacError, match="in use by another process"):
            evaluate(tiny_checkpoint, 1, ev, progress=False, max_steps=2)
        b = Benchmark(bench, preset="tiny", episodes=1, tasks=["whiteboard_erasing"], methods=["act"],
                      tables=["table1"], progress=False)
        with pytest.raises(VitacError, match="in use by another process"):
            b.run()
        b.run(report_only=True)  # reading the finished cells needs no lock
    finally:
        for h in holders:
            h.kill()
            h.wait()
    assert not any(run.iterdir())  # the refused training wrote nothing
    train("act", tiny_demos[0], run, preset="tiny", steps=1, progress=False)  # free after the kill
    evaluate(tiny_checkpoint, 1, ev, progress=False, max_steps=2)


def test_a_refused_or_failed_job_leaves_no_empty_folder(tmp_path):
    from vitacbullet.training.loop import train
    from vitacbullet.errors import VitacError

    with pytest.raises(VitacError):
        train("act", tmp_path / "no_such_demos", tmp_path / "run", preset="tiny", steps=1, progress=False)
    assert not (tmp_path / "run").exists()
    (tmp_path / "file").write_text("keep me")
    with pytest.raises(VitacError, match="is a file, not a folder"):  # an --out that is a file: named, kept
        train("act", tmp_path / "no_such_demos", tmp_path / "file", preset="tiny", steps=1, progress=False)
    assert (tmp_path / "file").read_text() == "keep me"


def test_output_and_input_checks_refuse_before_anything_is_made(tmp_path):
    """An output under an existing file, a file where a folder goes (and the reverse), a wrong suffix and a
    missing input are each refused with a VitacError naming the path; nothing is created or changed."""
    from vitacbullet.errors import VitacError
    from vitacbullet.io import check_input, check_output_dir, check_output_file, exclusive_dir

    f = tmp_path / "file"
    f.write_text("keep me")
    assert check_output_dir(tmp_path / "a" / "b", "x") == tmp_path / "a" / "b"  # makeable: accepted, not made
    assert check_output_file(tmp_path / "a" / "c.png", "x", ".png") == tmp_path / "a" / "c.png"
    assert check_output_file(f, "x") == f  # an existing file may be replaced
    for call, says in ((lambda: check_output_dir(f, "x"), "is a file, not a folder"),
                       (lambda: check_output_dir(f / "sub" / "deeper", "x"), f"{f} is a file, not a folder"),
                       (lambda: check_output_file(f / "sub" / "out.png", "x", ".png"), "out.png cannot be written"),
                       (lambda: check_output_file(tmp_path, "x"), "is a folder"),
                       (lambda: check_output_file(tmp_path / "o.jpg", "x", ".png"), "must end in .png"),
                       (lambda: check_input(tmp_path / "nope", "dataset"), "dataset"),
                       (lambda: check_input(f, "dataset", "folder"), "give a folder"),
                       (lambda: check_input(tmp_path, "video", "file"), "give a file")):
        with pytest.raises(VitacError, match=says):
            call()
    with pytest.raises(VitacError, match="cannot be written"):  # was a NotADirectoryError traceback
        with exclusive_dir(f / "run", "a test"):
            pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"] and f.read_text() == "keep me"
