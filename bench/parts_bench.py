"""The hand-part classifier (depth/parts.py, issue 17 item 3) measured.

    .venv/bin/python -m bench.parts_bench                   # both splits, 320x240 and 640x480; real overlays
    .venv/bin/python -m bench.parts_bench --quick           # the report split at 320x240, every 3rd frame
    .venv/bin/python -m bench.parts_bench --model X.npz     # another model file

Frames: every take of a split (eval/splits.py: one per scene, 30 frames) rendered with part
labels (synth/part_labels.py), the sensor's artefacts drawn as the evaluation's takes draw
them (RealSensorModel, the take's seed). The report split (left WebXR hand, shapes 11-13,
eval_motions.py, seeds from 100) is never trained on (synth/train_parts.py); the tuning
split's hands were (other poses, seeds and orientations), for comparison.
Pixels classified: the near band, every valid pixel at most 0.35 m behind the hand's nearest
point (nearest_blob's depth range, without its connectivity, so that a held object, clutter
or a second hand beside the hand are in it: the classifier has to call them 'other'); the
'ALL, blob' line classifies the nearest blob instead (track/init.nearest_blob, what the start
passes today; in the clutter scene it is often a box, not the hand).

Columns: acc = pixel accuracy over the blob's pixels, fa/pa/th/fi = recall of forearm / palm /
thumb / fingers pixels, palm / thumb / fing = centre errors mm: `kp` against keypoint centres
(palm: wrist and the four MCPs; thumb: its MCP, IP and tip; fingers: the long fingers' PIP,
DIP and tip), `surf` against the mean of the part's truly labelled visible points; miss = %
frames a part (palm, thumb, fingers) is not found; side = % frames whose thumb side
(parts.thumb_side, the thumb centre's side of the palm→fingers axis in the image) is right,
of the frames where the true side is clear (|sine| > 0.25; a thumb centre on the axis is
neither); ms = predict per frame (one core), px = pixels classified.
Real frames (tests/assets/realdata/sr305): how well the hand is told from the rest of the frame
by the boxes drawn around it by eye (`real_separation`: the mean hand probability in the box's
hand and outside the box, and their AUC; the only real-data measure of the classifier, never
trained on); colour overlays to build/parts_overlays/ (the nearest
blob, the start's hand region and the whole image classified; other grey, forearm orange,
palm green, thumb magenta, fingers cyan; white-ringed dots the centres).
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from smd_handcap.depth.camera import Intrinsics  # noqa: E402
from smd_handcap.depth.parts import PARTS, PartClassifier, hand_probability, part_centres, thumb_side  # noqa: E402
from smd_handcap.eval import other_world  # noqa: E402
from smd_handcap.eval.splits import split_specs  # noqa: E402
from smd_handcap.io.take import Take  # noqa: E402
from smd_handcap.model import dofs  # noqa: E402
from smd_handcap.synth.eval_motions import any_motion_params  # noqa: E402
from smd_handcap.synth.part_labels import labelled_frame  # noqa: E402
from smd_handcap.synth.real_sensor import RealSensorModel  # noqa: E402
from smd_handcap.synth.scene_takes import make_hand  # noqa: E402
from smd_handcap.synth.scenes import SceneTake, scene_poses  # noqa: E402
from smd_handcap.track.init import hand_region, nearest_blob, part_probs  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
ASSETS = REPO / "tests" / "assets" / "webxr-generic-hand"
REAL = REPO / "tests" / "assets" / "realdata" / "sr305"
OVERLAYS = REPO / "build" / "parts_overlays"
_K = dofs.KEYPOINT_NAMES
KP_CENTRES = {
    "palm": list(dofs.PALM_KEYPOINTS),
    "thumb": [_K.index(f"thumb_{j}") for j in ("mcp", "ip", "tip")],
    "fingers": [_K.index(f"{f}_{j}") for f in dofs.FINGERS for j in ("pip", "dip", "tip")],
}
COLOURS = np.array([(90, 90, 90), (0, 140, 255), (60, 200, 60), (255, 60, 200), (255, 200, 0)], np.uint8)  # BGR
CLEAR_SIDE = 0.25
HAND_LENGTH = 0.19       # m, the built-in hand's: what the start's hand_region is given
BAND = 0.35              # m, as track/init.nearest_blob's depth range


def split_frames(split: str, width: int, height: int, step: int = 1):
    """Yield (spec, i, depth (H,W) m with the sensor's artefacts, labels (H,W) int8, keypoints
    (21,3) m, intr) for every `step`-th frame of each take of `split`."""
    intr = Intrinsics.default(width, height)
    for spec in split_specs(split):
        hand = make_hand(spec.hand, ASSETS)
        params = scene_poses(spec.scene, any_motion_params(spec.motion, spec.frames, intr.fps))
        take = SceneTake(spec.scene, hand, params, intr, seed=spec.seed)
        sensor, rng = RealSensorModel(), np.random.default_rng(spec.seed)
        for i in range(len(take)):
            clean, labels = labelled_frame(take, i)
            depth = sensor.apply(clean, rng, intr.fx)          # every frame: the take's own draws
            if i % step == 0:
                yield spec, i, depth, labels, take.keypoints[i], intr


def points(depth, intr, ys, xs):
    z = depth[ys, xs].astype(np.float64)
    return np.stack([(xs - intr.cx) / intr.fx * z, (ys - intr.cy) / intr.fy * z, z], 1)


def near_band(depth, labels):
    """(H,W) bool the valid pixels at most BAND m behind the hand's nearest point (nearest_blob's
    depth band around the true hand, without its connectivity: objects beside it stay in)."""
    hand = depth[(labels >= 2) & (depth > 0)]
    if not len(hand):
        return nearest_blob(depth)
    return (depth > 0) & (depth <= np.percentile(hand, 0.5) + BAND)


def score_frame(clf, depth, labels, kp, intr, mask):
    """One frame's numbers over `mask`: confusion (P,P) counts, centre errors mm, side."""
    t0 = time.perf_counter()
    pred, probs = clf.predict(depth, intr, mask)
    ms = (time.perf_counter() - t0) * 1000
    c = part_centres(depth, intr, probs, mask)
    sel = (pred >= 0) & (labels >= 0)
    conf = np.zeros((len(PARTS), len(PARTS)), np.int64)
    np.add.at(conf, (labels[sel], pred[sel]), 1)
    row = {"conf": conf, "ms": ms, "px": int((pred >= 0).sum())}
    valid = (depth > 0) & mask
    for part, idx in KP_CENTRES.items():
        ys, xs = np.nonzero(valid & (labels == PARTS.index(part)))
        surf = points(depth, intr, ys, xs).mean(0) if len(ys) >= 10 else None
        got = c[part]
        row[f"{part}_kp"] = np.nan if got is None else 1000 * np.linalg.norm(got - kp[idx].mean(0))
        row[f"{part}_surf"] = np.nan if (got is None or surf is None) else 1000 * np.linalg.norm(got - surf)
        row[f"{part}_miss"] = got is None
        row[f"{part}_gap"] = np.nan if surf is None else 1000 * np.linalg.norm(surf - kp[idx].mean(0))
    true_side = thumb_side(*(kp[KP_CENTRES[p]].mean(0) for p in ("palm", "fingers", "thumb")))
    row["side_clear"] = abs(true_side) > CLEAR_SIDE
    row["side_ok"] = np.sign(c["thumb_side"]) == np.sign(true_side)
    return row


def summarise(rows) -> dict:
    conf = sum(r["conf"] for r in rows)
    rec = np.diag(conf) / np.maximum(conf.sum(1), 1)
    out = {"n": len(rows), "acc": 100 * np.trace(conf) / max(conf.sum(), 1),
           **{p: 100 * rec[k] for k, p in enumerate(PARTS)},
           "ms": float(np.median([r["ms"] for r in rows])), "px": float(np.median([r["px"] for r in rows]))}
    for part in KP_CENTRES:
        for kind in ("kp", "surf"):
            out[f"{part}_{kind}"] = float(np.nanmedian([r[f"{part}_{kind}"] for r in rows]))
        out[f"{part}_miss"] = 100 * np.mean([r[f"{part}_miss"] for r in rows])
        out[f"{part}_gap"] = float(np.nanmedian([r[f"{part}_gap"] for r in rows]))
    clear = [r for r in rows if r["side_clear"]]
    out["side"] = 100 * np.mean([r["side_ok"] for r in clear]) if clear else np.nan
    out["side_n"] = len(clear)
    out["conf"] = conf
    return out


HEADER = (f"{'':14s} {'n':>3s} {'acc':>5s} {'oth':>5s} {'fa':>5s} {'pa':>5s} {'th':>5s} {'fi':>5s} | "
          f"{'palm kp/surf':>12s} {'thumb kp/surf':>13s} {'fing kp/surf':>12s} | {'miss p/t/f':>11s} "
          f"{'side':>9s} | {'ms':>5s} {'px':>6s}")


def line(name, s) -> str:
    miss = "/".join(f"{s[p + '_miss']:.0f}" for p in KP_CENTRES)
    return (f"{name:14s} {s['n']:3d} {s['acc']:5.1f} {s['other']:5.1f} {s['forearm']:5.1f} {s['palm']:5.1f} "
            f"{s['thumb']:5.1f} {s['fingers']:5.1f} | {s['palm_kp']:5.0f}/{s['palm_surf']:<6.0f} "
            f"{s['thumb_kp']:6.0f}/{s['thumb_surf']:<6.0f} {s['fingers_kp']:5.0f}/{s['fingers_surf']:<6.0f} | "
            f"{miss:>11s} {s['side']:5.0f}%/{s['side_n']:<3d}| {s['ms']:5.1f} {s['px']:6.0f}")


def bench_split(clf, split, width, height, step, log=print) -> dict:
    rows: dict[str, list] = {}
    blob_rows = []
    for spec, _, depth, labels, kp, intr in split_frames(split, width, height, step):
        rows.setdefault(spec.scene, []).append(score_frame(clf, depth, labels, kp, intr, near_band(depth, labels)))
        blob_rows.append(score_frame(clf, depth, labels, kp, intr, nearest_blob(depth)))
    log(f"\n{split} split, {width}x{height} (errors mm, medians over frames; pixels: the near band)")
    log(HEADER)
    every = [r for rs in rows.values() for r in rs]
    for scene, rs in rows.items():
        log(line(scene, summarise(rs)))
    total = summarise(every)
    log(line("ALL", total))
    log(line("ALL, blob", summarise(blob_rows)) + "   <- pixels: the nearest blob instead")
    log("for scale, the true surface centre's distance to the keypoint centre (mm): " + ", ".join(
        f"{p} {total[p + '_gap']:.0f}" for p in KP_CENTRES))
    conf = total["conf"]
    log("confusion (rows true, columns predicted, % of the row): " + " ".join(f"{p:>8s}" for p in PARTS))
    for k, p in enumerate(PARTS):
        log(f"{'':47s}{p:>8s} " + " ".join(f"{100 * v / max(conf[k].sum(), 1):8.1f}" for v in conf[k]))
    return total


def timing(clf, log=print, reps: int = 20) -> None:
    """ms of predict (+ part_centres) on one 320x240 report frame's blob and on hand-sized regions:
    the fastest of `reps` runs (the machine's other load only adds) and the median."""
    spec, _, depth, labels, kp, intr = next(split_frames("report", 320, 240))
    blob = nearest_blob(depth)
    hand = cv2.dilate(((labels >= 1) & (depth > 0)).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    for name, mask, stride in (("nearest blob", blob, 1), ("hand+forearm", hand, 1), ("hand+forearm", hand, 2)):
        for _ in range(2):
            clf.predict(depth, intr, mask, stride)
        t = []
        for _ in range(reps):
            t0 = time.perf_counter()
            _, probs = clf.predict(depth, intr, mask, stride)
            t1 = time.perf_counter()
            part_centres(depth, intr, probs, mask)
            t.append((t1 - t0, time.perf_counter() - t1))
        t = np.array(t) * 1000
        lo, med = t.min(0), np.median(t, 0)
        log(f"  {name:13s} stride {stride}: {int((mask & (depth > 0))[::stride, ::stride].sum()):6d} px  "
            f"predict {lo[0]:5.1f} ms (median {med[0]:5.1f})  part_centres {lo[1]:4.1f} ms (median {med[1]:4.1f})")


def overlay(depth, labels, centres, intr, scale: int = 1) -> np.ndarray:
    """(H,W,3) uint8 BGR: grey depth, labelled pixels in their part's colour, centres as dots."""
    valid = depth > 0
    grey = np.zeros(depth.shape, np.uint8)
    if valid.any():
        lo, hi = np.percentile(depth[valid], [1, 99])
        grey[valid] = (255 - 200 * np.clip((depth[valid] - lo) / max(hi - lo, 1e-6), 0, 1)).astype(np.uint8)
    img = np.repeat(grey[..., None], 3, 2)
    lab = labels >= 0
    img[lab] = (0.35 * img[lab] + 0.65 * COLOURS[labels[lab]]).astype(np.uint8)
    for k, part in enumerate(PARTS):
        c = centres.get(part) if part != "other" else None
        if c is not None:
            u, v = intr.fx * c[0] / c[2] + intr.cx, intr.fy * c[1] / c[2] + intr.cy
            cv2.circle(img, (int(round(u)), int(round(v))), 6, (255, 255, 255), -1)
            cv2.circle(img, (int(round(u)), int(round(v))), 4, tuple(int(x) for x in COLOURS[k]), -1)
    return img


def real_overlays(clf, log=print) -> None:
    """Both SR305 takes: per frame [nearest blob classified | the start's hand region
    (track/init.hand_region) classified | whole image classified] to OVERLAYS, centres as dots."""
    OVERLAYS.mkdir(parents=True, exist_ok=True)
    for folder in sorted(p for p in REAL.iterdir() if p.is_dir()):
        take = Take.open(folder)
        intr = take.intrinsics
        for i in range(len(take)):
            depth = take.read(i)
            panels, sides = [], []
            for name, mask in (("blob", nearest_blob(depth)), ("region", hand_region(depth, intr, HAND_LENGTH)[0])):
                t0 = time.perf_counter()
                lab, probs = clf.predict(depth, intr, mask)
                ms = 1000 * (time.perf_counter() - t0)
                c = part_centres(depth, intr, probs, mask)
                img = overlay(depth, lab, c, intr)
                side = c["thumb_side"]
                cv2.putText(img, f"{name}: thumb side {side:+.2f} -> palm "
                            f"{'to camera' if side > 0 else 'away' if side < 0 else '?'}  {ms:.0f} ms",
                            (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
                panels.append(img)
                counts = np.bincount(lab[lab >= 0], minlength=len(PARTS))
                sides.append(f"{name} {int(mask.sum())} px (" + " ".join(
                    f"{p[:2]} {100 * n / max(counts.sum(), 1):.0f}%" for p, n in zip(PARTS, counts)) +
                    f") side {side:+.2f} {ms:.0f} ms")
            lab_all, _ = clf.predict(depth, intr, None)
            panels.append(overlay(depth, lab_all, {}, intr))
            cv2.imwrite(str(OVERLAYS / f"{folder.name}_{i:02d}.png"), np.concatenate(panels, 1))
            log(f"  {folder.name} #{i}: " + "; ".join(sides))
    log(f"overlays in {OVERLAYS} (a right hand, palm to the camera: thumb side > 0 is right)")


HAND_DEPTH = 0.12        # m: a box's pixels this far behind its nearest ones are taken as its hand
BOX_MARGIN = 10          # px: pixels this near a box are neither inside nor outside it


def real_separation(clf, log=print) -> dict:
    """How well the classifier tells the real hand from the rest of a real frame, on the
    hand boxes drawn by eye (tests/assets/realdata/sr305/*/hand_boxes_by_eye.json): the
    tracker's probabilities (init.part_probs: the nearest surface DEEP_BLOB deep, every 2nd
    pixel), hand = palm + thumb + fingers. `in`: the mean over the box's pixels at most
    HAND_DEPTH behind its nearest ones (the hand, by the box); `out`: over the pixels farther
    than BOX_MARGIN from the box (the head, the body, the forearm's far end); `auc`: the chance
    that a pixel of the first scores above one of the second. Returns {take: (in, out, auc)}."""
    log(f"{'take':17s} {'frames':>6s} {'in':>6s} {'out':>6s} {'auc':>6s}   (per frame: in / out)")
    got = {}
    for folder in sorted(p for p in REAL.iterdir() if p.is_dir()):
        boxes = other_world.hand_boxes(folder)
        take = Take.open(folder)
        ins, outs, frames = [], [], []
        for i, (u0, v0, u1, v1) in enumerate(boxes):
            depth = take.read(i)
            probs = part_probs(depth, take.intrinsics, clf)
            hand = hand_probability(probs)
            done = probs.max(-1) > 0
            box = np.zeros(depth.shape, bool)
            box[v0:v1 + 1, u0:u1 + 1] = True
            near = np.zeros_like(box)
            near[max(v0 - BOX_MARGIN, 0):v1 + BOX_MARGIN + 1, max(u0 - BOX_MARGIN, 0):u1 + BOX_MARGIN + 1] = True
            z = depth[box & done]
            inside = box & done & (depth <= np.percentile(z, 2) + HAND_DEPTH) if len(z) else box & done
            ins.append(hand[inside])
            outs.append(hand[done & ~near])
            frames.append(f"{ins[-1].mean():.2f}/{outs[-1].mean() if outs[-1].size else float('nan'):.2f}")
        a, b = np.concatenate(ins), np.concatenate(outs)
        auc = _auc(a, b)
        got[folder.name] = (float(a.mean()), float(b.mean()) if b.size else float("nan"), auc)
        log(f"{folder.name:17s} {len(boxes):6d} {a.mean():6.2f} {b.mean() if b.size else float('nan'):6.2f} "
            f"{auc:6.2f}   " + " ".join(frames))
    return got


def _auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """P(a random `pos` score > a random `neg` one), ties half (the Mann-Whitney U over n·m)."""
    if not len(pos) or not len(neg):
        return float("nan")
    ranks = np.argsort(np.argsort(np.concatenate([pos, neg]), kind="stable"), kind="stable").astype(float)
    both = np.concatenate([pos, neg])
    for v in np.unique(both):                       # ties: their mean rank
        same = both == v
        if same.sum() > 1:
            ranks[same] = ranks[same].mean()
    return float((ranks[:len(pos)].sum() - len(pos) * (len(pos) - 1) / 2) / (len(pos) * len(neg)))


def main(argv=None) -> int:
    cv2.setNumThreads(1)
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--real-only", action="store_true")
    a = ap.parse_args(argv)
    clf = PartClassifier.load(a.model)
    m = clf.meta
    print(f"model: {a.model or 'shipped'}; {len(clf.forest.roots)} trees, {len(clf.forest.feature)} nodes, depth "
          f"{clf.forest.max_level}, {len(clf.forest.offsets)} features; trained on {m.get('frames')} frames, "
          f"{len(m.get('hands', []))} hands")
    if a.real_only:
        pass
    elif a.quick:
        bench_split(clf, "report", 320, 240, 3)
    else:
        for split in ("report", "tuning"):
            bench_split(clf, split, 320, 240, 1)
        bench_split(clf, "report", 640, 480, 2)
        print("\npredict timing, 320x240, one core:")
        timing(clf)
    if not a.no_real:
        print("\nreal frames (SR305, right hand, no ground truth): the hand against the rest, by the boxes")
        real_separation(clf)
        print("\nreal frames, per frame:")
        real_overlays(clf)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
