"""The kitchenette: a toy-kitchen pick-and-place simulator in pure JAX.

    catalogue.py  object kinds, distractor catalogue, background variants, tasks
    env.py        Scene / State, reset, step (kinematic grasp, carry, release), success
    render.py     ray-cast camera image and ground-truth label masks
    expert.py     scripted (noisy) demonstrator
    oracle.py     the localizer over the simulator's truth ("oracle" in ``LOCALIZERS``)

Its policy is trained in ``byovla_jax.training.kitchenette``; the benchmark that runs every
method in it is ``byovla_jax.runs.kitchenette_eval``.
"""
