"""The compiled kernels, loaded as machine code without importing numba.

numba compiles (:mod:`lcfact.kernels.build`, in a child process, once per install, CPU and
version) each kernel of the ``numba_*`` modules into a C function over a range of its loop,
``f(start, stop, <each array: its data pointer and shape>, <each scalar>)``, and the object
code is kept in the per-user cache folder. A run loads it into an LLVM execution engine
through llvmlite's C library (the LLVM that numba compiles with; 20 ms, where importing
numba and building its registries takes 0.66 s) and calls it through ctypes, which releases
the GIL: a kernel's range runs in chunks on all cores.

A kernel module marks its functions with :func:`helper` (called from kernels: compiled
with them) and :func:`kernel` (called from Python with numpy arrays: ``k(n, *args)`` runs
``range(n)``); it imports neither numba nor llvmlite.
"""

from __future__ import annotations

import ctypes
import functools
import json
import os
import re
import sys
import threading
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from lcfact.geometry.linalg import on_threads, workers
from lcfact.progress import note

PACKAGE = Path(__file__).resolve().parents[1]
"""The lcfact package this module belongs to (its folder)."""
KERNEL_MODULES = (
    "lcfact.kernels.numba_angles",
    "lcfact.kernels.numba_camera_models",
    "lcfact.kernels.numba_colmap_records",
    "lcfact.kernels.numba_decimals",
    "lcfact.kernels.numba_factorize",
    "lcfact.kernels.numba_symmedian",
)
"""The modules whose :func:`kernel` functions are compiled (all at once, by the build)."""

MIN_CHUNK = 4096
"""Fewest loop iterations a thread is given (unless the kernel says otherwise, ``grain``):
below twice this, a kernel runs in the calling thread."""

STUBS = ("NRT_Free", "NRT_MemInfo_call_dtor", "numba_do_raise", "numba_gil_ensure",
         "numba_gil_release", "numba_runtime_build_excinfo_struct", "numba_unpickle")
"""numba runtime functions the object code names but never calls: arrays made from
pointers own no memory (``NRT_*`` run only for arrays that do), and the kernels raise no
exception (numpy's error model, no bounds checks: the rest handle a raised one). They are
bound to ``abort`` (unless numba, loaded in the same process, has bound its own), so a call
that should not happen stops the process instead of running on."""
ALIASES = {"numba_ldexp": "ldexp"}
"""numba's C helpers the kernels call, and the C library function each one is."""

_SCALARS = {"i8": ctypes.c_int64, "f8": ctypes.c_double, "b1": ctypes.c_int64}
"""Scalar argument codes -> ctypes type (a flag travels as int64)."""
_DTYPES: dict[str, np.dtype[Any]] = {
    code: np.dtype(t) for code, t in [("f8", np.float64), ("i8", np.int64), ("i4", np.int32),
                                      ("u8", np.uint64), ("u4", np.uint32), ("u1", np.uint8),
                                      ("b1", np.bool_)]}
"""Array element codes -> dtype."""
_ARG = re.compile(r"^(?P<code>[a-z][0-9])(?P<dims>\[[:,]*\])?(?P<out>!)?$")


class Arg(NamedTuple):
    """One argument of a kernel: an array (``ndim`` > 0) or a scalar of element ``code``;
    ``out``: an array the kernel writes, passed as it is (C-ordered, of its dtype)."""

    code: str
    ndim: int
    out: bool


def parse_spec(spec: str) -> tuple[Arg, ...]:
    """A kernel's arguments after ``start, stop``, from e.g. ``"i8[:] f8[:,:] f8 f8[:]!"``:
    element code (``f8 i8 i4 u8 u4 u1 b1``), ``[:]``/``[:,:]`` for an array of that many
    dimensions, ``!`` for one the kernel writes."""
    args = []
    for word in spec.split():
        m = _ARG.match(word)
        if m is None or m["code"] not in _DTYPES:
            raise ValueError(f"kernel argument {word!r}: expected e.g. f8, i8[:], f8[:,:]!")
        ndim = m["dims"].count(":") if m["dims"] else 0
        if ndim == 0 and (m["out"] or m["code"] not in _SCALARS):
            raise ValueError(f"kernel argument {word!r}: a scalar is f8, i8 or b1")
        args.append(Arg(m["code"], ndim, bool(m["out"])))
    return tuple(args)


class Helper:
    """A function that kernels call, compiled with them (numba's ``njit``; ``inline``:
    ``inline="always"``). Not callable from Python."""

    def __init__(self, func: Callable[..., Any], inline: bool) -> None:
        self.py_func, self.inline = func, inline
        functools.update_wrapper(self, func)

    def __call__(self, *args: Any) -> Any:
        raise TypeError(f"{self.py_func.__qualname__} runs compiled only, inside a kernel")


def helper(inline: bool = False) -> Callable[[Callable[..., Any]], Helper]:
    """Mark a function that kernels call (see :class:`Helper`)."""
    return lambda func: Helper(func, inline)


class Kernel:
    """A compiled kernel: ``func(start, stop, *args)`` loops over ``range(start, stop)``;
    ``k(n, *args)`` runs ``range(n)`` on all cores (``serial``: in one call, for a loop whose
    iterations depend on each other) and returns the sum of the chunks' results for
    ``returns="i8"`` (None for a kernel that returns nothing). ``n`` must be the length of
    argument ``over`` less ``extra`` (1 for CSR offsets), and every output writable: the
    compiled code checks no bound. A thread gets at least ``grain`` iterations."""

    def __init__(self, func: Callable[..., Any], spec: str, returns: str | None,
                 serial: bool, over: int, extra: int, grain: int) -> None:
        self.py_func, self.args, self.returns, self.serial = func, parse_spec(spec), returns, serial
        if self.args[over].ndim == 0:
            raise ValueError(f"kernel argument {over} is a scalar: no loop runs over it")
        self.over, self.extra, self.grain = over, extra, grain
        self.name = f"{func.__module__}.{func.__qualname__}"
        functools.update_wrapper(self, func)

    def __call__(self, n: int, *args: Any) -> int | None:
        if len(args) != len(self.args):
            raise TypeError(f"{self.name} takes {len(self.args)} arguments after n, "
                            f"got {len(args)}")
        flat: list[Any] = []
        keep = []  # the converted arrays stay alive for the call
        for value, arg in zip(args, self.args, strict=True):
            if arg.ndim == 0:
                flat.append(value)
                continue
            a = _array(value, arg, self.name)
            if arg.out and not a.flags.writeable:
                raise TypeError(f"{self.name}: an output array is read-only")
            keep.append(a)
            flat.append(a.ctypes.data)
            flat.extend(a.shape)
        n = int(n)
        bound = keep[sum(a.ndim > 0 for a in self.args[:self.over])].shape[0] - self.extra
        if n != bound:
            raise ValueError(f"{self.name}: {n} iterations over an argument of {bound}")
        fn = library().function(self)
        chunks = _chunks(n, self.grain) if not self.serial else [(0, n)]
        results = on_threads(lambda c: fn(*c, *flat), chunks)
        del keep
        return int(sum(results)) if self.returns else None

    def ctypes_signature(self) -> Any:
        """The C function's type, as ctypes calls it."""
        types: list[Any] = [ctypes.c_int64, ctypes.c_int64]
        for arg in self.args:
            types += ([ctypes.c_void_p] + [ctypes.c_int64] * arg.ndim if arg.ndim
                      else [_SCALARS[arg.code]])
        return ctypes.CFUNCTYPE(ctypes.c_int64 if self.returns else None, *types)


def kernel(spec: str, returns: str | None = None, serial: bool = False, over: int = 0,
           extra: int = 0, grain: int = MIN_CHUNK) -> Callable[[Callable[..., Any]], Kernel]:
    """Mark a kernel: ``func(start, stop, *args)`` with ``args`` as ``spec`` says
    (:func:`parse_spec`), its loop over argument ``over`` (less ``extra``), at least
    ``grain`` iterations to a thread; see :class:`Kernel`."""
    if returns not in (None, "i8"):
        raise ValueError("a kernel returns nothing or i8 (summed over the chunks)")
    return lambda func: Kernel(func, spec, returns, serial, over, extra, grain)


def _array(value: Any, arg: Arg, name: str) -> np.ndarray:
    """``value`` as kernel ``name``'s argument ``arg`` takes it: C-ordered, of its dtype (an
    input converted if it is not; an output refused, as the kernel's writes would go to a
    copy)."""
    dtype = _DTYPES[arg.code]
    a = np.asarray(value)
    if a.ndim != arg.ndim:
        raise TypeError(f"{name}: expected a {arg.ndim}-D array, got shape {a.shape}")
    if a.dtype == dtype and a.flags.c_contiguous:
        return a
    if arg.out:
        raise TypeError(f"{name}: an output array must be C-contiguous {dtype}, "
                        f"got {a.dtype} {'C' if a.flags.c_contiguous else 'strided'}")
    return np.ascontiguousarray(a, dtype=dtype)


def _chunks(n: int, grain: int = MIN_CHUNK) -> list[tuple[int, int]]:
    """``range(n)`` in pieces for the threads: four per thread, of at least ``grain``."""
    threads = workers()
    if threads < 2 or n < 2 * grain:
        return [(0, n)]
    pieces = max(2, min(4 * threads, n // grain))
    edges = [n * k // pieces for k in range(pieces + 1)]
    return list(zip(edges[:-1], edges[1:], strict=True))


# ---- the library: object code cached per install and CPU, loaded through llvmlite -------

def cache_dir() -> Path:
    """Where compiled kernels are cached: ``$LCFACT_CACHE_DIR/kernels``, else the platform's
    per-user cache folder (``$XDG_CACHE_HOME`` or ``~/.cache`` on Linux, ``~/Library/Caches``
    on macOS) + ``lcfact/kernels``."""
    if os.environ.get("LCFACT_CACHE_DIR"):
        return Path(os.environ["LCFACT_CACHE_DIR"]) / "kernels"
    if sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "lcfact" / "kernels"


def cpu() -> dict[str, str]:
    """The host's CPU and its features, as LLVM names them."""
    return {"name": _host("LLVMPY_GetHostCPUName"),
            "features": _host("LLVMPY_GetHostCPUFeatures")}


@functools.cache
def cache_key() -> str:
    """What the object code depends on besides its sources: Python, llvmlite, this lcfact
    (its version and its folder: two clones or installs never share a build), the host's
    CPU (:func:`cpu`) and numba's settings that change what it compiles (every ``NUMBA_*``
    variable: ``NUMBA_CPU_NAME``, ``NUMBA_OPT``, ``NUMBA_BOUNDSCHECK``, ...)."""
    import llvmlite  # the package alone: its version

    from lcfact.conventions import VERSION

    numba = {k: v for k, v in os.environ.items() if k.startswith("NUMBA_")}
    return json.dumps({"python": sys.version, "llvmlite": llvmlite.__version__,
                       "lcfact": VERSION, "package": str(PACKAGE), "cpu": cpu(),
                       "numba": numba}, sort_keys=True)


def cache_file() -> Path:
    """Where the object code for :func:`cache_key` is kept, in :func:`cache_dir`."""
    return cache_dir() / f"kernels-{zlib.crc32(cache_key().encode()):08x}.bin"


def read_cache(path: Path) -> tuple[dict[str, Any], bytes] | None:
    """The index and the object code of a cache file, if it is one, built for
    :func:`cache_key`, from sources that are unchanged."""
    try:
        data = path.read_bytes()
        head, _, body = data.partition(b"\n")
        index = json.loads(head)
        if index["key"] != cache_key() or index["body"] != fingerprint(body):
            return None
        for source, digest in index["sources"].items():
            if not Path(source).is_relative_to(PACKAGE) or \
                    digest != fingerprint(Path(source).read_bytes()):
                return None
        return index, body
    except (OSError, ValueError, KeyError, TypeError):
        return None


def fingerprint(data: bytes) -> str:
    """A file's fingerprint: its size and CRC-32 (a change, not an attack, is what it
    detects; ``hashlib`` would cost a run 6 ms to import)."""
    return f"{len(data)}:{zlib.crc32(data):08x}"


C_API = {"LLVMPY_GetDefaultTargetTriple": 1, "LLVMPY_GetTargetFromTriple": 2,
         "LLVMPY_CreateTargetMachine": 10, "LLVMPY_GetGlobalContext": 0,
         "LLVMPY_ParseAssembly": 3, "LLVMPY_CreateMCJITCompiler": 4,
         "LLVMPY_CreateObjectFile": 2, "LLVMPY_MCJITAddObjectFile": 2,
         "LLVMPY_FinalizeObject": 1, "LLVMPY_GetFunctionAddress": 2, "LLVMPY_AddSymbol": 2,
         "LLVMPY_SearchAddressOfSymbol": 1,
         "LLVMPY_InitializeNativeTarget": 0, "LLVMPY_InitializeNativeAsmPrinter": 0}
"""The functions of llvmlite's C library the loader calls, and how many arguments each
takes in the llvmlite this loader is written for (0.50; the build records them from the
llvmlite it runs with, and another count loads through llvmlite's own Python layer)."""


@functools.cache
def _c_library() -> ctypes.CDLL:
    """llvmlite's C library (LLVM and its ``LLVMPY_*`` functions), opened without importing
    llvmlite's Python layer, which takes 60 ms to import where opening the library takes 8."""
    import llvmlite  # the package alone: its version, not its binding

    name = {"darwin": "libllvmlite.dylib", "win32": "llvmlite.dll"}.get(sys.platform,
                                                                        "libllvmlite.so")
    return ctypes.CDLL(str(Path(llvmlite.__file__).parent / "binding" / name))


def _host(function: str) -> str:
    """A string llvmlite's C library gives about the host (``LLVMPY_GetHostCPUName``,
    ``LLVMPY_GetHostCPUFeatures``)."""
    lib = _c_library()
    out = ctypes.c_char_p()
    getattr(lib, function)(ctypes.byref(out))
    return (out.value or b"").decode()


class _Engine:
    """An MCJIT execution engine made through llvmlite's C library."""

    def __init__(self) -> None:
        lib = _c_library()
        p, s = ctypes.c_void_p, ctypes.c_char_p
        sig = {"LLVMPY_GetTargetFromTriple": (p, s, ctypes.POINTER(s)),
               "LLVMPY_CreateTargetMachine": (p, p, s, s, s, ctypes.c_int, s, s, ctypes.c_int,
                                              ctypes.c_int, s),
               "LLVMPY_GetGlobalContext": (p,),
               "LLVMPY_ParseAssembly": (p, p, s, ctypes.POINTER(s)),
               "LLVMPY_CreateMCJITCompiler": (p, p, p, ctypes.c_bool, ctypes.POINTER(s)),
               "LLVMPY_CreateObjectFile": (p, s, ctypes.c_size_t),
               "LLVMPY_MCJITAddObjectFile": (None, p, p),
               "LLVMPY_FinalizeObject": (None, p),
               "LLVMPY_GetFunctionAddress": (ctypes.c_uint64, p, s),
               "LLVMPY_AddSymbol": (None, s, p),
               "LLVMPY_SearchAddressOfSymbol": (p, s)}
        self._f = {}
        for name, (restype, *argtypes) in sig.items():
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = restype, argtypes
            self._f[name] = fn
        lib.LLVMPY_InitializeNativeTarget()
        lib.LLVMPY_InitializeNativeAsmPrinter()
        triple, err = ctypes.c_char_p(), ctypes.c_char_p()
        lib.LLVMPY_GetDefaultTargetTriple(ctypes.byref(triple))
        target = self._f["LLVMPY_GetTargetFromTriple"](triple.value, ctypes.byref(err))
        if not target:
            raise RuntimeError(f"LLVM has no target for {triple.value!r}: {err.value!r}")
        machine = self._f["LLVMPY_CreateTargetMachine"](
            target, triple.value, b"", b"", 2, b"default", b"jitdefault", 0, 0, b"")
        module = self._f["LLVMPY_ParseAssembly"](self._f["LLVMPY_GetGlobalContext"](), b"",
                                                 ctypes.byref(err))
        import platform

        arm = platform.machine().lower() in ("arm64", "aarch64")  # as llvmlite chooses
        self._engine = self._f["LLVMPY_CreateMCJITCompiler"](module, machine, arm,
                                                             ctypes.byref(err))
        if not (machine and module and self._engine):
            raise RuntimeError(f"LLVM's execution engine: {err.value!r}")
        self._objects: list[bytes] = []  # kept alive with the engine

    def add_symbol(self, name: str, address: int) -> None:
        self._f["LLVMPY_AddSymbol"](name.encode(), address)

    def defined(self, name: str) -> bool:
        """Whether a symbol is bound in this process's LLVM symbol table already."""
        return bool(self._f["LLVMPY_SearchAddressOfSymbol"](name.encode()))

    def add_object(self, data: bytes) -> None:
        self._objects.append(data)
        obj = self._f["LLVMPY_CreateObjectFile"](data, len(data))
        self._f["LLVMPY_MCJITAddObjectFile"](self._engine, obj)  # the engine takes it
        self._f["LLVMPY_FinalizeObject"](self._engine)

    def address(self, symbol: str) -> int:
        return int(self._f["LLVMPY_GetFunctionAddress"](self._engine, symbol.encode()))


class _BindingEngine:
    """The same engine through llvmlite's Python layer (for an llvmlite whose C functions
    take other arguments than :data:`C_API` says)."""

    def __init__(self) -> None:
        import llvmlite.binding as llvm

        llvm.initialize_native_target()
        llvm.initialize_native_asmprinter()
        machine = llvm.Target.from_default_triple().create_target_machine()
        self._llvm = llvm
        self._engine = llvm.create_mcjit_compiler(llvm.parse_assembly(""), machine)

    def add_symbol(self, name: str, address: int) -> None:
        self._llvm.add_symbol(name, address)

    def defined(self, name: str) -> bool:
        return bool(self._llvm.address_of_symbol(name))

    def add_object(self, data: bytes) -> None:
        self._engine.add_object_file(self._llvm.ObjectFileRef.from_data(data))
        self._engine.finalize_object()

    def address(self, symbol: str) -> int:
        return int(self._engine.get_function_address(symbol))


class Library:
    """The kernels' object code, loaded into one LLVM execution engine (MCJIT)."""

    def __init__(self, index: dict[str, Any], body: bytes) -> None:
        self._engine = _Engine() if index.get("c_api") == C_API else _BindingEngine()
        libc = ctypes.CDLL(None)
        for name, target in [*((s, "abort") for s in STUBS), *ALIASES.items()]:
            if not self._engine.defined(name):  # numba, loaded in this process, binds its own
                address = ctypes.cast(getattr(libc, target), ctypes.c_void_p).value
                self._engine.add_symbol(name, address or 0)
        missing = sorted({name for _, _, _, imports in index["kernels"].values()
                          for name in imports
                          if name not in STUBS and name not in ALIASES and
                          not hasattr(libc, name)})  # as the loader finds them: dlsym
        if missing:  # loading code that calls them would abort the process
            raise RuntimeError(f"the compiled kernels call {', '.join(missing)}, which this "
                               f"process does not have")
        self._index, self._body = index, body
        self._functions: dict[str, Any] = {}
        self._lock = threading.Lock()

    def function(self, k: Kernel) -> Any:
        """The ctypes function of kernel ``k`` (its object code added on first use)."""
        fn = self._functions.get(k.name)
        if fn is not None:
            return fn
        with self._lock:
            if k.name not in self._functions:
                entry = self._index["kernels"].get(k.name)
                if entry is None:
                    raise RuntimeError(f"the compiled library has no kernel {k.name}")
                symbol, start, size, _ = entry
                self._engine.add_object(self._body[start:start + size])
                address = self._engine.address(symbol)
                if not address:
                    raise RuntimeError(f"the compiled library lost kernel {k.name}")
                self._functions[k.name] = k.ctypes_signature()(address)
        return self._functions[k.name]


_library: Library | None = None
_broken: str | None = None
_library_lock = threading.Lock()


def loaded() -> bool:
    """Whether the compiled kernels are loaded in this process."""
    return _library is not None


def broken() -> str | None:
    """Why the compiled kernels could not be built or loaded in this process, if so (then
    every step runs in numpy)."""
    return _broken


def usable() -> bool:
    """Whether the compiled kernels load (building them first where the cache has none for
    this machine); :func:`broken` says why not."""
    if _broken is not None:
        return False
    try:
        library()
    except RuntimeError:
        return False
    return True


def library() -> Library:
    """The compiled kernels, loaded (once per process) from the cache, built first where the
    cache has none for this CPU, these versions and these sources.

    Raises
    ------
    RuntimeError
        If they could not be built or loaded (:func:`broken` says why from then on).
    """
    global _library, _broken
    if _library is not None:
        return _library
    with _library_lock:
        if _library is None:
            if _broken is not None:
                raise RuntimeError(_broken)
            try:
                path = cache_file()
                cached = read_cache(path)
                if cached is None:
                    writable(path.parent)
                    note(f"compiling lcfact's kernels for this CPU (once: later runs load "
                         f"them from {path.parent})")
                    build(path)
                    cached = read_cache(path)
                    if cached is None:
                        raise RuntimeError(f"the kernel build wrote no usable {path}")
                _library = Library(*cached)
            except Exception as exc:  # a broken numba or llvmlite, an unwritable cache
                _broken = f"{type(exc).__name__}: {exc}"
                raise RuntimeError(_broken) from exc
    return _library


BUILD = ("import sys; sys.path.insert(0, sys.argv[1]); from lcfact.kernels.build import main; "
         "sys.exit(main(sys.argv[1:]))")
"""The child process's program: the lcfact this process runs (its folder first on the
path, whatever the child's own path would find), then :func:`lcfact.kernels.build.main`."""


def build(path: Path) -> None:
    """Compile every kernel into ``path`` in a child process (numba imports there, not in
    this one), which writes it whole or not at all."""
    import subprocess

    root = str(Path(__file__).resolve().parents[2])
    done = subprocess.run([sys.executable, "-c", BUILD, root, str(path)], capture_output=True,
                          text=True, check=False)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no message"])[-1]
        raise RuntimeError(f"compiling the kernels failed (exit status {done.returncode}): "
                           f"{last}")


def writable(folder: Path) -> None:
    """Make ``folder`` if needed and check that a file can be created in it, before a build
    spends a minute compiling for it.

    Raises
    ------
    OSError
        If it cannot (a read-only home or container image: then the steps run in numpy).
    """
    import tempfile

    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryFile(dir=folder):
        pass


def source_digests(modules: Sequence[str]) -> dict[str, str]:
    """The fingerprint (:func:`fingerprint`) of the source file of each named module
    (imported)."""
    out = {}
    for name in modules:
        file = getattr(sys.modules[name], "__file__", None)
        if file and file.endswith(".py"):
            out[str(Path(file).resolve())] = fingerprint(Path(file).read_bytes())
    return out
