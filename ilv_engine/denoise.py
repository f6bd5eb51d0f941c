"""Blender's own OpenImageDenoise through ``ctypes``: found beside the running Blender, or a clear "not available".

Blender 4.2 and later ship OIDN 2.x as a shared library (with its CPU device module and oneTBB) in
the folder Blender's install rules name ``TARGETDIR_LIB``: ``add_bundled_libraries(openimagedenoise/lib)``
(``build_files/cmake/platform/platform_{unix,apple,win32}.cmake``) puts it in the bundled libraries,
and ``source/creator/CMakeLists.txt`` installs those in ``lib/`` beside the binary (Linux portable
release), ``Blender.app/Contents/Resources/lib`` (macOS), ``blender.shared/`` (Windows, through its
shared-library manifest) and ``bpy/lib`` (the ``bpy`` wheel; beside ``__init__.pyd`` on Windows).
No new dependency: the library is loaded from there (``find_library``), or from the file the
``ILV_PREVIEW_OIDN`` environment variable names.

The filter is OIDN's "RT" (ray-traced images), HDR, with the first hit's albedo and shading normal
as auxiliary images (:func:`first_hit_aux`), not marked clean (``cleanAux`` false). The C API calls
(``oidn.h`` 2.x): oidnNewDevice -> oidnCommitDevice -> oidnNewFilter("RT") -> oidnSetSharedFilterImage
(color, albedo, normal, output) -> oidnSetFilterBool("hdr") -> oidnSetFilterInt("quality") ->
oidnCommitFilter -> oidnExecuteFilter, each checked with oidnGetDeviceError.
"""
from __future__ import annotations

import ctypes
import importlib.util
import logging
import os
import sys
import threading

import numpy as np

log = logging.getLogger("ilv_preview")

ENV_VAR = "ILV_PREVIEW_OIDN"
# the library's names in Blender 4.2-5.x, per platform (the versioned name first)
LIBRARY_NAMES = {
    "linux": ("libOpenImageDenoise.so.2", "libOpenImageDenoise.so"),
    "darwin": ("libOpenImageDenoise.2.dylib", "libOpenImageDenoise.dylib"),
    "win32": ("OpenImageDenoise.dll",),
}
# OIDN 2.x constants (oidn.h)
_DEVICE_CPU = 1
_FORMAT_FLOAT3 = 3
QUALITY = {"default": 0, "fast": 4, "balanced": 5, "high": 6}
_RAYS_PER_BATCH = 1 << 18  # first_hit_aux traces this many rays at once (bounded memory at 4K)


class DenoiseError(RuntimeError):
    """OpenImageDenoise is missing or reported an error (the message is OIDN's own where it gave one)."""


def _platform():
    if sys.platform.startswith("linux"):
        return "linux"
    return "darwin" if sys.platform == "darwin" else ("win32" if sys.platform.startswith("win") else sys.platform)


def _blender_dirs():
    """Folders where the running Blender (or the ``bpy`` wheel) keeps its shared libraries, in order."""
    out = []
    bpy = sys.modules.get("bpy")
    roots = []
    if bpy is not None:
        # bpy's Python package is <root>/<version>/scripts/modules/bpy in a release and in the
        # wheel alike (the wheel's bpy/__init__.so replaces itself with it): <root> holds lib/
        path = getattr(bpy, "__file__", None)
        if path:
            roots.append(os.path.abspath(os.path.join(os.path.dirname(path), *([os.pardir] * 4))))
        binary = getattr(getattr(bpy, "app", None), "binary_path", "") or ""
        if binary:
            roots.append(os.path.dirname(os.path.abspath(binary)))
    else:
        try:  # the bpy wheel installed but not imported (the command line, the core's tests)
            spec = importlib.util.find_spec("bpy")
        except (ImportError, ValueError):
            spec = None
        if spec is not None and spec.submodule_search_locations:
            roots.extend(os.path.abspath(p) for p in spec.submodule_search_locations)
    roots.append(os.path.dirname(os.path.abspath(sys.executable)))
    for root in roots:
        for sub in ("lib", "blender.shared", ".", os.path.join(os.pardir, "Resources", "lib")):
            d = os.path.normpath(os.path.join(root, sub))
            if d not in out:
                out.append(d)
    return out


def find_library():
    """The path of Blender's OpenImageDenoise library, or None.

    ``ILV_PREVIEW_OIDN`` (a file) wins; set to something that is no file, nothing else is tried
    (the user asked for that one). Otherwise the folders beside the running Blender
    (:func:`_blender_dirs`) are searched for the platform's names (:data:`LIBRARY_NAMES`)."""
    forced = os.environ.get(ENV_VAR)
    if forced:
        return forced if os.path.isfile(forced) else None
    names = LIBRARY_NAMES.get(_platform(), ())
    for d in _blender_dirs():
        for name in names:
            path = os.path.join(d, name)
            if os.path.isfile(path):
                return path
    return None


def _not_found_message():
    forced = os.environ.get(ENV_VAR)
    if forced:
        return f"OpenImageDenoise not available: {ENV_VAR} names {forced!r}, which is not a file"
    return ("OpenImageDenoise not available: no library beside Blender (Blender 4.2 and later ship it; "
            f"set {ENV_VAR} to the path of libOpenImageDenoise to use another)")


def _bind(lib):
    """Declare the argument and result types of the OIDN 2.x functions used here."""
    c = ctypes
    vp, cp = c.c_void_p, c.c_char_p
    sig = {
        "oidnNewDevice": ([c.c_int], vp),
        "oidnCommitDevice": ([vp], None),
        "oidnGetDeviceError": ([vp, c.POINTER(cp)], c.c_int),
        "oidnReleaseDevice": ([vp], None),
        "oidnNewFilter": ([vp, cp], vp),
        "oidnSetSharedFilterImage": ([vp, cp, vp, c.c_int, c.c_size_t, c.c_size_t, c.c_size_t, c.c_size_t,
                                      c.c_size_t], None),
        "oidnUnsetFilterImage": ([vp, cp], None),
        "oidnSetFilterBool": ([vp, cp, c.c_bool], None),
        "oidnSetFilterInt": ([vp, cp, c.c_int], None),
        "oidnCommitFilter": ([vp], None),
        "oidnExecuteFilter": ([vp], None),
        "oidnReleaseFilter": ([vp], None),
    }
    for name, (args, res) in sig.items():
        f = getattr(lib, name)  # AttributeError: not OIDN 2.x
        f.argtypes, f.restype = args, res
    return lib


def _load_library(path):
    if _platform() == "win32" and hasattr(os, "add_dll_directory"):
        os.add_dll_directory(os.path.dirname(path))  # its core, device and tbb12 DLLs lie beside it
    return _bind(ctypes.CDLL(path))


class Denoiser:
    """One OIDN CPU device, loaded on first use and reused; ``denoise`` is thread-safe (one call at a time).

    ``available``: the library loaded and its device works; ``message``: why not in one line (None
    when available). ``path`` picks a library file; ``finder`` replaces :func:`find_library`."""

    def __init__(self, path=None, finder=None):
        self._path = path
        self._finder = finder or find_library
        self._lock = threading.RLock()
        self._tried = False
        self._lib = None
        self._device = None
        self._filter = None
        self._filter_key = None
        self._message = None
        self.library_path = None

    # -- loading ---------------------------------------------------------------------
    def _load(self):
        with self._lock:
            if self._tried:
                return
            self._tried = True
            path = self._path or self._finder()
            if path is None:
                self._message = _not_found_message()
                return
            try:
                lib = _load_library(path)
            except (OSError, AttributeError) as exc:
                self._message = f"OpenImageDenoise not available: {path} could not be loaded as OIDN 2.x ({exc})"
                return
            device = lib.oidnNewDevice(_DEVICE_CPU)
            self._lib = lib
            try:
                if not device:
                    self._check(None, "creating the CPU device")
                    raise DenoiseError("OpenImageDenoise: no CPU device")
                lib.oidnCommitDevice(device)
                self._check(device, "starting the CPU device")
            except DenoiseError as exc:
                if device:
                    lib.oidnReleaseDevice(device)
                self._lib, self._message = None, f"OpenImageDenoise not available: {exc}"
                return
            self._device, self.library_path = device, path
            log.info("ILV Preview: OpenImageDenoise from %s", path)

    def _check(self, device, what):
        message = ctypes.c_char_p()
        code = self._lib.oidnGetDeviceError(device, ctypes.byref(message))
        if code:
            text = message.value.decode("utf-8", "replace") if message.value else f"error {code}"
            raise DenoiseError(f"OpenImageDenoise failed {what}: {text}")

    @property
    def available(self):
        self._load()
        return self._device is not None

    @property
    def message(self):
        self._load()
        return self._message

    # -- filtering -------------------------------------------------------------------
    def denoise(self, color, albedo=None, normal=None, quality="balanced"):
        """``color`` (H, W, 3) linear HDR radiance denoised by OIDN's RT filter, as (H, W, 3) float32.

        ``albedo`` and ``normal`` (H, W, 3): the first hit's (:func:`first_hit_aux`); a normal needs
        an albedo (OIDN's rule: without one it is left out). NaN and inf become 0, negative radiance
        0, albedo is clamped to [0, 1]. Raises :class:`DenoiseError` (OIDN's message) on failure
        or when the library is missing."""
        if quality not in QUALITY:
            raise ValueError(f"quality {quality!r}: one of {', '.join(QUALITY)}")
        color = _clean(color, 0.0, None)
        if color.ndim != 3 or color.shape[2] != 3 or color.shape[0] < 1 or color.shape[1] < 1:
            raise ValueError(f"denoise needs an (H, W, 3) image, not {color.shape}")
        h, w = color.shape[:2]
        aux = {}
        if albedo is not None:
            aux["albedo"] = _clean(albedo, 0.0, 1.0, color.shape)
            if normal is not None:
                aux["normal"] = _clean(normal, -1.0, 1.0, color.shape)
        out = np.empty_like(color)
        with self._lock:
            if not self.available:
                raise DenoiseError(self._message)
            key = (h, w, tuple(aux), quality)
            lib = self._lib
            if self._filter_key != key:
                self._release_filter()
                flt = lib.oidnNewFilter(self._device, b"RT")
                self._check(self._device, "creating the RT filter")
                self._filter = flt
                lib.oidnSetFilterBool(flt, b"hdr", True)
                lib.oidnSetFilterBool(flt, b"cleanAux", False)
                lib.oidnSetFilterInt(flt, b"quality", QUALITY[quality])
            flt = self._filter
            for name, image in (("color", color), *aux.items(), ("output", out)):
                lib.oidnSetSharedFilterImage(flt, name.encode(), image.ctypes.data, _FORMAT_FLOAT3, w, h, 0, 0, 0)
            try:
                lib.oidnCommitFilter(flt)
                self._check(self._device, "preparing the filter")
                self._filter_key = key
                lib.oidnExecuteFilter(flt)
                self._check(self._device, "denoising")
            except DenoiseError:
                self._release_filter()
                raise
            for name in ("color", *aux, "output"):  # the filter keeps no pointer into freed arrays
                lib.oidnUnsetFilterImage(flt, name.encode())
        return out

    def _release_filter(self):
        if self._filter:
            self._lib.oidnReleaseFilter(self._filter)
        self._filter, self._filter_key = None, None

    def close(self):
        """Release the filter and the device (a later call loads them again)."""
        with self._lock:
            if self._lib is not None:
                self._release_filter()
                if self._device:
                    self._lib.oidnReleaseDevice(self._device)
            self._device, self._lib, self._tried = None, None, False


def _clean(image, lo, hi, shape=None):
    """``image`` as C-contiguous float32 with non-finite values 0, clipped to [lo, hi] (hi None: no bound)."""
    a = np.asarray(image, np.float32)
    if shape is not None and a.shape != shape:
        raise ValueError(f"auxiliary image of shape {a.shape}, the colour is {shape}")
    with np.errstate(invalid="ignore"):
        a = np.where(np.isfinite(a), a, np.float32(0.0))
        return np.ascontiguousarray(np.clip(a, lo, hi), np.float32)


_DENOISER = {"it": None}
_DENOISER_LOCK = threading.Lock()


def get_denoiser():
    """The process-wide :class:`Denoiser` (one OIDN device for the viewport, F12 and the command line)."""
    with _DENOISER_LOCK:
        if _DENOISER["it"] is None:
            _DENOISER["it"] = Denoiser()
        return _DENOISER["it"]


# -- auxiliary images ------------------------------------------------------------------------
def first_hit_aux(ctx, camera, samples=1, filter_width=1.5, filter_type="BLACKMAN_HARRIS", seed=0):
    """``(albedo, normal)``, each (H, W, 3) float32: what OIDN's auxiliary images hold at each pixel's first hit.

    One ray through each pixel centre (``samples`` 1), or ``samples`` rays drawn from the pixel
    filter and averaged (F12: the colour's own reconstruction filter, as OIDN asks of its aux images).
    Albedo, following OIDN's documentation ("Albedo") and Cycles (``film/denoising_passes.h``):
    the Lambert albedo plus the GGX lobe's F0 tint, clamped to [0, 1]; 1 on delta (mirror, glass)
    surfaces, as OIDN recommends for perfect specular ones; emission adds itself, and a ray that
    meets nothing takes the world's radiance, clamped (Cycles writes emission and background into
    its Denoising Albedo). Normal: the shading normal in world space (OIDN takes any consistent
    space), 0 for the background (as Cycles writes it)."""
    from .camera import generate_rays  # noqa: PLC0415
    from .sampling import filter_table, sample_filter  # noqa: PLC0415
    from .surface import surface_at  # noqa: PLC0415

    h, w = int(camera.height), int(camera.width)
    n = h * w
    samples = max(1, int(samples))
    albedo = np.zeros((n, 3), np.float32)
    normal = np.zeros((n, 3), np.float32)
    env = ctx.lights.environment
    rng = np.random.default_rng([int(seed), 14])
    table = filter_table(filter_width, filter_type) if samples > 1 else None
    rows = max(1, _RAYS_PER_BATCH // max(w, 1))
    for s in range(samples):
        for y0 in range(0, h, rows):
            pix = np.arange(y0 * w, min(y0 + rows, h) * w)
            px = (pix % w).astype(np.float64) + 0.5
            py = (pix // w).astype(np.float64) + 0.5
            if table is not None:
                px += sample_filter(table, rng.random(len(pix)))
                py += sample_filter(table, rng.random(len(pix)))
            o, d = generate_rays(camera, px, py)
            hits = ctx.tracer.intersect(o, d)
            a = np.zeros((len(pix), 3), np.float32)
            nrm = np.zeros((len(pix), 3), np.float32)
            miss = ~hits.hit
            if miss.any() and not env.is_black:
                a[miss] = env.radiance(d[miss])
            sel = np.flatnonzero(hits.hit)
            if len(sel):
                surf = surface_at(ctx, o, d, hits, sel)
                tab, r = surf.lobes(ctx.materials)
                hit_albedo = tab.kd[r] + np.where(tab.spec_on[r, None], tab.f0[r], np.float32(0.0))
                hit_albedo = np.where(tab.delta[r, None], np.float32(1.0), hit_albedo) + tab.emission[r]
                a[sel] = hit_albedo
                nrm[sel] = surf.ns
            with np.errstate(invalid="ignore"):
                albedo[pix] += np.clip(np.nan_to_num(a, nan=0.0, posinf=1.0), 0.0, 1.0)
            normal[pix] += nrm
    if samples > 1:
        albedo /= samples
        normal /= samples
    return albedo.reshape(h, w, 3), normal.reshape(h, w, 3)


def denoise_view(ctx, camera, image, denoiser=None, aux=None, quality="balanced", **aux_options):
    """``(denoised image, aux)``: ``image`` of ``camera`` denoised with the first hit's albedo and normal.

    The still viewport's and F12's call. ``aux`` (albedo, normal) is reused when given (the same
    camera and scene); else :func:`first_hit_aux` makes it (``aux_options``: its ``samples``,
    ``filter_width``, ``filter_type``). Raises :class:`DenoiseError` when the library is missing
    or OIDN fails."""
    denoiser = denoiser or get_denoiser()
    if not denoiser.available:
        raise DenoiseError(denoiser.message)
    if aux is None:
        aux = first_hit_aux(ctx, camera, **aux_options)
    return denoiser.denoise(image, aux[0], aux[1], quality), aux


# the passes a denoised F12 / command-line render adds, as Cycles names them
NOISY_PASS, ALBEDO_PASS, NORMAL_PASS = "Noisy Image", "Denoising Albedo", "Denoising Normal"
AUX_SAMPLES_MAX = 16  # rays a pixel for a final render's aux images, at most (its pixel samples)


def denoise_render(ctx, camera, settings, combined, denoiser=None, cancel=None):
    """A final render's denoise (F12, ``render --denoise``): ``(combined, passes, problem)``.

    ``combined`` denoised with the first hit's albedo and normal, drawn with the render's pixel
    filter and (up to :data:`AUX_SAMPLES_MAX`) pixel samples; ``passes``: {"Noisy Image": the
    undenoised image, "Denoising Albedo", "Denoising Normal"}; ``problem``: None, or why the
    image stays undenoised in one line (the library is missing, OIDN failed), with ``passes``
    holding what was made. ``cancel()`` true: nothing is denoised (``problem`` None, no passes)."""
    denoiser = denoiser or get_denoiser()
    if not denoiser.available:
        return combined, {}, denoiser.message
    if cancel is not None and cancel():
        return combined, {}, None
    passes = {NOISY_PASS: combined}
    try:
        aux = first_hit_aux(ctx, camera, samples=min(max(int(settings.pixel_samples), 1), AUX_SAMPLES_MAX),
                            filter_width=settings.filter_width, filter_type=settings.filter_type, seed=settings.seed)
        passes[ALBEDO_PASS], passes[NORMAL_PASS] = aux
        if cancel is not None and cancel():
            return combined, {}, None
        out, _ = denoise_view(ctx, camera, combined, denoiser, aux=aux)
    except (DenoiseError, ValueError) as exc:
        return combined, passes, f"denoising failed ({exc}); the image is undenoised"
    return out, passes, None
