"""One BYOVLA step for many ``Byovla`` episodes at once: ``edit_batch`` and ``act_batch``.

    act_batch(wrappers, keys, frames, instructions, K) -> [(actions f32[K, T, A], edited, report)]
    edit_batch(wrappers, keys, frames, instructions)   -> [(edited uint8[H, W, 3], report)]

Each episode has its own ``Byovla`` (its parts and its state), key, frame and instruction;
each call is one ``algorithm.edit`` / ``algorithm.act`` over their parts and states, and
advances every wrapper's state. The step itself (the stages, what is batched across the
episodes, the keys) is documented in ``algorithm.py``; callers that keep parts and states
themselves call it directly.
"""

from byovla_jax.byovla import act_batch, edit_batch

__all__ = ["act_batch", "edit_batch"]
