"""MP4 writing (imageio-ffmpeg ships its own ffmpeg binary, so this works offline)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def write_mp4(path, frames, fps: float = 20.0) -> Path:
    """Write uint8 (H, W, 3) frames as H.264; odd sizes are padded to even (yuv420p needs them)."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:  # frames may be a generator doing real work: a failure must not leave a half-written file
        with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=1,
                                ffmpeg_log_level="error", pixelformat="yuv420p") as w:
            for f in frames:
                f = np.asarray(f, np.uint8)
                h, wd = f.shape[:2]
                if h % 2 or wd % 2:
                    f = np.pad(f, ((0, h % 2), (0, wd % 2), (0, 0)))
                w.append_data(np.ascontiguousarray(f))
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
