"""The paper's Fig. 2 (and appendix B) reproduced in simulation with ``ProbeRig``.

Each probe episode: wait, press to a force, hold, slide 2 mm in a random direction, hold, release, wait
(20 Hz frames). The privileged label of every frame (no_contact | making | stable | releasing | sliding)
comes from the rig. Training episodes use the sphere, cylinder and box indenters at 2/4/6 N; held-out test
episodes use new seeds, unseen forces (3/5/7 N) and also the unseen ring indenter.

Measured per sensor kind (``dense``, ``sparse``):

* ``contact_state_accuracy``: the same classifier (:mod:`vitacbullet.diagnostics.classifier`) trained on each
  representation, 4 classes (no_contact, making, stable, releasing; sliding frames left out), held-out
  accuracy. ``making_vs_releasing_accuracy``: the same classifier trained and tested on those two classes only.
* ``force_correlation``: per making-contact frame, mean |TMC| over the image vs the rig's normal force,
  all held-out and training episodes pooled (``within_shape`` breaks it down by indenter).
* ``sliding_sign_separation``: fraction of sliding frames whose positive-TMC centroid lies ahead of the
  negative-TMC centroid along the slide direction (frames lacking either sign count as failures).
* ``flow_epe_px``: DIS end-point error against the rig's ground-truth gel displacement ``marker_disp``
  (cumulative: compared directly, both live on T0's grid; transient: the ground truth d_t - d_t-1 is carried to
  T_t-1's grid by inverting d_t-1). ``contact`` = pixels where the true displacement exceeds 0.1 px,
  ``overall`` = every pixel of every frame; both for the default DIS settings and the paper's Table 5.
"""
from __future__ import annotations

import io
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.stats import pearsonr, spearmanr

from vitacbullet.diagnostics.classifier import LogisticRegression, confusion, pooled_features
from vitacbullet.io import write_bytes_atomic
from vitacbullet.sim.probe import ProbeRig
from vitacbullet.tmc import DEFAULT_DIS, PAPER_DIS, TMC, tmc_episode
from vitacbullet.viz import flow_to_rgb, robust_scale, tmc_to_rgb

CLASSES = ("no_contact", "making", "stable", "releasing")
STATES = CLASSES + ("sliding",)
REPRESENTATIONS = ("raw", "cumulative", "tmc", "tmc_cumulative")
TRAIN = {"shapes": ("sphere", "cylinder", "box"), "forces": (2.0, 4.0, 6.0), "seeds": (0, 1), "seed_base": 1000}
TEST = {"shapes": ("sphere", "cylinder", "box", "ring"), "forces": (3.0, 5.0, 7.0), "seeds": (0,), "seed_base": 50000}
QUICK_TRAIN = {"shapes": ("sphere", "cylinder"), "forces": (2.0, 6.0), "seeds": (0,), "seed_base": 1000}
QUICK_TEST = {"shapes": ("sphere",), "forces": (4.0,), "seeds": (0,), "seed_base": 50000}
SLIDE_M = 0.002
CONTACT_PX = 0.1  # |true displacement| above which a pixel counts as in contact for EPE


def probe_script(force: float, angle: float) -> list:
    return [("wait", 0.15), ("press", force, 0.5), ("hold", 0.3),
            ("slide", SLIDE_M * np.cos(angle), SLIDE_M * np.sin(angle), 0.5), ("hold", 0.2),
            ("release", 0.4), ("wait", 0.15)]


def episode_specs(split: dict) -> list[dict]:
    specs = []
    for si, shape in enumerate(split["shapes"]):
        for fi, force in enumerate(split["forces"]):
            for seed in split["seeds"]:
                s = split["seed_base"] + 100 * si + 10 * fi + seed
                angle = float(np.random.default_rng(s).uniform(-np.pi, np.pi))
                specs.append({"shape": shape, "force": force, "seed": s, "angle": angle})
    return specs


@dataclass
class Summary:
    """What the metrics need from one episode (full frames are not kept: 30 episodes would need ~1 GB)."""

    spec: dict
    states: list
    force: np.ndarray
    features: dict  # representation -> (T, F)
    mean_abs_tmc: np.ndarray
    slide_lead: list
    epe: dict  # "default"/"paper" -> {"cumulative"/"transient" -> {"contact"/"overall" -> [sum, count]}}
    max_true_disp: float
    frames: dict | None = field(default=None, repr=False)  # kept for the fig2a episode only


def _transient_truth(d_now: np.ndarray, d_prev: np.ndarray) -> np.ndarray:
    """d_t - d_t-1 at the material points that sit at each pixel of frame t-1 (fixed-point inverse of d_t-1)."""
    h, w = d_now.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    qx, qy = xx.copy(), yy.copy()
    for _ in range(6):
        d = cv2.remap(d_prev, qx, qy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        qx, qy = xx - d[..., 0], yy - d[..., 1]
    return cv2.remap(np.ascontiguousarray(d_now - d_prev), qx, qy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _epe_sums(out, truth) -> dict:
    res = {k: {"contact": [0.0, 0], "overall": [0.0, 0]} for k in ("cumulative", "transient")}
    for t in range(1, truth.shape[0]):
        gts = {"cumulative": truth[t], "transient": _transient_truth(truth[t], truth[t - 1])}
        contact = np.hypot(truth[t][..., 0], truth[t][..., 1]) > CONTACT_PX
        for k, gt in gts.items():
            d = getattr(out, k)[t] - gt
            e = np.hypot(d[..., 0], d[..., 1])
            m = contact
            res[k]["overall"][0] += float(e.sum())
            res[k]["overall"][1] += e.size
            res[k]["contact"][0] += float(e[m].sum())
            res[k]["contact"][1] += int(m.sum())
    return res


def _slide_leads(tmc: np.ndarray, states, angle: float) -> list:
    d = np.array([np.cos(angle), np.sin(angle)])  # pad x = image columns, pad y = image rows
    h, w = tmc.shape[1:]
    yy, xx = np.mgrid[0:h, 0:w]
    out = []
    for t, s in enumerate(states):
        if s != "sliding":
            continue
        pos, neg = np.maximum(tmc[t], 0), np.maximum(-tmc[t], 0)
        if pos.sum() < 1e-9 or neg.sum() < 1e-9:
            out.append(False)
            continue
        cp = np.array([(pos * xx).sum(), (pos * yy).sum()]) / pos.sum()
        cn = np.array([(neg * xx).sum(), (neg * yy).sum()]) / neg.sum()
        out.append(bool((cp - cn) @ d > 0))
    return out


def run_episode(kind: str, spec: dict, keep_frames: bool = False) -> Summary:
    with ProbeRig(kind=kind, shape=spec["shape"], seed=spec["seed"]) as rig:
        frames = rig.run(probe_script(spec["force"], spec["angle"]))
    rgb = np.stack([f["rgb"] for f in frames])
    truth = np.stack([f["marker_disp"] for f in frames]).astype(np.float32)
    states = [f["state"] for f in frames]
    force = np.array([f["normal_force"] for f in frames], np.float64)
    out = tmc_episode(rgb, tmc=TMC(dis=DEFAULT_DIS), flows=True)
    paper = tmc_episode(rgb, tmc=TMC(dis=PAPER_DIS), flows=True)
    reps = {"raw": rgb.astype(np.float32) / 255.0, "cumulative": out.cumulative, "tmc": out.tmc,
            "tmc_cumulative": np.concatenate([out.tmc[..., None], out.cumulative], -1)}
    return Summary(
        spec=spec, states=states, force=force,
        features={k: pooled_features(v) for k, v in reps.items()},
        mean_abs_tmc=np.abs(out.tmc).mean((1, 2)),
        slide_lead=_slide_leads(out.tmc, states, spec["angle"]),
        epe={"default": _epe_sums(out, truth), "paper": _epe_sums(paper, truth)},
        max_true_disp=float(np.linalg.norm(truth, axis=-1).max()),
        frames={"rgb": rgb, "cumulative": out.cumulative, "transient": out.transient, "tmc": out.tmc}
        if keep_frames else None)


# ---------------------------------------------------------------------------------------------- metrics
def _xy(episodes, rep, classes):
    X, y, shapes = [], [], []
    for e in episodes:
        for t, s in enumerate(e.states):
            if s in classes:
                X.append(e.features[rep][t])
                y.append(classes.index(s))
                shapes.append(e.spec["shape"])
    return np.array(X), np.array(y), np.array(shapes)


def classification(train, test) -> dict:
    acc, bal, conf, per_shape, mvr = {}, {}, {}, {}, {}
    for rep in REPRESENTATIONS:
        X, y, _ = _xy(train, rep, CLASSES)
        Xt, yt, st = _xy(test, rep, CLASSES)
        p = LogisticRegression().fit(X, y, len(CLASSES)).predict(Xt)
        acc[rep] = float((p == yt).mean())
        recalls = [float((p[yt == k] == k).mean()) for k in range(len(CLASSES)) if (yt == k).any()]
        bal[rep] = float(np.mean(recalls))
        conf[rep] = confusion(yt, p, len(CLASSES)).tolist()
        per_shape[rep] = {s: float((p[st == s] == yt[st == s]).mean()) for s in sorted(set(st))}
        X2, y2, _ = _xy(train, rep, ("making", "releasing"))
        Xt2, yt2, _ = _xy(test, rep, ("making", "releasing"))
        mvr[rep] = float((LogisticRegression().fit(X2, y2, 2).predict(Xt2) == yt2).mean())
    n_test = {c: int(sum(s == c for e in test for s in e.states)) for c in CLASSES}
    return {"contact_state_accuracy": acc, "contact_state_balanced_accuracy": bal,
            "contact_state_confusion": {"rows_true_cols_pred": list(CLASSES), **conf},
            "contact_state_accuracy_per_test_shape": per_shape, "making_vs_releasing_accuracy": mvr,
            "test_frames_per_class": n_test}


def _corr(x, y) -> dict:
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return {"pearson_r": float("nan"), "spearman_rho": float("nan"), "n": int(len(x))}
    return {"pearson_r": float(pearsonr(x, y)[0]), "spearman_rho": float(spearmanr(x, y)[0]), "n": int(len(x))}


def making_points(episodes):
    f, a, s = [], [], []
    for e in episodes:
        m = np.array([st == "making" for st in e.states])
        f += list(e.force[m])
        a += list(e.mean_abs_tmc[m])
        s += [e.spec["shape"]] * int(m.sum())
    return np.array(f), np.array(a), np.array(s)


def force_correlation(episodes) -> dict:
    f, a, s = making_points(episodes)
    res = _corr(f, a)
    res["measure"] = "per making-contact frame: mean |TMC| over the image (px²) vs normal force (N), all episodes"
    res["within_shape"] = {sh: _corr(f[s == sh], a[s == sh]) for sh in sorted(set(s))}
    return res


def sliding_sign_separation(episodes) -> dict:
    leads = [x for e in episodes for x in e.slide_lead]
    return {"fraction": float(np.mean(leads)) if leads else float("nan"), "n_frames": len(leads)}


def flow_epe(episodes, which: str) -> dict:
    out = {}
    for k in ("cumulative", "transient"):
        out[k] = {}
        for region in ("contact", "overall"):
            s = sum(e.epe[which][k][region][0] for e in episodes)
            n = sum(e.epe[which][k][region][1] for e in episodes)
            out[k][region] = float(s / n) if n else float("nan")
    return out


# ---------------------------------------------------------------------------------------------- figures
def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()


def fig2a(e: Summary, sensor: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize


    fr = e.frames
    picks = {}
    for s in STATES:
        idx = [t for t, st in enumerate(e.states) if st == s]
        if idx:
            run = [idx[0]] + [t for a, t in zip(idx, idx[1:]) if t == a + 1]  # first contiguous run
            picks[s] = run[len(run) // 2]
    sel = list(picks.values())
    cs, ts = (robust_scale(np.linalg.norm(fr[k][sel], axis=-1)) for k in ("cumulative", "transient"))
    ms = robust_scale(fr["tmc"][sel])
    fig, ax = plt.subplots(len(picks), 4, figsize=(10, 1.9 * len(picks)), squeeze=False)
    for r, (s, t) in enumerate(picks.items()):
        ims = [fr["rgb"][t], flow_to_rgb(fr["cumulative"][t], cs), flow_to_rgb(fr["transient"][t], ts),
               tmc_to_rgb(fr["tmc"][t], ms)]
        for c, im in enumerate(ims):
            ax[r, c].imshow(im)
            ax[r, c].set_xticks([])
            ax[r, c].set_yticks([])
        ax[r, 0].set_ylabel(s.replace("_", " "))
    for c, title in enumerate(("raw", f"cumulative (|f|≤{cs:.2g} px)", f"transient (|f|≤{ts:.2g} px)", "TMC")):
        ax[0, c].set_title(title, fontsize=9)
    sm = plt.cm.ScalarMappable(norm=Normalize(-ms, ms), cmap="RdBu_r")
    fig.colorbar(sm, ax=ax[:, 3], fraction=0.05, label="TMC (px²)")
    fig.suptitle(f"{sensor} sensor, {e.spec['shape']} {e.spec['force']:g} N (held-out episode)")
    data = _png(fig)
    plt.close(fig)
    return data


def fig2b(test, cls: dict, sensor: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    colours = dict(zip(STATES, ("0.5", "tab:red", "tab:green", "tab:blue", "tab:purple")))
    for s in STATES:
        pts = np.array([e.features["tmc"][t] for e in test for t, st in enumerate(e.states) if st == s])
        if not len(pts):
            continue
        means = pts[:, 0::2]  # pooled_features on TMC (1 channel): cell mean, cell std, next cell ...
        ax[0].scatter(np.maximum(means, 0).sum(1), np.maximum(-means, 0).sum(1), s=10, c=colours[s],
                      label=s.replace("_", " "), alpha=0.7)
    ax[0].set_xscale("symlog", linthresh=1e-3)
    ax[0].set_yscale("symlog", linthresh=1e-3)
    ax[0].set_xlabel("positive TMC (sum of positive cell means, px²)")
    ax[0].set_ylabel("negative TMC (px²)")
    ax[0].legend(fontsize=8)
    ax[0].set_title("held-out frames by contact state")
    reps = REPRESENTATIONS
    x = np.arange(len(reps))
    ax[1].bar(x - 0.2, [cls["contact_state_accuracy"][r] for r in reps], 0.4, label="4 states")
    ax[1].bar(x + 0.2, [cls["making_vs_releasing_accuracy"][r] for r in reps], 0.4, label="making vs releasing")
    ax[1].set_xticks(x, [r.replace("_", "+") for r in reps])
    ax[1].set_ylim(0, 1)
    ax[1].axhline(0.95, ls="--", c="k", lw=0.8)
    ax[1].set_ylabel("held-out accuracy")
    ax[1].legend(fontsize=8, loc="lower right")
    ax[1].set_title("logistic regression on pooled features")
    fig.suptitle(f"{sensor} sensor")
    data = _png(fig)
    plt.close(fig)
    return data


def fig2c(episodes, corr: dict, sensor: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f, a, s = making_points(episodes)
    fig, ax = plt.subplots(figsize=(5, 4))
    for sh in sorted(set(s)):
        ax.scatter(f[s == sh], a[s == sh], s=12, label=sh)
    ax.set_xlabel("normal force (N)")
    ax.set_ylabel("mean |TMC| during making contact (px²)")
    ax.set_title(f"{sensor}: Pearson r={corr['pearson_r']:.2f}, Spearman ρ={corr['spearman_rho']:.2f}")
    ax.legend(fontsize=8)
    data = _png(fig)
    plt.close(fig)
    return data


# ---------------------------------------------------------------------------------------------- driver
def analyse(sensor: str, out_dir, quick: bool = False, progress=None) -> dict:
    t0 = time.perf_counter()
    train_specs = episode_specs(QUICK_TRAIN if quick else TRAIN)
    test_specs = episode_specs(QUICK_TEST if quick else TEST)
    train, test = [], []
    for i, spec in enumerate(train_specs + test_specs):
        is_test = i >= len(train_specs)
        e = run_episode(sensor, spec, keep_frames=is_test and not any(x.frames is not None for x in test))
        (test if is_test else train).append(e)
        if progress is not None:
            progress(1)
    cls = classification(train, test)
    everything = train + test
    corr = force_correlation(everything)
    metrics = {
        **cls,
        "force_correlation": corr,
        "sliding_sign_separation": sliding_sign_separation(everything),
        "flow_epe_px": {**flow_epe(everything, "default"), "dis": "default (finest scale 1)",
                        "regions": f"contact: true |displacement| > {CONTACT_PX} px; overall: all pixels"},
        "flow_epe_px_paper_dis": flow_epe(everything, "paper"),
        "episodes": {"train": len(train), "test": len(test), "frames": int(sum(len(e.states) for e in everything)),
                     "train_split": {k: v for k, v in (QUICK_TRAIN if quick else TRAIN).items()},
                     "test_split": {k: v for k, v in (QUICK_TEST if quick else TEST).items()}},
        "episodes_without_imprint": [f"{e.spec['shape']} {e.spec['force']:g} N seed {e.spec['seed']}"
                                     for e in everything if e.max_true_disp < CONTACT_PX],
        "seconds": round(time.perf_counter() - t0, 1),
    }
    mvr = metrics["making_vs_releasing_accuracy"]
    metrics["claims"] = {
        "tmc_contact_state_accuracy_ge_0.95": {"measured": cls["contact_state_accuracy"]["tmc"],
                                               "met": cls["contact_state_accuracy"]["tmc"] >= 0.95},
        "cumulative_at_least_0.15_below_tmc_on_making_vs_releasing": {
            "measured_gap": mvr["tmc"] - mvr["cumulative"], "met": mvr["tmc"] - mvr["cumulative"] >= 0.15},
        "force_pearson_r_ge_0.9": {"measured": corr["pearson_r"], "met": bool(corr["pearson_r"] >= 0.9)},
        "flow_epe_le_0.5px_in_contact": {
            "measured": {k: metrics["flow_epe_px"][k]["contact"] for k in ("cumulative", "transient")},
            "met": all(metrics["flow_epe_px"][k]["contact"] <= 0.5 for k in ("cumulative", "transient"))},
    }
    keep = next(e for e in test if e.frames is not None)
    write_bytes_atomic(out_dir / f"fig2a_{sensor}.png", fig2a(keep, sensor))
    write_bytes_atomic(out_dir / f"fig2b_{sensor}.png", fig2b(test, cls, sensor))
    write_bytes_atomic(out_dir / f"fig2c_{sensor}.png", fig2c(everything, corr, sensor))
    return metrics
