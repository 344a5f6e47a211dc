"""The kitchenette: a simulated benchmark for BYOVLA, in one package.

The simulator (pure JAX), behind the benchmark's environment interface
(``byovla_jax/benchmark/``: the methods, the closed loop, the report, the removal analysis):

    catalogue.py    object kinds, distractor catalogue, background variants, tasks
    env.py          Scene / State, reset, step (kinematic grasp, carry, release), success
    render.py       ray-cast camera image and ground-truth label masks
    expert.py       scripted (noisy) demonstrator
    oracle.py       the localizer over the simulator's truth
    oracle_edit.py  the oracle editors: a frame re-rendered without regions
    truth.py        what a frame carries (state, labels, the kitchenette's oracle)
    protocol.py     the frozen benchmark protocol: splits, seeds, conditions, thresholds
    trials.py       a trial's scene: trial_state(split, index, seed, condition), one place
    environment.py  the benchmark's Environment and Simulator for the kitchenette
    removal.py      its side of the removal analysis (frames, counterfactual renders)
    robot.py        the kitchenette as a robot for the policy server

Its policy:

    policy.py     the shipped checkpoint and its loader (inference only)
    training.py   how that checkpoint was trained (optax;
                  ``experiments/train_kitchenette_policy.py``)

Its bindings to the runners:

    evaluation.py the benchmark run on the kitchenette (``experiments/kitchenette_eval.py``)
    frames.py     first frames with their oracle regions (the sweep's "kitchenette" source)
    curve.py      the training curve (loss and screening success)
"""
