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
