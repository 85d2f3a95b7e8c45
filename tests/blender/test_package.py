"""The extension as users get it: built with Blender's own builder, installed into a fresh Blender.

Builds only the current platform's zip (wheels cached outside the clone, see
tools/build_extension.py), then installs it with `extensions.package_install_files` into a
separate bpy process whose user resources are a temp folder and whose Python path holds no
scipy/cv2, so those two can only come from the wheels bundled in the zip.
"""
import os
import platform
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SITE = Path(__import__("numpy").__file__).resolve().parents[1]   # the venv's site-packages
BUNDLED = ("scipy", "cv2", "opencv", "rosbags", "lz4", "typing_extensions", "lzfse", "openexr", "OpenEXR")
WHEELS = ["lz4", "lzfse", "opencv_python_headless", "openexr", "rosbags", "scipy", "typing_extensions"]
NOT_BUNDLED = ("apsw", "ruamel", "backports")     # rosbags' requirements for rosbag2 only: must not be needed
SAMPLES = ROOT / "tests" / "assets" / "formats"

INSTALL_SCRIPT = r'''
import sys, bpy
zip_path = sys.argv[-1]
r = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                             enable_on_install=True)
assert r == {"FINISHED"}, r
assert "bl_ext.user_default.smd_handcap" in bpy.context.preferences.addons
for idname in ("import_take", "solve", "bake", "export"):
    getattr(bpy.ops.smd_handcap, idname).get_rna_type()   # raises KeyError when missing
import scipy, scipy.ndimage, cv2
print("SCIPY", scipy.__file__)
print("CV2", cv2.__file__)
# the camera formats' wheels: import as the readers do, and read a .bag and an .mkv from the assets
import rosbags.rosbag1, lz4.frame, lzfse, OpenEXR
print("ROSBAGS", rosbags.rosbag1.__file__)   # rosbags is a namespace package
print("LZFSE", lzfse.__file__)
print("OPENEXR", OpenEXR.__file__)
ext = __import__("bl_ext.user_default.smd_handcap.smd_handcap.io.take", fromlist=["Take"])
for sample in sys.argv[-3:-1]:
    t = ext.Take.open(sample)
    assert t.read(0).max() > 3.0, sample
parts = __import__("bl_ext.user_default.smd_handcap.smd_handcap.depth.parts", fromlist=["PartClassifier"])
assert len(parts.PartClassifier.load().forest.roots) > 0      # the shipped model, read from the zip
'''


def current_platform():
    machine = platform.machine().lower()
    arch = "arm64" if machine in ("arm64", "aarch64") else "x64"
    system = {"Linux": "linux", "Windows": "windows", "Darwin": "macos"}[platform.system()]
    return f"{system}-{arch}"


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("ext")
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"),
                           "--platforms", current_platform(), "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    zips = list(out.glob("*.zip"))
    assert len(zips) == 1, zips
    return zips[0]


def test_manifest_lists_no_numpy_and_a_wheel_per_platform():
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert manifest["blender_version_min"] == "5.0.0" and manifest["id"] == "smd_handcap"
    assert "files" in manifest["permissions"]
    wheels = manifest["wheels"]
    assert not any("numpy" in w for w in wheels)
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import build_extension
    finally:
        sys.path.remove(str(ROOT / "tools"))
    for plat in manifest["platforms"]:
        names = [w for w in wheels if build_extension.matches_platform(w, plat)]
        assert sorted(n.split("/")[-1].split("-")[0] for n in names) == WHEELS, (plat, names)


def test_zip_holds_the_addon_and_wheels_but_no_tests(built_zip):
    names = zipfile.ZipFile(built_zip).namelist()
    assert "__init__.py" in names and "blender_manifest.toml" in names
    assert "operators/solve.py" in names and "smd_handcap/io/take.py" in names
    assert "smd_handcap/data/parts_forest.npz" in names          # the hand-part classifier's model
    for banned in ("tests/", "bench/", "tools/", ".git", ".venv/", "build/"):
        assert not any(n.startswith(banned) for n in names), banned
    wheels = [n for n in names if n.startswith("wheels/")]
    assert sorted(w.split("/")[-1].split("-")[0] for w in wheels) == WHEELS, wheels


def test_blender_validates_the_zip(built_zip):
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import build_extension
    finally:
        sys.path.remove(str(ROOT / "tools"))
    out = build_extension.run_blender_ext("validate", str(built_zip))
    assert "FATAL" not in out


def test_zip_installs_and_enables_in_a_fresh_blender(built_zip, tmp_path):
    # A site-packages without scipy/cv2: they must come from the wheels in the zip.
    shim = tmp_path / "site"
    shim.mkdir()
    for entry in SITE.iterdir():
        if not entry.name.startswith(BUNDLED + NOT_BUNDLED):
            (shim / entry.name).symlink_to(entry)
    (tmp_path / "install.py").write_text(INSTALL_SCRIPT)
    res = tmp_path / "resources"
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(res), PYTHONPATH=str(shim))
    samples = [str(SAMPLES / "realsense-bag" / "single_depth_color_640x480.bag"),
               str(SAMPLES / "azure-kinect-mkv" / "recording.mkv")]
    proc = subprocess.run([sys.executable, "-S", str(tmp_path / "install.py"), *samples, str(built_zip)],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    keys = ("SCIPY", "CV2", "ROSBAGS", "LZFSE", "OPENEXR")
    lines = dict(ln.split(" ", 1) for ln in proc.stdout.splitlines() if ln.startswith(keys))
    for key in keys:
        assert Path(lines[key]).resolve().is_relative_to(res.resolve()), (key, lines[key], proc.stdout[-2000:])
