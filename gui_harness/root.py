"""The Debian trixie root that holds real Blender 4.3 with its window (Xvfb, Mesa llvmpipe).

Built once with debootstrap and cached outside the repository (default
``/var/cache/ilv-preview/trixie-root``, or ``$ILV_GUI_ROOT``); a stamp file in it
records the package list, so a second call costs nothing. Everything here runs as
root (debootstrap, chroot, mount).

    python gui_harness/root.py [--root DIR]      # prepare (or check) the root only

The Debian mirror debootstrap uses is the host's own (``host_mirror``: the first
archive in its apt sources that carries the suite), so that a machine behind a
local mirror or proxy builds the root from there.
"""
from __future__ import annotations

import argparse
import contextlib
import glob
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.request

DEFAULT_ROOT = "/var/cache/ilv-preview/trixie-root"
SUITE = "trixie"
APT_SOURCES = "/etc/apt/sources.list"              # one-line format; and the deb822 files below
APT_SOURCES_D = "/etc/apt/sources.list.d"
PACKAGES = ["blender", "xvfb", "xauth", "libgl1-mesa-dri", "libegl-mesa0", "x11-apps", "imagemagick",
            "python3-numpy", "python3-cattr", "python3-requests",
            # libEGL.so.1 (glvnd): without it `blender -b ... -f 1` aborts (SIGABRT) as soon as a render
            # engine with bl_use_gpu_context (ILV Preview) renders: "Couldn't open libEGL.so.1"
            "libegl1"]
STAMP = ".ilv-preview-root-stamp"
# the chroot's environment (nothing of the host's leaks in)
CHROOT_ENV = {"HOME": "/root", "PATH": "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
              "LANG": "C.UTF-8", "LC_ALL": "C.UTF-8", "TERM": "dumb", "DEBIAN_FRONTEND": "noninteractive"}


def root_dir(path=None):
    return os.path.abspath(path or os.environ.get("ILV_GUI_ROOT") or DEFAULT_ROOT)


def log(msg):
    print(f"[gui-harness {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def run(cmd, timeout, check=True, **kwargs):
    """subprocess.run with a timeout that kills the whole process group."""
    kwargs.setdefault("start_new_session", True)
    if kwargs.pop("capture_output", False):
        kwargs["stdout"] = kwargs["stderr"] = subprocess.PIPE
    with subprocess.Popen(cmd, **kwargs) as p:
        try:
            out, err = p.communicate(timeout=timeout)
        except BaseException as exc:
            kill_group(p)
            out, err = p.communicate()
            if not isinstance(exc, subprocess.TimeoutExpired):
                raise
            raise RuntimeError(f"timed out after {timeout} s: {' '.join(map(str, cmd))}") from None
    if check and p.returncode != 0:
        raise RuntimeError(f"exit status {p.returncode}: {' '.join(map(str, cmd))}\n"
                           + (err.decode(errors='replace')[-4000:] if isinstance(err, bytes) else (err or "")))
    return subprocess.CompletedProcess(cmd, p.returncode, out, err)


def kill_group(p, grace=5.0):
    """SIGTERM then SIGKILL the process group of ``p`` (started with start_new_session=True)."""
    if p.poll() is not None:
        return
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, sig)
        try:
            p.wait(grace)
            return
        except subprocess.TimeoutExpired:
            continue


def _is_mount(path):
    path = os.path.realpath(path)
    with open("/proc/self/mounts") as f:
        return any(line.split()[1] == path for line in f)


@contextlib.contextmanager
def mounted(root):
    """/proc, /sys, /dev (+ /dev/pts, /dev/shm) bind-mounted in ``root``, resolv.conf copied; always unmounted."""
    done = []
    try:
        for src in ("/proc", "/sys", "/dev", "/dev/pts", "/dev/shm"):
            dst = os.path.join(root, src.lstrip("/"))
            if not os.path.isdir(src) or not _is_mount(src):
                continue
            os.makedirs(dst, exist_ok=True)
            if _is_mount(dst):  # left over from a killed run: reuse, but unmount at the end
                done.append(dst)
                continue
            run(["mount", "--bind", src, dst], timeout=30)
            done.append(dst)
        etc = os.path.join(root, "etc")
        if os.path.isdir(etc) and os.path.exists("/etc/resolv.conf"):
            target = os.path.join(etc, "resolv.conf")
            if os.path.islink(target):
                os.unlink(target)
            shutil.copyfile("/etc/resolv.conf", target)
        yield root
    finally:
        unmount_all(root, done)


def unmount_all(root, extra=()):
    """Unmount everything below ``root`` (deepest first), lazily if a plain umount fails."""
    real = os.path.realpath(root)
    with open("/proc/self/mounts") as f:
        points = [line.split()[1] for line in f]
    points = [p for p in points if p.startswith(real + "/")] + [p for p in extra if p not in points]
    for p in sorted(set(points), key=len, reverse=True):
        if not _is_mount(p):
            continue
        r = subprocess.run(["umount", p], capture_output=True, timeout=30)
        if r.returncode != 0:
            subprocess.run(["umount", "-l", p], capture_output=True, timeout=30)


def remove_tree(path):
    """Unmount everything below ``path``, then delete it; refuses while anything is still mounted
    there (deleting through a bind mount of /dev or /proc would delete the host's files)."""
    unmount_all(path)
    real = os.path.realpath(path)
    with open("/proc/self/mounts") as f:
        left = [line.split()[1] for line in f if line.split()[1].startswith(real + "/")]
    if left:
        raise SystemExit(f"refusing to delete {path}: still mounted below it: {', '.join(left)}")
    shutil.rmtree(path)


def chroot_cmd(root, argv, env=None):
    e = dict(CHROOT_ENV)
    e.update(env or {})
    return ["chroot", root, "/usr/bin/env", "-i"] + [f"{k}={v}" for k, v in e.items()] + list(argv)


def stamp_text():
    return f"suite={SUITE}\npackages={' '.join(PACKAGES)}\n"


def is_ready(root):
    stamp = os.path.join(root, STAMP)
    return os.path.exists(stamp) and open(stamp).read() == stamp_text()


def _deb822_uris(text):
    """URIs of the enabled ``Types: deb`` stanzas of a deb822 ``.sources`` file, each with its suites."""
    out = []
    for stanza in re.split(r"\n\s*\n", text):
        fields, key = {}, None
        for line in stanza.splitlines():
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            if line[0] in " \t" and key:  # a continuation line
                fields[key] += " " + line.strip()
                continue
            key, _, value = line.partition(":")
            key = key.strip().lower()
            fields[key] = value.strip()
        if "deb" in fields.get("types", "").split() and fields.get("enabled", "yes").lower() != "no":
            suites = fields.get("suites", "").split()
            out += [(uri, suites) for uri in fields.get("uris", "").split()]
    return out


def _one_line_uris(text):
    """URIs of the ``deb`` lines of a one-line sources.list, each with its suite."""
    out = []
    for line in text.splitlines():
        line = re.sub(r"\[[^\]]*\]", " ", line.split("#", 1)[0]).split()  # drop comments and [options]
        if len(line) >= 3 and line[0] == "deb":
            out.append((line[1], [line[2]]))
    return out


def apt_source_uris(sources=APT_SOURCES, sources_d=APT_SOURCES_D):
    """The host's Debian archive URIs, in apt's order (``sources.list``, then ``sources.list.d``
    sorted): archives named only for security or update suites (``bookworm-security``) come last,
    since they carry no full release."""
    found = []
    if os.path.exists(sources):
        found += _one_line_uris(open(sources, errors="replace").read())
    for path in sorted(glob.glob(os.path.join(sources_d, "*"))):
        text = open(path, errors="replace").read() if os.path.isfile(path) else ""
        if path.endswith(".sources"):
            found += _deb822_uris(text)
        elif path.endswith(".list"):
            found += _one_line_uris(text)
    def full_release(suites):  # `bookworm`, not only `bookworm-security` / `bookworm-updates`
        return any("-" not in s and "/" not in s for s in suites)

    uris = []
    for uri, suites in sorted(found, key=lambda f: not full_release(f[1])):
        uri = uri.rstrip("/")
        if uri.startswith(("http://", "https://", "file:/")) and uri not in uris:
            uris.append(uri)
    return uris


def host_mirror(suite=SUITE, sources=APT_SOURCES, sources_d=APT_SOURCES_D, timeout=20):
    """The first archive of the host's apt sources that carries ``dists/SUITE/Release``; SystemExit
    naming the sources and the archives tried when there is none."""
    uris = apt_source_uris(sources, sources_d)
    tried = []
    for uri in uris:
        try:
            with urllib.request.urlopen(f"{uri}/dists/{suite}/Release", timeout=timeout):
                return uri
        except (OSError, ValueError) as exc:
            tried.append(f"{uri} ({exc})")
    where = f"{sources} and {sources_d}/*.sources, *.list"
    if not uris:
        raise SystemExit(f"no Debian archive found in the host's apt sources ({where}): debootstrap needs a "
                         f"mirror that carries {suite}; add one there (e.g. a deb822 stanza with URIs:)")
    raise SystemExit(f"none of the archives in the host's apt sources ({where}) carries dists/{suite}: "
                     + "; ".join(tried))


def ensure_host_debootstrap():
    if shutil.which("debootstrap"):
        return
    log("installing debootstrap on the host (apt)")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    run(["apt-get", "update"], timeout=600, env=env, stdout=subprocess.DEVNULL)
    run(["apt-get", "install", "-y", "--no-install-recommends", "debootstrap"], timeout=600, env=env,
        stdout=subprocess.DEVNULL)


def prepare(root=None, force=False):
    """Create the root if it is missing (or its stamp differs); returns its path. Idempotent."""
    root = root_dir(root)
    if is_ready(root) and not force:
        return root
    if os.geteuid() != 0:
        raise SystemExit("preparing the Blender root needs root (debootstrap, chroot, mount)")
    t0 = time.time()
    ensure_host_debootstrap()
    os.makedirs(os.path.dirname(root), exist_ok=True)
    if not os.path.exists(os.path.join(root, "usr/bin/apt-get")):
        partial = root + ".partial"
        if os.path.exists(partial):
            remove_tree(partial)
        mirror = host_mirror()
        log(f"debootstrap {SUITE} from {mirror} into {partial} (a few minutes)")
        run(["debootstrap", "--variant=minbase", "--include=ca-certificates", SUITE, partial, mirror],
            timeout=1800, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        if os.path.exists(root):  # an unstamped, broken leftover
            remove_tree(root)
        os.rename(partial, root)
    with mounted(root):
        log("apt-get install in the root: " + " ".join(PACKAGES))
        run(chroot_cmd(root, ["apt-get", "update"]), timeout=900, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        run(chroot_cmd(root, ["apt-get", "install", "-y", "--no-install-recommends"] + PACKAGES), timeout=1800,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        run(chroot_cmd(root, ["apt-get", "clean"]), timeout=300, check=False)
        ver = run(chroot_cmd(root, ["blender", "--version"]), timeout=120, capture_output=True).stdout.decode(errors="replace").splitlines()
    with open(os.path.join(root, STAMP), "w") as f:
        f.write(stamp_text())
    log(f"root ready in {time.time() - t0:.0f} s: {ver[0] if ver else '?'}")
    return root


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", help=f"default $ILV_GUI_ROOT or {DEFAULT_ROOT}")
    p.add_argument("--force", action="store_true", help="re-run apt-get install even if the stamp is there")
    args = p.parse_args()
    print(prepare(args.root, args.force))


if __name__ == "__main__":
    main()
