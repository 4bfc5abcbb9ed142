"""MP4 writing and the frame-stacking tool used to look at failures."""
import cv2
import numpy as np
import pytest

from vitacbullet.errors import VitacError
from vitacbullet.evaluation.video import main, stack_frames, write_mp4


def test_stack_frames_picks_the_requested_steps(tmp_path):
    levels = [0, 80, 160, 240]  # one flat grey level per frame, so each frame is recognisable after H.264
    frames = [np.full((32, 48, 3), v, np.uint8) for v in levels]
    video = write_mp4(tmp_path / "ep.mp4", frames)
    out = stack_frames(video, [3, 1], tmp_path / "f.png")
    img = cv2.imread(str(out))
    assert img.shape == (64, 48, 3)
    assert abs(float(img[:32].mean()) - 240) < 6 and abs(float(img[32:].mean()) - 80) < 6
    with pytest.raises(VitacError, match="outside"):
        stack_frames(video, [4], tmp_path / "g.png")
    assert not (tmp_path / "g.png").exists()
    assert main([str(tmp_path / "missing.mp4"), "--steps", "0", "--out", str(tmp_path / "h.png")]) == 2
    (tmp_path / "bad.mp4").write_bytes(b"not a video")
    with pytest.raises(VitacError, match="cannot read"):
        stack_frames(tmp_path / "bad.mp4", [0], tmp_path / "i.png")
