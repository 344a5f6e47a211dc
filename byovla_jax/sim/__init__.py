"""The kitchenette benchmark: a toy-kitchen pick-and-place simulator in pure JAX.

    catalogue.py  object kinds, distractor catalogue, background variants, tasks
    env.py        Scene / State, reset, step (kinematic grasp, carry, release), success
    render.py     ray-cast camera image and ground-truth label masks
    expert.py     scripted (noisy) demonstrator
    policy.py     the shipped small Octo policy (demonstrations, training, loading)
    evaluate.py   closed-loop success rates of every method x condition

The oracle localizer over this simulator lives in ``byovla_jax.sim.oracle``.
"""
