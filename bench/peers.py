#!/usr/bin/env python3
"""Our CPU benchmarks beside independent peers, timed in one run on one machine, as one table.

    python3 bench/peers.py [--bin PATH] [--base PATH] [--threads N] [--rounds K] [--install]
                           [--json OUT.json]

Peers (same inputs as our benchmark of the same row, built here in numpy):
  - scipy.fft: 3 rfftn + 1 irfftn of a 256^3 float32 grid (our DPSR solve's transforms);
  - scikit-image `measure.marching_cubes` on the bumpy sphere of `proxy_mc_r256`;
  - Open3D tensor `VoxelBlockGrid` integration of the 20 exact sphere depth maps of
    `tsdf_integrate_20x256` (256x256 with colour, voxel 2/256, truncation 4 voxels) and its
    `extract_triangle_mesh`.
`--base` runs an older binary's benchmarks interleaved with `--bin`'s (A, B, A, B...), so the
speed-up of a change is measured in the same run, not against figures from another day. Each of
our figures is the median over rounds of `toposurfel bench --json` medians; each peer's the
median of 5 timed runs after one untimed one. Every process gets N threads (rayon, OpenMP, scipy
workers). Peers missing from this Python are named and skipped unless `--install` installs them
with pip (never done by CI).
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# (our benchmark, peer key or None, target ratio ours/peer or None, the issue's wording)
ROWS = [
    ("splat_fwd_bwd_200k", None, None, "<= 150 ms"),
    ("proxy_fwdbwd_r256", "scipy_fft_r256", 1.5, "<= 1.5x scipy.fft"),
    ("proxy_mc_r256", "skimage_mc_r256", 0.4, "<= 0.4x"),
    ("tsdf_integrate_20x256", "open3d_integrate_20x256", 0.4, "<= 0.4x"),
    ("tsdf_extract_20x256", "open3d_extract_20x256", 0.5, "<= 0.5x"),
    ("proxy_fft_r256", "scipy_fft_r256", None, "keep (<= 1x)"),
    ("train_step_sv_256_cpu", None, None, ">= 3x faster than the base"),
    ("train_stage2_step_256_r64_cpu", None, None, ">= 3x faster than the base"),
]
PIP = {"scipy": "scipy", "skimage": "scikit-image", "open3d": "open3d"}


def ours(binary: Path, names: list[str], threads: int) -> dict[str, dict]:
    cmd = [str(binary), "--threads", str(threads), "bench", "--json", *names]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return {r["name"]: r for r in rows if r["name"] in names}


def timed(f, repeats: int = 5) -> float:
    f()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def peer_fft(np, threads: int) -> dict[str, float]:
    import scipy.fft

    rng = np.random.default_rng(0)
    grids = [rng.standard_normal((256, 256, 256), dtype=np.float32) for _ in range(3)]

    def run():
        spectra = [scipy.fft.rfftn(g, workers=threads) for g in grids]
        scipy.fft.irfftn(spectra[0] + spectra[1] + spectra[2], s=(256, 256, 256), workers=threads)

    return {"scipy_fft_r256": timed(run)}


def bumpy_sphere(np, r: int = 256):
    # The same field as proxy_mc_r256: p = index / r - 0.5, indexed [i][j][k] with x = i.
    c = np.arange(r, dtype=np.float32) / r - np.float32(0.5)
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    d = np.sqrt(x * x + y * y + z * z)
    return (d - 0.3 - 0.02 * np.sin(20 * x) * np.cos(17 * y)).astype(np.float32)


def peer_mc(np) -> dict[str, float]:
    from skimage import measure

    v = bumpy_sphere(np)
    return {"skimage_mc_r256": timed(lambda: measure.marching_cubes(v, 0.0))}


def sphere_frames(np, views: int = 20, size: int = 256):
    """The depth maps of crates/cli/src/benches/tsdf.rs: Fibonacci cameras at distance 3 looking
    at the unit sphere, horizontal FOV 50 degrees, camera-space z depth, colour (p + 1) / 2."""
    f = size / (2 * math.tan(math.radians(25)))
    half = size / 2
    frames = []
    for i in range(views):
        z = 1 - 2 * (i + 0.5) / views
        phi = i * math.pi * (3 - math.sqrt(5))
        s = math.sqrt(1 - z * z)
        centre = np.array([s * math.cos(phi), s * math.sin(phi), z]) * 3
        fwd = -centre / np.linalg.norm(centre)
        up = np.array([1.0, 0, 0]) if abs(fwd[2]) > 0.9 else np.array([0, 0, 1.0])
        right = np.cross(fwd, up)
        right /= np.linalg.norm(right)
        rot = np.stack([right, np.cross(fwd, right), fwd])  # world-to-camera rows
        u, v = np.meshgrid(np.arange(size) + 0.5, np.arange(size) + 0.5)
        ray = np.stack([(u - half) / f, (v - half) / f, np.ones_like(u)], -1) @ rot
        a = (ray * ray).sum(-1)
        b = 2 * ray @ centre
        c = centre @ centre - 1
        disc = b * b - 4 * a * c
        t = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0.0)
        p = centre + ray * t[..., None]
        color = np.where(t[..., None] > 0, (p + 1) / 2, 0.0)
        extrinsic = np.eye(4)
        extrinsic[:3, :3] = rot
        extrinsic[:3, 3] = -rot @ centre
        # Open3D puts pixel centres at integers, we at +0.5: its principal point is ours - 0.5.
        intrinsic = np.array([[f, 0, half - 0.5], [0, f, half - 0.5], [0, 0, 1]])
        frames.append((t.astype(np.float32), color.astype(np.float32), intrinsic, extrinsic))
    return frames


def peer_tsdf(np) -> dict[str, float]:
    import open3d as o3d
    import open3d.core as o3c

    device = o3c.Device("CPU:0")
    frames = [
        (
            o3d.t.geometry.Image(o3c.Tensor(d)),
            o3d.t.geometry.Image(o3c.Tensor(c)),
            o3c.Tensor(k, o3c.float64),
            o3c.Tensor(e, o3c.float64),
        )
        for d, c, k, e in sphere_frames(np)
    ]
    voxel = 2.0 / 256

    def fuse():
        vbg = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight", "color"),
            attr_dtypes=(o3c.float32, o3c.float32, o3c.float32),
            attr_channels=((1), (1), (3)),
            voxel_size=voxel,
            block_resolution=8,
            block_count=100000,
            device=device,
        )
        for depth, color, k, e in frames:
            blocks = vbg.compute_unique_block_coordinates(depth, k, e, 1.0, 10.0, 4.0)
            vbg.integrate(blocks, depth, color, k, k, e, 1.0, 10.0, 4.0)
        return vbg

    grid = fuse()
    return {
        "open3d_integrate_20x256": timed(fuse),
        "open3d_extract_20x256": timed(lambda: grid.extract_triangle_mesh()),
    }


def peers(threads: int, install: bool) -> tuple[dict[str, float], dict[str, str]]:
    times, versions = {}, {}
    for module, run in (("scipy", "fft"), ("skimage", "mc"), ("open3d", "tsdf")):
        try:
            __import__(module)
        except ImportError:
            if not install:
                print(f"peers: {module} is not installed (pip install {PIP[module]}, or --install)"
                      ", its rows are skipped", file=sys.stderr)
                continue
            subprocess.run([sys.executable, "-m", "pip", "install", PIP[module]], check=True)
        import numpy as np

        mod = __import__(module)
        versions[module] = getattr(mod, "__version__", "?")
        print(f"peers: timing {module} {versions[module]}", file=sys.stderr)
        if run == "fft":
            times.update(peer_fft(np, threads))
        elif run == "mc":
            times.update(peer_mc(np))
        else:
            times.update(peer_tsdf(np))
    return times, versions


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--bin", type=Path, default=ROOT / "target" / "release" / "toposurfel")
    ap.add_argument("--base", type=Path, help="an older toposurfel binary to time beside --bin")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--rounds", type=int, default=3, help="runs of each binary's benchmarks")
    ap.add_argument("--rows", help="comma-separated benchmark names (default: every row)")
    ap.add_argument("--no-peers", action="store_true", help="time only our binaries")
    ap.add_argument("--install", action="store_true", help="pip-install missing peers")
    ap.add_argument("--json", type=Path, help="also write the table as JSON here")
    args = ap.parse_args()
    for b in [args.bin] + ([args.base] if args.base else []):
        if not b.is_file():
            ap.error(f"{b}: no such binary (cargo build --release -p toposurfel)")
    rows = [r for r in ROWS if not args.rows or r[0] in args.rows.split(",")]
    if not rows:
        ap.error(f"--rows matches none of {', '.join(r[0] for r in ROWS)}")
    # Threads are fixed before numpy/scipy/Open3D load their thread pools.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(args.threads)

    names = [r[0] for r in rows]
    samples: dict[str, dict[str, list[float]]] = {"new": {}, "base": {}}
    simd = {}
    for k in range(args.rounds):
        for label, binary in (("new", args.bin), ("base", args.base)):
            if binary is None:
                continue
            print(f"peers: round {k + 1}/{args.rounds}, {label} {binary}", file=sys.stderr)
            for name, r in ours(binary, names, args.threads).items():
                samples[label].setdefault(name, []).append(r["median_ms"])
                simd[(label, name)] = r.get("simd", "scalar")
    times, versions = ({}, {}) if args.no_peers else peers(args.threads, args.install)

    med = {lab: {n: statistics.median(v) for n, v in s.items()} for lab, s in samples.items()}
    table = []
    for name, peer, target, wording in rows:
        new = med["new"].get(name)
        base = med["base"].get(name)
        p = times.get(peer) if peer else None
        ratio = new / p if new is not None and p else None
        speedup = base / new if new and base else None
        if name.startswith("train_"):
            ok = speedup is not None and speedup >= 3.0
        elif name == "splat_fwd_bwd_200k":
            ok = new is not None and new <= 150.0
        elif target is not None:
            ok = ratio is not None and ratio <= target
        else:
            ok = ratio is not None and ratio <= 1.0
        table.append({
            "bench": name, "simd": simd.get(("new", name)), "ms": new, "base_ms": base,
            "speedup": speedup, "peer": peer, "peer_ms": p, "ratio": ratio, "target": wording,
            "met": ok if (p or base or name == "splat_fwd_bwd_200k") else None,
        })

    def f(x, fmt):
        return "-" if x is None else format(x, fmt)

    print(f"\n{datetime.date.today()}, {cpu_name()}, {args.threads} threads, "
          f"{args.rounds} rounds; peers: "
          + (", ".join(f"{m} {v}" for m, v in versions.items()) or "none"))
    print("| work | simd | ours ms | base ms | speed-up | peer | peer ms | ratio | target | met |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for t in table:
        met = {True: "yes", False: "no", None: "-"}[t["met"]]
        print(f"| `{t['bench']}` | {t['simd'] or '-'} | {f(t['ms'], '.1f')} | "
              f"{f(t['base_ms'], '.1f')} | {f(t['speedup'], '.2f')} | {t['peer'] or '-'} | "
              f"{f(t['peer_ms'], '.1f')} | {f(t['ratio'], '.2f')} | {t['target']} | {met} |")
    if args.json:
        args.json.write_text(json.dumps({
            "date": str(datetime.date.today()), "cpu": cpu_name(), "threads": args.threads,
            "rounds": args.rounds, "peers": versions, "rows": table,
        }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
