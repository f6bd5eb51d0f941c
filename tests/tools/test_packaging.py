"""The per-platform extension zips (tools/build_extension.py) against Blender's own
``extension build --split-platforms`` (bpy's bundled ``bl_pkg/cli/blender_ext.py``), and the
GUI harness's Debian mirror taken from the host's apt sources (gui_harness/root.py)."""
import glob
import importlib.util
import os
import subprocess
import sys
import tomllib
import zipfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path[:0] = [os.path.join(ROOT, "tools"), os.path.join(ROOT, "gui_harness")]

import build_extension as bx  # noqa: E402
import root as gui_root  # noqa: E402

PLATFORMS = ["linux-x64", "windows-x64", "macos-x64", "macos-arm64", "linux-arm64"]
EXTRA_WHEELS = ["./wheels/a-1.0-cp311-cp311-manylinux2014_x86_64.whl",
                "./wheels/a-1.0-cp311-cp311-musllinux_1_2_aarch64.whl",
                "./wheels/a-1.0-cp311-cp311-macosx_10_9_universal2.whl",
                "./wheels/a-1.0-cp311-cp311-macosx_11_0_arm64.whl",
                "./wheels/a-1.0-cp311-cp311-win_amd64.whl",
                "./wheels/b-2.0-py3-none-any.whl"]


def blender_ext_path():
    bpy_dir = importlib.util.find_spec("bpy").submodule_search_locations[0]  # not imported: a plain script
    found = glob.glob(os.path.join(bpy_dir, "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))
    assert found, "bpy ships bl_pkg/cli/blender_ext.py"
    return found[0]


@pytest.fixture(scope="module")
def blender_ext():
    spec = importlib.util.spec_from_file_location("blender_ext_for_test", blender_ext_path())
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_wheels_for_a_platform_are_blenders(blender_ext):
    with open(os.path.join(ROOT, bx.MANIFEST), "rb") as f:
        wheels = tomllib.load(f)["wheels"] + EXTRA_WHEELS
    for platform in PLATFORMS:
        assert bx.wheels_for(wheels, platform) == blender_ext.paths_filter_wheels_by_platform(wheels, platform)
    assert bx.wheels_for(EXTRA_WHEELS, "macos-x64") == [EXTRA_WHEELS[2], EXTRA_WHEELS[5]]


def test_every_platform_gets_every_package():
    bx.check_platform_parity(EXTRA_WHEELS[:1] + EXTRA_WHEELS[4:], ["linux-x64", "windows-x64"])
    with pytest.raises(SystemExit, match="no wheel for windows-x64 of: a cp311"):
        bx.check_platform_parity(EXTRA_WHEELS[:1], ["linux-x64", "windows-x64"])
    with pytest.raises(SystemExit, match="none of the manifest's platforms"):
        bx.check_platform_parity(EXTRA_WHEELS[:2], ["linux-x64"])


def fake_extension(tmp_path):
    src = tmp_path / "src"
    (src / "wheels").mkdir(parents=True)
    (src / "pkg").mkdir()
    wheels = [EXTRA_WHEELS[0], EXTRA_WHEELS[4], EXTRA_WHEELS[5]]
    for w in wheels:
        with zipfile.ZipFile(src / w, "w") as z:
            z.writestr("x.txt", w)
    (src / "__init__.py").write_text("def register(): pass\ndef unregister(): pass\n")
    (src / "pkg" / "mod.py").write_text("X = 1\n")
    (src / "notes.txt").write_text("left out\n")
    (src / "blender_manifest.toml").write_text(
        'schema_version = "1.0.0"\nid = "fake_ext"\nversion = "1.2.3"\nname = "Fake"\ntagline = "A test"\n'
        'maintainer = "Test"\ntype = "add-on"\nlicense = ["SPDX:GPL-3.0-or-later"]\n'
        'blender_version_min = "4.2.0"\nplatforms = ["linux-x64", "windows-x64"]\n'
        "wheels = [" + ", ".join(f'"{w}"' for w in wheels) + "]\n\n"
        '[build]\npaths_exclude_pattern = ["__pycache__/", ".*", "/notes.txt"]\n')
    return src


def test_the_zips_are_blenders_split_build(tmp_path):
    """Same file names, same entries, and the manifest inside byte for byte as Blender writes it."""
    src = fake_extension(tmp_path)
    ours, theirs = tmp_path / "ours", tmp_path / "theirs"
    theirs.mkdir()
    r = subprocess.run([sys.executable, blender_ext_path(), "build", "--source-dir", str(src), "--output-dir",
                        str(theirs), "--split-platforms"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    paths = bx.build(str(ours), root=str(src))
    names = sorted(os.path.basename(p) for p in paths)
    assert names == ["fake_ext-1.2.3-linux_x64.zip", "fake_ext-1.2.3-windows_x64.zip"]
    assert sorted(os.listdir(theirs)) == names
    for name in names:
        with zipfile.ZipFile(ours / name) as a, zipfile.ZipFile(theirs / name) as b:
            assert sorted(a.namelist()) == sorted(b.namelist())
            assert a.read(bx.MANIFEST) == b.read(bx.MANIFEST)
            platform = "linux-x64" if "linux" in name else "windows-x64"
            generated = tomllib.loads(a.read(bx.MANIFEST).decode())["build"]["generated"]
            assert generated["platforms"] == [platform]
            assert generated["wheels"] == [w for w in (EXTRA_WHEELS[0], EXTRA_WHEELS[4], EXTRA_WHEELS[5])
                                           if platform in (bx.wheel_platforms(w) or {platform})]
            assert sorted("./" + n for n in a.namelist() if n.endswith(".whl")) == sorted(generated["wheels"])
    assert bx.build(str(tmp_path / "one"), ["windows-x64"], root=str(src)) == [
        str(tmp_path / "one" / "fake_ext-1.2.3-windows_x64.zip")]


def test_the_mirror_comes_from_the_hosts_apt_sources(tmp_path):
    d = tmp_path / "sources.list.d"
    d.mkdir()
    (d / "debian.sources").write_text(
        "Types: deb\n# a comment\nURIs: http://mirror.example/debian-security\nSuites: bookworm-security\n"
        "Components: main\n\n"
        "Types: deb deb-src\nURIs: http://mirror.example/debian/\nSuites: bookworm bookworm-updates\n"
        "Components: main\n\n"
        "Enabled: no\nTypes: deb\nURIs: http://disabled.example/debian\nSuites: bookworm\n")
    (d / "other.list").write_text("deb [arch=amd64 signed-by=/k.gpg] http://one-line.example/debian trixie main\n"
                                  "# deb http://commented.example/debian trixie main\n")
    (d / "x.list.disabled").write_text("deb http://not-read.example/debian trixie main\n")
    sources = tmp_path / "sources.list"
    sources.write_text("deb-src http://src-only.example/debian bookworm main\n")
    assert gui_root.apt_source_uris(str(sources), str(d)) == [
        "http://mirror.example/debian", "http://one-line.example/debian", "http://mirror.example/debian-security"]
    local = tmp_path / "archive"
    (local / "dists" / "trixie").mkdir(parents=True)
    (local / "dists" / "trixie" / "Release").write_text("Suite: trixie\n")
    sources.write_text(f"deb file://{local} trixie main\n")
    (d / "debian.sources").unlink()
    (d / "other.list").unlink()
    assert gui_root.host_mirror(sources=str(sources), sources_d=str(d)) == f"file://{local}"
    with pytest.raises(SystemExit, match="carries dists/bookworm"):
        gui_root.host_mirror("bookworm", str(sources), str(d))
    with pytest.raises(SystemExit, match="no Debian archive found in the host's apt sources"):
        gui_root.host_mirror(sources=str(tmp_path / "none"), sources_d=str(tmp_path / "none.d"))
