#!/usr/bin/env python3
"""The quality suite: reruns a named set of scenes x variants with fixed seeds and writes one
results table (Markdown + JSON). Every whole-run figure in BENCHMARKS.md and the README comes
from here, with the suite's name and date.

    python3 bench/quality.py SUITE [--jobs N] [--out DIR] [--bin PATH] [--rows A,B] [--list]

Scenes are rendered by `toposurfel synth` (fixed seeds) into OUT/scenes and reused while their
synth command is unchanged; meshes come from ../shared/data/meshes (TOPOSURFEL_DATA) or the
built-in shapes, so nothing else is needed. Per row: Chamfer, accuracy, completeness, F1 at the
row's tau, signed bias (median signed distance of the mesh's surface samples to the watertight
GT, inside negative; also in pixels of the footprint at the object's distance), test PSNR/SSIM,
surfels, stage times, wall time, peak RSS, and the exact commands. On Blender-layout scenes
(`transforms_test.json`, as every synthesised one) each row's mesh is also textured
(`toposurfel texture`, the paper's mesh-based NVS protocol, section C.3) and the textured mesh's
test PSNR/SSIM are its mesh-NVS columns (`--no-mesh-nvs` skips them). Rows already finished in
OUT by the same binary (its SHA-256) with the same command are not rerun: delete OUT/runs/ROW
to force it. Rows from another binary are rerun unless `--reuse-stale` keeps them; the table
names each row's commit, so a mixed table says so.

Standard library only, so it runs wherever `python3` does; `--jobs N` runs N rows at once with
2/N threads each (default 1 row with all cores).
"""
from __future__ import annotations

import argparse
import concurrent.futures
import datetime
import hashlib
import json
import math
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(os.environ.get("TOPOSURFEL_DATA", ROOT.parent / "shared" / "data"))


# --- scenes ------------------------------------------------------------------------------------
def mesh_source(name: str) -> list[str]:
    """synth flags for a shared mesh (by file stem) or a built-in shape."""
    path = DATA / "meshes" / f"{name}.obj"
    if name in ("spot", "bunny", "armadillo", "cow"):
        file = {"bunny": "bunny_instantngp", "armadillo": "armadillo_instantngp"}.get(name, name)
        return ["--mesh", str(DATA / "meshes" / f"{file}.obj")]
    if path.exists():
        return ["--mesh", str(path)]
    return ["--shape", name]


RIG_VIEWS = {"hemisphere": 100, "dtu": 49, "sphere": 100}


def scene_spec(obj: str, rig: str, res: int, extra: tuple[str, ...] = ()) -> dict:
    name = f"{obj.replace(',', '+')}-{rig}-{res}" + "".join(f"-{e.strip('-')}" for e in extra)
    args = mesh_source(obj) if "," not in obj else ["--shape", obj]
    args += ["--rig", rig, "--views", str(RIG_VIEWS[rig]), "--test-views", "10",
             "--res", str(res), "--seed", "0", *extra]
    return {"name": name, "synth": args, "res": res}


# --- suites ------------------------------------------------------------------------------------
FAST = ["--preset", "fast", "--white-background", "--seed", "0"]
MV_OFF = ["--multi-view-geo-weight", "0", "--multi-view-ncc-weight", "0"]
# The warm-up trained for as many iterations as the full method (fast: 2500 + 1000).
WARMUP_AS_LONG = ["--no-mesh-loop", "--iterations", "3500"]


def row(name, scene, flags, tau=0.01, extract=None, base=None, note="", home=None):
    """`home = (suite, run)`: the row is that suite's run (same scene, same command), trained
    once for both tables."""
    return {"name": name, "scene": scene, "flags": flags, "tau": tau,
            "extract": extract, "base": base, "note": note, "home": home}


# The README's demo, flag for flag (its printed result is this row's).
DEMO_SYNTH = ["--shape", "torus-knot", "--rig", "hemisphere", "--views", "60", "--test-views", "8",
              "--res", "96"]
DEMO_TRAIN = ["--preset", "fast", "--white-background"]


def suite_smoke():
    demo = {"name": "demo-knot-hemisphere-96", "synth": DEMO_SYNTH, "res": 96}
    tiny = {"name": "knot-hemisphere-64", "synth": ["--shape", "torus-knot", "--rig", "hemisphere",
                                                     "--views", "60", "--test-views", "4",
                                                     "--res", "64"], "res": 64}
    short = ["--iterations", "800", "--densify-until", "600", "--trim-until", "600",
             "--single-view-from", "400", "--multi-view-from", "400"]
    return [
        row("demo", demo, DEMO_TRAIN),
        row("knot64-warmup-800", tiny, FAST + ["--no-mesh-loop"] + short),
    ]


def suite_multiview():
    """Multi-view on from iteration 0 (paper), from the preset's start (default), off: the
    warm-up alone, so the mesh loop does not mask the effect."""
    rows = []
    for obj in ("spot", "bunny"):
        for rig in ("hemisphere", "dtu"):
            s = scene_spec(obj, rig, 128)
            base = FAST + ["--no-mesh-loop"]
            rows += [
                row(f"{s['name']}-mv-default", s, base),
                row(f"{s['name']}-mv-off", s, base + MV_OFF),
            ]
            if obj == "spot" and rig == "hemisphere":
                rows.append(row(f"{s['name']}-mv-from0", s, base + ["--multi-view-from", "0"]))
            # The default model's TSDF mesh from the median depth instead of the plane depth
            # (the inward-bias question of issue 15; extract only).
            rows.append(row(f"{s['name']}-mv-default-median", s, [],
                            extract=["--tsdf-depth", "median"], base=f"{s['name']}-mv-default"))
    return rows


def suite_objects():
    rows = []
    for res in (128, 256):
        for obj in ("spot", "bunny", "armadillo", "rings", "chair"):
            for rig in ("hemisphere", "dtu"):
                s = scene_spec(obj, rig, res)
                rows += [
                    row(f"{s['name']}-full", s, FAST),
                    row(f"{s['name']}-warmup", s, FAST + WARMUP_AS_LONG),
                ]
    return rows


def scene_mode(res=128):
    return scene_spec("torus-knot,chair", "hemisphere", res, ("--scene",))


# Scene mode: the background sphere lies 8 or more units from every camera (radius 12 around
# hemisphere cameras at 4); depth beyond 7 is background, which the GT leaves out.
SCENE_DEPTH_TRUNC = ["--depth-trunc", "7"]


def suite_scene():
    s = scene_mode()
    rows = [
        row("scene-full", s, FAST),
        row("scene-warmup", s, FAST + WARMUP_AS_LONG),
        row("scene-no-hybrid", s, FAST + ["--no-hybrid-init"]),
    ]
    # The same models' TSDF meshes without the background (extract, cheap).
    for base in ("scene-full", "scene-warmup", "scene-no-hybrid"):
        rows.append(row(f"{base}-trunc7", s, [], extract=SCENE_DEPTH_TRUNC, base=base))
    return rows


def suite_parts():
    """The multi-part object (alpha masks, no ground): default extraction against keeping every
    component and against the old defaults (largest component, no masks)."""
    s = scene_spec("torus-knot,chair", "hemisphere", 128)
    run = row("parts-default", s, FAST + ["--no-mesh-loop", "--iterations", "3500"])
    return [
        run,
        row("parts-clusters0", s, [], extract=["--clusters", "0"], base="parts-default"),
        row("parts-old-defaults", s, [], extract=["--clusters", "1", "--mask-depth", "false"],
            base="parts-default"),
    ]


def suite_bias():
    """The inward bias (issue 15): the 2D covariance's screen-space dilation (3DGS 0.3 px^2)
    fattens every silhouette by the same number of pixels, and the warm-up shrinks the object to
    match. The default against smaller dilations, multi-view on (the default) and off."""
    rows = []
    for obj, rig in (("spot", "hemisphere"), ("bunny", "hemisphere"), ("spot", "dtu")):
        s = scene_spec(obj, rig, 128)
        base = FAST + ["--no-mesh-loop"]
        for dil in ("0.3", "0.1", "0"):
            rows.append(row(f"{s['name']}-dil{dil}", s, base + ["--screen-dilation", dil]))
        # Opacity compensation: the dilation blurs without adding opacity.
        for dil in ("0.3", "0.1"):
            rows.append(row(f"{s['name']}-dil{dil}-comp", s,
                            base + ["--screen-dilation", dil, "--opacity-compensation"]))
        if obj == "spot" and rig == "hemisphere":
            rows.append(row(f"{s['name']}-mv-off-dil0.1", s,
                            base + MV_OFF + ["--screen-dilation", "0.1"]))
    return rows


def suite_ablations():
    def home(n, variant):
        # The objects suite trains the same two runs of its objects; the scene is its own.
        return ("objects", f"{n}-{variant}") if n.startswith("spot") else None

    rows = []
    for s in (scene_spec("spot", "hemisphere", 128), scene_mode()):
        n = s["name"]
        rows += [
            row(f"{n}-full", s, FAST, home=home(n, "full")),
            row(f"{n}-no-mesh-loop", s, FAST + WARMUP_AS_LONG, home=home(n, "warmup")),
            row(f"{n}-no-warmup", s, FAST + ["--no-warmup"]),
            row(f"{n}-flip-view", s, FAST + ["--normal-flip", "view"]),
            row(f"{n}-flip-random", s, FAST + ["--normal-flip", "random"]),
            row(f"{n}-no-hybrid", s, FAST + ["--no-hybrid-init"]),
            row(f"{n}-no-geo-density", s, FAST + ["--no-geo-density"]),
            row(f"{n}-pps1", s, FAST + ["--points-per-surfel", "1"]),
            row(f"{n}-pps5", s, FAST + ["--points-per-surfel", "5"]),
            row(f"{n}-dpsr64", s, FAST + ["--dpsr-res", "64"]),
            row(f"{n}-dpsr128", s, FAST + ["--dpsr-res", "128"]),
            row(f"{n}-final-proxy", s, FAST + ["--final-mesh", "proxy"]),
        ]
    return rows


SUITES = {
    "smoke": suite_smoke,
    "multiview": suite_multiview,
    "objects": suite_objects,
    "scene": suite_scene,
    "parts": suite_parts,
    "ablations": suite_ablations,
    "bias": suite_bias,
}


# --- running -----------------------------------------------------------------------------------
def run_measured(cmd: list[str], log: Path) -> tuple[int, float, float]:
    """Runs `cmd` with output to `log`; (exit code, wall seconds, peak RSS in MiB)."""
    start = time.monotonic()
    with open(log, "w") as f:
        f.write("$ " + shlex.join(cmd) + "\n")
        f.flush()
        p = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(p.pid, 0)
        p.returncode = os.waitstatus_to_exitcode(status)
    return p.returncode, time.monotonic() - start, usage.ru_maxrss / 1024.0


def without_binary(cmd: str) -> str:
    """A recorded command line without its first word (the binary's path, which names its
    SHA-256): what the cache compares, beside the SHA itself."""
    return shlex.join(shlex.split(cmd)[1:])


def ensure_scene(binary: str, spec: dict, out: Path, reuse_stale: bool = False) -> Path:
    """Synthesises the scene unless the same synth arguments ran on the same binary (or on any,
    with `reuse_stale`)."""
    d = out / "scenes" / spec["name"]
    cmd = [binary, "synth", "-o", str(d), *spec["synth"]]
    stamp = d / "synth.cmd"
    if stamp.exists():
        prev = stamp.read_text()
        same_args = without_binary(prev) == without_binary(shlex.join(cmd))
        if same_args and (reuse_stale or shlex.split(prev)[0] == binary):
            return d
    d.mkdir(parents=True, exist_ok=True)
    code, _, _ = run_measured(cmd, d.parent / f"{spec['name']}.log")
    if code != 0:
        raise RuntimeError(f"synth failed for {spec['name']}: see {d.parent / (spec['name'] + '.log')}")
    stamp.write_text(shlex.join(cmd))
    return d


def pixel_footprint(scene: Path) -> float | None:
    """Size of one pixel at the object's centre distance, from synth.json."""
    try:
        s = json.loads((scene / "synth.json").read_text())
        return s["radius"] * 2.0 * math.tan(0.5 * math.radians(s["fov_deg"])) / s["resolution"]
    except (OSError, KeyError, ValueError):
        return None


def eval_command(binary: str, mesh: Path, scene: Path, tau: float) -> list[str]:
    """Completeness and recall count the GT samples a training camera sees (DTU's observation
    masks): the dtu rig sees a frontal cap, the hemisphere rig nothing from below."""
    return [binary, "eval", "--mesh", str(mesh), "--gt", str(scene / "gt_mesh.ply"),
            "--threshold", str(tau), "--visible-from", str(scene)]


def evaluate(cmd: list[str], log: Path) -> dict:
    out = subprocess.run(cmd, capture_output=True, text=True)
    log.write_text("$ " + shlex.join(cmd) + "\n" + out.stdout + out.stderr)
    if out.returncode != 0:
        return {"error": out.stderr.strip()[-300:]}
    return json.loads(out.stdout)


def add_scores(result: dict, binary: str, mesh: Path, scene: Path, run: Path) -> dict:
    cmd = eval_command(binary, mesh, scene, result["tau"])
    ev = evaluate(cmd, run / "eval.log")
    foot = pixel_footprint(scene)
    bias = (ev.get("signed_bias") or {}).get("median")
    f1 = ev.get("f1") or {}
    result.update({
        "eval_command": shlex.join(cmd),
        "chamfer": ev.get("overall"), "accuracy": ev.get("accuracy"),
        "completeness": ev.get("completeness"), "observed": ev.get("observed_fraction"),
        "f1": f1.get("fscore"), "precision": f1.get("precision"), "recall": f1.get("recall"),
        "bias": bias, "pixel_footprint": foot,
        "bias_px": bias / foot if bias is not None and foot else None,
        "eval": ev,
    })
    if "error" in ev:
        result["error"] = "eval: " + ev["error"]
    return result


# The texture command's defaults (2048^2 texels, 3000 steps) are the paper's protocol; they are
# spelled out so the cache sees a change of them.
MESH_NVS_FLAGS = ["--size", "2048", "--iterations", "3000", "--seed", "0"]


def mesh_nvs_command(glob: list[str], model: Path, mesh: Path, run: Path) -> list[str]:
    """Textures `mesh` against the run's training images; `model` is the train output whose
    scene, resolution and background it uses (an extraction row's base run)."""
    return glob + ["texture", "-m", str(model), "--mesh", str(mesh), "-o", str(run / "texture"),
                   *MESH_NVS_FLAGS]


def add_mesh_nvs(result: dict, cmd: list[str], run: Path) -> dict:
    """Mesh-based novel-view synthesis of the row's mesh: test PSNR/SSIM of the textured mesh."""
    code, wall, _ = run_measured(cmd, run / "texture.log")
    result["mesh_nvs_command"] = shlex.join(cmd)
    result["mesh_nvs_s"] = round(wall, 1)
    if code != 0:
        result["mesh_nvs_error"] = f"exit {code}: see {run / 'texture.log'}"
        result["mesh_nvs_psnr"] = result["mesh_nvs_ssim"] = None
        return result
    m = json.loads((run / "texture" / "metrics.json").read_text())
    result.pop("mesh_nvs_error", None)
    result["mesh_nvs_psnr"], result["mesh_nvs_ssim"] = m.get("psnr"), m.get("ssim")
    return result


def binary_identity(binary: str) -> dict:
    """What a finished row was produced by: the binary's SHA-256 (the cache key) and the commit
    the tree was at (with `-dirty` when tracked files differ), for the table."""
    digest = hashlib.sha256(Path(binary).read_bytes()).hexdigest()[:16]
    git = ["git", "-C", str(ROOT)]
    commit = subprocess.run(git + ["rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip() or "unknown"
    dirty = subprocess.run(git + ["status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    return {"binary_sha": digest, "commit": commit + ("-dirty" if dirty else "")}


def run_row(binary: str, r: dict, out: Path, threads: int | None, rows_by_name: dict,
            identity: dict, rescore_only: bool = False, reuse_stale: bool = False,
            mesh_nvs: bool = True) -> dict:
    if r.get("home"):
        suite, run_name = r["home"]
        out = out.parent / suite
    else:
        run_name = r["name"]
    scene = ensure_scene(binary, r["scene"], out, reuse_stale)
    run = out / "runs" / run_name
    glob = [binary] + (["--threads", str(threads)] if threads else [])
    if r["base"]:
        base_run = out / "runs" / r["base"]
        mesh = run / "final.ply"
        cmd = glob + ["extract", "-m", str(base_run), "-s", str(scene), "-o", str(mesh),
                      *r["extract"]]
        base_result = rows_by_name.get(r["base"], {})
    else:
        mesh = run / "mesh" / "final.ply"
        cmd = glob + ["train", "-s", str(scene), "-o", str(run), *r["flags"]]
        base_result = {}
    model = out / "runs" / r["base"] if r["base"] else run
    nvs_cmd = (mesh_nvs_command(glob, model, mesh, run)
               if mesh_nvs and (scene / "transforms_test.json").is_file() else None)
    done = run / "quality_row.json"
    if done.exists():
        prev = json.loads(done.read_text())
        same_binary = prev.get("binary_sha") == identity["binary_sha"]
        same_args = without_binary(prev.get("command", "")) == without_binary(shlex.join(cmd))
        if (same_args and "error" not in prev
                and (same_binary or reuse_stale or rescore_only)):
            # Trained with this command already; rescore if the evaluation changed.
            changed = False
            if prev.get("eval_command") != shlex.join(eval_command(binary, mesh, scene, r["tau"])):
                add_scores(prev, binary, mesh, scene, run)
                changed = True
            if nvs_cmd and prev.get("mesh_nvs_command") != shlex.join(nvs_cmd):
                add_mesh_nvs(prev, nvs_cmd, run)
                changed = True
            if changed:
                done.write_text(json.dumps(prev, indent=1))
            return prev
    if rescore_only:
        return {"name": r["name"], "error": "not run yet (--rescore-only; the same --jobs/--threads "
                                            "as the run that trained it?)"}
    if r["base"] and base_result.get("binary_sha") != identity["binary_sha"]:
        # An extraction is only as current as the model it reads.
        identity = {**identity, "commit": f"{identity['commit']} (model: "
                                          f"{base_result.get('commit', 'unknown')})"}
    run.mkdir(parents=True, exist_ok=True)
    code, wall, rss = run_measured(cmd, run.parent / f"{run_name}.log")
    result = {"name": run_name, "scene": r["scene"]["name"], "command": shlex.join(cmd),
              "synth": shlex.join([binary, "synth", *r["scene"]["synth"]]), "exit": code,
              "wall_s": round(wall, 1), "peak_rss_mib": round(rss, 1), "tau": r["tau"],
              "note": r["note"], **identity}
    if code != 0:
        result["error"] = f"exit {code}: see {run.parent / (run_name + '.log')}"
        return result
    metrics_path = (out / "runs" / r["base"] if r["base"] else run) / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.exists() else {}
    stage2 = metrics.get("stage2") or {}
    result.update({
        "test_psnr": metrics.get("test_psnr"), "test_ssim": metrics.get("test_ssim"),
        "surfels": metrics.get("surfels"), "train_s": metrics.get("train_seconds"),
        "stage2_s": stage2.get("seconds"), "mesh_faces": metrics.get("mesh_faces"),
    })
    add_scores(result, binary, mesh, scene, run)
    if nvs_cmd:
        add_mesh_nvs(result, nvs_cmd, run)
    if r["base"]:
        # The model's figures are the base run's; the mesh is this row's own.
        result["wall_s"] = round(wall + (base_result.get("wall_s") or 0.0), 1)
        result["mesh_faces"] = None
    page = (out / "runs" / (r["base"] or run_name)) / "report" / "index.html"
    if page.exists():
        # `train` writes the run's HTML report; the table links it.
        result["report"] = str(page)
    done.write_text(json.dumps(result, indent=1))
    return result


def fmt(v, digits):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def stale_note(results: list[dict], meta: dict) -> str:
    other = [r["name"] for r in results
             if "error" not in r and r.get("binary_sha") != meta["binary_sha"]]
    if not other:
        return "every row ran on this binary."
    return (f"{len(other)} rows kept from other binaries (--reuse-stale; each row's commit is "
            "listed with its command): " + ", ".join(other) + ".")


def markdown(suite: str, results: list[dict], meta: dict) -> str:
    lines = [f"# Quality suite `{suite}`, {meta['date']}", "",
             f"Machine: {meta['machine']}; binary `{meta['binary']}` at commit {meta['commit']} "
             f"(SHA-256 {meta['binary_sha']}); {stale_note(results, meta)}",
             "Completeness and recall over the GT samples the training cameras see (observed share "
             "in brackets); bias = median signed distance (inside negative), in pixels of the "
             "footprint at the object's distance in brackets. Mesh NVS: test PSNR / SSIM of the "
             "row's mesh textured from the training images (`toposurfel texture`, "
             f"`{shlex.join(MESH_NVS_FLAGS)}`; `-` where not run).",
             "", "| row | Chamfer | acc | comp (obs) | F1 (tau) | bias (px) | test PSNR | SSIM "
             "| mesh NVS PSNR / SSIM | surfels | train s | stage 2 s | wall s | peak MiB |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        if "error" in r:
            lines.append(f"| {r['name']} | failed: {r['error']} |" + " |" * 12)
            continue
        nvs = (f"failed: {r['mesh_nvs_error']}" if r.get("mesh_nvs_error") else
               f"{fmt(r.get('mesh_nvs_psnr'), 2)} / {fmt(r.get('mesh_nvs_ssim'), 3)}")
        lines.append(
            f"| {r['name']} | {fmt(r['chamfer'], 5)} | {fmt(r['accuracy'], 5)} "
            f"| {fmt(r['completeness'], 5)} ({fmt(r.get('observed'), 2)}) "
            f"| {fmt(r['f1'], 3)} ({r['tau']}) "
            f"| {fmt(r['bias'], 5)} ({fmt(r['bias_px'], 2)}) | {fmt(r['test_psnr'], 2)} "
            f"| {fmt(r['test_ssim'], 3)} | {nvs} | {fmt(r['surfels'], 0)} | {fmt(r['train_s'], 0)} "
            f"| {fmt(r['stage2_s'], 0)} | {fmt(r['wall_s'], 0)} | {fmt(r['peak_rss_mib'], 0)} |")
    lines += ["", "Commands (synth, then the row's), and the commit each row ran at:", ""]
    for r in results:
        report = f"; [report]({r['report']})" if r.get("report") else ""
        lines.append(f"- `{r['name']}` ({r.get('commit', 'unknown')}): `{r.get('synth', '')}`; "
                     f"`{r.get('command', '')}`{report}")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("suite", nargs="?", choices=sorted(SUITES))
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", type=Path, default=ROOT / "targets" / "quality")
    ap.add_argument("--bin", default=str(ROOT / "target" / "release" / "toposurfel"))
    ap.add_argument("--threads", type=int, help="worker threads per row (default: cores / jobs)")
    ap.add_argument("--rows", help="only these rows (comma-separated names)")
    ap.add_argument("--list", action="store_true", help="print the suite's rows and exit")
    ap.add_argument("--rescore-only", action="store_true",
                    help="never train: rescore finished rows, report the others as missing")
    ap.add_argument("--no-mesh-nvs", action="store_true",
                    help="do not texture the rows' meshes (no mesh-NVS columns)")
    ap.add_argument("--reuse-stale", action="store_true",
                    help="keep finished rows that another binary produced (the table says which)")
    args = ap.parse_args()
    if args.suite is None:
        ap.error(f"name a suite: {', '.join(sorted(SUITES))}")
    rows = SUITES[args.suite]()
    if args.rows:
        wanted = set(args.rows.split(","))
        unknown = wanted - {r["name"] for r in rows}
        if unknown:
            ap.error(f"no such rows in {args.suite}: {', '.join(sorted(unknown))}")
        rows = [r for r in rows if r["name"] in wanted or any(
            r["name"] == x["base"] for x in rows if x["name"] in wanted)]
    if args.list:
        for r in rows:
            print(r["name"], shlex.join(r["flags"] or r["extract"] or []))
        return 0
    if not Path(args.bin).exists():
        print(f"error: no binary at {args.bin}: run `cargo build --release` first", file=sys.stderr)
        return 1
    if any("--mesh" in r["scene"]["synth"] for r in rows) and not (DATA / "meshes").is_dir():
        print(f"error: {DATA / 'meshes'} not found (set TOPOSURFEL_DATA)", file=sys.stderr)
        return 1
    out = args.out / args.suite
    out.mkdir(parents=True, exist_ok=True)
    identity = binary_identity(args.bin)
    # Rows run a private copy, so a rebuild while the suite runs cannot change the binary
    # under it (rows keep their start's binary and say so).
    snapshot = args.out / "bin" / f"toposurfel-{identity['binary_sha']}"
    if not snapshot.exists():
        snapshot.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(args.bin, snapshot.with_suffix(".part"))
        snapshot.with_suffix(".part").rename(snapshot)
    binary = str(snapshot)
    threads = args.threads or (max(1, (os.cpu_count() or 2) // args.jobs) if args.jobs > 1 else None)
    results: dict[str, dict] = {}
    ordered = [r for r in rows if not r["base"]] + [r for r in rows if r["base"]]
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        # Trained rows first (in parallel), then the rows that re-extract from them.
        for stage in (False, True):
            batch = [r for r in ordered if bool(r["base"]) == stage]
            futures = {pool.submit(run_row, binary, r, out, threads, results, identity,
                                   args.rescore_only, args.reuse_stale,
                                   not args.no_mesh_nvs): r for r in batch}
            for f in concurrent.futures.as_completed(futures):
                r = futures[f]
                try:
                    results[r["name"]] = f.result()
                    if r.get("home"):
                        # Shared with another suite: its record, under this table's name.
                        results[r["name"]] = {**results[r["name"]], "name": r["name"],
                                              "note": "the {} suite's {}".format(*r["home"])}
                except Exception as e:  # a failed row is reported in the table, not fatal
                    results[r["name"]] = {"name": r["name"], "error": str(e)}
                res = results[r["name"]]
                print(f"{r['name']}: chamfer {fmt(res.get('chamfer'), 5)} "
                      f"psnr {fmt(res.get('test_psnr'), 2)} mesh-nvs psnr "
                      f"{fmt(res.get('mesh_nvs_psnr'), 2)} wall {fmt(res.get('wall_s'), 0)} s",
                      flush=True)
    ordered_results = [results[r["name"]] for r in rows]
    meta = {"suite": args.suite, "date": datetime.date.today().isoformat(),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores", "binary": binary,
            **identity}
    (out / "results.json").write_text(json.dumps({"meta": meta, "rows": ordered_results}, indent=1))
    (out / "results.md").write_text(markdown(args.suite, ordered_results, meta))
    print(f"wrote {out / 'results.md'} and results.json")
    return 0 if all("error" not in r for r in ordered_results) else 2


if __name__ == "__main__":
    sys.exit(main())
