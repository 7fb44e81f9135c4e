"""Compile lcfact's kernels into object code: ``python -m lcfact.kernels.build FILE``.

Run by :func:`lcfact.kernels.native.build` in a child process, so that numba imports here
and not in the run. Each kernel module's :func:`~lcfact.kernels.native.helper` functions
become numba ``njit`` functions (in the module's namespace, which the kernels' code reads),
each :func:`~lcfact.kernels.native.kernel` an ``njit`` function wrapped in a numba
``cfunc`` over pointers and shapes; the object code of each goes to FILE after a JSON
index line (the cache key; kernel -> symbol, offset, size, imported symbols; the object
code's and each source file's fingerprint; the llvmlite C functions' argument counts), written to a
temporary file and renamed.
"""

from __future__ import annotations

import importlib
import json
import os
import sys
import tempfile
from pathlib import Path
from types import ModuleType
from typing import Any

from lcfact.kernels import native

NJIT: dict[str, Any] = {"error_model": "numpy", "cache": False}
"""numba options of every compiled function: numpy's error model (a division by zero gives
inf or NaN, as in the numpy twins, and raises nothing)."""


def _wrapper(k: native.Kernel, jitted: Any, numba: Any) -> Any:
    """The cfunc of kernel ``k``: arrays from (pointer, shape...), then the kernel."""
    from numba import types

    params, call = ["start", "stop"], ["start", "stop"]
    sig: list[Any] = [types.int64, types.int64]
    for i, arg in enumerate(k.args):
        if arg.ndim == 0:
            params.append(f"x{i}")
            call.append(f"x{i}")
            sig.append(types.float64 if arg.code == "f8" else types.int64)
            continue
        dims = [f"a{i}_{d}" for d in range(arg.ndim)]
        params += [f"a{i}", *dims]
        call.append(f"carray(a{i}, ({', '.join(dims)},))")
        pointer = types.CPointer(numba.from_dtype(native._DTYPES[arg.code]))  # type: ignore[no-untyped-call]
        sig += [pointer] + [types.int64] * arg.ndim
    source = (f"def wrapper({', '.join(params)}):\n"
              f"    return kernel({', '.join(call)})\n")
    space: dict[str, Any] = {"kernel": jitted, "carray": numba.carray}
    exec(compile(source, f"<cfunc of {k.name}>", "exec"), space)  # noqa: S102
    returns = types.int64 if k.returns else types.void
    return numba.cfunc(returns(*sig), error_model="numpy")(space["wrapper"])


def _imports(library: Any) -> list[str]:
    """The symbols a compiled library's code takes from outside it (functions, data)."""
    module = library._final_module
    names = {f.name for f in module.functions if f.is_declaration}
    names |= {g.name for g in module.global_variables if g.is_declaration}
    return sorted(n for n in names if not n.startswith("llvm."))


def jit_helpers(module: ModuleType) -> None:
    """Replace each :class:`~lcfact.kernels.native.Helper` of a kernel module by its numba
    ``njit`` function, in the module's namespace (where the kernels' code finds it; the
    tests call a helper so, from Python)."""
    import numba

    for name, value in list(vars(module).items()):
        if isinstance(value, native.Helper):
            options = {**NJIT, "inline": "always"} if value.inline else NJIT
            setattr(module, name, numba.njit(**options)(value.py_func))


def compile_all() -> tuple[dict[str, Any], bytes]:
    """The index and the object code of every kernel of :data:`native.KERNEL_MODULES`."""
    import numba

    modules = [importlib.import_module(name) for name in native.KERNEL_MODULES]
    for module in modules:  # helpers first: the kernels' code calls them by name
        jit_helpers(module)
    kernels: dict[str, list[Any]] = {}
    body = bytearray()
    for module in modules:
        for value in list(vars(module).values()):
            if not isinstance(value, native.Kernel) or value.name in kernels:
                continue
            cf = _wrapper(value, numba.njit(**NJIT)(value.py_func), numba)
            library = cf._library
            obj = library.codegen._tm.emit_object(library._final_module)
            kernels[value.name] = [cf.native_name, len(body), len(obj), _imports(library)]
            body += obj
    lcfact = [name for name in sys.modules if name == "lcfact" or name.startswith("lcfact.")]
    return {"key": native.cache_key(), "kernels": kernels, "body": native.fingerprint(bytes(body)),
            "sources": native.source_digests(lcfact), "c_api": _c_api()}, bytes(body)


def _c_api() -> dict[str, int]:
    """How many arguments each function of :data:`native.C_API` takes in this llvmlite, as
    its Python layer declares them."""
    from llvmlite.binding import ffi

    return {name: len(getattr(ffi.lib, name).argtypes or ()) for name in native.C_API}


def main(argv: list[str]) -> int:
    """``argv[-1]``: the cache file to write."""
    path = Path(argv[-1])
    index, body = compile_all()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(json.dumps(index).encode() + b"\n" + body)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
