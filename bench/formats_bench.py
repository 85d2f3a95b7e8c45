"""Reading speed and memory of the take readers (smd_handcap/io/formats).

    .venv/bin/python -m bench.formats_bench                         # 10,000 frames of 640x480
    .venv/bin/python -m bench.formats_bench --frames 2000 --containers bag mkv

Writes one take in each container the project can write (the exchange folder of 16-bit PNGs,
a RealSense-style .bag, uncompressed and LZ4, an Azure-Kinect-style .mkv) into a temporary
folder, then reads each through `Take.open(path).frames()` in a fresh process (so its peak
RSS is the reader's alone) and prints frames/s and peak RSS. Targets: >= 300 frames/s and
peak RSS < 300 MB, whatever the take's length.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_FPS, TARGET_RSS_MB = 300.0, 300.0


def frames(n, w, h):
    import numpy as np
    rng = np.random.default_rng(0)
    v, u = np.mgrid[0:h, 0:w]
    base = [(0.5 + 0.0005 * u + 0.0003 * v + 0.02 * k + rng.normal(0, 0.002, (h, w))).astype(np.float32)
            for k in range(8)]
    for b in base:
        b[::7, ::5] = 0.0                     # holes, as sensors have
    for i in range(n):
        yield base[i % len(base)]


def write(kind, root: Path, n, w, h) -> Path:
    from smd_handcap.depth.camera import Intrinsics
    from smd_handcap.io.formats.writers import kinect_calibration, write_bag, write_mkv
    from smd_handcap.io.take import write_take
    intr = Intrinsics.default(w, h)
    if kind == "folder":
        # the frames cycle through 8 images: 8 PNGs encoded, the rest hard links to them (each
        # file is still opened and decoded when read)
        take = write_take(root / "take", intr, frames(min(n, 8), w, h))
        for i in range(8, n):
            os.link(take / "depth" / f"{i % 8:06d}.png", take / "depth" / f"{i:06d}.png")
        return take
    if kind in ("bag", "bag-lz4"):
        return write_bag(root / f"{kind}.bag", intr, frames(n, w, h),
                         compression="lz4" if kind == "bag-lz4" else "none")
    if kind == "mkv":
        if (w, h) != (640, 576):
            mode_w, mode_h = 640, 576                # NFOV unbinned: the Kinect's size
        else:
            mode_w, mode_h = w, h
        cal = kinect_calibration(504.6, 504.7, 332.8, 348.8)
        return write_mkv(root / "take.mkv", frames(n, mode_w, mode_h), calibration=cal)
    raise ValueError(kind)


def read_child(path: str) -> None:
    """In the child: stream every frame, print {"frames", "seconds", "lost", "peak_rss_mb"}."""
    from smd_handcap.io.take import Take
    t0 = time.perf_counter()
    take = Take.open(path)
    n = lost = 0
    for fr in take.frames():
        n += 1
        lost += not fr.ok
    secs = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0    # KiB on Linux
    print(json.dumps({"frames": n, "seconds": secs, "lost": lost, "peak_rss_mb": rss,
                      "size": f"{take.intrinsics.width}x{take.intrinsics.height}"}))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=10_000)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--containers", nargs="+", default=["folder", "bag", "bag-lz4", "mkv"],
                   choices=["folder", "bag", "bag-lz4", "mkv"])
    p.add_argument("--dir", type=Path, help="where to write the takes (default: a temp folder, removed)")
    p.add_argument("--read-child", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.read_child:
        read_child(args.read_child)
        return 0
    root = Path(args.dir or tempfile.mkdtemp(prefix="smd_formats_bench_"))
    root.mkdir(parents=True, exist_ok=True)
    ok = True
    try:
        for kind in args.containers:
            t0 = time.perf_counter()
            path = write(kind, root, args.frames, args.width, args.height)
            wrote = time.perf_counter() - t0
            size = sum(f.stat().st_size for f in path.rglob("*")) if path.is_dir() else path.stat().st_size
            proc = subprocess.run([sys.executable, "-m", "bench.formats_bench", "--read-child", str(path)],
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                print(f"{kind}: read failed: {proc.stderr.strip().splitlines()[-1:]}")
                ok = False
                continue
            r = json.loads(proc.stdout.strip().splitlines()[-1])
            fps = r["frames"] / max(r["seconds"], 1e-9)
            good = fps >= TARGET_FPS and r["peak_rss_mb"] < TARGET_RSS_MB and r["lost"] == 0
            ok &= good
            print(f"{kind:8s} {r['frames']} frames {r['size']}: {fps:7.0f} frames/s, peak RSS "
                  f"{r['peak_rss_mb']:6.1f} MB, {size / 1e9:.2f} GB on disk (written in {wrote:.0f} s)"
                  f"{'' if good else '  BELOW TARGET'}", flush=True)
            if path.is_dir():
                shutil.rmtree(path)
            else:
                path.unlink()
    finally:
        if args.dir is None:
            shutil.rmtree(root, ignore_errors=True)
    print(f"targets: >= {TARGET_FPS:.0f} frames/s, peak RSS < {TARGET_RSS_MB:.0f} MB: "
          f"{'met' if ok else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
