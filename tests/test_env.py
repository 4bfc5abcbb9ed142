"""The simulator core: env API, specs, lighting, determinism, bad input, resource hygiene."""
import gc
import os

import numpy as np
import pybullet
import pytest
import torch

from vitacbullet.envs.base import VitacEnv
from vitacbullet.errors import VitacError

SMALL = dict(camera_hw=(32, 32), tactile_hw=(30, 40))


@pytest.fixture(scope="module")
def env():
    e = VitacEnv("whiteboard_erasing", expert=True, **SMALL)
    yield e
    e.close()


def run_expert(env, seed, steps, options=None):
    obs, info = env.reset(seed=seed, options=options)
    frames = [obs]
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(info["privileged"]["expert_action"])
        frames.append(obs)
        if term or trunc:
            break
    return frames, info


def test_gymnasium_checker_passes():
    from gymnasium.utils.env_checker import check_env

    e = VitacEnv("whiteboard_erasing", **SMALL)
    try:
        check_env(e, skip_render_check=False)
    finally:
        e.close()


def test_torchrl_check_env_specs_and_keys():
    from torchrl.envs import check_env_specs

    from vitacbullet.envs import make_env

    env = make_env("whiteboard_erasing", tmc=True, expert=True, **SMALL)
    try:
        check_env_specs(env)
        td = env.reset()
        for key in [("pixels", "third"), ("pixels", "wrist"), ("tactile", "left"), ("tactile", "right"),
                    ("tmc", "left"), "proprio", ("stage", "grasp_eraser"), ("privileged", "expert_action")]:
            assert key in td.keys(True), key
        assert td["pixels", "third"].dtype == torch.uint8 and td["proprio"].shape == (14,)
        assert ("privileged", "marker_disp_left") not in td.keys(True)  # large fields only on request
    finally:
        env.close()


def test_same_seed_same_observations(env):
    a, _ = run_expert(env, 5, 60)
    run_expert(env, 6, 10)  # a different episode in between must not leak into the next one
    b, _ = run_expert(env, 5, 60)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert np.array_equal(x["pixels"]["third"], y["pixels"]["third"])
        assert np.array_equal(x["tactile"]["left"], y["tactile"]["left"])
        assert np.array_equal(x["proprio"], y["proprio"])
    c, _ = run_expert(env, 7, 0)
    assert not np.array_equal(a[0]["proprio"], c[0]["proprio"]) or not np.array_equal(
        a[0]["pixels"]["third"], c[0]["pixels"]["third"])


def test_action_noise_perturbs_execution_not_labels():
    """DART recording: executed joints drift (seeded), the expert's labels react, the noise-free env is unchanged."""
    def rollout(noise, steps=25):
        e = VitacEnv("whiteboard_erasing", expert=True, action_noise=noise, **SMALL)
        try:
            obs, info = e.reset(seed=3)
            props, labels = [], []
            for _ in range(steps):
                a = info["privileged"]["expert_action"]
                labels.append(a)
                obs, _, _, _, info = e.step(a)
                props.append(obs["proprio"][:6])
            return np.array(props), np.array(labels)
        finally:
            e.close()
    p0, l0 = rollout(0.0)
    p1, l1 = rollout(0.01)
    p1b, l1b = rollout(0.01)
    np.testing.assert_array_equal(p1, p1b)  # seeded: same seed, same perturbation
    drift = np.abs(p1 - p0).max()
    assert 1e-3 < drift < 0.1, drift  # the arm was pushed off the plan ...
    assert np.abs(l1 - l0).max() > 1e-4  # ... and the expert's next targets responded to it
    # with the noise off the rollout is just as reproducible
    p0b, _ = rollout(0.0)
    np.testing.assert_array_equal(p0, p0b)
    with pytest.raises(VitacError, match="action_noise"):
        VitacEnv("whiteboard_erasing", action_noise=-1.0, **SMALL)


def test_lighting_changes_cameras_not_tactile(env):
    # step until the pads touch the eraser, so the tactile images carry contact
    base, info = run_expert(env, 3, 45, options={"lighting": "none"})
    assert info["privileged"]["contact_left"], "the expert should be holding the eraser by step 45"
    for mode in ("uniform", "nonuniform", "temporal"):
        other, _ = run_expert(env, 3, 45, options={"lighting": mode})
        diff_rgb = np.abs(other[-1]["pixels"]["third"].astype(int) - base[-1]["pixels"]["third"]).mean()
        assert diff_rgb > 2.0, f"lighting {mode} did not change the third view"
        assert np.array_equal(other[-1]["tactile"]["left"], base[-1]["tactile"]["left"]), mode
        assert np.array_equal(other[-1]["tactile"]["right"], base[-1]["tactile"]["right"]), mode


def test_temporal_lighting_changes_within_episode(env):
    frames, _ = run_expert(env, 2, 30, options={"lighting": "temporal"})
    from vitacbullet.sim.lighting import sample_lighting

    st = sample_lighting("temporal", np.random.default_rng(0))
    assert st.at(0.0).ambient != st.at(1.0).ambient
    # the robot barely moves in the first steps; the picture changes through the lighting alone
    assert np.abs(frames[0]["pixels"]["third"].astype(int) - frames[20]["pixels"]["third"]).mean() > 1.0


@pytest.mark.parametrize("bad", [np.full(7, np.nan), np.zeros(6), np.zeros((2, 7))])
def test_bad_actions_are_clear_errors(env, bad):
    env.reset(seed=0)
    with pytest.raises(VitacError) as e:
        env.step(bad)
    assert "action" in str(e.value)


def test_out_of_range_actions_are_clipped(env):
    env.reset(seed=0)
    a = np.full(7, 100.0, np.float32)
    obs, *_ = env.step(a)  # documented clipping, no error
    assert np.all(obs["proprio"][:6] <= env.rig.action_high[:6] + 0.05)


def test_unknown_names_list_the_choices():
    with pytest.raises(VitacError, match="whiteboard_erasing"):
        VitacEnv("whiteboard")
    with pytest.raises(VitacError, match="nonuniform"):
        VitacEnv("whiteboard_erasing", lighting="disco", **SMALL)
    with pytest.raises(VitacError, match="dense"):
        VitacEnv("whiteboard_erasing", sensor="gelsight", **SMALL)


def test_unknown_reset_option(env):
    with pytest.raises(VitacError, match="lighting"):
        env.reset(seed=0, options={"light": "none"})


def test_privileged_only_in_info(env):
    obs, info = env.reset(seed=0)
    assert set(obs) == {"pixels", "tactile", "proprio"}
    assert "board_force" in info["privileged"] and "stage" in info


def test_create_close_cycles_leak_nothing():
    def rss_mb():
        with open(f"/proc/{os.getpid()}/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

    ids = []
    for i in range(100):
        e = VitacEnv("whiteboard_erasing", camera_hw=(16, 16), tactile_hw=(18, 24))
        ids.append(e.rig.c._client)
        e.close()
        e.close()  # closing twice is harmless
        if i == 9:
            gc.collect()
            start = rss_mb()
    gc.collect()
    assert not any(pybullet.isConnected(physicsClientId=c) for c in ids)
    assert rss_mb() - start < 60, "100 create/close cycles grew memory"


def _small_env(**kw):
    from vitacbullet.envs import make_env

    return make_env("whiteboard_erasing", tmc=True, expert=True, **SMALL, **kw)


def test_make_env_inside_parallel_env():
    from torchrl.envs import ParallelEnv

    penv = ParallelEnv(2, _small_env, mp_start_method="fork")
    try:
        penv.set_seed(11)
        from vitacbullet.envs.expert import ExpertPolicy

        td = penv.rollout(4, ExpertPolicy())
        assert td.batch_size == (2, 4)
        assert td["next", "tmc", "left"].shape == (2, 4, 30, 40)
        # two workers, two different seeds: different initial states
        assert not torch.equal(td["privileged", "eraser_pose"][0, 0], td["privileged", "eraser_pose"][1, 0])
    finally:
        penv.close()


def test_connecting_prints_nothing(capfd):
    """pybullet's C code prints ``argv[0]=`` on every connect; make_client silences it (one line per env
    in every demo and evaluation log), and stdout works as before afterwards."""
    from vitacbullet.sim.client import close_client, make_client

    capfd.readouterr()
    client = make_client()
    close_client(client)
    print("still here")
    out = capfd.readouterr().out
    assert "argv" not in out and out == "still here\n", out
