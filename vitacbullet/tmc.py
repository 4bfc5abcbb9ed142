"""Tactile Motion Correlation (TMC, paper §3.2): DIS optical flow and its transient·cumulative dot product.

For tactile frames ``T0`` (the episode's first, no-contact frame), ``Tt-1`` and ``Tt``::

    cumulative_t = DIS(T0   -> Tt)      (h, w, 2) px, (dx, dy), on T0's pixel grid
    transient_t  = DIS(Tt-1 -> Tt)      (h, w, 2) px
    tmc_t        = <transient_t, cumulative_t>  per pixel, float32 (h, w), px²

At an episode's first frame both flows are zero by definition (no DIS call). Everything is batched
over leading dims (envs, pads, ...): images are ``(..., h, w, 3)`` uint8 RGB.

DIS parameters: the paper's Table 5 mapped onto ``cv2.DISOpticalFlow`` (OpenCV 5.1)
=====================================================================================

==========================  =====  ===============================================================
paper (Table 5)             value  OpenCV
==========================  =====  ===============================================================
θ_ps patch size             8      ``setPatchSize(8)``
θ_ov patch overlap          0.3    ``setPatchStride(round(8 · (1 - 0.3))) = 6``: OpenCV takes a stride
                                   in whole pixels, so the real overlap is 2/8 = 0.25 (stride 5 would
                                   be 0.375; 6 is the nearer one).
θ_it inverse-search iters   8      ``setGradientDescentIterations(8)``
θ_sf finest scale           2      ``setFinestScale(2)`` in ``PAPER_DIS``: the flow is computed at 1/2²
                                   resolution and bilinearly upsampled (a 30×40 field at 120×160).
                                   ``DEFAULT_DIS`` uses 1 (60×80); measured reason below.
θ_ss coarsest scale         5      ``setCoarsestScale(5)``, but OpenCV **clamps** it to its automatic
                                   level ``min(int(log2(max(h,w)/(4·ps)) + 0.5), int(log2(min(h,w)/ps)))``
                                   (measured: any request ≥ that level gives bit-identical flow). At the
                                   paper's 1024×436 this is exactly 5; at our 120×160 it is **2**, so the
                                   pyramid has a single level. Levels 3–5 would be 15×20 … 3×5 images,
                                   smaller than an 8×8 patch; nothing can be done about it and nothing is.
                                   If the clamped level falls below the finest scale (images under ~90 px
                                   on the long side), OpenCV silently re-chooses both scales (and, for
                                   finest 3/4, the patch size) and *keeps* the changed finest scale on the
                                   object: :class:`FlowEstimator` therefore re-applies every parameter
                                   before each call. :func:`effective_scales` says what really runs.
θ_sd downscale factor       2      fixed at 2 in OpenCV (``resize(…, INTER_AREA)`` by halves): same.
δ intensity weight          5      ``setVariationalRefinementDelta(5)``
γ gradient weight           10     ``setVariationalRefinementGamma(10)``
α smoothness weight         10     ``setVariationalRefinementAlpha(10)``
θ_vo outer iterations       s+1    ``setVariationalRefinementIterations`` sets OpenCV's fixed-point
                                   (outer) iterations, one count for every level. We use
                                   ``finest_scale + 1`` (3 for the paper, 2 by default), the paper's
                                   count at the finest level; coarser levels get that count, not s+1.
θ_vi inner SOR iterations   5      hard-coded to 5 in OpenCV's DIS: same.
(not in the table)                 mean normalisation on, spatial propagation on, ε = 0.01 (OpenCV
                                   defaults; OF_DIS also normalises patch means).
==========================  =====  ===============================================================

Finest scale: the default is 1, not the paper's 2
-------------------------------------------------
``PAPER_DIS`` is Table 5 literally; ``DEFAULT_DIS`` (used by :class:`TMC` and the torchrl transform unless
told otherwise) is the same with ``finest_scale=1`` (so θ_vo = 2). Measured on synthetic 120×160 marker
images with known motion (``MarkerPattern``, dense and sparse, 2 seeds each; uniform shifts 0.25-1.5 px,
a 2 px Gaussian shear and a 1.5 px radial dilation), mean / worst-case end-point error and one-thread cost:

=============  ==================  =============
finest scale   EPE mean / max px   ms per flow
=============  ==================  =============
2 (paper)      0.35 / 0.82         0.17
1 (default)    0.10 / 0.25         0.57
0              0.06 / 0.20         1.9
=============  ==================  =============

At finest scale 2 the 120×160 image is matched at 30×40, where a dense marker (≈2 px across) is
sub-pixel and aliases: a uniform 1 px shift of dense markers came out as 0.73 px. The paper's images
are presumably larger (it does not state their size); one level finer puts the flow on a 60×80 grid.
Pass ``dis=PAPER_DIS`` to get the paper's setting exactly.

DIS results do not depend on ``cv2.setNumThreads`` (measured for 1, 2, 4, 8 and default threads),
which is why online and offline TMC are bit-identical wherever they run.

Preprocessing
=============
Gel shading changes under an imprint and breaks DIS's brightness constancy (tactile-sim note: up to
7.6 px of spurious flow between sparse markers). Each frame is converted to grey and divided by a
Gaussian-blurred copy of itself (σ = ``background_sigma`` = 3 px, larger than a marker, smaller than
an imprint): ``round(128 · g / (blur(g) + 1))`` saturated to uint8. Since g / blur(g) = 1 + (g - blur(g)) /
blur(g), this is a local high-pass normalised by the local brightness: smooth additive *and*
multiplicative shading cancel while markers (of either polarity) remain. Measured on a shading-only
change (strong synthetic imprint shading, no marker motion, dense markers, 120×160): spurious flow in
the imprint fell from 0.12 px (grey only) to 0.03 px; sparse markers 0.09 -> 0.04 px
(tests/test_tmc.py checks that it at least halves).
Each frame is preprocessed once; the online tracker caches T0 and Tt-1 preprocessed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import cv2
import numpy as np

from vitacbullet.errors import VitacError


@dataclass(frozen=True)
class DISParams:
    """DIS settings; the defaults are the paper's Table 5 (see the module docstring for the mapping)."""

    patch_size: int = 8
    patch_overlap: float = 0.3
    gradient_descent_iterations: int = 8
    finest_scale: int = 2
    coarsest_scale: int = 5
    delta: float = 5.0
    gamma: float = 10.0
    alpha: float = 10.0
    outer_iterations: int | None = None  # None: finest_scale + 1 (the paper's θ_vo = s + 1 at the finest level)
    sor_iterations: int = 5  # OpenCV hard-codes 5; any other value is rejected

    def __post_init__(self):
        if self.sor_iterations != 5:
            raise VitacError(f"sor_iterations={self.sor_iterations}: OpenCV's DIS always runs 5 SOR iterations; "
                             "leave it at 5")
        if not 0.0 <= self.patch_overlap < 1.0:
            raise VitacError(f"patch_overlap={self.patch_overlap} must be in [0, 1)")
        if self.patch_size < 2 or self.finest_scale < 0:
            raise VitacError("patch_size must be >= 2 and finest_scale >= 0")

    @property
    def patch_stride(self) -> int:
        return max(1, int(round(self.patch_size * (1.0 - self.patch_overlap))))

    @property
    def fixed_point_iterations(self) -> int:
        return self.finest_scale + 1 if self.outer_iterations is None else self.outer_iterations

    def apply(self, dis) -> None:
        dis.setPatchSize(self.patch_size)
        dis.setPatchStride(self.patch_stride)
        dis.setGradientDescentIterations(self.gradient_descent_iterations)
        dis.setFinestScale(self.finest_scale)
        dis.setCoarsestScale(self.coarsest_scale)
        dis.setVariationalRefinementDelta(self.delta)
        dis.setVariationalRefinementGamma(self.gamma)
        dis.setVariationalRefinementAlpha(self.alpha)
        dis.setVariationalRefinementIterations(self.fixed_point_iterations)
        dis.setUseMeanNormalization(True)
        dis.setUseSpatialPropagation(True)

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d.update(patch_stride=self.patch_stride, fixed_point_iterations=self.fixed_point_iterations)
        return d


PAPER_DIS = DISParams()
# What TMC uses unless told otherwise: Table 5 with the finest scale one level finer (see the module docstring:
# at 120×160 the paper's finest scale 2 mis-estimates a uniform 1 px shift of dense markers by ~0.3 px).
DEFAULT_DIS = replace(PAPER_DIS, finest_scale=1)


def effective_scales(hw, params: DISParams = DEFAULT_DIS) -> tuple[int, int]:
    """(finest, coarsest) pyramid levels OpenCV 5.1 really uses for an image of size ``hw``."""
    h, w = hw
    p = params.patch_size
    # int() truncates toward zero like the C++ cast in OpenCV's calc()
    auto = min(int(math.log(max(w, h) / (4.0 * p)) / math.log(2.0) + 0.5), int(math.log(min(w, h) / p) / math.log(2.0)))
    coarsest = auto if params.coarsest_scale < 0 else min(params.coarsest_scale, auto)
    finest = params.finest_scale
    if coarsest < finest:  # OpenCV's fallback (autoSelectPatchSizeAndScales); finest 3/4 also change the patch
        coarsest = max(0, int(math.floor(math.log2(2.0 * w / (5.0 * p)))))
        finest = max(coarsest - {1: 2, 3: 4, 4: 5}.get(finest, 2), 0)
    return finest, coarsest


@dataclass(frozen=True)
class Preprocess:
    """Grey, then divide by a blurred background estimate (``background_sigma=None``: grey only)."""

    background_sigma: float | None = 3.0

    def __call__(self, images: np.ndarray) -> np.ndarray:
        """(..., h, w, 3) uint8 RGB -> (..., h, w) uint8."""
        x = check_rgb(images)
        lead, (h, w) = x.shape[:-3], x.shape[-3:-1]
        flat = x.reshape(-1, h, w, 3)
        out = np.empty((flat.shape[0], h, w), np.uint8)
        for i, im in enumerate(flat):
            out[i] = self.one(im)
        return out.reshape(*lead, h, w)

    def one(self, image: np.ndarray) -> np.ndarray:
        g = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
        if self.background_sigma is None:
            return g
        g = g.astype(np.float32)
        bg = cv2.GaussianBlur(g, (0, 0), self.background_sigma, borderType=cv2.BORDER_REFLECT)
        bg += 1.0
        # round(128 · g / (bg + 1)) saturated to uint8 in one OpenCV call (half the cost of numpy here)
        return cv2.divide(g, bg, scale=128.0, dtype=cv2.CV_8U)


def check_rgb(images, what: str = "tactile image") -> np.ndarray:
    """Validate ``(..., h, w, 3)`` uint8 and return it as a numpy array."""
    x = images.numpy() if hasattr(images, "numpy") and not isinstance(images, np.ndarray) else np.asarray(images)
    if x.ndim < 3 or x.shape[-1] != 3:
        if x.ndim >= 2 and (x.ndim == 2 or x.shape[-1] in (1,) or x.shape[-1] > 4):
            raise VitacError(f"{what} has shape {tuple(x.shape)}, which looks greyscale; TMC expects RGB "
                             "(..., h, w, 3) uint8: stack the grey image to 3 channels "
                             "(np.repeat(img[..., None], 3, -1)) or pass the sensor's RGB output")
        raise VitacError(f"{what} has shape {tuple(x.shape)}; expected (..., h, w, 3) uint8 RGB")
    if x.dtype != np.uint8:
        raise VitacError(f"{what} has dtype {x.dtype}; expected uint8 RGB in [0, 255] "
                         "(convert with (img * 255).clip(0, 255).astype(np.uint8) if it is float in [0, 1])")
    if min(x.shape[-3:-1]) < 16:
        raise VitacError(f"{what} is {x.shape[-3]}×{x.shape[-2]} px; DIS needs at least 16 px on each side")
    return x


def _same_shape(a: np.ndarray, b: np.ndarray, what_a: str, what_b: str) -> None:
    if a.shape != b.shape:
        raise VitacError(f"{what_a} has shape {tuple(a.shape)} but {what_b} has shape {tuple(b.shape)}; "
                         "all frames of one sensor must have the same size (resize them first)")


class FlowEstimator:
    """DIS flow between preprocessed grey images, batched over leading dims. Picklable (the cv2 object is not
    pickled; it is recreated on first use)."""

    def __init__(self, params: DISParams = DEFAULT_DIS):
        self.params = params
        self._dis = None

    def __getstate__(self):
        return {"params": self.params, "_dis": None}

    def flow(self, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
        """(..., h, w) uint8, (..., h, w) uint8 -> (..., h, w, 2) float32 flow from src to dst."""
        _same_shape(src, dst, "reference frame", "current frame")
        if self._dis is None:
            self._dis = cv2.DISOpticalFlow.create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        lead, hw = src.shape[:-2], src.shape[-2:]
        a, b = src.reshape(-1, *hw), dst.reshape(-1, *hw)
        out = np.empty((a.shape[0], *hw, 2), np.float32)
        for i in range(a.shape[0]):
            # OpenCV rewrites its finest scale on small images and keeps it: re-apply every time.
            self.params.apply(self._dis)
            out[i] = self._dis.calc(np.ascontiguousarray(a[i]), np.ascontiguousarray(b[i]), None)
        return out.reshape(*lead, *hw, 2)


def correlation(transient: np.ndarray, cumulative: np.ndarray) -> np.ndarray:
    """Per-pixel dot product of two (..., h, w, 2) flows -> (..., h, w) float32."""
    t, c = np.asarray(transient, np.float32), np.asarray(cumulative, np.float32)
    _same_shape(t, c, "transient flow", "cumulative flow")
    return t[..., 0] * c[..., 0] + t[..., 1] * c[..., 1]


@dataclass
class TMCOutput:
    tmc: np.ndarray  # (..., h, w) float32
    cumulative: np.ndarray | None = None  # (..., h, w, 2) float32
    transient: np.ndarray | None = None


@dataclass
class TMC:
    """The TMC computation: preprocessing + DIS + dot product, shared by the online and offline paths."""

    dis: DISParams = DEFAULT_DIS
    preprocess: Preprocess = field(default_factory=Preprocess)

    def __post_init__(self):
        self._flow = FlowEstimator(self.dis)

    def from_preprocessed(self, first: np.ndarray, prev: np.ndarray, cur: np.ndarray,
                          start: np.ndarray | None = None, flows: bool = False) -> TMCOutput:
        """Grey (..., h, w) frames -> TMC; rows where ``start`` (shape ``...``) is True are zero (no DIS call)."""
        lead, hw = cur.shape[:-2], cur.shape[-2:]
        n = int(np.prod(lead, dtype=np.int64))
        start = np.zeros(n, bool) if start is None else np.broadcast_to(np.asarray(start, bool), lead).reshape(n)
        cum = np.zeros((n, *hw, 2), np.float32)
        tra = np.zeros((n, *hw, 2), np.float32)
        idx = np.flatnonzero(~start)
        if idx.size:
            f, p, c = (x.reshape(n, *hw)[idx] for x in (first, prev, cur))
            cum[idx] = self._flow.flow(f, c)
            tra[idx] = self._flow.flow(p, c)
        out = TMCOutput(correlation(tra, cum).reshape(*lead, *hw))
        if flows:
            out.cumulative, out.transient = cum.reshape(*lead, *hw, 2), tra.reshape(*lead, *hw, 2)
        return out

    def frames(self, first, prev, cur, flows: bool = False) -> TMCOutput:
        """RGB (..., h, w, 3) uint8 frames T0, Tt-1, Tt -> TMC (stateless convenience)."""
        f, p, c = check_rgb(first, "first frame"), check_rgb(prev, "previous frame"), check_rgb(cur, "current frame")
        _same_shape(f, c, "first frame", "current frame")
        _same_shape(p, c, "previous frame", "current frame")
        return self.from_preprocessed(self.preprocess(f), self.preprocess(p), self.preprocess(c), flows=flows)


class TMCTracker:
    """Online TMC with per-row state (first and previous preprocessed frame) for any leading batch shape.

    ``reset(frames, mask)`` starts new episodes in the rows where ``mask`` is True (all rows if None) and
    returns their (zero) output; ``step(frames)`` returns TMC for the next frames of every row.
    """

    def __init__(self, tmc: TMC | None = None, flows: bool = False):
        self.tmc = TMC() if tmc is None else tmc
        self.flows = flows
        self._first = self._prev = self._last = None

    def reset(self, frames, mask=None) -> TMCOutput:
        x = check_rgb(frames)
        lead = x.shape[:-3]
        m = np.ones(lead, bool) if mask is None else np.broadcast_to(np.asarray(mask, bool).reshape(
            *lead, -1).any(-1), lead)
        pre = self.tmc.preprocess(x)
        if self._first is None or self._first.shape != pre.shape:
            if not m.all():
                raise VitacError("partial reset before any full reset (or after the frame size changed); "
                                 "reset every row first")
            self._first, self._prev = pre.copy(), pre.copy()
        else:
            self._first[m] = pre[m]
            self._prev[m] = pre[m]
        zero = self.tmc.from_preprocessed(pre, pre, pre, start=np.ones(lead, bool), flows=self.flows)
        if self._last is None or self._last.tmc.shape != zero.tmc.shape:
            self._last = zero
        else:  # rows not reset keep their latest output
            for name in ("tmc", "cumulative", "transient"):
                v = getattr(self._last, name)
                if v is not None:
                    v[m] = getattr(zero, name)[m]
        return _copy(self._last)

    def step(self, frames) -> TMCOutput:
        if self._first is None:
            raise VitacError("TMCTracker.step() before reset(); call reset(first_frames) at the episode start")
        x = check_rgb(frames)
        pre = self.tmc.preprocess(x)
        _same_shape(pre, self._prev, "frame", "the frames this tracker was reset with")
        out = self.tmc.from_preprocessed(self._first, self._prev, pre, flows=self.flows)
        self._prev = pre
        self._last = out
        return _copy(out)


def _copy(o: TMCOutput) -> TMCOutput:
    return TMCOutput(*(None if v is None else v.copy() for v in (o.tmc, o.cumulative, o.transient)))


def episode_starts_from_done(done) -> np.ndarray:
    """(..., T) bool 'done after step t' -> (..., T) bool 'step t starts an episode' (t = 0 always starts)."""
    d = np.asarray(done, bool)
    s = np.zeros_like(d)
    s[..., 0] = True
    s[..., 1:] = d[..., :-1]
    return s


def tmc_episode(frames, starts=None, tmc: TMC | None = None, flows: bool = False) -> TMCOutput:
    """Offline TMC over a time series: frames (T, ..., h, w, 3) uint8, starts (T,) or (T, ...) bool
    (True where an episode begins; default: only t = 0). Bit-identical to :class:`TMCTracker` fed the same
    frames with ``reset`` at every start."""
    tmc = TMC() if tmc is None else tmc
    x = check_rgb(frames, "episode frames")
    if x.ndim < 4:
        raise VitacError(f"episode frames have shape {tuple(x.shape)}; expected (T, ..., h, w, 3)")
    T, lead = x.shape[0], x.shape[1:-3]
    if starts is None:
        st = np.zeros((T, *lead), bool)
        st[0] = True
    else:
        st = np.asarray(starts, bool)
        if st.shape[0] != T:
            raise VitacError(f"starts has {st.shape[0]} entries but there are {T} frames; give one flag per frame")
        st = np.broadcast_to(st.reshape(T, *st.shape[1:], *[1] * (len(lead) + 1 - st.ndim)), (T, *lead)).copy()
    if not st[0].all():
        raise VitacError("the first frame must start an episode (starts[0] is False): the episode's no-contact "
                         "frame T0 is unknown; pass whole episodes")
    pre = tmc.preprocess(x)
    t = np.arange(T).reshape(T, *[1] * len(lead))
    first_idx = np.maximum.accumulate(np.where(st, t, 0), axis=0)
    prev_idx = np.where(st, t, t - 1)
    first = np.take_along_axis(pre, first_idx[..., None, None], 0)
    prev = np.take_along_axis(pre, prev_idx[..., None, None], 0)
    return tmc.from_preprocessed(first, prev, pre, start=st, flows=flows)
