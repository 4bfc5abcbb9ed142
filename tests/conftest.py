"""Shared fixtures: one tiny real demo dataset, recorded once per session (DIRECT mode, tiny images)."""
import sys
from pathlib import Path

import pytest

# studies/ is not installed: its scripts run from the repository root, and so do their tests
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DEMO_KW = dict(camera_hw=(24, 24), tactile_hw=(18, 24))


@pytest.fixture(scope="session")
def tiny_demos(tmp_path_factory):
    from vitacbullet.data.demos import DemoRecorder

    out = tmp_path_factory.mktemp("demos") / "wb"
    meta = DemoRecorder("whiteboard_erasing", 2, out, seed=3, env_kwargs=DEMO_KW, progress=False).run()
    return out, meta


@pytest.fixture(scope="session")
def tiny_checkpoint(tiny_demos, tmp_path_factory):
    """An ACT checkpoint after two optimizer steps: enough to exercise evaluation, not to succeed."""
    from vitacbullet.training.loop import train

    out = tmp_path_factory.mktemp("runs") / "act"
    train("act", tiny_demos[0], out, preset="tiny", steps=2, progress=False)
    return out
