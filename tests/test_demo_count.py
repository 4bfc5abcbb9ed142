"""studies.demo_count: one benchmark per demo-count multiple, the k = 1 points from a base benchmark."""
import json

import pytest
import torch

from studies.demo_count import demo_count
from vitacbullet.data.dataset import load_dataset
from vitacbullet.errors import VitacError


def test_demo_count_runs_each_multiple_and_reads_a_base(tmp_path):
    kw = dict(tasks=["whiteboard_erasing"], methods=["act"], preset="tiny", steps=2, episodes=1, max_steps=3,
              progress=False)
    r = demo_count(tmp_path / "study", multiples=(1, 2), run=True, **kw)
    assert [(x["multiple"], x["demos"], x["finished"]) for x in r["rows"]] == [(1, 2, True), (2, 4, True)]
    one, two = (load_dataset(tmp_path / "study" / f"whiteboard_erasing-x{k}" / "demos" / "whiteboard_erasing")[0]
                for k in (1, 2))
    n = len(one)
    assert torch.equal(two["action"][:n], one["action"])  # the same seed: the larger set holds the smaller
    assert "| whiteboard_erasing | ACT* | 4 |" in (tmp_path / "study" / "demo_count.md").read_text()
    assert (tmp_path / "study" / "demo_count.png").stat().st_size > 3000
    # a base benchmark gives the k = 1 point, read and not run; a missing multiple is reported as not run
    base = tmp_path / "study" / "whiteboard_erasing-x1"
    r2 = demo_count(tmp_path / "report", multiples=(1, 3), base=base, **kw)
    # with a base and no --steps, the other counts train for the base's steps, not a budget of their own
    r3 = demo_count(tmp_path / "equal", multiples=(1, 2), base=base, run=True, **dict(kw, steps=None))
    assert r3["rows"][1]["finished"] and r3["rows"][1]["steps"] == r2["rows"][0]["steps"] == 2
    assert r2["rows"][0]["finished"] and r2["rows"][0]["folder"] == str(base)
    assert r2["rows"][1] == {**r2["rows"][1], "finished": False, "demos": 6}
    assert json.loads((tmp_path / "report" / "demo_count.json").read_text())["base"] == str(base)
    with pytest.raises(VitacError, match="holds no benchmark"):
        demo_count(tmp_path / "x", base=tmp_path / "nothing", **kw)
    with pytest.raises(VitacError, match="unknown method"):
        demo_count(tmp_path / "x", **dict(kw, methods=["gpt"]))
