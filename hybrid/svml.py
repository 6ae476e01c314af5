"""NumPy's SVML routines, callable from numba-compiled code (8 lanes per call).

On an AVX-512 CPU NumPy computes float64 ``arctan2``, ``power`` and ``log1p`` with the
SVML it bundles and exports; :func:`atan2_8`, :func:`pow_8` and :func:`log1p_8` call
those same routines on ``out[at:at+8]`` from compiled code (:mod:`hybrid.kernel`), so
that it rounds as NumPy does.  Whether NumPy really uses them is checked by
:mod:`hybrid.kernel_run`.  numba's cache of :mod:`hybrid.kernel` does not see edits to
this file: delete ``hybrid/__pycache__/kernel.*`` after changing the code generation.
"""

from __future__ import annotations

import ctypes
import importlib
from typing import Any

import llvmlite.binding as llvm
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["LINKED", "atan2_8", "log1p_8", "numpy_cpu_features", "pow_8"]

try:  # NumPy 2 / 1.x
    _umath = importlib.import_module("numpy._core._multiarray_umath")
except ImportError:  # pragma: no cover
    _umath = importlib.import_module("numpy.core._multiarray_umath")
_NAMES = ("__svml_atan28_ha", "__svml_pow8_ha", "__svml_log1p8_ha")


def _link() -> bool:
    """Register NumPy's SVML routines with LLVM; False if NumPy has none (a stand-in
    address is registered then: the kernel never calls it)."""
    lib = ctypes.CDLL(_umath.__file__)
    found = all(hasattr(lib, name) for name in _NAMES)
    stand_in = ctypes.cast(ctypes.pythonapi.Py_IsInitialized, ctypes.c_void_p).value
    for name in _NAMES:
        address = ctypes.cast(getattr(lib, name), ctypes.c_void_p).value if found else stand_in
        llvm.add_symbol(name, address)
    return found


#: Whether NumPy's SVML routines were found (not yet whether NumPy uses them).
LINKED = _link()


def numpy_cpu_features() -> dict[str, bool]:
    """The CPU features NumPy dispatches on (the ones it found and did not disable)."""
    return dict(_umath.__cpu_features__)


def _codegen(name: str, nargs: int) -> Any:
    """Code of ``out[at:at+8] = name(in1[at:at+8], ...)``: zmm arguments, one call."""
    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        vec = ir.VectorType(ir.DoubleType(), 8)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vec, [vec] * nargs),
                                            name)
        ptrs = [builder.bitcast(cgutils.gep(builder, context.make_array(ty)(context, builder, a)
                                            .data, args[-1]), vec.as_pointer())
                for ty, a in zip(sig.args[:-1], args[:-1], strict=True)]
        out = builder.call(fn, [builder.load(p, align=8) for p in ptrs[:-1]])
        builder.store(out, ptrs[-1], align=8)
        return context.get_dummy_value()
    return codegen


def _atan2_typer(typingctx: Any, y: Any, x: Any, out: Any, at: Any) -> Any:
    return types.void(y, x, out, at), _codegen(_NAMES[0], 2)


def _pow_typer(typingctx: Any, x: Any, e: Any, out: Any, at: Any) -> Any:
    return types.void(x, e, out, at), _codegen(_NAMES[1], 2)


def _log1p_typer(typingctx: Any, x: Any, out: Any, at: Any) -> Any:
    return types.void(x, out, at), _codegen(_NAMES[2], 1)


# Typed Any: compiled-code calls pass one argument less than the typers take.
#: ``out[at:at+8] = arctan2(y[at:at+8], x[at:at+8])``.
atan2_8: Any = intrinsic(_atan2_typer)
#: ``out[at:at+8] = x[at:at+8] ** e[at:at+8]``.
pow_8: Any = intrinsic(_pow_typer)
#: ``out[at:at+8] = log1p(x[at:at+8])``.
log1p_8: Any = intrinsic(_log1p_typer)
