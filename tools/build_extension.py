"""Build the installable extension zips, one per platform, as
``blender --command extension build --split-platforms`` does.

    python tools/build_extension.py [--out-dir dist] [--platform linux-x64 ...]

For each platform of the manifest's ``platforms`` it writes
``OUT_DIR/ID-VERSION-PLATFORM.zip`` (the platform with ``_`` for ``-``, e.g.
``ilv_preview-0.1.0-linux_x64.zip``): the manifest's files, plus only the wheels
of the manifest's ``wheels`` that are built for that platform. The manifest inside
each zip is the source manifest with Blender's generated table appended (Blender's
own ``blender_ext.py``, ``subcmd_author.build``)::

    # BEGIN GENERATED CONTENT.
    # This must not be included in source manifests.
    [build.generated]
    platforms = ["linux-x64"]
    wheels = ["./wheels/...", ...]
    # END GENERATED CONTENT.

which Blender reads in place of the top-level ``platforms`` and ``wheels``.
Wheels missing from ``wheels/`` are fetched with ``pip download`` for their
platform and Python tag. Every platform must get the same packages for the same
Python versions (a wheel missing for one platform is an error here, not a failed
import on a user's machine). The GUI harness (``gui_harness/run.py``) runs
``extension validate`` on each zip and installs the linux-x64 one in Blender 4.3.
"""
from __future__ import annotations

import argparse
import fnmatch
import os
import re
import subprocess
import sys
import tomllib
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MANIFEST = "blender_manifest.toml"
# wheel platform tag -> Blender platform (blender_ext.py: platform_system_replace_for_wheels, platform_machine_replace)
WHEEL_SYSTEMS = {"manylinux": "linux", "musllinux": "linux", "linux": "linux", "win": "windows", "macosx": "macos"}
WHEEL_MACHINES = {"x86_64": "x64", "amd64": "x64", "aarch64": "arm64", "arm64": "arm64"}
WHEEL_NAME = re.compile(r"(?P<dist>[^-]+)-(?P<ver>[^-]+)(-\d[^-]*)?-(?P<py>[^-]+)-(?P<abi>[^-]+)-(?P<plat>[^-]+)\.whl$")


def _excluded(rel, patterns):
    rel_posix = "/" + rel.replace(os.sep, "/")
    for pat in patterns:
        if pat.endswith("/"):
            name = pat.strip("/")
            if pat.startswith("/"):
                if rel_posix.startswith("/" + name + "/"):
                    return True
            elif ("/" + name + "/") in rel_posix + "/":
                return True
        elif pat.startswith("/"):
            if rel_posix == pat:
                return True
        elif fnmatch.fnmatch(os.path.basename(rel), pat):
            return True
    return False


def _wheel(path):
    m = WHEEL_NAME.match(os.path.basename(path))
    if not m:
        raise SystemExit(f"cannot parse wheel name {os.path.basename(path)}")
    return m


def wheel_platforms(path):
    """Blender platforms a wheel runs on, from its platform tags (``manylinux_2_28_x86_64`` ->
    ``linux-x64``, ``win_amd64`` -> ``windows-x64``, ``macosx_10_9_universal2`` -> both macOS;
    ``any`` -> None: every platform)."""
    out = set()
    for tag in _wheel(path)["plat"].split("."):
        if tag == "any":
            return None
        m = re.match(r"(?P<sys>[a-z]+?)(\d+|_\d+_\d+)?_(?P<mach>.+)$", tag)
        system = WHEEL_SYSTEMS.get(m["sys"]) if m else None
        if system is None:
            raise SystemExit(f"unknown wheel platform tag {tag!r} in {os.path.basename(path)}")
        mach = m["mach"].rsplit("_", 1)[-1] if m["mach"] not in WHEEL_MACHINES else m["mach"]
        machines = ["x64", "arm64"] if mach == "universal2" else [WHEEL_MACHINES.get(mach, mach)]
        out.update(f"{system}-{x}" for x in machines)
    return out


def wheels_for(wheels, platform):
    """The wheels (paths as in the manifest, order kept) that run on ``platform``."""
    return [w for w in wheels if wheel_platforms(w) is None or platform in wheel_platforms(w)]


def check_platform_parity(wheels, platforms):
    """Each platform gets the same (package, Python tag) set; every wheel belongs to a declared platform."""
    for w in wheels:
        plats = wheel_platforms(w)
        if plats is not None and not plats & set(platforms):
            raise SystemExit(f"{w} is for {sorted(plats)}, none of the manifest's platforms {platforms}")
    have = {p: {(_wheel(w)["dist"].lower(), _wheel(w)["py"]) for w in wheels_for(wheels, p)} for p in platforms}
    every = set().union(*have.values())
    for p in platforms:
        if have[p] != every:
            raise SystemExit(f"no wheel for {p} of: " + ", ".join(f"{d} {py}" for d, py in sorted(every - have[p])))


def fetch_wheel(path):
    m = _wheel(path)
    plat = m["plat"].split(".")[-1]
    pyver = m["py"][2] + "." + m["py"][3:]
    os.makedirs(os.path.dirname(path), exist_ok=True)
    subprocess.check_call([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
                           "--platform", plat, "--python-version", pyver, f"{m['dist']}=={m['ver']}",
                           "-d", os.path.dirname(path)])
    if not os.path.exists(path):
        raise SystemExit(f"pip did not produce {os.path.basename(path)}")


def _toml_string(text):
    """A TOML basic string, written as blender_ext.py's ``toml_repr_string`` writes it."""
    plain = set("0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ/_-. ")
    return '"' + "".join(c if c in plain else (f"\\u{ord(c):04x}" if ord(c) <= 0xFFFF else f"\\U{ord(c):08x}")
                         for c in text) + '"'


def generated_manifest(source, platform, wheels):
    """The source manifest's bytes with Blender's ``[build.generated]`` table for ``platform`` appended."""
    return source + b"".join((
        b"\n\n# BEGIN GENERATED CONTENT.\n# This must not be included in source manifests.\n[build.generated]\n",
        f"platforms = [{_toml_string(platform)}]\n".encode(),
        b"wheels = [", ", ".join(_toml_string(w) for w in wheels).encode(), b"]\n# END GENERATED CONTENT.\n",
    ))


def source_files(root, patterns):
    """The manifest's files (the paths_exclude_pattern applied; wheels, dot-files, .pyc and .zip left out)."""
    files = []
    for dirpath, dirnames, filenames in os.walk(root):
        rel_dir = os.path.relpath(dirpath, root)
        dirnames[:] = [d for d in dirnames
                       if not _excluded(os.path.normpath(os.path.join(rel_dir, d)) + "/", patterns)
                       and not d.startswith(".") and d != "wheels"]
        for fn in filenames:
            rel = os.path.normpath(os.path.join(rel_dir, fn))
            if fn.startswith(".") or _excluded(rel, patterns) or fn.endswith((".pyc", ".zip")) or rel == MANIFEST:
                continue
            files.append(rel)
    return sorted(files)


def zip_name(manifest, platform):
    """``ID-VERSION-PLATFORM.zip`` as ``extension build --split-platforms`` names it (``-`` -> ``_``)."""
    return f"{manifest['id']}-{manifest['version']}-{platform.replace('-', '_')}.zip"


def build(out_dir, platforms=None, root=ROOT):
    """Write one zip per platform (all of the manifest's, or ``platforms``) of the extension in
    ``root`` into ``out_dir``; returns their paths."""
    with open(os.path.join(root, MANIFEST), "rb") as f:
        source = f.read()
    manifest = tomllib.loads(source.decode())
    if "generated" in manifest.get("build", {}):
        raise SystemExit(f"{MANIFEST} contains the reserved table [build.generated]")
    declared = manifest.get("platforms") or []
    if not declared:
        raise SystemExit(f"{MANIFEST} declares no platforms: nothing to split by")
    unknown = sorted(set(platforms or ()) - set(declared))
    if unknown:
        raise SystemExit(f"{unknown} not in the manifest's platforms {declared}")
    wheels = manifest.get("wheels", [])
    check_platform_parity(wheels, declared)
    files = source_files(root, manifest.get("build", {}).get("paths_exclude_pattern", []))
    os.makedirs(out_dir, exist_ok=True)
    outs = []
    for platform in [p for p in declared if not platforms or p in platforms]:
        mine = wheels_for(wheels, platform)
        for w in mine:
            if not os.path.exists(os.path.join(root, w)):
                fetch_wheel(os.path.normpath(os.path.join(root, w)))
        out = os.path.join(out_dir, zip_name(manifest, platform))
        tmp = os.path.join(out_dir, "." + os.path.basename(out))
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
            z.writestr(MANIFEST, generated_manifest(source, platform, mine))
            for rel in files:
                z.write(os.path.join(root, rel), rel.replace(os.sep, "/"))
            for w in mine:  # wheels are zip files already: stored, not compressed again
                z.write(os.path.join(root, w), os.path.normpath(w).replace(os.sep, "/"),
                        compress_type=zipfile.ZIP_STORED)
        os.replace(tmp, out)
        print(f"{out}: {platform}, {1 + len(files) + len(mine)} files ({len(mine)} wheels), "
              f"{os.path.getsize(out) / 1e6:.1f} MB")
        outs.append(out)
    return outs


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out-dir", default=os.path.join(ROOT, "dist"))
    p.add_argument("--platform", action="append", help="build only this platform's zip (repeatable)")
    args = p.parse_args()
    build(args.out_dir, args.platform)


if __name__ == "__main__":
    main()
