"""Finding 3: numba's on-disk cache of the compiled kernels, shared by the add-on and the command line.

Each test works on its own copy of the source tree (and so its own ``__pycache__`` or
``NUMBA_CACHE_DIR``): the real cache is never read nor written.
"""
import os
import shutil
import sys

import pytest

import faultlib

sys.path.insert(0, os.path.join(faultlib.ROOT, "tests", "core"))
from core_util import KERNEL_RUN  # noqa: E402

_F12 = """
import sys
sys.path.insert(0, {root!r})
import sample_scenes
scene = sample_scenes.build("cornell_box_1", resolution=(16, 16))
p = scene.ilv_preview
p.gather_m, p.gather_n, p.pixel_samples, p.light_samples = 4, 8, 1, 1
p.method = "RT"  # (the fewest kernels to compile: the cache is what this test is about)
scene.render.engine = "ILV_PREVIEW"
scene.render.filepath = {out!r}
scene.render.use_file_extension = False
scene.render.image_settings.file_format = "OPEN_EXR"
bpy.ops.render.render(write_still=True)
print("F12 wrote", os.path.exists({out!r}))
"""

_CLI = ("render", "cornell_box_1", "--method", "rt", "--resolution", "16", "16", "--samples", "1", "--gather", "4",
        "8", "--light-samples", "1")

_FALLBACK = "could not be loaded"  # the warning of a cache entry that fell back to compiling


def _copy_tree(dest):
    ignore = shutil.ignore_patterns(".git", ".venv*", "__pycache__", "out", "dist", "tests", "wheels", ".cache",
                                    "gui_harness", "benchmarks", "docs")
    shutil.copytree(faultlib.ROOT, dest, ignore=ignore)
    return str(dest)


def _f12_through_the_addon(root, out):
    """F12 in a fresh bpy with the copy registered as the tests' ``addon`` fixture registers it
    (``ilv_preview_under_test``: no extension user directory, so numba caches in ``__pycache__``)."""
    register = faultlib.REGISTER.replace(repr(faultlib.ROOT), repr(root))
    return faultlib.run_python(["-c", register + _F12.format(root=root, out=str(out))], timeout=600, cwd=root,
                               env={"NUMBA_CACHE_DIR": ""})


def _cli(root, out):
    return faultlib.run_python(["-m", "ilv_engine", *_CLI, "--out", str(out)], timeout=600, cwd=root,
                               env={"NUMBA_CACHE_DIR": ""})


def _cached_indexes(root):
    return sorted(os.path.join(d, f) for d, _, files in os.walk(root) for f in files if f.endswith(".nbi"))


def test_f12_through_the_addon_and_the_cli_share_one_tree_and_its_pycache(tmp_path):
    """Finding 3 (the issue's scenario): F12 through the add-on registered as the tests do, then
    ``python -m ilv_engine render`` from the same tree with the same ``__pycache__`` (it failed with
    "No module named 'ilv_preview_under_test'"), then F12 again (the reverse: the add-on finding
    the command line's entries): each renders with exit code 0, no traceback and no cache entry
    that fails to load; each import name keeps its own entries, and the second F12 loads its
    own and writes none."""
    root = _copy_tree(tmp_path / "src")
    indexes = []
    for k, step in enumerate((_f12_through_the_addon, _cli, _f12_through_the_addon)):
        out = tmp_path / f"run{k}.exr"
        run = step(root, out)
        run.assert_clean()
        assert _FALLBACK not in run.text, run.text[-3000:]
        assert out.exists()
        indexes.append(set(_cached_indexes(root)))
    assert indexes[0] and indexes[0] < indexes[1]  # the command line added its own, in the tree's __pycache__
    assert indexes[2] == indexes[1]


@pytest.fixture(scope="module")
def compiled_cache(tmp_path_factory):
    """A copied tree, a NUMBA_CACHE_DIR holding the error-diffusion kernel compiled under the
    command line's name (``ilv_engine``) and under another one (as the add-on's), and the kernel's
    result (the count of ones in the dithered image)."""
    base = tmp_path_factory.mktemp("kernel_cache")
    root = _copy_tree(base / "src")
    cache = base / "numba"
    ones = {_dither(root, name, cache) for name in ("ilv_engine", "addon_under_another_name")}
    assert len(ones) == 1 and next(iter(ones))[1:] == (0, "")  # compiled under each name, no warning
    return root, cache, next(iter(ones))[0]


def _dither(root, name, cache):
    """(ones in the dithered image, cache hits, the fallback warning if any) of one run."""
    run = faultlib.run_python(["-c", KERNEL_RUN, root, name], timeout=300, env={"NUMBA_CACHE_DIR": str(cache)})
    run.assert_clean()
    _, ones, hits = next(line for line in run.stdout.splitlines() if line.startswith("RESULT")).split()
    warning = next((line for line in run.stderr.splitlines() if _FALLBACK in line), "")
    return int(ones), int(hits), warning


def _entries(cache, name_tag):
    """(index file, data file) of the dither kernel compiled under the import name with this tag."""
    import hashlib

    tag = hashlib.blake2b(name_tag.encode(), digest_size=4).hexdigest()
    (index,) = [os.path.join(d, f) for d, _, files in os.walk(cache) for f in files
                if f.startswith("dither._diffuse_kernel") and f.endswith(f"-{tag}.py311.nbi")]
    return index, index[:-len(".nbi")] + ".1.nbc"


def _truncate(path, _other):
    with open(path, "rb") as f:
        head = f.read(100)
    with open(path, "wb") as f:
        f.write(head)


def _garble(path, _other):
    with open(path, "r+b") as f:
        f.seek(20)
        f.write(bytes(range(256)) * 4)


def _empty(path, _other):
    open(path, "wb").close()


def _from_another_name(path, other):
    shutil.copyfile(other, path)  # machine code that names the other import name's module


@pytest.mark.parametrize("kind, spoil", [("data", _truncate), ("index", _empty), ("index", _garble),
                                         ("data", _from_another_name)])
def test_a_cache_entry_that_cannot_be_loaded_falls_back_to_compiling(compiled_cache, tmp_path, kind, spoil):
    """Finding 3: a cached kernel that fails to load (a truncated, garbled or empty file, or
    machine code written under another import name, which raised "No module named ...") is
    compiled instead, with one warning and the same result, never an exception to the caller;
    the entry written then is loaded by the next process (the cache heals)."""
    root, pristine, ones = compiled_cache
    cache = tmp_path / "numba"
    shutil.copytree(pristine, cache)
    index, data = _entries(cache, "ilv_engine.render_cache.dither")
    other = _entries(cache, "addon_under_another_name.ilv_engine.render_cache.dither")[1]
    spoil(index if kind == "index" else data, other)
    again, hits, warning = _dither(root, "ilv_engine", cache)
    assert (again, hits) == (ones, 0) and "compiling it again" in warning
    assert _dither(root, "ilv_engine", cache) == (ones, 1, "")  # loaded: the entry was written anew
    if kind == "index":  # the index written anew is this name's alone: the other name's entries are kept
        assert _dither(root, "addon_under_another_name", cache)[1:] == (1, "")
