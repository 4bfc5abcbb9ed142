"""GelSensor and ProbeRig: physics of the imprint, the marker field, the image, bad input."""
import cv2
import numpy as np
import pybullet as p
import pytest
from pybullet_utils import bullet_client

from vitacbullet.errors import VitacError
from vitacbullet.sim.probe import ProbeRig
from vitacbullet.tactile import GelSensor
from vitacbullet.tactile.depth import DepthCamera, pose_matrix
from vitacbullet.sim.probe import CONTACT_STATES

HW = (60, 80)            # small images keep the suite fast; pad 20 x 15 mm -> 0.25 mm pixels
PAD = (0.020, 0.015)


def _rig(kind="sparse", shape="sphere", seed=0, **kw):
    return ProbeRig(kind=kind, shape=shape, seed=seed, hw=kw.pop("hw", HW), pad_size=PAD, **kw)


def _patch_mean_dx(frame, thr=1e-5):
    m = frame["indentation"] > thr
    return float(frame["marker_disp"][..., 0][m].mean())


# ---------------------------------------------------------------- depth camera

def test_depth_camera_is_orthographic_exact_and_sees_only_the_slab():
    c = bullet_client.BulletClient(connection_mode=p.DIRECT)
    try:
        h, w = HW
        px = PAD[0] / w
        cam = DepthCamera(HW, PAD, depth_window=0.0035)
        T_pad = pose_matrix([0.1, -0.2, 0.3], p.getQuaternionFromEuler([0.3, -0.2, 0.5]))
        # a big box whose bottom face is a plane tilted about the pad's y, through pad point q
        R = pose_matrix([0, 0, 0], p.getQuaternionFromEuler([0, 0.05, 0]))
        q, he = np.array([0.001, 0.0005, -0.001]), 0.05
        T_box = T_pad @ pose_matrix(q + R[:3, :3] @ [0, 0, he], p.getQuaternionFromEuler([0, 0.05, 0]))
        box = _static_box(c, T_box, he)
        # distractors: one behind the gel (a finger), one beyond the surface, one inside the slab that is
        # not a contact partner
        behind = _static_box(c, T_pad @ pose_matrix([0, 0, -0.006], [0, 0, 0, 1]), 0.0015)
        beyond = _static_box(c, T_pad @ pose_matrix([0.005, 0, 0.0016], [0, 0, 0, 1]), 0.0015)
        other = _static_box(c, T_pad @ pose_matrix([-0.006, 0.004, -0.0005], [0, 0, 0, 1]), 0.0011)
        z, seg = cam.render(c, T_pad, keep_links={(box, -1), (behind, -1), (beyond, -1)})
        rr, cc = np.mgrid[0:h, 0:w]
        X, Y = (cc + 0.5 - w / 2) * px, (rr + 0.5 - h / 2) * px
        n = R[:3, :3] @ [0, 0, -1]
        z_true = q[2] - (n[0] * (X - q[0]) + n[1] * (Y - q[1])) / n[2]
        assert not np.isnan(z).any()
        assert np.abs(z - z_true).max() < 1e-6          # exact to a micrometre: orthographic, pixel centres
        assert set(np.unique(seg)) == {box}             # nothing else leaks into the depth
        # without the tilted box, the in-slab non-partner stays hidden and the others are clipped
        z2, _ = cam.render(c, T_pad, keep_links={(behind, -1), (beyond, -1)})
        assert np.isnan(z2).all()
        assert c.getVisualShapeData(other)[0][7][3] == 1.0   # colours are restored after the render
    finally:
        c.disconnect()


def test_fine_meshes_render_the_true_surface(tmp_path):
    from vitacbullet.tactile.shapes import cylinder_mesh, sphere_mesh, write_obj
    c = bullet_client.BulletClient(connection_mode=p.DIRECT)
    try:
        h, w = HW
        px = PAD[0] / w
        cam = DepthCamera(HW, PAD, depth_window=0.0035)
        rr, cc = np.mgrid[0:h, 0:w]
        X, Y = (cc + 0.5 - w / 2) * px, (rr + 0.5 - h / 2) * px
        R, d = 0.008, 0.0015
        write_obj(sphere_mesh(R, 48), tmp_path / "s.obj")
        vis = c.createVisualShape(p.GEOM_MESH, fileName=str(tmp_path / "s.obj"))
        body = c.createMultiBody(0, -1, vis, basePosition=[0, 0, R - d])
        z, _ = cam.render(c, np.eye(4), {(body, -1)})
        z_true = (R - d) - np.sqrt(np.clip(R * R - X ** 2 - Y ** 2, 0, None))
        inside = z_true < -1e-4
        assert np.isfinite(z[inside]).all() and np.abs(z - z_true)[inside].max() < 3e-5
        c.removeBody(body)
        # a cylinder along y: the primitive visual would be ~0.9 mm too fat, the mesh is right
        vis = c.createVisualShape(p.GEOM_MESH, visualFrameOrientation=p.getQuaternionFromEuler([np.pi / 2, 0, 0]),
                                  **cylinder_mesh(0.003, 0.03))
        body = c.createMultiBody(0, -1, vis, basePosition=[0, 0, 0.003 - d])
        z, _ = cam.render(c, np.eye(4), {(body, -1)})
        z_true = (0.003 - d) - np.sqrt(np.clip(0.003 ** 2 - X ** 2, 0, None))
        inside = z_true < -1e-4
        assert np.abs(z - z_true)[inside].max() < 3e-5 and np.isnan(z[z_true > 1e-4]).all()
    finally:
        c.disconnect()


def _static_box(c, T, he):
    from scipy.spatial.transform import Rotation
    col = c.createCollisionShape(p.GEOM_BOX, halfExtents=[he] * 3)
    vis = c.createVisualShape(p.GEOM_BOX, halfExtents=[he] * 3, rgbaColor=[0.5, 0.5, 0.5, 1])
    return c.createMultiBody(0, col, vis, basePosition=T[:3, 3].tolist(),
                             baseOrientation=Rotation.from_matrix(T[:3, :3]).as_quat().tolist())


# ---------------------------------------------------------------- press

def test_press_depth_area_and_force_grow_and_match_pybullet():
    rig = _rig("sparse")
    try:
        seg = [("press", 1.0, 0.4), ("hold", 0.25), ("press", 5.0, 0.3), ("hold", 0.25),
               ("press", 10.0, 0.3), ("hold", 0.25)]
        frames = rig.run(seg)
        assert c_dyn(rig)[9] == pytest.approx(rig.sensor.cfg.contact_stiffness)
        ends = [frames[i] for i in np.cumsum([len(rig_frames_of(frames, k)) for k in range(len(seg))]) - 1]
        holds = [ends[1], ends[3], ends[5]]
        depth = [f["indentation"].max() for f in holds]
        area = [(f["indentation"] > 1e-5).sum() for f in holds]
        force = [f["normal_force"] for f in holds]
        assert depth[0] < depth[1] < depth[2] and area[0] < area[1] < area[2]
        assert 0.15e-3 <= depth[0] <= 0.3e-3 and 1.5e-3 <= depth[2] <= 2.5e-3   # 1-10 N: 0.2-2 mm
        for f, target in zip(force, (1.0, 5.0, 10.0)):
            assert f == pytest.approx(target, rel=0.1)
        # the readout is what holds the indenter: the constraint's force, within 10 %
        fz = abs(rig.c.getConstraintState(rig.cid)[2])
        assert holds[-1]["normal_force"] == pytest.approx(fz, rel=0.1)
        assert all(f["state"] == "stable" for f in rig_frames_of(frames, 5))
        assert set(f["state"] for f in frames) <= set(CONTACT_STATES)
    finally:
        rig.close()


def test_indentation_follows_force_whatever_the_contact_shape():
    depth = {}
    for shape, comp in [("sphere", True), ("box", True), ("ring", True), ("sphere", False), ("box", False)]:
        rig = _rig("dense", shape=shape, shape_independent_stiffness=comp)
        try:
            f = rig.run([("press", 5.0, 0.4), ("hold", 0.2)])[-1]
            assert f["normal_force"] == pytest.approx(5.0, rel=0.1)
            depth[shape, comp] = f["indentation"].max()
        finally:
            rig.close()
    # pybullet's stiffness is per contact point: without the compensation a box face (4 points) barely sinks
    assert depth["box", False] < 0.5 * depth["sphere", False]
    for shape in ("box", "ring"):
        assert 0.75 < depth[shape, True] / depth["sphere", True] < 1.33


def test_probe_labels_follow_the_script_and_bad_segments_are_refused():
    rig = _rig("sparse")
    try:
        frames = rig.run([("wait", 0.1), ("press", 4.0, 0.4), ("hold", 0.2), ("slide", 0.001, 0.0, 0.2),
                          ("press", 2.0, 0.2), ("release", 0.4), ("wait", 0.1)])
        states = [f["state"] for f in frames]
        assert states[0] == "no_contact" and states[-1] == "no_contact"
        assert set(states) == set(CONTACT_STATES)
        order = [states.index(s) for s in ("making", "stable", "sliding", "releasing")]
        assert order == sorted(order)
        assert all(s == "releasing" for s in [f["state"] for f in rig_frames_of(frames, 4)])
        with pytest.raises(VitacError, match="probe segment"):
            rig.run([("jump", 1.0)])
        with pytest.raises(VitacError, match="needs 3 numbers"):
            rig.run([("slide", 0.001, 0.5)])
        with pytest.raises(VitacError, match="duration"):
            rig.run([("hold", 0)])
    finally:
        rig.close()


def c_dyn(rig):
    return rig.c.getDynamicsInfo(rig.pad_body, rig.pad_link)


def rig_frames_of(frames, segment):
    return [f for f in frames if f["segment"] == segment]


def test_pressing_pushes_markers_outwards_and_motion_per_frame_is_moderate():
    rig = _rig("dense")
    try:
        frames = rig.run([("press", 6.0, 0.5), ("hold", 0.2)])
        f = frames[-1]
        h, w = HW
        rr, cc = np.mgrid[0:h, 0:w]
        radial = (cc - (w - 1) / 2) * f["marker_disp"][..., 0] + (rr - (h - 1) / 2) * f["marker_disp"][..., 1]
        ring = (f["indentation"] < 1e-5) & (np.linalg.norm(f["marker_disp"], axis=-1) > 0.05)
        assert ring.sum() > 20 and (radial[ring] > 0).mean() > 0.95
        steps = [np.abs(b["marker_disp"] - a["marker_disp"]).max() for a, b in zip(frames, frames[1:])]
        assert max(steps) * (160 / w) <= 3.0    # <= 3 px per 20 Hz frame at the default 160-wide image
    finally:
        rig.close()


# ---------------------------------------------------------------- shear memory

def test_drag_sticks_then_slips_and_partly_recovers_on_reversal():
    rig = _rig("sparse", indenter_friction=0.5)
    try:
        script = [("press", 5.0, 0.4), ("hold", 0.1), ("slide", 0.004, 0.0, 0.8),
                  ("slide", -0.0002, 0.0, 0.1), ("slide", -0.003, 0.0, 0.6)]
        frames = rig.run(script)
        hold = rig_frames_of(frames, 1)[-1]
        drag = rig_frames_of(frames, 2)
        back_a = rig_frames_of(frames, 3)[-1]
        back = rig_frames_of(frames, 4)
        base = _patch_mean_dx(hold)
        dx = [_patch_mean_dx(f) - base for f in drag]
        assert dx[2] > 0.3                                   # markers follow the drag (+x)
        assert drag[-1]["slipping"] and not drag[0]["slipping"]
        assert abs(dx[-1] - dx[-3]) < 0.05 * dx[-1]          # saturated while slipping
        lim_px = 0.5 * 5.0 / rig.sensor.cfg.shear_stiffness / rig.sensor.cfg.px
        assert dx[-1] < lim_px * 1.05                        # bounded by mu F_n / k_t
        partly = _patch_mean_dx(back_a) - base
        assert 0.1 * dx[-1] < partly < 0.9 * dx[-1]          # a small reversal: partial recovery
        assert _patch_mean_dx(back[-1]) - base < -0.5 * dx[-1]  # a long one: sheared the other way
        assert drag[-1]["shear_force"][0] > 0.3 * 5.0 * 0.5  # friction drags the gel along +x
    finally:
        rig.close()


def test_twist_rotates_the_field_about_the_contact():
    rig = _rig("dense", shape="box")
    try:
        frames = rig.run([("press", 6.0, 0.4), ("hold", 0.1), ("twist", 0.05, 0.3)])
        d = frames[-1]["marker_disp"] - rig_frames_of(frames, 1)[-1]["marker_disp"]
        h, w = HW
        rr, cc = np.mgrid[0:h, 0:w]
        x, y = cc - (w - 1) / 2, rr - (h - 1) / 2
        tang = (-y * d[..., 0] + x * d[..., 1])             # counter-clockwise (x to y) component
        m = (frames[-1]["indentation"] > 1e-5) & (np.hypot(x, y) > 4)
        assert (tang[m] > 0).mean() > 0.9
    finally:
        rig.close()


# ---------------------------------------------------------------- image vs ground truth

def _dot_centroids(rgb):
    g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    bg = cv2.dilate(g, np.ones((9, 9), np.uint8))       # local gel brightness without the dots
    dark = np.clip(1.0 - g / np.maximum(bg, 1), 0, 1)
    n, lab, stats, _ = cv2.connectedComponentsWithStats((dark > 0.25).astype(np.uint8))
    yy, xx = np.mgrid[0:rgb.shape[0], 0:rgb.shape[1]]
    out = []
    for i in range(1, n):
        if stats[i, cv2.CC_STAT_AREA] < 4:
            continue
        x0, y0, ww, hh = stats[i, :4]
        win = (slice(max(y0 - 2, 0), y0 + hh + 2), slice(max(x0 - 2, 0), x0 + ww + 2))
        wgt = dark[win] * (cv2.dilate((lab[win] == i).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)
        out.append([(wgt * xx[win]).sum() / wgt.sum(), (wgt * yy[win]).sum() / wgt.sum()])
    return np.array(out)


def test_marker_disp_matches_the_dots_drawn_to_subpixel():
    rig = _rig("sparse", hw=(120, 160), noise_std=0.5)
    try:
        frames = rig.run([("press", 6.0, 0.4), ("slide", 0.0015, 0.001, 0.3)])
        f = frames[-1]
        expected = f["markers"]                                   # rest + marker_disp sampled at rest
        disp_at = np.linalg.norm(expected - f["markers_rest"], axis=1)
        assert disp_at.max() > 1.5                                # the test needs real motion
        found = _dot_centroids(f["rgb"])
        h, w = 120, 160
        inner = ((expected[:, 0] > 6) & (expected[:, 0] < w - 7) & (expected[:, 1] > 6)
                 & (expected[:, 1] < h - 7))
        d = np.linalg.norm(found[None, :, :] - expected[inner][:, None, :], axis=-1).min(1)
        assert inner.sum() > 60
        assert np.median(d) < 0.1 and d.max() < 0.35
        # and it is not a trivial match: against the rest positions the moved dots are far off
        moved = inner & (disp_at > 1.0)
        d_rest = np.linalg.norm(found[None] - f["markers_rest"][moved][:, None], axis=-1).min(1)
        assert np.median(d_rest) > 0.7
    finally:
        rig.close()


def test_no_contact_gives_the_reference_frame_up_to_noise():
    rig = _rig("dense")
    try:
        f = rig.run([("wait", 0.1)])[-1]
        assert not f["contact"] and not f["rendered"]
        diff = f["rgb"].astype(np.float32) - rig.sensor.reference_rgb
        sigma = rig.sensor.cfg.noise_std
        assert 0.3 * sigma < diff.std() < 1.5 * sigma + 0.5 and np.abs(diff).max() <= 7 * sigma + 1
        assert not f["marker_disp"].any() and not f["indentation"].any()
    finally:
        rig.close()


def test_same_seed_same_images_other_seed_or_kind_differs():
    script = [("press", 4.0, 0.3), ("slide", 0.001, 0, 0.1)]
    runs = {}
    for key in (("dense", 3), ("dense", 3), ("dense", 4), ("sparse", 3)):
        rig = _rig(key[0], seed=key[1])
        try:
            runs.setdefault(key, []).append(np.stack([f["rgb"] for f in rig.run(script)]))
        finally:
            rig.close()
    a, b = runs[("dense", 3)]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, runs[("dense", 4)][0])
    assert np.abs(a.astype(int) - runs[("sparse", 3)][0]).mean() > 5


def test_reset_draws_a_new_pattern_within_the_ranges():
    s = GelSensor("sparse", hw=HW, pad_size=PAD)
    s.reset(np.random.default_rng(1))
    r1 = s.markers.rest.copy()
    s.reset(np.random.default_rng(2))
    r2 = s.markers.rest.copy()
    assert len(r1) == len(r2) == 99 and not np.allclose(r1, r2)
    # neighbour interval within +-5 % (plus the small jitter) of the grid's nominal
    nn = np.sort(np.linalg.norm(r2[None] - r2[:, None], axis=-1), 1)[:, 1]
    nominal = min(HW[1] / 11, HW[0] / 9)
    assert 0.9 * nominal < np.median(nn) < 1.1 * nominal


# ---------------------------------------------------------------- bad input

def test_bad_input_gives_clear_errors():
    with pytest.raises(VitacError, match="dense.*sparse"):
        GelSensor("medium")
    with pytest.raises(VitacError, match="hw"):
        GelSensor("dense", hw=(120,))
    with pytest.raises(VitacError, match="hw"):
        GelSensor("dense", hw=(0, 160))
    with pytest.raises(VitacError, match="non-square"):
        GelSensor("dense", hw=(120, 160), pad_size=(0.02, 0.02))
    with pytest.raises(VitacError, match="millimetres"):
        GelSensor("dense", pad_size=(20, 15))
    with pytest.raises(VitacError, match="unknown GelSensor option"):
        GelSensor("dense", blurr=3)
    s = GelSensor("dense", hw=HW, pad_size=PAD)
    with pytest.raises(VitacError, match="attach"):
        s.read()
    with pytest.raises(VitacError, match="Generator"):
        s.reset(3)
    c = bullet_client.BulletClient(connection_mode=p.DIRECT)
    try:
        with pytest.raises(VitacError, match="does not exist"):
            s.attach(c, 7, -1)
        body = c.createMultiBody(0, c.createCollisionShape(p.GEOM_BOX, halfExtents=[0.01] * 3))
        with pytest.raises(VitacError, match="out of range"):
            s.attach(c, body, 3)
    finally:
        c.disconnect()
    with pytest.raises(VitacError, match="indenter shape"):
        ProbeRig(shape="cube")


def test_sensor_kinds_are_one_name_in_the_schema_the_sensor_and_its_config():
    """The envs check ``schema.SENSOR_KINDS`` without importing the sensor, the sensor builds from its own
    table: the two must name the same kinds, and a kind reaches the config under that name."""
    from vitacbullet import schema
    from vitacbullet.tactile.config import SENSOR_KINDS

    assert tuple(SENSOR_KINDS) == schema.SENSOR_KINDS == ("dense", "sparse")
    s = GelSensor(kind="sparse", hw=HW, pad_size=PAD)
    assert s.cfg.kind == "sparse" and s.cfg.marker_kind == "grid"
    with pytest.raises(VitacError, match=r"^unknown sensor kind 'medium'; choose one of: dense, sparse$"):
        GelSensor(kind="medium")
    with pytest.raises(VitacError, match="unknown sensor kind 'medium'"):
        ProbeRig(kind="medium")


def test_sensor_revision_check_refuses_only_another_recorded_revision(monkeypatch):
    from vitacbullet.tactile import config

    assert isinstance(config.SENSOR_REVISION, int) and config.SENSOR_REVISION >= 1
    config.check_sensor_revision(config.SENSOR_REVISION, "dataset d", "record the demos again")
    config.check_sensor_revision(None, "dataset d", "record the demos again")  # not recorded: nothing to check
    monkeypatch.setattr(config, "SENSOR_REVISION", config.SENSOR_REVISION + 1)
    with pytest.raises(VitacError, match=r"^dataset d was made with revision 1 of the gel sensor, but this "
                                         r"version's sensor is revision 2 .*; record the demos again$"):
        config.check_sensor_revision(1, "dataset d", "record the demos again")
    with pytest.raises(VitacError, match="not an integer"):
        config.check_sensor_revision("2", "dataset d", "record the demos again")
