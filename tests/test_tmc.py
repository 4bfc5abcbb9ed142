import cv2
import numpy as np
import pytest

from vitacbullet.tactile.synthetic import MarkerPattern, gaussian_shear, imprint_height, radial_dilation
from vitacbullet.errors import VitacError
from vitacbullet.tmc import (DEFAULT_DIS, PAPER_DIS, DISParams, FlowEstimator, Preprocess, TMC, TMCTracker, effective_scales,
                             episode_starts_from_done, tmc_episode)

HW = (120, 160)
CENTRE = (80, 60)


def uniform(dx, dy=0.0, hw=HW):
    d = np.zeros((*hw, 2), np.float32)
    d[..., 0], d[..., 1] = dx, dy
    return d


@pytest.fixture(scope="module", params=["dense", "sparse"])
def pattern(request):
    return MarkerPattern(request.param, HW, np.random.default_rng(7))


def interior(a, m=12):
    return a[m:-m, m:-m]


def test_uniform_motion_gives_the_dot_product_of_the_two_shifts(pattern):
    tmc = TMC()
    t0, t1, t2 = (pattern.render(uniform(s, 0.5 * s)) for s in (0.0, 1.0, 2.0))
    # making: cumulative (2, 1), transient (1, 0.5) -> +2.5 px²
    making = interior(tmc.frames(t0, t1, t2).tmc)
    # releasing: cumulative (1, 0.5), transient (-1, -0.5) -> -1.25 px²
    releasing = interior(tmc.frames(t0, t2, t1).tmc)
    assert np.median(making) == pytest.approx(2.5, abs=0.25)
    assert np.median(releasing) == pytest.approx(-1.25, abs=0.15)
    assert (making > 0).mean() > 0.98 and (releasing < 0).mean() > 0.98


def test_press_sign_is_positive_making_negative_releasing_zero_stable(pattern):
    tmc = TMC()

    def frame(a):
        return pattern.render(radial_dilation(HW, a, 15, CENTRE), imprint_height(HW, 2 * a, 12, CENTRE),
                              shading_gain=400)

    t0 = frame(0.0)
    region = np.linalg.norm(radial_dilation(HW, 1.0, 15, CENTRE), axis=-1) > 0.5
    making = tmc.frames(t0, frame(1.0), frame(1.5)).tmc[region]
    releasing = tmc.frames(t0, frame(1.5), frame(1.0)).tmc[region]
    stable = tmc.frames(t0, frame(1.5), frame(1.5)).tmc
    assert making.mean() > 0.2 and (making > 0).mean() > 0.9
    assert releasing.mean() < -0.2 and (releasing < 0).mean() > 0.9
    assert np.abs(stable).max() < 1e-3  # no transient motion -> ~0 everywhere


def _epe(flow, disp, mask):
    return float(np.linalg.norm(flow - disp, axis=-1)[mask].mean())


@pytest.mark.parametrize("disp", [uniform(0.25), uniform(0.5, -0.5), uniform(1.3, 0.7),
                                  gaussian_shear(HW, 2.0, 20.0, CENTRE, 0.4)],
                         ids=["0.25px", "0.5px-diag", "1.3px", "gauss-shear-2px"])
def test_flow_epe_on_known_marker_motion(pattern, disp):
    pre, est = Preprocess(), FlowEstimator(DEFAULT_DIS)
    flow = est.flow(pre(pattern.render()), pre(pattern.render(disp)))
    mag = np.linalg.norm(disp, axis=-1)
    mask = mag > 0.2 * mag.max()
    mask[:8], mask[-8:], mask[:, :8], mask[:, -8:] = False, False, False, False  # DIS borders
    epe = _epe(flow, disp, mask)
    # measured with DEFAULT_DIS at 120×160: 0.03-0.09 px for shifts, 0.10-0.16 px for the shear field
    assert epe < (0.15 if mag.max() - mag.min() < 1e-6 else 0.3), epe


def test_background_division_cancels_shading_better_than_grey():
    pattern = MarkerPattern("dense", HW, np.random.default_rng(3))
    hgt = imprint_height(HW, 3.0, 10.0, CENTRE)
    ref, cur = pattern.render(), pattern.render(None, hgt, shading_gain=1500)  # shading only, no marker motion
    est, region = FlowEstimator(), hgt > 0.3
    spurious = {}
    for name, pre in {"grey": Preprocess(None), "divided": Preprocess()}.items():
        spurious[name] = float(np.linalg.norm(est.flow(pre(ref), pre(cur)), axis=-1)[region].mean())
    assert spurious["divided"] < 0.5 * spurious["grey"], spurious


def test_online_tracker_equals_offline_episode_bit_for_bit():
    rng = np.random.default_rng(0)
    pats = [MarkerPattern(k, (64, 96), rng) for k in ("dense", "sparse")]
    amps = [0, 0.5, 1.0, 1.5, 1.5, 1.0, 0, 0.7, 1.4, 0.2]
    frames = np.stack([np.stack([p.render(radial_dilation((64, 96), a, 10, (48, 32))) for p in pats]) for a in amps])
    starts = np.zeros((len(amps), 2), bool)
    starts[0] = True
    starts[6, 0] = True  # pad 0 restarts at t=6, pad 1 at t=4: partial resets
    starts[4, 1] = True
    tr = TMCTracker(flows=True)
    online = []
    for t in range(len(amps)):
        if t == 0:
            o = tr.reset(frames[0])
        else:
            o = tr.step(frames[t])
            if starts[t].any():
                r = tr.reset(frames[t], starts[t])
                o.tmc[starts[t]] = r.tmc[starts[t]]
                o.cumulative[starts[t]] = r.cumulative[starts[t]]
                o.transient[starts[t]] = r.transient[starts[t]]
        online.append(o)
    off = tmc_episode(frames, starts, flows=True)
    for name in ("tmc", "cumulative", "transient"):
        on = np.stack([getattr(o, name) for o in online])
        assert np.array_equal(on, getattr(off, name)), name
    assert np.all(off.tmc[starts] == 0) and np.abs(off.tmc[~starts]).sum() > 0


def test_episode_starts_from_done_shifts_by_one():
    done = np.array([0, 0, 1, 0, 1, 0], bool)
    assert episode_starts_from_done(done).tolist() == [True, False, False, True, False, True]


@pytest.mark.parametrize("hw", [(120, 160), (240, 320), (436, 1024)])
def test_effective_scales_say_what_opencv_runs(hw):
    rng = np.random.default_rng(1)
    a = cv2.GaussianBlur(rng.integers(0, 255, hw, dtype=np.uint8), (0, 0), 1.5)
    b = np.roll(a, (1, 2), (0, 1))
    finest, coarsest = effective_scales(hw, PAPER_DIS)
    explicit = DISParams(finest_scale=finest, coarsest_scale=coarsest)
    assert np.array_equal(FlowEstimator(PAPER_DIS).flow(a, b), FlowEstimator(explicit).flow(a, b))
    assert effective_scales((120, 160), PAPER_DIS) == (2, 2) and effective_scales((436, 1024), PAPER_DIS) == (2, 5)


def test_estimator_is_not_poisoned_by_a_small_image():
    # OpenCV rewrites its finest scale on images < ~90 px and keeps it; we re-apply the parameters.
    rng = np.random.default_rng(2)
    big = cv2.GaussianBlur(rng.integers(0, 255, HW, dtype=np.uint8), (0, 0), 1.5)
    small = big[:40, :56].copy()
    est = FlowEstimator()
    fresh = FlowEstimator().flow(big, np.roll(big, 1, 1))
    est.flow(small, np.roll(small, 1, 1))
    assert np.array_equal(est.flow(big, np.roll(big, 1, 1)), fresh)


def test_paper_parameters_map_onto_opencv():
    d = PAPER_DIS.to_dict()
    assert (d["patch_size"], d["patch_stride"], d["gradient_descent_iterations"]) == (8, 6, 8)
    assert (d["finest_scale"], d["coarsest_scale"], d["fixed_point_iterations"]) == (2, 5, 3)
    assert (d["delta"], d["gamma"], d["alpha"]) == (5.0, 10.0, 10.0)
    with pytest.raises(VitacError, match="SOR"):
        DISParams(sor_iterations=3)


def test_bad_inputs_raise_clear_errors():
    tmc = TMC()
    rgb = np.zeros((*HW, 3), np.uint8)
    with pytest.raises(VitacError, match="greyscale"):
        tmc.frames(rgb[..., 0], rgb[..., 0], rgb[..., 0])
    with pytest.raises(VitacError, match="greyscale"):
        tmc.frames(rgb[..., :1], rgb[..., :1], rgb[..., :1])
    with pytest.raises(VitacError, match="same size"):
        tmc.frames(rgb, rgb, np.zeros((60, 80, 3), np.uint8))
    with pytest.raises(VitacError, match="uint8"):
        tmc.frames(rgb.astype(np.float32), rgb, rgb)
    tr = TMCTracker()
    with pytest.raises(VitacError, match="before reset"):
        tr.step(rgb)
    tr.reset(rgb)
    with pytest.raises(VitacError, match="same size"):
        tr.step(np.zeros((60, 80, 3), np.uint8))
    with pytest.raises(VitacError, match="first frame must start"):
        tmc_episode(np.stack([rgb, rgb]), np.array([False, True]))


def _write_video(path, frames, fps=10):
    import imageio

    w = imageio.get_writer(str(path), format="FFMPEG", fps=fps, codec="libx264", quality=9,
                           pixelformat="yuv420p", macro_block_size=2)
    for f in frames:
        w.append_data(f)
    w.close()


def test_tmc_video_renders_four_panels(tmp_path):
    import imageio
    import json

    from vitacbullet.cli import main

    hw = (60, 80)
    pat = MarkerPattern("sparse", hw, np.random.default_rng(0))
    amps = [0, 0, 0.5, 1.0, 1.5, 1.5, 1.0, 0.5, 0, 0]
    _write_video(tmp_path / "in.mp4", [pat.render(radial_dilation(hw, a, 10, (40, 30))) for a in amps])
    out = tmp_path / "out" / "tmc.mp4"
    assert main(["tmc-video", str(tmp_path / "in.mp4"), "--out", str(out), "--reference-frame", "1"]) == 0
    frames = [f for f in imageio.get_reader(str(out), format="FFMPEG")]
    meta = json.loads(out.with_suffix(".json").read_text())
    assert len(frames) == len(amps) == meta["frames"]
    up = meta["upscale"]
    assert frames[0].shape == (hw[0] * up, 4 * hw[1] * up, 3)
    assert meta["scales"]["tmc"] > 0 and meta["reference_frame"] == 1
    # TMC panel (4th quarter): red-dominant while pressing (frame 3), blue-dominant while releasing (frame 6)
    q = frames[0].shape[1] // 4
    press, release = frames[3][:, 3 * q:].astype(int), frames[6][:, 3 * q:].astype(int)
    assert (press[..., 0] - press[..., 2]).mean() > 5
    assert (release[..., 2] - release[..., 0]).mean() > 5


@pytest.mark.parametrize("content", [b"", b"not a video at all", None], ids=["empty", "junk", "missing"])
def test_tmc_video_bad_input_is_one_line_error(tmp_path, capsys, content):
    from vitacbullet.cli import main

    src = tmp_path / "bad.mp4"
    if content is not None:
        src.write_bytes(content)
    assert main(["tmc-video", str(src), "--out", str(tmp_path / "o.mp4")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.mp4" in err and "Traceback" not in err
    assert not (tmp_path / "o.mp4").exists()


def test_tmc_analysis_quick_writes_figures_and_finite_metrics(tmp_path):
    import json
    import math

    pytest.importorskip("vitacbullet.sim.probe")
    from vitacbullet.cli import main

    assert main(["tmc-analysis", "--out", str(tmp_path), "--quick", "--sensor", "dense"]) == 0
    for f in ("fig2a_dense.png", "fig2b_dense.png", "fig2c_dense.png", "metrics.json"):
        assert (tmp_path / f).stat().st_size > 1000 or f == "metrics.json"
    m = json.loads((tmp_path / "metrics.json").read_text())["sensors"]["dense"]
    values = [*m["contact_state_accuracy"].values(), *m["making_vs_releasing_accuracy"].values(),
              m["force_correlation"]["pearson_r"], m["force_correlation"]["spearman_rho"],
              m["sliding_sign_separation"]["fraction"],
              *(m["flow_epe_px"][k][r] for k in ("cumulative", "transient") for r in ("contact", "overall"))]
    assert all(isinstance(v, float) and math.isfinite(v) for v in values), values
    assert set(m["contact_state_accuracy"]) >= {"raw", "cumulative", "tmc"}
    assert all(0.0 <= v <= 1.0 for v in m["contact_state_accuracy"].values())
    assert set(m["claims"]) and all(isinstance(c["met"], bool) for c in m["claims"].values())
