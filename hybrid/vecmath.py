"""Vector math routines callable from numba-compiled code: NumPy's SVML and glibc's libmvec.

* **NumPy's SVML (8 lanes, AVX-512).**  On an AVX-512 CPU NumPy computes float64
  ``arctan2``, ``power`` and ``log1p`` with the SVML it bundles and exports;
  :func:`atan2_8`, :func:`pow_8` and :func:`log1p_8` call those same routines on 8
  lanes, so that the kernel (:mod:`hybrid.kernel`) rounds as NumPy does.
* **glibc's libmvec (4 lanes, AVX2).**  The C library's vector functions (``sin``,
  ``cos``, ``atan2``, ``log1p``, ``pow``; glibc >= 2.35), within 4 ulp of the
  correctly rounded result: :func:`sin_4` … :func:`pow_4` on 4 lanes.  Where
  NumPy has no SVML they replace the C library's scalar calls, which are most of a
  scalar kernel's time; the results then agree with NumPy's to a few ulp, not bit for bit.

Whether NumPy really uses SVML, and whether libmvec is present and accurate, is checked by
:mod:`hybrid.kernel_run`.  numba's cache of :mod:`hybrid.kernel` does not see edits to
this file: delete ``hybrid/__pycache__/kernel.*`` after changing the code generation.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import importlib
from typing import Any

import llvmlite.binding as llvm
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["LINKED", "MVEC_LINKED", "atan2_4", "atan2_8", "cos_4", "log1p_4",
           "log1p_8", "numpy_cpu_features", "pow_4", "pow_8", "sin_4"]

try:  # NumPy 2 / 1.x
    _umath = importlib.import_module("numpy._core._multiarray_umath")
except ImportError:  # pragma: no cover
    _umath = importlib.import_module("numpy.core._multiarray_umath")
_NAMES = ("__svml_atan28_ha", "__svml_pow8_ha", "__svml_log1p8_ha")


_MVEC = {"sin": "_ZGVdN4v_sin", "cos": "_ZGVdN4v_cos", "atan2": "_ZGVdN4vv_atan2",
         "log1p": "_ZGVdN4v_log1p", "pow": "_ZGVdN4vv_pow"}


def _link(path: str | None, names: tuple[str, ...]) -> bool:
    """Register the routines ``names`` of the shared library ``path`` with LLVM; False if
    it lacks one (a stand-in address is registered then: the kernel never calls it)."""
    try:
        lib = ctypes.CDLL(path) if path else None
    except OSError:
        lib = None
    found = lib is not None and all(hasattr(lib, name) for name in names)
    stand_in = ctypes.cast(ctypes.pythonapi.Py_IsInitialized, ctypes.c_void_p).value
    for name in names:
        address = ctypes.cast(getattr(lib, name), ctypes.c_void_p).value if found else stand_in
        llvm.add_symbol(name, address)
    return found


#: Whether NumPy's SVML routines were found (not yet whether NumPy uses them).
LINKED = _link(_umath.__file__, _NAMES)
#: Whether glibc's libmvec routines were found (not yet whether they are accurate here).
MVEC_LINKED = _link(ctypes.util.find_library("mvec"), tuple(_MVEC.values()))


def numpy_cpu_features() -> dict[str, bool]:
    """The CPU features NumPy dispatches on (the ones it found and did not disable)."""
    return dict(_umath.__cpu_features__)


def _codegen(name: str, nargs: int, lanes: int) -> Any:
    """Code of ``out.flat[o:o+lanes] = name(in1.flat[i1:i1+lanes], ...)`` for arguments
    (in1, i1, …, out, o) of C-contiguous arrays and flat offsets (a row of a 2-D array
    without a view of it: no reference counting): vector arguments (zmm for 8 lanes,
    ymm for 4), one call."""
    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        vec = ir.VectorType(ir.DoubleType(), lanes)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vec, [vec] * nargs),
                                            name)
        ptrs = [builder.bitcast(cgutils.gep(builder, context.make_array(ty)(context, builder, a)
                                            .data, at), vec.as_pointer())
                for ty, a, at in zip(sig.args[::2], args[::2], args[1::2], strict=True)]
        out = builder.call(fn, [builder.load(p, align=8) for p in ptrs[:-1]])
        builder.store(out, ptrs[-1], align=8)
        return context.get_dummy_value()
    return codegen


def _unary(name: str, lanes: int) -> Any:
    """The intrinsic ``f(x, i, out, o)``: ``out.flat[o:o+lanes] = name(x.flat[i:i+lanes])``."""
    def typer(typingctx: Any, x: Any, i: Any, out: Any, o: Any) -> Any:
        return types.void(x, i, out, o), _codegen(name, 1, lanes)
    return intrinsic(typer)


def _binary(name: str, lanes: int) -> Any:
    """The intrinsic ``f(a, i, b, j, out, o)``: ``out.flat[o:o+lanes] = name(a.flat[i:…],
    b.flat[j:…])``."""
    def typer(typingctx: Any, a: Any, i: Any, b: Any, j: Any, out: Any, o: Any) -> Any:
        return types.void(a, i, b, j, out, o), _codegen(name, 2, lanes)
    return intrinsic(typer)


# Typed Any: compiled-code calls pass one argument less than the typers take.  Each takes
# (input, flat offset, …, output, flat offset) and computes 8 or 4 lanes.
#: arctan2(y, x), 8 lanes (NumPy's SVML).
atan2_8: Any = _binary(_NAMES[0], 8)
#: x ** e, 8 lanes (NumPy's SVML).
pow_8: Any = _binary(_NAMES[1], 8)
#: log1p(x), 8 lanes (NumPy's SVML).
log1p_8: Any = _unary(_NAMES[2], 8)
#: sin(x), 4 lanes (libmvec).
sin_4: Any = _unary(_MVEC["sin"], 4)
#: cos(x), 4 lanes (libmvec).
cos_4: Any = _unary(_MVEC["cos"], 4)
#: log1p(x), 4 lanes (libmvec).
log1p_4: Any = _unary(_MVEC["log1p"], 4)
#: arctan2(y, x), 4 lanes (libmvec).
atan2_4: Any = _binary(_MVEC["atan2"], 4)
#: x ** e, 4 lanes (libmvec).
pow_4: Any = _binary(_MVEC["pow"], 4)
