"""Lower CasADi SX functions to batched numpy / torch / compiled C callables.

Approach
--------
A CasADi ``SXFunction`` is a straight-line program: a list of scalar
*instructions* operating on a work vector (``fn.n_instructions()``,
``fn.instruction_id(k)``, ``fn.instruction_input(k)``,
``fn.instruction_output(k)``, ``fn.instruction_constant(k)``).  Every
instruction is elementwise, so replacing each scalar work-vector entry by a
1-D array over the batch evaluates the whole function for ``B`` samples at
once, with one vectorized numpy / torch operation per instruction.

:func:`lower` walks the instruction list once and generates Python *source
code* for a single function: one line per instruction, one local variable
``w<j>`` per work-vector slot (CasADi reuses slots, so rebinding a local
releases the previous array just like CasADi reuses its work vector), and
constants inlined as Python float literals.  Instructions whose operands are
all constants are folded at generation time.  The source is compiled once
with :func:`exec`; calling the result therefore has no per-instruction
interpretation overhead.  The same generator serves both backends: the
generated code calls names such as ``sin`` or ``atan2`` which are bound to
``np.sin`` / ``np.arctan2`` or ``torch.sin`` / ``torch.atan2`` in the
namespace the code is executed in.

Inputs are transposed to "nonzero-major" layout ``(nnz, B)`` so that every
scalar input is a contiguous row.  Each output is assembled with a single
``np.stack`` / ``torch.stack`` of its entries in dense row-major order
(structural zeros filled with a shared zero vector, constant entries
broadcast to ``(B,)``), followed by a free reshape.

The ``"c"`` backend (:mod:`octoolbox.native`) emits C from the same folded
instruction list (:func:`_program`) and compiles it; ``"auto"`` takes it where
a C compiler is found and numpy code otherwise.

torch is imported lazily, only when a torch backend function is built or
called, so the toolbox works without torch installed.  The torch path uses
only out-of-place differentiable operations, so autograd works through the
lowered function.

Example
-------
>>> import casadi as ca, numpy as np
>>> x = ca.SX.sym("x", 2)
>>> f = ca.Function("f", [x], [ca.sin(x) * x[0]], ["x"], ["y"])
>>> bf = lower(f)
>>> bf(np.zeros((10, 2)))[0].shape
(10, 2)
"""

from octoolbox.lowering.program import BACKENDS, BatchedFunction, clear_cache, lower, supported_ops

__all__ = ["BACKENDS", "BatchedFunction", "clear_cache", "lower", "supported_ops"]
