"""Build the installable extension zip: the manifest's files plus the wheels it lists.

    python tools/build_extension.py --out dist/ilv_preview-VERSION.zip

Wheels missing from ``wheels/`` are fetched with ``pip download`` for their
platform and Python tag. The zip has the layout ``blender --command extension
build`` produces (manifest at the root); ``extension validate`` is run on it in
real Blender by the GUI harness (a later issue).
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


def fetch_wheel(path):
    name = os.path.basename(path)
    m = re.match(r"(?P<dist>[^-]+)-(?P<ver>[^-]+)-(?P<py>cp\d+)-[^-]+-(?P<plat>.+)\.whl$", name)
    if not m:
        raise SystemExit(f"cannot parse wheel name {name}")
    plat = m["plat"].split(".")[-1]
    pyver = m["py"][2] + "." + m["py"][3:]
    os.makedirs(os.path.dirname(path), exist_ok=True)
    subprocess.check_call([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
                           "--platform", plat, "--python-version", pyver, f"{m['dist']}=={m['ver']}",
                           "-d", os.path.dirname(path)])
    if not os.path.exists(path):
        raise SystemExit(f"pip did not produce {name}")


def build(out):
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as f:
        manifest = tomllib.load(f)
    patterns = manifest.get("build", {}).get("paths_exclude_pattern", [])
    wheels = [os.path.normpath(os.path.join(ROOT, w)) for w in manifest.get("wheels", [])]
    for w in wheels:
        if not os.path.exists(w):
            fetch_wheel(w)
    files = []
    for dirpath, dirnames, filenames in os.walk(ROOT):
        rel_dir = os.path.relpath(dirpath, ROOT)
        dirnames[:] = [d for d in dirnames
                       if not _excluded(os.path.normpath(os.path.join(rel_dir, d)) + "/", patterns)
                       and not d.startswith(".") and d != "wheels"]
        for fn in filenames:
            rel = os.path.normpath(os.path.join(rel_dir, fn))
            if fn.startswith(".") or _excluded(rel, patterns) or fn.endswith((".pyc", ".zip")):
                continue
            files.append(rel)
    files += [os.path.relpath(w, ROOT) for w in wheels]
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for rel in sorted(set(files)):
            # wheels are zip files already: stored, not compressed again
            kind = zipfile.ZIP_STORED if rel.endswith(".whl") else zipfile.ZIP_DEFLATED
            z.write(os.path.join(ROOT, rel), rel.replace(os.sep, "/"), compress_type=kind)
    print(f"{out}: {len(files)} files, {os.path.getsize(out) / 1e6:.1f} MB")
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    build(p.parse_args().out)


if __name__ == "__main__":
    main()
