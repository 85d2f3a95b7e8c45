"""Build the Blender extension zip(s): fetch the pinned wheels, check the manifest, run Blender's builder.

    .venv/bin/python tools/build_extension.py                     # every platform in the manifest
    .venv/bin/python tools/build_extension.py --platforms linux-x64
    .venv/bin/python tools/build_extension.py --write-manifest    # rewrite the manifest's wheels list

Steps
1. `pip download` the wheels of scipy and opencv-python-headless (versions pinned in
   requirements.txt; cp311; one wheel per Blender platform) into a cache outside the clone
   (default ~/.cache/smd_handcap/wheels, or $SMD_HANDCAP_WHEEL_CACHE), then copy them into
   `wheels/` (gitignored). numpy is never bundled: Blender ships it. A wheel already in the
   cache is not fetched again.
2. Check that the manifest's `wheels = [...]` lists exactly those files for the platforms built
   (`--write-manifest` rewrites the list instead; only with all platforms).
3. Stage a copy of the source with a manifest limited to the platforms built (Blender's builder
   needs every listed wheel on disk), run `blender_ext.py build --split-platforms` from the bpy
   wheel (the manifest's `[build] paths_exclude_pattern` leaves out tests/, bench/, tools/ ...),
   then `blender_ext.py validate` on every zip.

Prints one line per built zip; exits non-zero with one clear line on failure.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / "blender_manifest.toml"
# numpy: shipped by Blender. The camera formats' (smd_handcap/io/formats): rosbags + lz4 +
# typing_extensions (.bag), lzfse (Record3D), openexr (EXR depth); rosbags' other requirements
# (apsw, ruamel.yaml, backports.zstd) serve rosbag2 / its type store, which are never imported.
BUNDLED = ("scipy", "opencv-python-headless", "rosbags", "lz4", "typing_extensions", "lzfse", "openexr")
PYTHON = ("3.11", "cp", "cp311")                   # Blender 5.0's Python
# Blender platform -> pip --platform tags (for macOS pip also accepts every older version).
PIP_PLATFORM = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_13_0_arm64",),          # Blender's own macOS floor is lower;
    "macos-x64": ("macosx_13_0_x86_64",),           # opencv 4.11 wheels start at macOS 13
}
# Blender platform -> substring of the wheel's platform tag (for checking the manifest list).
WHEEL_TAG = {"linux-x64": "_x86_64", "windows-x64": "win_amd64",
             "macos-arm64": "_arm64", "macos-x64": "_x86_64"}
STAGE_SKIP = {".git", ".venv", "build", "dist", "wheels", "__pycache__", ".pytest_cache"}


class BuildError(Exception):
    pass


def default_cache() -> Path:
    env = os.environ.get("SMD_HANDCAP_WHEEL_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "smd_handcap" / "wheels"


def pins(requirements: Path = ROOT / "requirements.txt") -> list[str]:
    """['scipy==1.15.3', 'opencv-python-headless==4.11.0.86'] from requirements.txt."""
    found = {}
    for line in requirements.read_text().splitlines():
        m = re.match(r"\s*([A-Za-z0-9_.-]+)\s*==\s*([^\s#;]+)", line)
        if m:
            found[m.group(1).lower()] = m.group(2)
    missing = [p for p in BUNDLED if p not in found]
    if missing:
        raise BuildError(f"{requirements}: no '==' pin for {', '.join(missing)}")
    return [f"{p}=={found[p]}" for p in BUNDLED]


def blender_ext_script() -> Path:
    """blender_ext.py as shipped in the bpy wheel (found without importing bpy)."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("the bpy wheel is not installed in this Python (pip install bpy)")
    base = Path(list(spec.submodule_search_locations)[0])
    hits = sorted(base.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not hits:
        raise BuildError(f"{base}: no scripts/addons_core/bl_pkg/cli/blender_ext.py in the bpy wheel")
    return hits[-1]


def wheel_platform_of(filename: str) -> str:
    return filename[:-len(".whl")].split("-")[-1]


def matches_platform(filename: str, platform: str) -> bool:
    tag = wheel_platform_of(filename)
    if tag == "any":                       # a pure-Python wheel serves every platform
        return True
    if platform.startswith("linux"):
        return "linux" in tag and tag.endswith(WHEEL_TAG[platform])
    if platform.startswith("windows"):
        return tag == WHEEL_TAG[platform]
    return "macosx" in tag and tag.endswith(WHEEL_TAG[platform])


def fetch(pin: str, platform: str, cache: Path) -> Path:
    """The wheel of `pin` for a Blender platform, from the cache or downloaded into it."""
    cache.mkdir(parents=True, exist_ok=True)
    index_path = cache / "index.json"
    index = json.loads(index_path.read_text()) if index_path.exists() else {}
    key = f"{pin}|{platform}|{PYTHON[2]}"
    if key in index and (cache / index[key]).is_file():
        return cache / index[key]
    version, impl, abi = PYTHON
    with tempfile.TemporaryDirectory(dir=cache, prefix=".dl_") as tmp:
        cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
               "--no-deps", "--only-binary=:all:", "--python-version", version,
               "--implementation", impl, "--abi", abi,
               *(a for tag in PIP_PLATFORM[platform] for a in ("--platform", tag)),
               "-d", tmp, pin]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        got = list(Path(tmp).glob("*.whl"))
        if proc.returncode != 0 or len(got) != 1:
            last = (proc.stderr.strip().splitlines() or ["no wheel"])[-1]
            raise BuildError(f"pip download {pin} for {platform} failed: {last}")
        target = cache / got[0].name
        os.replace(got[0], target)
    index[key] = target.name
    tmp_index = index_path.with_name(index_path.name + f".tmp{os.getpid()}")
    tmp_index.write_text(json.dumps(index, indent=1, sort_keys=True))
    os.replace(tmp_index, index_path)
    return target


def manifest_wheels(manifest: dict) -> list[str]:
    return [w[len("./wheels/"):] if w.startswith("./wheels/") else w for w in manifest.get("wheels", [])]


def write_manifest_wheels(names: list[str], path: Path = MANIFEST) -> None:
    """Rewrite the `wheels = [...]` block of the manifest in place (atomically)."""
    text = path.read_text()
    block = "wheels = [\n" + "".join(f'  "./wheels/{n}",\n' for n in sorted(names)) + "]"
    new, n = re.subn(r"(?ms)^wheels = \[.*?^\]", block, text)
    if n == 0:
        new = re.sub(r"(?m)^\[permissions\]", block + "\n\n[permissions]", text, count=1)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(new)
    os.replace(tmp, path)


def check_manifest(manifest: dict, platforms: list[str], fetched: dict[str, list[str]]) -> None:
    listed = manifest_wheels(manifest)
    for platform in platforms:
        want = sorted(fetched[platform])
        have = sorted(w for w in listed if matches_platform(w, platform))
        if want != have:
            raise BuildError(
                f"blender_manifest.toml wheels for {platform} are {have or 'none'}, the pins give "
                f"{want}: run tools/build_extension.py --write-manifest")


def stage(platforms: list[str], fetched: dict[str, list[str]], stage_dir: Path) -> Path:
    """A copy of the source at stage_dir/smd_handcap with only the wheels and platforms built."""
    src = stage_dir / "smd_handcap"
    if src.exists():
        shutil.rmtree(src)
    shutil.copytree(ROOT, src, ignore=lambda d, names: [n for n in names if n in STAGE_SKIP])
    (src / "wheels").mkdir()
    names = sorted({n for p in platforms for n in fetched[p]})
    for n in names:
        shutil.copy2(ROOT / "wheels" / n, src / "wheels" / n)
    text = MANIFEST.read_text()
    text = re.sub(r"(?m)^platforms = \[.*\]$",
                  "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]", text)
    (src / "blender_manifest.toml").write_text(text)
    write_manifest_wheels(names, src / "blender_manifest.toml")
    return src


def run_blender_ext(*args: str) -> str:
    proc = subprocess.run([sys.executable, str(blender_ext_script()), *args],
                          capture_output=True, text=True)
    out = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0 or "FATAL_ERROR" in out:
        lines = [ln for ln in out.splitlines() if ln.strip()]
        raise BuildError(f"blender_ext {args[0]} failed: {lines[-1] if lines else proc.returncode}")
    return out


def build(platforms: list[str] | None = None, out_dir: Path | None = None, cache: Path | None = None,
          write_manifest: bool = False, validate: bool = True, log=print) -> list[Path]:
    """Build one zip per platform; return their paths."""
    manifest = tomllib.loads(MANIFEST.read_text())
    all_platforms = list(manifest.get("platforms", []))
    platforms = list(platforms or all_platforms)
    unknown = [p for p in platforms if p not in PIP_PLATFORM]
    if unknown:
        raise BuildError(f"unknown platform {unknown[0]!r} (known: {', '.join(PIP_PLATFORM)})")
    if write_manifest and sorted(platforms) != sorted(all_platforms):
        raise BuildError("--write-manifest needs every platform of the manifest")
    cache = cache or default_cache()
    out_dir = Path(out_dir or ROOT / "build" / "extension")
    wheels_dir = ROOT / "wheels"
    wheels_dir.mkdir(exist_ok=True)
    fetched: dict[str, list[str]] = {}
    for platform in platforms:
        fetched[platform] = []
        for pin in pins():
            wheel = fetch(pin, platform, cache)
            target = wheels_dir / wheel.name
            if not target.exists():
                shutil.copy2(wheel, target)
            fetched[platform].append(wheel.name)
            log(f"wheel {platform}: {wheel.name}")
    if write_manifest:
        write_manifest_wheels(sorted({n for names in fetched.values() for n in names}))
        manifest = tomllib.loads(MANIFEST.read_text())
    check_manifest(manifest, platforms, fetched)

    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="smd_handcap_stage_") as tmp:
        src = stage(platforms, fetched, Path(tmp))
        run_blender_ext("build", "--source-dir", str(src), "--output-dir", str(out_dir),
                        "--split-platforms")
    version = manifest["version"]
    zips = [out_dir / f"{manifest['id']}-{version}-{p.replace('-', '_')}.zip" for p in platforms]
    for z in zips:
        if not z.is_file():
            raise BuildError(f"builder reported success but {z} is missing")
        if validate:
            run_blender_ext("validate", str(z))
        log(f"built {z} ({z.stat().st_size / 1e6:.1f} MB)")
    return zips


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--platforms", nargs="+", metavar="PLATFORM",
                        help=f"Blender platforms to build (default: the manifest's; {', '.join(PIP_PLATFORM)})")
    parser.add_argument("--out", type=Path, help="output folder (default build/extension)")
    parser.add_argument("--cache", type=Path, help=f"wheel cache (default {default_cache()})")
    parser.add_argument("--write-manifest", action="store_true",
                        help="rewrite the manifest's wheels list from the downloaded wheels")
    parser.add_argument("--no-validate", action="store_true", help="skip blender_ext validate")
    args = parser.parse_args(argv)
    try:
        build(args.platforms, args.out, args.cache, args.write_manifest, not args.no_validate)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
