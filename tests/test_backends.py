"""The local process pool behind ``--workers N``: results in finishing order, stop on demand, dead workers."""
import os
import time

import pytest

from vitacbullet.backends import ProcessPool, pool_for, run_all
from vitacbullet.errors import VitacError


def _square_after(x, delay):
    time.sleep(delay)
    return x * x


def _die(_):
    os._exit(3)


def test_run_all_returns_every_result_and_pool_for_picks_the_pool():
    assert pool_for("local", 1) is None
    got = {}
    run_all(ProcessPool(2), _square_after, [(k, 0.0) for k in range(5)], lambda job, r: got.update({job[0]: r}),
            limit=2)
    assert got == {k: k * k for k in range(5)}


def test_a_stop_ends_the_units_still_running_without_waiting_for_them():
    seen = []
    t = time.perf_counter()
    # the first unit ends at once and asks to stop; the second would sleep 60 s
    run_all(ProcessPool(2), _square_after, [(1, 0.0), (2, 60.0), (3, 0.0)], lambda job, r: seen.append(r) or True,
            limit=2)
    assert seen == [1]
    assert time.perf_counter() - t < 30  # terminated, not waited for (60 s)


def test_a_dead_worker_is_a_one_line_error():
    with pytest.raises(VitacError, match="a worker process died"):
        run_all(ProcessPool(2), _die, [(0,), (1,)], lambda job, r: None, limit=2)
