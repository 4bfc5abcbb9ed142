"""Gel sensor parameters and the two sensor kinds (``dense``: random dots like InTac/DM-Tac, ``sparse``: a
regular dot grid like the Xense sensor).

All lengths are metres, forces newtons. ``SensorConfig.make(kind, hw, pad_size, **overrides)`` checks
the user's input and is the only way the sensor builds its configuration.

``SENSOR_REVISION`` versions the sensor model as a whole: demos record it (``meta.json``'s
``sensor_revision``, beside ``sensor``, the kind's name) and training and evaluation refuse data of
another revision (``check_sensor_revision``), as they do for a task's ``revision``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from vitacbullet.errors import VitacError, check_choice
from vitacbullet.schema import TACTILE_HW

# Bump when the sensor's rendering changes (any default or kind override below, or the imprint, optics,
# marker or displacement code): images of demos recorded before would then differ from what the
# simulator renders now, so a policy trained on them is not a result on this version.
SENSOR_REVISION = 1


@dataclass(frozen=True)
class SensorConfig:
    kind: str = "dense"                     # one of SENSOR_KINDS
    hw: tuple = TACTILE_HW                  # image (rows, cols)
    pad_size: tuple = (0.020, 0.015)        # sensing area (width along x = columns, height along y = rows)

    # --- contact physics (set on the pad link with changeDynamics) ---
    contact_stiffness: float = 5000.0       # N/m: 1-10 N indents 0.2-2 mm
    contact_damping: float = 100.0          # N s/m: enough to stop a rigid indenter ringing at 240 Hz
    lateral_friction: float = 1.0           # pad friction; PyBullet multiplies it with the partner's
    shape_independent_stiffness: bool = True  # divide the stiffness by the number of contact points (see sensor)

    # --- depth camera / imprint ---
    depth_window: float = 0.0035            # render the partner's surface for z in [-depth_window, 0) (< pad thickness)
    max_indent: float = 0.003               # indentation is clipped here
    depth_downsample: int = 2               # render depth at 1/n resolution, upsample: TinyRenderer's cost is
                                            # per covered pixel (a 24 mm cylinder: 4.5 ms at 160x120, 1.6 at 80x60)
    blur_sigmas_m: tuple = (0.0006, 0.0003, 0.00015)  # pyramid blur (coarse to fine); contact core re-imposed after each
    blur_final_m: float = 0.00015           # last blur without re-imposing: no kink (ring) where the gel leaves

    # --- optics ---
    background_rgb: tuple = (196, 192, 186) # flat gel under its own LEDs (no scene light enters the sensor)
    vignette: float = 0.12                  # relative darkening towards the corners
    light_azimuths_deg: tuple = (90.0, 210.0, 330.0)
    light_colors: tuple = ((1.0, 0.25, 0.2), (0.2, 1.0, 0.3), (0.25, 0.35, 1.0))
    light_elevation_deg: float = 35.0
    light_gain: float = 190.0               # intensity levels per unit change of n.L
    contact_tint: float = -12.0             # levels per mm of indentation (the thinned coating looks darker)
    gel_texture: float = 3.0                # std of the static fine gel texture, levels
    noise_std: float = 1.5                  # temporal sensor noise, levels

    # --- markers ---
    marker_kind: str = "random"             # "random" (dense) or "grid" (sparse)
    marker_spacing_m: float = 0.0005        # mean distance between neighbouring markers
    marker_radius_m: float = 0.00011
    marker_grid: tuple = (9, 11)            # rows, cols for the grid kind
    marker_darkness: float = 0.8            # fraction of light a marker absorbs
    marker_rgb: tuple = (30, 30, 38)
    marker_jitter: float = 0.35             # random-kind: jitter as a fraction of the spacing; grid kind: 0.02
    marker_dropout: float = 0.04
    spacing_jitter: float = 0.05            # per-episode interval scale +- 5 %

    # --- displacement field ---
    dilation_sigma_m: float = 0.0015        # radial spread of the lateral bulge around an imprint
    dilation_gain: float = 0.15             # marker push-out per unit imprint (dimensionless)
    shear_stiffness: float = 12000.0        # N/m, tangential: elastic shear limit = mu * F_n / k_t
    shear_spread_m: float = 0.0012          # how far the gel around the patch follows the stuck region
    twist_limit_scale: float = 1.0          # twist clamps at the same slip limit at the patch's mean radius

    @property
    def px(self) -> float:
        """Metres per pixel (square pixels)."""
        return self.pad_size[0] / self.hw[1]

    @staticmethod
    def make(kind: str = "dense", hw=TACTILE_HW, pad_size=(0.020, 0.015), **overrides) -> "SensorConfig":
        check_choice("sensor kind", kind, SENSOR_KINDS)  # the table's keys: schema.SENSOR_KINDS names them too
        hw = _check_hw(hw)
        pad_size = _check_pad_size(pad_size, hw)
        fields = {f.name for f in dataclasses.fields(SensorConfig)}
        bad = sorted(set(overrides) - fields)
        if bad:
            raise VitacError(f"unknown GelSensor option(s) {', '.join(bad)}; valid options: {', '.join(sorted(fields))}")
        kw = dict(SENSOR_KINDS[kind])
        kw.update(overrides)
        cfg = SensorConfig(kind=kind, hw=hw, pad_size=pad_size, **kw)
        if not 0 < cfg.max_indent <= cfg.depth_window:
            raise VitacError(f"max_indent={cfg.max_indent} must be in (0, depth_window={cfg.depth_window}]")
        if cfg.contact_stiffness <= 0 or cfg.shear_stiffness <= 0:
            raise VitacError("contact_stiffness and shear_stiffness must be > 0 (N/m)")
        check_choice("marker_kind", cfg.marker_kind, ("random", "grid"))
        check_choice("depth_downsample", cfg.depth_downsample, (1, 2, 4))
        if hw[0] % cfg.depth_downsample or hw[1] % cfg.depth_downsample:
            raise VitacError(f"hw={hw} must be divisible by depth_downsample={cfg.depth_downsample}")
        return cfg


def _check_hw(hw) -> tuple:
    try:
        h, w = (int(v) for v in hw)
        ok = (h, w) == tuple(hw)
    except (TypeError, ValueError):
        ok = False
    if not ok or h < 16 or w < 16 or h > 2048 or w > 2048:
        raise VitacError(f"hw={hw!r} must be two integers (rows, cols) between 16 and 2048, e.g. hw=(120, 160)")
    return (h, w)


def _check_pad_size(pad_size, hw) -> tuple:
    try:
        wx, hy = (float(v) for v in pad_size)
    except (TypeError, ValueError):
        raise VitacError(f"pad_size={pad_size!r} must be (width_x, height_y) in metres, e.g. (0.020, 0.015)") from None
    if not (0.002 <= wx <= 0.2 and 0.002 <= hy <= 0.2):
        raise VitacError(f"pad_size={pad_size!r} must be in metres between 0.002 and 0.2 (did you pass millimetres?)")
    pxx, pxy = wx / hw[1], hy / hw[0]
    if abs(pxx - pxy) > 0.01 * pxx:
        raise VitacError(f"pad_size {wx}x{hy} m and hw {hw} give non-square pixels ({pxx:.3g} vs {pxy:.3g} m); "
                         f"use pad_size=({wx}, {wx * hw[0] / hw[1]:.6g}) or change hw")
    return (wx, hy)


# Overrides per sensor kind on top of the dataclass defaults (which are the dense sensor's). A new kind is
# one entry here and its name in schema.SENSOR_KINDS (which the envs and the CLI check without importing
# the sensor); changing an entry changes the rendering: bump SENSOR_REVISION.
SENSOR_KINDS = {
    "dense": dict(),
    "sparse": dict(
        background_rgb=(206, 210, 214),
        light_colors=((1.0, 0.45, 0.35), (0.4, 1.0, 0.5), (0.45, 0.55, 1.0)),
        light_gain=150.0,
        marker_kind="grid",
        marker_grid=(9, 11),
        marker_radius_m=0.00034,
        marker_darkness=0.85,
        marker_rgb=(20, 20, 24),
        marker_jitter=0.02,
        marker_dropout=0.0,
        gel_texture=1.5,
    ),
}


def check_sensor_revision(revision, what: str, fix: str) -> None:
    """Refuse ``what`` (demos, a checkpoint) made with another ``SENSOR_REVISION``: its tactile images are
    not what this version renders. Data without a recorded revision (a user's own recordings, the
    synthetic datasets, demos recorded before the revision was recorded) has nothing to check."""
    if revision is None:
        return
    if not isinstance(revision, int) or isinstance(revision, bool):
        raise VitacError(f"{what} records sensor_revision {revision!r}, which is not an integer; {fix}")
    if revision != SENSOR_REVISION:
        raise VitacError(f"{what} was made with revision {revision} of the gel sensor, but this version's "
                         f"sensor is revision {SENSOR_REVISION} (the rendering changed); {fix}")
