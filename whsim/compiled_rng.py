"""``Generator.integers(n)`` inside compiled loops, drawn from the generator's own stream.

A compiled loop that must draw where the Python code draws (a navigator's
random side-step) has to take numpy's numbers from numpy's stream, or the
day changes. numba can take a ``Generator`` as an argument, but unboxing it
costs about 10 us a call, more than a seed-scale tick. Here the loop gets
two integers instead (:func:`stream`): the address of the bit generator's
C function ``next_uint32`` and of its state, the interface numpy publishes
for this (``BitGenerator.ctypes``). :func:`below` draws with numpy's
algorithm for a bounded ``int64`` below ``2**32`` (Lemire's method on 32-bit
draws, ``random_bounded_uint64`` in numpy's ``distributions.c``), so the
numbers are ``Generator.integers(n)``'s and the stream is left where numpy
leaves it, half-used 64-bit words included (tested against numpy, draw for
draw, interleaved with Python draws).

The generator must outlive the loop's use of its addresses: hold it.
"""

from __future__ import annotations

import ctypes

import numpy as np

__all__ = ["COMPILED", "below", "stream"]


def stream(rng: np.random.Generator) -> tuple[int, int]:
    """``(next_uint32 function address, state address)`` of ``rng``'s bit generator."""
    c = rng.bit_generator.ctypes
    return int(ctypes.cast(c.next_uint32, ctypes.c_void_p).value), int(c.state_address)


def _next_uint32(fn: int, state: int) -> int:
    """The next 32-bit draw of the stream; compiled code only (replaced below)."""
    raise RuntimeError("whsim.compiled_rng draws inside numba-compiled code only")


def below(rng_stream, n):
    """``Generator.integers(n)`` for ``1 <= n < 2**32``, from ``rng_stream`` (:func:`stream`).

    Compiled code only (a numba function called from another).
    """
    fn, state = rng_stream[0], rng_stream[1]
    rng = np.uint64(n - 1)
    if rng == 0:
        return np.int64(0)  # numpy draws nothing for a one-value range
    excl = np.uint64(n)
    m = np.uint64(_next_uint32(fn, state)) * excl
    low = m & np.uint64(0xFFFFFFFF)
    if low < excl:
        threshold = (np.uint64(0xFFFFFFFF) - rng) % excl
        while low < threshold:
            m = np.uint64(_next_uint32(fn, state)) * excl
            low = m & np.uint64(0xFFFFFFFF)
    return np.int64(m >> np.uint64(32))


COMPILED = False
try:  # compiled: navigators draw inside their compiled ticks
    from llvmlite import ir
    from numba import njit, types
    from numba.extending import intrinsic

    @intrinsic
    def _next_uint32(typingctx, fn, state):
        """Call ``next_uint32(state)`` through its address (a runtime value, so
        the functions that use it stay cacheable)."""
        sig = types.uint32(types.intp, types.intp)

        def codegen(context, builder, signature, args):
            void_p = ir.IntType(8).as_pointer()
            fnty = ir.FunctionType(ir.IntType(32), [void_p])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            return builder.call(f, [builder.inttoptr(args[1], void_p)])

        return sig, codegen

    below = njit(cache=True, inline="always")(below)
    COMPILED = True
except ImportError:  # pragma: no cover - numba is a core dependency
    pass
