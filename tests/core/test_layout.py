"""The boundaries of the folder tree: the core imports no Blender module, the glue lives apart."""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PACKAGE = os.path.join(ROOT, "ilv_engine")
# the outer layers: the Blender glue, and the command-line front end (it opens scenes in bpy)
OUTER = ("ilv_engine.blender", "ilv_engine.cli", "ilv_engine.__main__")


def core_modules():
    names = []
    for folder, dirs, files in os.walk(PACKAGE):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        for f in files:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(folder, f), ROOT)[:-3].replace(os.sep, ".")
                name = rel[: -len(".__init__")] if rel.endswith(".__init__") else rel
                if not name.startswith(OUTER):
                    names.append(name)
    return sorted(names)


def test_the_core_imports_no_blender_module():
    """Every core module imports (and so do the modules it imports) with bpy, gpu and mathutils
    made unimportable: the core runs and is tested without Blender."""
    names = core_modules()
    assert "ilv_engine.session" in names and "ilv_engine.worker" in names and len(names) > 20
    code = ("import importlib, sys\n"
            "for m in ('bpy', 'gpu', 'gpu_extras', 'mathutils', 'bmesh'):\n"
            "    sys.modules[m] = None\n"
            f"for name in {names!r}:\n"
            "    importlib.import_module(name)\n"
            "bad = sorted(m for m in sys.modules if m.startswith('ilv_engine.blender'))\n"
            "assert not bad, bad\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]


def test_no_core_module_names_bpy():
    """No core source mentions an import of bpy (a lazy import inside a function would pass the
    import test above and still tie the core to Blender)."""
    offenders = []
    for name in core_modules():
        path = os.path.join(ROOT, *name.split(".")) + ".py"
        if not os.path.exists(path):
            path = os.path.join(ROOT, *name.split("."), "__init__.py")
        with open(path, encoding="utf-8") as f:
            for line in f:
                s = line.strip()
                if s.startswith(("import bpy", "from bpy", "import mathutils", "from mathutils", "import gpu")):
                    offenders.append(f"{name}: {s}")
    assert not offenders, offenders
