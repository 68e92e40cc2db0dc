r"""DAQP's own C solver, called from compiled code: the QP solve without Python.

The daqp wheel's extension module exports DAQP's C API, among it
``void daqp_quadprog(DAQPResult *res, DAQPProblem *qp, DAQPSettings *settings)``, the
function ``daqp.solve`` runs. `DaqpCall` lays the three structs out once, over
arrays that stay put (the condensed QP's ``H``, ``g``, ``C``, the finite bounds and the
sense flags of `twip.mpc.fused.TickWorkspace`, and a solution and a multiplier
buffer), so that a compiled kernel calls DAQP with four integers through
`call_daqp`: the same C function on the same numbers as ``daqp.solve``, hence the
same solution to the last bit, without the Python call, the argument conversion and the
new arrays.

The struct layouts are those of DAQP 0.9–0.11 (``types.h``, ``api.h``):

- ``DAQPProblem``: ``int n, m, ms``; pointers ``H, f, A, bupper, blower, sense,
  break_points``; ``int nh, problem_type``;
- ``DAQPResult``: pointers ``x, lam``; ``double fval, soft_slack``; ``int exitflag,
  iter, nodes``; ``double solve_time, setup_time``;
- ``DAQPSettings``: filled by DAQP's own ``daqp_default_settings`` into a buffer larger
  than the struct; only its first member, ``primal_tol``, is set here.

The tests compare this path with ``daqp.solve`` on many QPs (solutions, exit flags and
iterations), which a changed layout would fail.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip._jit import ENABLED, jit

FloatArray = NDArray[np.float64]

#: Byte size of the zeroed buffers that hold the structs (larger than any of them).
STRUCT_BYTES: int = 256
#: Indices into the int64 view of a ``DAQPResult``: its ``exitflag``/``iter`` word.
RESULT_FLAGS_WORD: int = 4


def daqp_library() -> ctypes.CDLL | None:
    """Return the daqp wheel's extension module opened by ctypes, or None without one."""
    try:
        import daqp
    except ImportError:
        return None
    path = getattr(daqp, "__file__", None)
    if not path:
        return None
    try:
        library = ctypes.CDLL(path)
        library.daqp_quadprog  # noqa: B018 - the symbol must be exported
        library.daqp_default_settings  # noqa: B018
    except (OSError, AttributeError):
        return None
    return library


def _address(array: NDArray[Any]) -> int:
    return int(array.ctypes.data)


class DaqpCall:
    """DAQP's C problem, settings and result over arrays that stay put.

    Args:
        H: (n, n) C-contiguous float64 Hessian.
        f: (n,) linear term.
        A: (m − n, n) C-contiguous constraint matrix (rows after the simple bounds).
        upper: (m,) finite upper bounds, simple bounds first.
        lower: (m,) finite lower bounds.
        sense: (m,) int32 sense flags (0 inequality, 5 equality).
        primal_tol: DAQP's primal feasibility tolerance.
        library: The library of `daqp_library`.
        solution: Optional (n,) C-contiguous float64 buffer for the solution (default:
            a new one), e.g. a view into an array a compiled kernel reads.
        result: Optional C-contiguous int64 buffer of `STRUCT_BYTES` // 8 words for
            the result struct (default: a new one), likewise.

    Attributes:
        x: (n,) the solution DAQP writes.
        lam: (m,) the multipliers DAQP writes.
        function: Address of ``daqp_quadprog``.
        structs: (3,) int64 ``[result, problem, settings]`` addresses.
    """

    def __init__(self, H: FloatArray, f: FloatArray, A: FloatArray, upper: FloatArray,
                 lower: FloatArray, sense: NDArray[np.int32], primal_tol: float,
                 library: ctypes.CDLL, solution: FloatArray | None = None,
                 result: NDArray[np.int64] | None = None) -> None:
        arrays = (H, f, A, upper, lower)
        if not all(a.dtype == np.float64 and a.flags.c_contiguous for a in arrays):
            raise ValueError("DAQP's arrays must be C-contiguous float64")
        if sense.dtype != np.int32 or not sense.flags.c_contiguous:
            raise ValueError("DAQP's sense flags must be C-contiguous int32")
        n, m = len(f), len(upper)
        if H.shape != (n, n) or A.shape != (m - n, n) or lower.shape != (m,) or (
                sense.shape != (m,)):
            raise ValueError("DAQP's arrays do not agree in size")
        if solution is not None and not (solution.shape == (n,) and solution.dtype == np.float64
                                         and solution.flags.c_contiguous):
            raise ValueError("DAQP's solution buffer must be a C-contiguous float64 (n,)")
        if result is not None and not (result.shape == (STRUCT_BYTES // 8,)
                                       and result.dtype == np.int64
                                       and result.flags.c_contiguous):
            raise ValueError(f"DAQP's result buffer must be {STRUCT_BYTES // 8} C-contiguous "
                             "int64 words")
        self._keep = (H, f, A, upper, lower, sense)  # the struct points into them
        self.x = np.zeros(n) if solution is None else solution
        self.lam = np.zeros(m)
        self.problem = np.zeros(STRUCT_BYTES // 8, dtype=np.int64)
        ints = self.problem.view(np.int32)
        ints[0], ints[1], ints[2] = n, m, n  # n, m, ms
        self.problem[2:8] = [_address(a) for a in (*arrays, sense)]  # H, f, A, bu, bl, sense
        # break_points NULL, nh 0, problem_type 0 (a QP): left zero
        self.result = np.zeros(STRUCT_BYTES // 8, dtype=np.int64) if result is None else result
        self.result[:] = 0
        self.result[0] = _address(self.x)
        self.result[1] = _address(self.lam)
        self.settings = np.zeros(STRUCT_BYTES // 8, dtype=np.int64)
        library.daqp_default_settings(ctypes.c_void_p(_address(self.settings)))
        self.settings.view(np.float64)[0] = primal_tol  # primal_tol: the first member
        self.function = ctypes.cast(library.daqp_quadprog, ctypes.c_void_p).value or 0
        self.structs = np.array([_address(self.result), _address(self.problem),
                                 _address(self.settings)], dtype=np.int64)

    @property
    def exitflag(self) -> int:
        """DAQP's exit flag of the last solve (1 optimal, 2 soft-optimal, < 0 failed)."""
        return int(self.result[RESULT_FLAGS_WORD : RESULT_FLAGS_WORD + 1].view(np.int32)[0])

    @property
    def iterations(self) -> int:
        """DAQP's iterations of the last solve."""
        return int(self.result[RESULT_FLAGS_WORD : RESULT_FLAGS_WORD + 1].view(np.int32)[1])

    def solve(self) -> int:
        """Run ``daqp_quadprog`` from Python (the tests' reference); return the exit flag."""
        prototype = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)
        prototype(self.function)(*(ctypes.c_void_p(int(a)) for a in self.structs))
        return self.exitflag


@jit
def result_flags(result):
    """Return (exit flag, iterations) from the int64 view of a ``DAQPResult``."""
    word = result[RESULT_FLAGS_WORD]
    exitflag = word & 0xFFFFFFFF
    if exitflag >= 0x80000000:  # a negative int32
        exitflag -= 0x100000000
    return exitflag, (word >> 32) & 0xFFFFFFFF


def _call_python(function: int, result: int, problem: int, settings: int) -> None:
    prototype = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)
    prototype(function)(ctypes.c_void_p(result), ctypes.c_void_p(problem),
                        ctypes.c_void_p(settings))


def _build_intrinsic() -> Any:
    """Numba intrinsic: call a ``void f(void*, void*, void*)`` at an address (all int64)."""
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def call_address(typingctx, function, a, b, c):  # type: ignore[no-untyped-def]
        signature = types.void(types.int64, types.int64, types.int64, types.int64)

        def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
            pointer = ir.IntType(8).as_pointer()
            prototype = ir.FunctionType(ir.VoidType(), [pointer] * 3)
            target = builder.inttoptr(args[0], prototype.as_pointer())
            builder.call(target, [builder.inttoptr(value, pointer) for value in args[1:]])
            return context.get_dummy_value()

        return signature, codegen

    return call_address


#: ``call_daqp(function, result, problem, settings)``: run ``daqp_quadprog`` at the
#: address ``function`` on the structs at those addresses (callable from compiled
#: kernels; plain ctypes when numba is off).
call_daqp: Any = _build_intrinsic() if ENABLED else _call_python
