#!/usr/bin/env python3
"""Where the inward bias comes from (issue 15): how far a model's rendered silhouettes lie outside
the ground truth's, and how far its rendered depth lies behind it, on a synthesised scene's test
views.

    python3 bench/silhouette_probe.py SCENE [--run RUN ...] [--sigma 0.0047 ...]
                                      [--dilation 0 0.1 0.3] [--bin PATH]

Three kinds of model, each rendered with `toposurfel render` and compared with the scene's test
images (alpha) and `depth_test` (camera z):
- `surface`: surfels sampled on the GT mesh (spacing 1.2 sigma, in-plane scale sigma, tangent,
  opacity 0.99), at each dilation with and without opacity compensation: what the renderer draws
  for a model that is exactly right;
- `run`: a trained model with its own settings;
- `run-snapped`: the same surfels moved along the GT normal onto the GT surface, those more than
  `--snap-depth` inside dropped (hidden surfels from the random start): how fat the trained
  footprints are once the geometry is right.

Per model: the silhouette's outward shift in pixels ((rendered alpha sum - GT alpha sum) / GT
silhouette perimeter) and the median depth difference (rendered - GT, scene units; positive =
behind) over pixels at least 3 pixels inside the GT silhouette.

A diagnostic, not a quality figure; needs numpy, scipy and pillow (`pip install numpy scipy
pillow`), unlike the quality suite.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image
from scipy import ndimage
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent.parent


def read_ply(path: Path):
    """Float vertex properties (dict of arrays) and triangle indices (or None) of a binary PLY."""
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode().splitlines()
    counts, props, element = {}, [], None
    for line in header:
        t = line.split()
        if t[0] == "element":
            element = t[1]
            counts[element] = int(t[2])
        elif t[0] == "property" and element == "vertex":
            if t[1] not in ("float", "float32"):
                raise SystemExit(f"{path}: vertex property {t[-1]} is {t[1]}, not float")
            props.append(t[-1])
    nv = counts["vertex"]
    body = raw[end:]
    v = np.frombuffer(body[: nv * 4 * len(props)], dtype="<f4").reshape(nv, len(props))
    faces = None
    if counts.get("face"):
        nf = counts["face"]
        rec = np.frombuffer(body[nv * 4 * len(props): nv * 4 * len(props) + nf * 13],
                            dtype=np.uint8).reshape(nf, 13)
        if not (rec[:, 0] == 3).all():
            raise SystemExit(f"{path}: only triangle meshes are supported")
        faces = rec[:, 1:].copy().view("<i4").reshape(nf, 3)
    return {p: v[:, k] for k, p in enumerate(props)}, faces, raw[:end].decode()


def surface_samples(gt_path: Path, count: int, seed: int):
    """`count` area-uniform points on the GT mesh with their face normals, and its total area."""
    v, f, _ = read_ply(gt_path)
    p = np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    n = np.cross(b - a, c - a)
    area = np.linalg.norm(n, axis=1)
    n /= area[:, None] + 1e-300
    rng = np.random.default_rng(seed)
    fi = rng.choice(len(f), count, p=area / area.sum())
    u, w = rng.random(count), rng.random(count)
    flip = u + w > 1
    u[flip], w[flip] = 1 - u[flip], 1 - w[flip]
    pts = a[fi] + u[:, None] * (b[fi] - a[fi]) + w[:, None] * (c[fi] - a[fi])
    return pts, n[fi], 0.5 * area.sum()


PLY_PROPS = (["x", "y", "z", "nx", "ny", "nz"] + [f"f_dc_{i}" for i in range(3)]
             + [f"f_rest_{i}" for i in range(45)] + ["opacity"]
             + [f"scale_{i}" for i in range(3)] + [f"rot_{i}" for i in range(4)])


def write_surface_model(gt_path: Path, sigma: float, out: Path) -> int:
    """Tangent surfels on the GT surface (the 3DGS PLY layout `render --ply` reads)."""
    _, _, area = surface_samples(gt_path, 1, 0)
    count = int(area / (1.2 * sigma) ** 2)
    pts, nrm, _ = surface_samples(gt_path, count, 1)
    # Quaternion (w, x, y, z) turning +z onto the normal.
    w = 1.0 + nrm[:, 2]
    q = np.stack([w, -nrm[:, 1], nrm[:, 0], np.zeros_like(w)], 1)
    q[w < 1e-6] = [0.0, 1.0, 0.0, 0.0]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    d = np.zeros((count, len(PLY_PROPS)), np.float32)
    d[:, 0:3], d[:, 3:6] = pts, nrm
    d[:, 54] = np.log(0.99 / 0.01)
    d[:, 55:58] = [np.log(sigma), np.log(sigma), np.log(1e-7)]
    d[:, 58:62] = q
    header = ("ply\nformat binary_little_endian 1.0\n" f"element vertex {count}\n"
              + "".join(f"property float {p}\n" for p in PLY_PROPS) + "end_header\n")
    out.write_bytes(header.encode() + d.tobytes())
    return count


def snapped_model(run_ply: Path, gt_path: Path, max_depth: float, out: Path) -> int:
    """The run's surfels moved onto the GT surface; those deeper than `max_depth` dropped."""
    v, _, header = read_ply(run_ply)
    names = list(v)
    data = np.stack([v[k] for k in names], 1).astype(np.float32)
    pts, nrm, _ = surface_samples(gt_path, 2_000_000, 0)
    x = data[:, 0:3].astype(np.float64)
    _, i = cKDTree(pts).query(x)
    signed = np.einsum("ij,ij->i", x - pts[i], nrm[i])
    data[:, 0:3] = x - signed[:, None] * nrm[i]
    keep = signed > -max_depth
    data = data[keep]
    header = header.replace(f"element vertex {len(x)}\n", f"element vertex {len(data)}\n")
    out.write_bytes(header.encode() + data.tobytes())
    return int(keep.sum())


def compare(render_dir: Path, scene: Path) -> dict:
    shifts, depths = [], []
    for png in sorted((scene / "test").glob("*.png")):
        name = png.stem
        gt = np.asarray(Image.open(png)).astype(np.float64) / 255.0
        if gt.shape[-1] != 4:
            raise SystemExit(f"{png}: no alpha channel (a synthesised scene is needed)")
        gt_alpha = gt[..., 3]
        gt_depth = np.load(scene / "depth_test" / f"{name}.npy")
        alpha = np.load(render_dir / "alpha" / f"{name}.npy")
        depth = np.load(render_dir / "depth" / f"{name}.npy")
        inside = gt_alpha > 0.5
        perimeter = (inside ^ ndimage.binary_erosion(inside)).sum()
        shifts.append((alpha.sum() - gt_alpha.sum()) / max(perimeter, 1))
        core = ndimage.binary_erosion(gt_alpha > 0.999, iterations=3) & (gt_depth > 0)
        depths.append(float(np.median((depth - gt_depth)[core])))
    return {"silhouette_shift_px": float(np.mean(shifts)),
            "depth_behind": float(np.mean(depths)), "views": len(shifts)}


def render(binary: str, args: list[str], out: Path) -> None:
    cmd = [binary, "--threads", "1", "render", *args, "--save-depth", "-o", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{res.stderr[-500:]}")


def latest_ply(run: Path) -> Path:
    clouds = sorted((run / "point_cloud").glob("iteration_*/point_cloud.ply"),
                    key=lambda p: int(p.parent.name.split("_")[1]))
    if not clouds:
        raise SystemExit(f"{run}: no point_cloud/iteration_N/point_cloud.ply")
    return clouds[-1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", type=Path)
    ap.add_argument("--run", type=Path, action="append", default=[])
    ap.add_argument("--sigma", type=float, nargs="*", default=[0.0047])
    ap.add_argument("--dilation", nargs="*", default=["0", "0.1", "0.3"])
    ap.add_argument("--snap-depth", type=float, default=0.03)
    ap.add_argument("--bin", default=str(ROOT / "target" / "release" / "toposurfel"))
    args = ap.parse_args()
    scene, gt = args.scene, args.scene / "gt_mesh.ply"
    if not gt.exists():
        print(f"error: {gt} not found (a scene from `toposurfel synth` is needed)", file=sys.stderr)
        return 1
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for sigma in args.sigma:
            model = tmp / f"surface-{sigma}.ply"
            n = write_surface_model(gt, sigma, model)
            for dil in args.dilation:
                for comp in ("false", "true"):
                    if comp == "true" and float(dil) == 0.0:
                        continue  # compensation is the identity without dilation
                    out = tmp / f"r-{sigma}-{dil}-{comp}"
                    render(args.bin, ["--ply", str(model), "-s", str(scene),
                                      "--screen-dilation", dil,
                                      "--opacity-compensation", comp], out)
                    rows.append({"model": f"surface sigma {sigma} ({n} surfels)",
                                 "dilation": float(dil), "compensation": comp == "true",
                                 **compare(out, scene)})
        for run in args.run:
            config = json.loads((run / "config.json").read_text())
            dil = str(config.get("screen_dilation", 0.3))
            comp = "true" if config.get("opacity_compensation") else "false"
            out = tmp / f"run-{run.name}"
            render(args.bin, ["-m", str(run), "-s", str(scene)], out)
            rows.append({"model": f"run {run.name}", "dilation": float(dil),
                         "compensation": comp == "true", **compare(out, scene)})
            snapped = tmp / f"snapped-{run.name}.ply"
            n = snapped_model(latest_ply(run), gt, args.snap_depth, snapped)
            out = tmp / f"snapped-{run.name}"
            render(args.bin, ["--ply", str(snapped), "-s", str(scene), "--screen-dilation", dil,
                              "--opacity-compensation", comp], out)
            rows.append({"model": f"run {run.name} snapped ({n} surfels)", "dilation": float(dil),
                         "compensation": comp == "true", **compare(out, scene)})
    print("| model | dilation | compensation | silhouette shift (px) | depth behind |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['model']} | {r['dilation']} | {'on' if r['compensation'] else 'off'} "
              f"| {r['silhouette_shift_px']:+.3f} | {r['depth_behind']:+.5f} |")
    print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
