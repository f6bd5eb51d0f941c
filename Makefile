# ILV Preview developer commands. `make demo` and `make test` set everything up on a fresh machine.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' blender_manifest.toml)
OUT ?= out
METHOD ?= ilv

.PHONY: setup demo test test-bpy42 extension clean gui-root gui-test gui-quick

$(VENV)/.installed: requirements-dev.txt
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "Python 3.11 is needed (bpy 5.0.1 wheels): found " + sys.version' 
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements-dev.txt
	touch $@

setup: $(VENV)/.installed

# The main job: Cornell Box 1 rendered by the engine (F12's default method, 5D light vectors;
# METHOD=rt for the paper's ray tracer); image, passes and timing into $(OUT)/.
demo: setup
	$(PY) -m ilv_engine render cornell_box_1 --method $(METHOD) --resolution 512 512 --diagnostics \
	    --out $(OUT)/cornell_box_1_$(METHOD).exr --json $(OUT)/cornell_box_1_$(METHOD).json

# All tests: the headless suite, then the GUI harness in real Blender 4.3 (needs root; its Debian
# root is built once, about 2 minutes, and cached outside the repository; about 10 minutes a run).
test: setup
	$(PY) -m pytest -q tests
	$(MAKE) gui-test GUI_ARGS="--converge-s 20"

# The headless suite on Blender 4.2 LTS (bpy 4.2.23), in its own environment.
VENV42 := .venv-bpy42
$(VENV42)/.installed: requirements-dev.txt
	$(PYTHON) -m venv $(VENV42)
	$(VENV42)/bin/python -m pip install --quiet --upgrade pip
	sed 's/^bpy==.*/bpy==4.2.23/' requirements-dev.txt > $(VENV42)/requirements.txt
	$(VENV42)/bin/python -m pip install --quiet -r $(VENV42)/requirements.txt
	touch $@

# (test_draw.py needs a headless GPU context, which bpy 4.2's EGL set-up refuses here with
# EGL_BAD_MATCH; the drawing is covered in Blender 4.3's real window by the GUI harness)
test-bpy42: $(VENV42)/.installed
	$(VENV42)/bin/python -m pytest -q tests --ignore=tests/blender/test_draw.py

# One zip per platform of the manifest, as `blender --command extension build --split-platforms`
# writes them: dist/ilv_preview-$(VERSION)-linux_x64.zip, ...-windows_x64.zip, each with only its wheels.
extension: setup
	rm -f dist/ilv_preview-$(VERSION).zip
	$(PY) tools/build_extension.py --out-dir dist

# Real Blender 4.3 with its window (Debian trixie root, cached in $$ILV_GUI_ROOT or
# /var/cache/ilv-preview/trixie-root; needs root): validate every platform's zip, install the
# linux-x64 one, orbit each sample scene in Solid / ILV Preview / Cycles, compare with headless
# renders. Results: $(GUI_OUT)/report.json.
GUI_OUT ?= $(OUT)/gui
GUI_ARGS ?=

gui-root:
	$(PYTHON) gui_harness/root.py

gui-test: extension
	$(PY) gui_harness/run.py --out $(GUI_OUT) $(GUI_ARGS)

gui-quick: extension
	$(PY) gui_harness/run.py --out $(GUI_OUT) --quick $(GUI_ARGS)

clean:
	rm -rf $(VENV) $(VENV42) dist $(OUT) .cache
