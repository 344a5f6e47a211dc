"""States the renderer's regression fixture was rendered from (``test_render_golden.py``).

Each condition's first frames of two evaluation trials, and the same scenes after 12 steps
of a fixed random action sequence (the gripper moved, lowered, opened or closed).
"""

import jax
import jax.numpy as jnp

from byovla_jax.kitchenette import env, protocol, trials


def golden_states() -> env.State:
    """A State of [16] arrays: 4 conditions x 2 trials, at reset and after 12 steps."""
    firsts = [trials.trial_states("evaluation", [0, 1], 0, c) for c in protocol.CONDITIONS]
    first = jax.tree.map(lambda *x: jnp.concatenate(x), *firsts)
    actions = jax.random.uniform(jax.random.key(7), (12, 8, 7), minval=-1.0, maxval=1.0)

    def body(s, a):
        return jax.vmap(env.step)(s, a), None

    later, _ = jax.lax.scan(body, first, actions)
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), first, later)
