"""Python bindings of stdgen's C library (libstdgen.so, ABI 2).

    import stdgen
    with stdgen.Context() as ctx:
        job = ctx.submit_reference(grid=(32, 32, 48))
        while not job.poll().finished:
            ...                                  # a frame of your loop
        with job.take_result() as result:
            body = result.layer(0)
            body.positions                       # read-only numpy view, (vertex_count, 3) float32
            result.save_glb("character.glb")

The library is found through the ``STDGEN_LIBRARY`` environment variable (a path to libstdgen.so) or
next to this package. Declarations come from the shipped header (``stdgen.h`` beside this file) through
cffi in ABI mode: nothing is compiled at install time and no layout is written twice.

Every failing call raises :class:`StdgenError` carrying the status name and the library's message (which
names the offending value). Objects own their handles: ``close()`` releases one early, ``with`` closes
it, and a forgotten one is released when it is garbage collected. Layer arrays are zero-copy views into
the result's memory: they keep the result alive, so they stay valid after the :class:`Result` is closed or
deleted, and they are read-only.

A character from one picture: load the diffusion pipelines as :class:`DiffusionModel` objects and call
:meth:`Context.generate_from_picture`; :meth:`Result.picture_images` copies out its intermediate images.
Progress callbacks get their stage as a :class:`Stage`.
"""

from __future__ import annotations

import enum
import os
import threading
import weakref
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import cffi
import numpy as np

from ._cdef import cdef_source

__all__ = [
    "StdgenError",
    "Context",
    "Model",
    "DiffusionModel",
    "Stage",
    "PictureImages",
    "Job",
    "JobProgress",
    "Result",
    "Layer",
    "DeviceInfo",
    "devices",
    "set_log_callback",
    "version",
    "abi_version",
    "library_path",
]

_HERE = os.path.dirname(os.path.abspath(__file__))

ffi = cffi.FFI()
with open(os.path.join(_HERE, "stdgen.h"), encoding="utf-8") as _f:
    ffi.cdef(cdef_source(_f.read()))


def _find_library() -> str:
    env = os.environ.get("STDGEN_LIBRARY")
    if env:
        if not os.path.isfile(env):
            raise ImportError(f"stdgen: STDGEN_LIBRARY={env!r} is not a file")
        return env
    beside = os.path.join(_HERE, "libstdgen.so")
    if os.path.isfile(beside):
        return beside
    raise ImportError(
        f"stdgen: libstdgen.so not found: set STDGEN_LIBRARY to its path or put it at {beside!r}"
    )


library_path = _find_library()
lib = ffi.dlopen(library_path)
if lib.stdgen_abi_version() != lib.STDGEN_ABI_VERSION:
    raise ImportError(
        f"stdgen: {library_path} implements ABI {lib.stdgen_abi_version()}, "
        f"these bindings were written for ABI {lib.STDGEN_ABI_VERSION}"
    )


class StdgenError(Exception):
    """A failed stdgen call: ``status`` (the code), ``status_name`` ("STDGEN_STATUS_...") and ``message``."""

    def __init__(self, status: int, message: str, status_name: Optional[str] = None):
        self.status = int(status)
        self.status_name = status_name or _status_name(self.status)
        self.message = message
        super().__init__(f"{self.status_name}: {message}")


def _status_name(status: int) -> str:
    return ffi.string(lib.stdgen_status_string(status)).decode()


def _check(status: int, what: str) -> None:
    if status != lib.STDGEN_STATUS_OK:
        message = ffi.string(lib.stdgen_last_error_message()).decode(errors="replace")
        raise StdgenError(status, message or what)


def _invalid(message: str) -> StdgenError:
    """An argument refused on the Python side, reported as the library reports its own."""
    return StdgenError(lib.STDGEN_STATUS_INVALID_ARGUMENT, message)


def _new(ctype: str):
    """A zeroed struct with its struct_size set (the size this header declares)."""
    s = ffi.new(ctype + " *")
    s.struct_size = ffi.sizeof(ctype)
    return s


class Stage(enum.IntEnum):
    """The progress stages (``STDGEN_STAGE_*``), in the order they run: what a progress callback's
    ``stage`` and :attr:`JobProgress.stage` are (an ``int`` subclass, so ``stage == 4`` still holds;
    ``stage.name`` is "EXTRACT", ...). A stage this module does not know comes as a plain ``int``."""

    NETWORK = lib.STDGEN_STAGE_NETWORK
    PROPOSAL = lib.STDGEN_STAGE_PROPOSAL
    FIELD = lib.STDGEN_STAGE_FIELD
    EXTRACT = lib.STDGEN_STAGE_EXTRACT
    CANONICALIZE = lib.STDGEN_STAGE_CANONICALIZE
    MULTIVIEW = lib.STDGEN_STAGE_MULTIVIEW


def _stage(value: int):
    try:
        return Stage(int(value))
    except ValueError:
        return int(value)


def version() -> tuple:
    """The library's (major, minor, patch)."""
    v = lib.stdgen_version()
    return (v >> 22, (v >> 12) & 0x3FF, v & 0xFFF)


def abi_version() -> int:
    """The ABI version the loaded library implements."""
    return lib.stdgen_abi_version()


# The log callback must outlive its installation; one global, as in the C library.
_log_state = {"callback": None, "handle": None}
_log_lock = threading.Lock()


def set_log_callback(callback: Optional[Callable[[int, str], None]], max_level: int = 2) -> None:
    """Installs ``callback(level, message)`` for library messages at ``max_level`` (1 error .. 4 debug) or
    more severe; ``None`` removes it. It may be called from stdgen's job threads."""
    with _log_lock:
        if callback is None:
            _check(lib.stdgen_set_log_callback(ffi.NULL, ffi.NULL, 1), "stdgen_set_log_callback")
            _log_state.update(callback=None, handle=None)
            return

        @ffi.callback("stdgen_log_fn")
        def trampoline(_user, level, message):
            try:
                callback(int(level), ffi.string(message).decode(errors="replace"))
            except Exception:  # noqa: BLE001 - an exception may not unwind into C
                pass

        _check(lib.stdgen_set_log_callback(trampoline, ffi.NULL, max_level), "stdgen_set_log_callback")
        _log_state.update(callback=callback, handle=trampoline)


@dataclass(frozen=True)
class DeviceInfo:
    """One Vulkan device as ``stdgen_device_list`` reports it."""

    index: int
    name: str
    device_type: int
    usable: bool
    subgroup_size: int
    device_local_bytes: int
    max_storage_buffer_range: int


def devices() -> list:
    """The Vulkan devices stdgen sees."""
    count = ffi.new("uint32_t *")
    _check(lib.stdgen_device_list(ffi.NULL, 0, count), "stdgen_device_list")
    n = count[0]
    if n == 0:
        return []
    infos = ffi.new("stdgen_device_info[]", n)
    infos[0].struct_size = ffi.sizeof("stdgen_device_info")
    _check(lib.stdgen_device_list(infos, n, count), "stdgen_device_list")
    return [
        DeviceInfo(
            index=i.index,
            name=ffi.string(i.name).decode(errors="replace"),
            device_type=i.device_type,
            usable=bool(i.usable),
            subgroup_size=i.subgroup_size,
            device_local_bytes=i.device_local_bytes,
            max_storage_buffer_range=i.max_storage_buffer_range,
        )
        for i in infos[0 : min(n, count[0])]
    ]


class _Handle:
    """Owns one C handle and releases it exactly once: on ``release()`` or when garbage collected.

    Python objects that need the handle alive (a Result's arrays) hold this object, not the wrapper,
    so closing the wrapper only drops the wrapper's reference."""

    def __init__(self, ptr, destroy, keep=()):
        self.ptr = ptr
        # `keep`: objects the handle needs alive until it is released (e.g. the Context of a Result).
        self._finalizer = weakref.finalize(self, destroy, ptr, *keep)

    def release(self) -> None:
        self._finalizer()


def _destroy(fn):
    return lambda ptr, *_keep: fn(ptr)


class _Owner:
    """Common close() / context-manager behaviour."""

    _kind = "object"

    def __init__(self, handle: Optional[_Handle]):
        self._handle = handle

    @property
    def _ptr(self):
        if self._handle is None:
            raise ValueError(f"stdgen: this {self._kind} is closed")
        return self._handle.ptr

    @property
    def closed(self) -> bool:
        return self._handle is None

    # Jobs are destroyed on close (that cancels a running one); other handles are released once nothing
    # needs them: a Result's arrays keep its handle, Models, Jobs and Results keep their Context's.
    _release_on_close = False

    def close(self) -> None:
        """Releases this object's reference to its handle (idempotent); the handle itself is destroyed at
        once unless arrays or dependent objects still use it, and then when the last of them goes."""
        handle, self._handle = self._handle, None
        if handle is not None and self._release_on_close:
            handle.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __del__(self):
        # A forgotten object: its _Handle's finalizer destroys the C handle once nothing else holds it
        # (getattr: a constructor that raised left no handle).
        handle = getattr(self, "_handle", None)
        if handle is not None and self._release_on_close:
            handle.release()


def _grid(grid) -> tuple:
    if grid is None:
        return (0, 0, 0)
    try:
        gx, gy, gz = (int(g) for g in grid)
    except (TypeError, ValueError):
        raise _invalid(f"grid must be three non-negative integers (x, y, z), got {grid!r}") from None
    for name, g in (("x", gx), ("y", gy), ("z", gz)):
        if g < 0 or g > 0xFFFFFFFF:
            raise _invalid(f"grid {name} = {g} is out of range (0 .. 2^32-1)")
    return (gx, gy, gz)


_LAYER_BITS = {"whole": 1 << 0, "nohair": 1 << 1, "body": 1 << 2, "cloth": 1 << 3, "hair": 1 << 4}


def _layers(layers) -> int:
    if layers is None:
        return 0
    if isinstance(layers, int):
        if layers < 0 or layers > 0xFFFFFFFF:
            raise _invalid(f"layers = {layers} is out of range")
        return layers
    bits = 0
    for name in layers:
        if name not in _LAYER_BITS:
            raise _invalid(f"unknown layer {name!r} (expected one of {', '.join(_LAYER_BITS)})")
        bits |= _LAYER_BITS[name]
    return bits


class _Progress:
    """A Python progress callback as a C ``stdgen_progress_fn``: ``fn(stage, fraction)`` (``stage`` a
    :class:`Stage`) returning a true value cancels. An exception in it cancels too, and is raised by the
    call (or ``take_result``) in place of the CANCELLED error. Called on the job's thread for jobs (cffi takes the GIL for it)."""

    def __init__(self, fn):
        if not callable(fn):
            raise _invalid(f"progress = {fn!r} is not callable")
        self.fn = fn
        self.error = None
        self.c = ffi.callback("stdgen_progress_fn", self._call, error=1)

    def _call(self, _user, stage, fraction):
        try:
            return 1 if self.fn(_stage(stage), float(fraction)) else 0
        except BaseException as e:  # noqa: BLE001 - must not unwind into C; re-raised by the caller
            self.error = e
            return 1

    def raise_error(self):
        if self.error is not None:
            raise self.error


def _generate_desc(grid, layers, dense: bool, memory_budget: int, progress=None, texture_size: int = 0, lods=0):
    d = _new("stdgen_generate_desc")
    d.grid_x, d.grid_y, d.grid_z = _grid(grid)
    if isinstance(lods, int) and not isinstance(lods, bool):
        if lods < 0 or lods > lib.STDGEN_MAX_LODS:
            raise _invalid(f"lods = {lods} is not in 0..{lib.STDGEN_MAX_LODS}")
        d.lod_count = lods
    else:
        ratios = list(lods)
        if len(ratios) > lib.STDGEN_MAX_LODS:
            raise _invalid(f"lods: {len(ratios)} ratios, at most {lib.STDGEN_MAX_LODS}")
        d.lod_count = len(ratios)
        for i, r in enumerate(ratios):
            d.lod_ratios[i] = r
    d.layers = _layers(layers)
    if not isinstance(texture_size, int) or texture_size < 0 or texture_size > 0xFFFFFFFF:
        raise _invalid(f"texture_size = {texture_size!r} (expected 0 or a texel count)")
    d.texture_size = texture_size
    d.flags = lib.STDGEN_GENERATE_DENSE if dense else 0
    if memory_budget < 0:
        raise _invalid(f"memory_budget = {memory_budget} is negative")
    d.memory_budget = memory_budget
    prog = None
    if progress is not None:
        prog = _Progress(progress)
        d.progress = prog.c
    return d, prog


class Context(_Owner):
    """A Vulkan device and everything stdgen creates on it (``stdgen_context``)."""

    _kind = "Context"

    def __init__(self, device_index: int = -1, validation: bool = False):
        if not isinstance(device_index, int) or device_index < -1 or device_index > 0x7FFFFFFF:
            raise _invalid(f"device_index = {device_index!r} (expected -1 or a device index)")
        desc = _new("stdgen_context_desc")
        desc.abi_version = lib.STDGEN_ABI_VERSION
        desc.device_index = device_index
        desc.flags = lib.STDGEN_CONTEXT_VALIDATION if validation else 0
        out = ffi.new("stdgen_context **")
        _check(lib.stdgen_context_create(desc, out), "stdgen_context_create")
        super().__init__(_Handle(out[0], _destroy(lib.stdgen_context_destroy)))

    def generate_reference(self, grid=None, layers=None, dense=False, memory_budget=0, progress=None,
                           texture_size=0, lods=0) -> "Result":
        """Generates the built-in reference character, blocking this thread (the GIL is released).
        ``progress(stage, fraction)``, if given, is called between GPU submissions; a true return cancels.
        ``texture_size`` > 0 bakes textures of that size in a UV atlas per layer (and the face layers).
        ``lods``: extra levels of detail per layer, a count (1/2, 1/4, ... of LOD0's triangles) or a list
        of decreasing ratios (see :meth:`Result.lod`)."""
        desc, prog = _generate_desc(grid, layers, dense, memory_budget, progress, texture_size, lods)
        out = ffi.new("stdgen_result **")
        status = lib.stdgen_generate_reference(self._ptr, desc, out)
        if prog is not None:
            prog.raise_error()
        _check(status, "stdgen_generate_reference")
        return Result._adopt(out[0], self)

    def submit_reference(self, grid=None, layers=None, dense=False, memory_budget=0, progress=None) -> "Job":
        """Starts the reference character on a thread of stdgen's and returns its :class:`Job` at once
        (``progress`` as for :meth:`generate_reference`, called on the job's thread)."""
        desc, prog = _generate_desc(grid, layers, dense, memory_budget, progress)
        out = ffi.new("stdgen_job **")
        _check(lib.stdgen_job_submit_reference(self._ptr, desc, out), "stdgen_job_submit_reference")
        return Job(out[0], self, prog)

    def load_model(self, path, face_path=None) -> "Model":
        """Loads S-LRM weights (``stdgen convert``'s safetensors) onto this context's device."""
        return Model(self, path, face_path)

    def generate_from_images(self, model: "Model", views: Sequence, grid=None, layers=None, dense=False,
                             memory_budget=0, progress=None) -> "Result":
        """Generates from six views (numpy uint8 arrays, H x W x 3 or 4), blocking this thread."""
        images, keep = _images(views)
        desc, prog = _generate_desc(grid, layers, dense, memory_budget, progress)
        out = ffi.new("stdgen_result **")
        status = lib.stdgen_generate_from_images(self._ptr, model._ptr, images, len(keep), desc, out)
        if prog is not None:
            prog.raise_error()
        _check(status, "stdgen_generate_from_images")
        return Result._adopt(out[0], self)

    def submit_images(self, model: "Model", views: Sequence, grid=None, layers=None, dense=False,
                      memory_budget=0, progress=None) -> "Job":
        """Starts a generation from six views as a :class:`Job` (the pixels are copied before it returns)."""
        images, keep = _images(views)
        desc, prog = _generate_desc(grid, layers, dense, memory_budget, progress)
        out = ffi.new("stdgen_job **")
        _check(
            lib.stdgen_job_submit_images(self._ptr, model._ptr, images, len(keep), desc, out),
            "stdgen_job_submit_images",
        )
        return Job(out[0], self, prog)

    def load_diffusion(self, path, kind: str, precision: str = "stored") -> "DiffusionModel":
        """Loads a diffusion pipeline folder (``stdgen convert --stage ...``'s output) onto this context's
        device: see :class:`DiffusionModel`."""
        return DiffusionModel(self, path, kind, precision)

    def generate_from_picture(self, model: "Model", multiview: "DiffusionModel", picture,
                              canonicalize: Optional["DiffusionModel"] = None, steps=0,
                              canonicalize_guidance=0.0, multiview_guidance=0.0, seed=0,
                              canonicalize_size=None, multiview_size=None, grid=None, layers=None,
                              dense=False, memory_budget=0, progress=None, texture_size=0,
                              lods=0) -> "Result":
        """Generates a layered character from one picture (a numpy uint8 array, H x W x 4 with alpha as
        the matte, or H x W x 3), blocking this thread (the GIL is released): canonicalization to an
        A-pose image with ``canonicalize`` (None when the picture already is an A-pose front image), six
        normal and six colour views with ``multiview``, then ``model`` (the S-LRM) as
        :meth:`generate_from_images` does. The result keeps the intermediate images
        (:meth:`Result.picture_images`).

        Sampler settings (0 or None: the released ones): ``steps`` denoising steps of both pipelines
        (40; at most 1000), ``canonicalize_guidance`` (5), ``multiview_guidance`` (3), ``seed`` of the
        noise (the same seed gives the same character on the same device), ``canonicalize_size`` and
        ``multiview_size`` as (height, width), multiples of 64 (1024 x 640 and 1024 x 576).
        ``progress(stage, fraction)`` reports :attr:`Stage.CANONICALIZE` and :attr:`Stage.MULTIVIEW` after
        every denoising step, then the network and extraction stages; a true return cancels (between
        steps) and the call raises ``STDGEN_STATUS_CANCELLED``. The other options as for
        :meth:`generate_reference`."""
        args, prog = _picture_args(model, multiview, picture, canonicalize, steps, canonicalize_guidance,
                                   multiview_guidance, seed, canonicalize_size, multiview_size, grid, layers,
                                   dense, memory_budget, progress, texture_size, lods)
        out = ffi.new("stdgen_result **")
        status = lib.stdgen_generate_from_picture(self._ptr, *args[:-1], out)
        del args  # the pixels were read by the call
        if prog is not None:
            prog.raise_error()
        _check(status, "stdgen_generate_from_picture")
        return Result._adopt(out[0], self)

    def submit_picture(self, model: "Model", multiview: "DiffusionModel", picture,
                       canonicalize: Optional["DiffusionModel"] = None, steps=0, canonicalize_guidance=0.0,
                       multiview_guidance=0.0, seed=0, canonicalize_size=None, multiview_size=None, grid=None,
                       layers=None, dense=False, memory_budget=0, progress=None, texture_size=0,
                       lods=0) -> "Job":
        """Starts :meth:`generate_from_picture` as a :class:`Job` and returns at once: every argument is
        checked now and the picture is copied. :meth:`Job.poll` reports the denoising steps as
        :attr:`Stage.CANONICALIZE` and :attr:`Stage.MULTIVIEW`, :meth:`Job.cancel` stops between steps,
        and the result of :meth:`Job.take_result` keeps the intermediate images."""
        args, prog = _picture_args(model, multiview, picture, canonicalize, steps, canonicalize_guidance,
                                   multiview_guidance, seed, canonicalize_size, multiview_size, grid, layers,
                                   dense, memory_budget, progress, texture_size, lods)
        out = ffi.new("stdgen_job **")
        _check(lib.stdgen_job_submit_picture(self._ptr, *args[:-1], out), "stdgen_job_submit_picture")
        return Job(out[0], self, prog)


def _picture_args(model, multiview, picture, canonicalize, steps, canonicalize_guidance, multiview_guidance,
                  seed, canonicalize_size, multiview_size, grid, layers, dense, memory_budget, progress,
                  texture_size, lods):
    """The checked arguments of ``stdgen_generate_from_picture`` after the context and before the out
    pointer, then the picture's pixels (keep them until the call returns), and the progress wrapper."""
    if not isinstance(model, Model):
        raise _invalid(f"model = {model!r} is not a stdgen.Model")
    if not isinstance(multiview, DiffusionModel):
        raise _invalid(f"multiview = {multiview!r} is not a stdgen.DiffusionModel")
    if canonicalize is not None and not isinstance(canonicalize, DiffusionModel):
        raise _invalid(f"canonicalize = {canonicalize!r} is not a stdgen.DiffusionModel or None")
    image = _new("stdgen_image")
    keep = _fill_image(image, picture, "picture")
    pdesc = _picture_desc(steps, canonicalize_guidance, multiview_guidance, seed, canonicalize_size,
                          multiview_size)
    desc, prog = _generate_desc(grid, layers, dense, memory_budget, progress, texture_size, lods)
    canon = canonicalize._ptr if canonicalize is not None else ffi.NULL
    return (model._ptr, canon, multiview._ptr, image, pdesc, desc, keep), prog


def _fill_image(img, v, what: str):
    """Points the ``stdgen_image`` ``img`` at the pixels of ``v`` (a uint8 (height, width, 3 or 4) array);
    returns the contiguous array, which must outlive the call."""
    a = np.ascontiguousarray(v)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] not in (3, 4):
        raise _invalid(
            f"{what} must be a uint8 array of shape (height, width, 3 or 4), "
            f"got dtype {a.dtype} shape {a.shape}"
        )
    img.struct_size = ffi.sizeof("stdgen_image")
    img.format = lib.STDGEN_PIXEL_RGBA8 if a.shape[2] == 4 else lib.STDGEN_PIXEL_RGB8
    img.pixels = ffi.cast("const uint8_t *", ffi.from_buffer(a))
    img.height, img.width = a.shape[0], a.shape[1]
    img.row_stride = a.shape[1] * a.shape[2]
    return a


def _images(views: Sequence):
    views = list(views)
    images = ffi.new("stdgen_image[]", max(len(views), 1))
    # The arrays must live until the call returns: keep them with the cdata.
    keep = [_fill_image(images[i], v, f"views[{i}]") for i, v in enumerate(views)]
    return images, keep


class Model(_Owner):
    """Loaded S-LRM weights on a context's device (``stdgen_model``). Keeps its Context alive."""

    _kind = "Model"

    def __init__(self, context: Context, path, face_path=None):
        desc = _new("stdgen_model_desc")
        cpath = ffi.new("char[]", os.fsencode(path))
        cface = ffi.new("char[]", os.fsencode(face_path)) if face_path is not None else ffi.NULL
        desc.path = cpath
        desc.face_path = cface
        out = ffi.new("stdgen_model **")
        _check(lib.stdgen_model_load(context._ptr, desc, out), "stdgen_model_load")
        self.context = context
        super().__init__(_Handle(out[0], _destroy(lib.stdgen_model_destroy), keep=(context._handle,)))


_DIFFUSION_KINDS = {"multiview": lib.STDGEN_DIFFUSION_MULTIVIEW, "canonicalize": lib.STDGEN_DIFFUSION_CANONICALIZE}
_PRECISIONS = {"stored": 0, "float16": lib.STDGEN_DIFFUSION_HALF, "float32": lib.STDGEN_DIFFUSION_FLOAT32}


class DiffusionModel(_Owner):
    """A diffusion pipeline loaded on a context's device (``stdgen_diffusion``): ``kind`` "multiview"
    (A-pose image -> six normal and six colour views) or "canonicalize" (a picture in any pose -> an
    A-pose image), from the pipeline folder ``stdgen convert --stage multiview|canonicalize`` writes;
    every component's keys and shapes are checked. ``precision`` picks how the conv and Linear weights are
    stored on the device: "stored" (as the folder stores them: float16 for full-size conversions),
    "float16" (``STDGEN_DIFFUSION_HALF``: half the device memory) or "float32"
    (``STDGEN_DIFFUSION_FLOAT32``); the sums are float32 either way. Keeps its Context
    alive; may be shared between threads."""

    _kind = "DiffusionModel"

    def __init__(self, context: Context, path, kind: str, precision: str = "stored"):
        code = _choice("kind", kind, _DIFFUSION_KINDS)
        flags = _choice("precision", precision, _PRECISIONS)
        desc = _new("stdgen_diffusion_desc")
        desc.kind = code
        cpath = ffi.new("char[]", os.fsencode(path))
        desc.path = cpath
        desc.flags = flags
        out = ffi.new("stdgen_diffusion **")
        _check(lib.stdgen_diffusion_load(context._ptr, desc, out), "stdgen_diffusion_load")
        self.context = context
        self.kind = kind
        self.precision = precision
        super().__init__(_Handle(out[0], _destroy(lib.stdgen_diffusion_destroy), keep=(context._handle,)))


def _size(name: str, size) -> tuple:
    if size is None:
        return (0, 0)
    try:
        h, w = (int(v) for v in size)
    except (TypeError, ValueError):
        raise _invalid(f"{name} must be (height, width), got {size!r}") from None
    for v in (h, w):
        if v < 0 or v > 0xFFFFFFFF:
            raise _invalid(f"{name} = {size!r} is out of range (0 .. 2^32-1)")
    return (h, w)


def _picture_desc(steps, canonicalize_guidance, multiview_guidance, seed, canonicalize_size, multiview_size):
    d = _new("stdgen_picture_desc")
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 0 or steps > 0xFFFFFFFF:
        raise _invalid(f"steps = {steps!r} (expected 0 for the released count, or a step count)")
    d.steps = steps
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0 or seed > 0xFFFFFFFFFFFFFFFF:
        raise _invalid(f"seed = {seed!r} (expected an integer 0 .. 2^64-1)")
    d.seed = seed
    for name, g in (("canonicalize_guidance", canonicalize_guidance), ("multiview_guidance", multiview_guidance)):
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not np.isfinite(g):
            raise _invalid(f"{name} = {g!r} (expected a finite number; 0 for the released one)")
    d.canonicalize_guidance = canonicalize_guidance
    d.multiview_guidance = multiview_guidance
    d.canonicalize_height, d.canonicalize_width = _size("canonicalize_size", canonicalize_size)
    d.multiview_height, d.multiview_width = _size("multiview_size", multiview_size)
    return d


_STATES = {1: "queued", 2: "running", 3: "done", 4: "failed", 5: "cancelled"}


@dataclass(frozen=True)
class JobProgress:
    """What ``stdgen_job_poll`` reports: ``state`` ("queued", "running", "done", "failed", "cancelled"),
    ``stage`` (a :class:`Stage`, 0 before the first report), ``fraction`` of it and the final
    ``status`` (0 unless failed or cancelled)."""

    state: str
    stage: int
    fraction: float
    status: int

    @property
    def finished(self) -> bool:
        return self.state in ("done", "failed", "cancelled")


class Job(_Owner):
    """A generation running on a thread of stdgen's (``stdgen_job``). Closing a running job cancels it;
    without a progress callback it returns at once (``stdgen_job_release``: the job's thread ends by
    itself), with one it waits for the job's next progress point (``stdgen_job_destroy``), since the
    callback must outlive the job's thread."""

    _kind = "Job"
    _release_on_close = True

    def __init__(self, ptr, context: Context, progress: Optional[_Progress] = None):
        self.context = context
        self._progress = progress
        # The C callback must outlive the job's thread: the handle keeps it until stdgen_job_destroy.
        free = lib.stdgen_job_destroy if progress is not None else lib.stdgen_job_release
        super().__init__(_Handle(ptr, _destroy(free), keep=(context._handle, progress)))

    def poll(self) -> JobProgress:
        """The job's state now; never blocks on the work."""
        p = _new("stdgen_job_progress")
        _check(lib.stdgen_job_poll(self._ptr, p), "stdgen_job_poll")
        return JobProgress(_STATES.get(p.state, f"unknown state {p.state}"), _stage(p.stage), p.fraction, p.status)

    def wait(self, timeout_ms: Optional[int] = None) -> bool:
        """Blocks until the job has finished (True) or ``timeout_ms`` passed (False); None = no limit."""
        if timeout_ms is None:
            t = lib.STDGEN_WAIT_FOREVER
        elif isinstance(timeout_ms, int) and 0 <= timeout_ms < lib.STDGEN_WAIT_FOREVER:
            t = timeout_ms
        else:
            raise _invalid(f"timeout_ms = {timeout_ms!r} (expected None or 0 .. 2^32-2 milliseconds)")
        status = lib.stdgen_job_wait(self._ptr, t)
        if status == lib.STDGEN_STATUS_TIMEOUT:
            return False
        _check(status, "stdgen_job_wait")
        return True

    def cancel(self) -> None:
        """Asks the job to stop at its next progress point; returns at once."""
        _check(lib.stdgen_job_cancel(self._ptr), "stdgen_job_cancel")

    def take_result(self) -> "Result":
        """The result of a done job (once). Raises StdgenError with the job's status if it failed or was
        cancelled, and ``STDGEN_STATUS_NOT_READY`` while it runs or once the result was taken."""
        out = ffi.new("stdgen_result **")
        status = lib.stdgen_job_take_result(self._ptr, out)
        if self._progress is not None and status != lib.STDGEN_STATUS_OK:
            self._progress.raise_error()
        _check(status, "stdgen_job_take_result")
        return Result._adopt(out[0], self.context)


_FRAMES = {"gltf": 0, "godot": 0, "unreal": 1}
_WINDINGS = {"ccw": 0, "cw": 1}
_INDEX_FORMATS = {"u32": 0, "u16": 1, "auto": 2}
_COLOR_FORMATS = {"f32": 0, "unorm8": 1}
_UV_FORMATS = {"f32": 0, "f16": 1}


def _choice(name: str, value, table: dict) -> int:
    if value not in table:
        raise _invalid(f"{name} = {value!r} (expected one of {', '.join(map(repr, table))})")
    return table[value]


class _ArrayOwner:
    """The base object of a layer's numpy arrays: exposes one buffer read-only and holds the result's
    handle so the memory outlives every other reference to the Result."""

    def __init__(self, handle: _Handle, address: int, shape: tuple, typestr: str):
        self._handle = handle
        self.__array_interface__ = {
            "data": (address, True),  # read-only
            "shape": shape,
            "typestr": typestr,
            "version": 3,
        }


class Layer:
    """One layer of a result: ``name``, ``semantic`` (``STDGEN_LAYER_*`` bit), counts, bounds and the
    zero-copy read-only arrays ``positions`` (n, 3), ``normals`` (n, 3), ``colors`` (n, 4) float32,
    ``indices`` (triangles, 3) uint32 and ``uvs`` (n, 2) float32 or None."""

    def __init__(self, handle: _Handle, index: int, view):
        self.index = index
        self.name = ffi.string(view.name).decode()
        self.semantic = view.semantic
        self.vertex_count = view.vertex_count
        self.index_count = view.index_count
        self.empty = bool(view.empty)
        self.bounds_min = tuple(view.bounds_min)
        self.bounds_max = tuple(view.bounds_max)
        n = view.vertex_count
        self.positions = _array(handle, view.positions, (n, 3), "<f4")
        self.normals = _array(handle, view.normals, (n, 3), "<f4")
        self.colors = _array(handle, view.colors, (n, 4), "<f4")
        self.indices = _array(handle, view.indices, (view.index_count // 3, 3), "<u4")
        self.uvs = _array(handle, view.uvs, (n, 2), "<f4") if view.has_uvs else None

    @property
    def triangle_count(self) -> int:
        return self.index_count // 3

    def __repr__(self) -> str:
        return f"<stdgen.Layer {self.name!r}: {self.vertex_count} vertices, {self.triangle_count} triangles>"


def _array(handle: _Handle, ptr, shape: tuple, typestr: str) -> np.ndarray:
    count = shape[0] * shape[1]
    if count == 0:
        a = np.empty(shape, dtype=np.dtype(typestr))
        a.flags.writeable = False
        return a
    if ptr == ffi.NULL:
        raise StdgenError(lib.STDGEN_STATUS_INTERNAL, f"layer view has a NULL array for {count} elements")
    address = int(ffi.cast("uintptr_t", ptr))
    return np.asarray(_ArrayOwner(handle, address, shape, typestr))


class Texture:
    """One texture of a result (``stdgen_result_texture``): ``kind`` (``TEXTURE_*``), ``layer``, ``width``,
    ``height``, ``color_space`` (``lib.STDGEN_COLOR_SPACE_*``) and ``pixels``, a zero-copy read-only uint8
    array of shape (height, width, 4) for RGBA8 or (height, width) for R8 (the eye-opening mask)."""

    def __init__(self, handle: _Handle, view):
        self.kind = view.kind
        self.layer = view.layer
        self.width = view.width
        self.height = view.height
        self.color_space = view.color_space
        channels = 4 if view.format == lib.STDGEN_TEXTURE_FORMAT_RGBA8 else 1
        if view.row_stride != channels * view.width:
            raise StdgenError(lib.STDGEN_STATUS_INTERNAL, f"texture row stride {view.row_stride} for width {view.width}")
        shape = (view.height, view.width, 4) if channels == 4 else (view.height, view.width)
        self.pixels = _array(handle, view.pixels, shape, "|u1")


TEXTURE_BASE_COLOR = 1
TEXTURE_NORMAL = 2
TEXTURE_IRIS = 3
TEXTURE_BROW_LASH = 4
TEXTURE_EYE_MASK = 5


class FaceInput:
    """What the face decomposition worked from (``stdgen_result_face_input``): ``crop`` (height, width, 4)
    RGBA8 sRGB and ``classes`` (height, width) uint8, zero-copy and read-only; ``crop_x``, ``crop_y`` and
    ``texture_size`` (body texels); ``crop_to_uv`` (2, 3) float32: ``uv = M @ (x, y, 1)`` for continuous
    crop pixel coordinates (pixel centres at ``i + 0.5``); ``eyes_found``."""

    def __init__(self, handle: _Handle, view):
        self.width = view.width
        self.height = view.height
        self.crop_x = view.crop_x
        self.crop_y = view.crop_y
        self.texture_size = view.texture_size
        self.eyes_found = bool(view.eyes_found)
        self.crop_to_uv = np.array(list(view.crop_to_uv), dtype=np.float32).reshape(2, 3)
        self.crop = _array(handle, view.crop, (view.height, view.width, 4), "|u1")
        self.classes = _array(handle, view.classes, (view.height, view.width), "|u1")


def _layer_image(name: str, a):
    a = np.asarray(a)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 4:
        raise _invalid(f"face layer {name}: expected a (height, width, 4) uint8 array, got {a.dtype} {a.shape}")
    a = np.ascontiguousarray(a)
    img = _new("stdgen_image")
    img.format = lib.STDGEN_PIXEL_RGBA8
    img.width, img.height = a.shape[1], a.shape[0]
    img.row_stride = a.strides[0]
    buf = ffi.from_buffer(a)
    img.pixels = ffi.cast("const uint8_t *", buf)
    return img, (a, buf)


_PICTURE_IMAGES = {"apose": lib.STDGEN_PICTURE_APOSE, "normal": lib.STDGEN_PICTURE_NORMAL,
                   "color": lib.STDGEN_PICTURE_COLOR}
# The generated views of the multi-view pipeline (the StdGEN cameras: azimuth 0, 45, 90, 180, 270, 315).
_PICTURE_VIEWS = 6


@dataclass(frozen=True)
class PictureImages:
    """The intermediate images of a generation from a picture (:meth:`Result.picture_images`), each a new
    (height, width, 4) uint8 RGBA array (opaque): ``apose`` (the canonicalized A-pose image; without a
    canonicalization pipeline, the picture composited on white at its own size), ``normals`` and
    ``colors`` (six views each, camera order: azimuth 0 = front, 45, 90, 180, 270, 315)."""

    apose: np.ndarray
    normals: list
    colors: list


class Result(_Owner):
    """A generated layered character (``stdgen_result``). Keeps its Context alive."""

    _kind = "Result"

    def __init__(self):
        raise TypeError("stdgen.Result objects come from Context.generate_reference or Job.take_result")

    @classmethod
    def _adopt(cls, ptr, context: Context) -> "Result":
        self = object.__new__(cls)
        self.context = context
        _Owner.__init__(self, _Handle(ptr, _destroy(lib.stdgen_result_destroy), keep=(context._handle,)))
        return self

    def __len__(self) -> int:
        count = ffi.new("uint32_t *")
        _check(lib.stdgen_result_layer_count(self._ptr, count), "stdgen_result_layer_count")
        return count[0]

    @property
    def layer_count(self) -> int:
        return len(self)

    def layer(self, index) -> Layer:
        """Layer ``index`` (an int, or a layer name such as "body")."""
        if isinstance(index, str):
            for layer in self.layers():
                if layer.name == index:
                    return layer
            names = [layer.name for layer in self.layers()]
            raise _invalid(f"no layer named {index!r} in this result (it has {names})")
        if not isinstance(index, int) or index < 0 or index > 0xFFFFFFFF:
            raise _invalid(f"layer index {index!r} is not a non-negative integer")
        view = _new("stdgen_layer_view")
        _check(lib.stdgen_result_layer(self._ptr, index, view), "stdgen_result_layer")
        return Layer(self._handle, index, view)

    def layers(self) -> list:
        return [self.layer(i) for i in range(len(self))]

    @property
    def texture_count(self) -> int:
        count = ffi.new("uint32_t *")
        _check(lib.stdgen_result_texture_count(self._ptr, count), "stdgen_result_texture_count")
        return count[0]

    def texture(self, index: int) -> Texture:
        """Texture ``index`` (0 .. texture_count - 1)."""
        if not isinstance(index, int) or index < 0 or index > 0xFFFFFFFF:
            raise _invalid(f"texture index {index!r} is not a non-negative integer")
        view = _new("stdgen_texture_view")
        _check(lib.stdgen_result_texture(self._ptr, index, view), "stdgen_result_texture")
        return Texture(self._handle, view)

    def textures(self) -> list:
        return [self.texture(i) for i in range(self.texture_count)]

    def face_input(self) -> FaceInput:
        """The face crop, its class map and the crop-to-UV transform, for an external face model."""
        view = _new("stdgen_face_input")
        _check(lib.stdgen_result_face_input(self._ptr, view), "stdgen_result_face_input")
        return FaceInput(self._handle, view)

    def set_face_layers(self, brow_lash, base_skin, iris) -> None:
        """Replaces the face layers with an external model's (StdGEN++'s frame order; each a
        (height, width, 4) uint8 RGBA array of the face input's size) and recomputes eye masks, irises and
        the gaze contract. Arrays and textures taken before stay valid and unchanged; on error nothing
        changes."""
        images = [_layer_image(n, a) for n, a in (("brow_lash", brow_lash), ("base_skin", base_skin), ("iris", iris))]
        desc = _new("stdgen_face_layers_desc")
        desc.brow_lash, desc.base_skin, desc.iris = (img for img, _ in images)
        _check(lib.stdgen_result_set_face_layers(self._ptr, desc), "stdgen_result_set_face_layers")

    def picture_image(self, which: str, index: int = 0) -> np.ndarray:
        """One intermediate image of a generation from a picture (``stdgen_result_picture_image``), copied
        out as a new (height, width, 4) uint8 RGBA array: ``which`` "apose" (index 0), "normal" or
        "color" (index 0..5, camera order). A result not made by :meth:`Context.generate_from_picture`
        has none (``STDGEN_STATUS_INVALID_ARGUMENT``)."""
        code = _choice("which", which, _PICTURE_IMAGES)
        if not isinstance(index, int) or isinstance(index, bool) or index < 0 or index > 0xFFFFFFFF:
            raise _invalid(f"picture image index {index!r} is not a non-negative integer")
        view = _new("stdgen_image")
        _check(lib.stdgen_result_picture_image(self._ptr, code, index, view), "stdgen_result_picture_image")
        if view.format != lib.STDGEN_PIXEL_RGBA8 or view.row_stride < 4 * view.width:
            raise StdgenError(lib.STDGEN_STATUS_INTERNAL,
                              f"picture image format {view.format}, row stride {view.row_stride} for width {view.width}")
        h, w, stride = view.height, view.width, view.row_stride
        if h == 0 or w == 0:
            return np.zeros((h, w, 4), dtype=np.uint8)
        rows = np.frombuffer(ffi.buffer(view.pixels, stride * h), dtype=np.uint8).reshape(h, stride)
        return rows[:, : 4 * w].reshape(h, w, 4).copy()

    def picture_images(self) -> "PictureImages":
        """All intermediate images of a generation from a picture, copied out: the A-pose image and the six
        normal and six colour views (see :meth:`picture_image`)."""
        return PictureImages(
            apose=self.picture_image("apose"),
            normals=[self.picture_image("normal", i) for i in range(_PICTURE_VIEWS)],
            colors=[self.picture_image("color", i) for i in range(_PICTURE_VIEWS)],
        )

    def save_glb(self, path) -> None:
        """Writes the result as GLB (one named node/mesh per non-empty layer); atomic."""
        cpath = ffi.new("char[]", os.fsencode(path))
        _check(lib.stdgen_result_save_glb(self._ptr, cpath), "stdgen_result_save_glb")

    def lod_count(self, index: int) -> int:
        """Number of levels of detail of layer ``index``: 1 (the layer itself) plus the extra levels."""
        if not isinstance(index, int) or index < 0 or index > 0xFFFFFFFF:
            raise _invalid(f"layer index {index!r} is not a non-negative integer")
        count = ffi.new("uint32_t *")
        _check(lib.stdgen_result_lod_count(self._ptr, index, count), "stdgen_result_lod_count")
        return count[0]

    def lod(self, index: int, lod: int) -> dict:
        """Level ``lod`` of layer ``index`` (``stdgen_result_layer_lod``): ``indices`` (a copy, flat
        uint32 into the layer's vertices), ``triangle_count``, ``error`` (metres), ``screen_coverage`` and
        ``ratio``. Level 0 is the layer's own triangles."""
        if not isinstance(index, int) or index < 0 or index > 0xFFFFFFFF:
            raise _invalid(f"layer index {index!r} is not a non-negative integer")
        if not isinstance(lod, int) or lod < 0 or lod > 0xFFFFFFFF:
            raise _invalid(f"lod {lod!r} is not a non-negative integer")
        view = _new("stdgen_lod_view")
        _check(lib.stdgen_result_layer_lod(self._ptr, index, lod, view), "stdgen_result_layer_lod")
        n = view.index_count
        indices = np.frombuffer(ffi.buffer(view.indices, 4 * n), dtype=np.uint32).copy() if n else \
            np.zeros(0, dtype=np.uint32)
        return {
            "indices": indices,
            "triangle_count": view.triangle_count,
            "error": view.error,
            "screen_coverage": view.screen_coverage,
            "ratio": view.ratio,
        }

    def copy_layer(self, index: int, frame="gltf", winding="ccw", index_format="u32", color_format="f32",
                   uv_format="f32", attributes=("positions", "normals", "colors", "uvs", "indices"),
                   lod=0) -> dict:
        """Copies layer ``index`` into new (owned, writable) numpy arrays through
        ``stdgen_result_layer_copy``, in the frame ("gltf", "godot", "unreal"), winding ("ccw", "cw")
        and formats asked for. Returns a dict of the ``attributes`` copied ("uvs" only when the layer has
        them); indices are flat, uint16 or uint32 as the index format gives, of level of detail ``lod``
        (0: the layer's own; the vertices are the same for every level)."""
        if not isinstance(index, int) or index < 0 or index > 0xFFFFFFFF:
            raise _invalid(f"layer index {index!r} is not a non-negative integer")
        if not isinstance(lod, int) or lod < 0 or lod > 0xFFFFFFFF:
            raise _invalid(f"lod {lod!r} is not a non-negative integer")
        known = ("positions", "normals", "colors", "uvs", "indices")
        for a in attributes:
            if a not in known:
                raise _invalid(f"unknown attribute {a!r} (expected some of {', '.join(known)})")
        desc = _new("stdgen_copy_desc")
        desc.lod = lod
        desc.frame = _choice("frame", frame, _FRAMES)
        desc.winding = _choice("winding", winding, _WINDINGS)
        desc.index_format = _choice("index_format", index_format, _INDEX_FORMATS)
        desc.color_format = _choice("color_format", color_format, _COLOR_FORMATS)
        desc.uv_format = _choice("uv_format", uv_format, _UV_FORMATS)
        sizes = _new("stdgen_copy_sizes")
        _check(lib.stdgen_result_layer_copy_bounds(self._ptr, index, desc, sizes), "stdgen_result_layer_copy_bounds")
        n = sizes.vertex_count
        wanted = {
            "positions": (np.float32, (n, 3)),
            "normals": (np.float32, (n, 3)),
            "colors": (np.float32, (n, 4)) if color_format == "f32" else (np.uint8, (n, 4)),
            "uvs": (np.float32, (n, 2)) if uv_format == "f32" else (np.float16, (n, 2)),
            "indices": (np.uint16 if sizes.index_size == 2 else np.uint32, (sizes.index_count,)),
        }
        out = {}
        for name in attributes:
            if name == "uvs" and not sizes.has_uvs:
                continue
            dtype, shape = wanted[name]
            a = np.zeros(shape, dtype=dtype)
            buf = getattr(desc, name)
            if a.size:
                buf.data = ffi.from_buffer(a)
            buf.size = a.nbytes
            out[name] = a
        _check(lib.stdgen_result_layer_copy(self._ptr, index, desc), "stdgen_result_layer_copy")
        return out
