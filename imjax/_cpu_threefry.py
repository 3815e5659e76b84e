"""Speed only, the same bits: JAX's threefry random-bit generator lowered without its rolled loop on the CPU.

On the CPU JAX lowers threefry2x32 as a 5-iteration while loop (less code to compile); on a GPU it
unrolls it. Inside a training step's while_loop each random draw then runs its own inner loop: chapter
6's step makes about a dozen draws, and on the 2-core CPU the inner loops cost ~20% of exp. 1's step
(docs/decisions.md "Chapter 6: exp. 1's step on the CPU"). The unrolled lowering is JAX's own (the one other
platforms use): the same rounds in the same order, so every array is bit for bit what it was
(tests/test_core.py checks draws against values taken before the change). The hook is JAX-internal: where
a JAX version lacks it, nothing changes.
"""

from __future__ import annotations


def use_unrolled_threefry_on_cpu() -> bool:
    """Register the unrolled lowering for the CPU; False where this JAX has no such hook."""
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as threefry
        mlir.register_lowering(threefry.threefry2x32_p, threefry._threefry2x32_lowering_rule, platform="cpu")
    except (ImportError, AttributeError):
        return False
    return True


UNROLLED = use_unrolled_threefry_on_cpu()
