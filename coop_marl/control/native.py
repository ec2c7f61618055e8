"""daqp's C solver called from compiled code: ``daqp_quadprog`` of the library the ``daqp`` wheel
ships, with the problem, settings and result structs of daqp 0.11 laid out in numpy buffers.

The Python binding (``daqp.solve``) fills the same structs and calls the same function, so a
solve here returns its answer bit for bit (tested) without the binding's per-call conversions:
a 7-joint QP of the controller solves in about 2.4 µs from a compiled loop against 6–12 µs
through the binding (``coop-marl bench``, its backends line). :data:`NATIVE` is None (and
:data:`UNAVAILABLE` says why) when numba is missing or the installed daqp is not a version whose
structs this module knows; callers then take the binding.
"""

from __future__ import annotations

import ctypes
from importlib import metadata

import numpy as np

from ..sim.kernels import numba

__all__ = ["NATIVE", "UNAVAILABLE", "DaqpNative", "KNOWN_VERSIONS", "quadprog"]

#: daqp releases whose C structs are laid out as below (``csrc/include/types.h`` and ``api.h``)
KNOWN_VERSIONS = ("0.11.",)

# DAQPProblem (80 bytes): int n, m, ms; then pointers H, f, A, bupper, blower, sense, break_points
# (8-byte aligned, from byte 16); int nh, problem_type. As an int64 buffer: slots 2..8 the
# pointers, slots 0..1 and 9 the int pairs.
_PROBLEM_SLOTS = 10
# DAQPResult (64 bytes): pointers x, lam; double fval, soft_slack; int exitflag (byte 32), iter,
# nodes; double solve_time (byte 48), setup_time.
_RESULT_SLOTS = 8
_EXITFLAG_INT = 8  # exitflag as the int32 at byte 32
# DAQPSettings is 136 bytes in 0.11; daqp_default_settings fills it; the buffer leaves room.
_SETTINGS_DOUBLES = 64


class DaqpNative:
    """The address of ``daqp_quadprog`` and a buffer of daqp's default settings."""

    def __init__(self, library: ctypes.CDLL):
        self.address = ctypes.cast(library.daqp_quadprog, ctypes.c_void_p).value
        defaults = library.daqp_default_settings
        defaults.argtypes, defaults.restype = [ctypes.c_void_p], None
        self.settings = np.zeros(_SETTINGS_DOUBLES)
        defaults(self.settings.ctypes.data)
        self.settings.flags.writeable = False


def _load() -> tuple[DaqpNative | None, str]:
    if numba is None:
        return None, "numba is not installed (or COOP_MARL_NO_NUMBA is set)"
    try:
        import daqp

        version = metadata.version("daqp")
    except (ImportError, metadata.PackageNotFoundError) as e:  # pragma: no cover - daqp is a dependency
        return None, f"daqp is not importable: {e}"
    if not version.startswith(KNOWN_VERSIONS):
        return None, f"daqp {version} is installed; the compiled path knows the C structs of daqp {', '.join(v + 'x' for v in KNOWN_VERSIONS)}"
    try:
        return DaqpNative(ctypes.CDLL(daqp.__file__)), ""
    except (OSError, AttributeError) as e:  # pragma: no cover - a wheel built without exported symbols
        return None, f"daqp's library does not export daqp_quadprog: {e}"


NATIVE, UNAVAILABLE = _load()


if numba is not None:
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def _call_void3(typingctx, address, a, b, c):
        """Call the C function ``void f(void*, void*, void*)`` at ``address`` with three
        addresses (all int64 here, so that functions calling it stay cacheable: the address is
        an argument, not a constant baked into the code)."""
        sig = types.void(types.int64, types.int64, types.int64, types.int64)

        def codegen(context, builder, signature, args):
            ptr = ir.IntType(8).as_pointer()
            fn = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [ptr, ptr, ptr]).as_pointer())
            builder.call(fn, [builder.inttoptr(x, ptr) for x in args[1:]])
            return context.get_dummy_value()

        return sig, codegen

    @numba.njit(cache=True, nogil=True)
    def quadprog(address, settings, H, f, A, n_rows, upper, lower, sense, x, lam, problem, result):
        """daqp_quadprog on  min ½ xᵀHx + fᵀx  s.t. lower ≤ [x; A x] ≤ upper  (``sense``: 0 an
        inequality, 5 an equality; the first n entries of the bounds are simple bounds on x;
        only the first ``n_rows`` rows of ``A`` are read). Writes ``x`` and ``lam``; returns
        daqp's exit flag (1: optimal). ``problem`` and ``result`` are int64 scratch buffers of
        10 and 8 entries; H, A C-contiguous float64, sense int32."""
        n = f.shape[0]
        m = n + n_rows
        ints = problem.view(np.int32)
        ints[0] = n
        ints[1] = m
        ints[2] = n
        problem[2] = H.ctypes.data
        problem[3] = f.ctypes.data
        rows = np.int64(0)  # NULL without rows, as the binding passes
        if n_rows:
            rows = np.int64(A.ctypes.data)
        problem[4] = rows
        problem[5] = upper.ctypes.data
        problem[6] = lower.ctypes.data
        problem[7] = sense.ctypes.data
        problem[8] = 0  # no break points (one hierarchy)
        problem[9] = 0  # nh = 0, problem_type = 0 (a QP)
        result[0] = x.ctypes.data
        result[1] = lam.ctypes.data
        _call_void3(address, result.ctypes.data, problem.ctypes.data, settings.ctypes.data)
        return result.view(np.int32)[_EXITFLAG_INT]
else:  # pragma: no cover
    quadprog = None
