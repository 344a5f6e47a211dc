"""The kitchenette: a simulated benchmark for BYOVLA, in one package.

The simulator (pure JAX):

    catalogue.py  object kinds, distractor catalogue, background variants, tasks
    env.py        Scene / State, reset, step (kinematic grasp, carry, release), success
    render.py     ray-cast camera image and ground-truth label masks
    expert.py     scripted (noisy) demonstrator
    oracle.py     the localizer over the simulator's truth
    protocol.py   the frozen benchmark protocol: splits, seeds, conditions, thresholds
    trials.py     a trial's scene: trial_state(split, index, seed, condition), one place
    frames.py     first frames with their oracle regions (the sweep's "kitchenette" source)

Its policy:

    policy.py     the shipped checkpoint and its loader (inference only)
    training.py   how that checkpoint was trained (optax;
                  ``experiments/train_kitchenette_policy.py``)

The benchmark:

    evaluation.py the closed-loop evaluation (``experiments/kitchenette_eval.py``)
    episodes.py   a batch of episodes in closed loop (render, edit, act, execute, record)
    methods.py    how each method builds its BYOVLA and its oracle
    removal.py    the removal analysis (probe Delta against removing the region)
    report.py     tables, McNemar tests, figures, provenance
    curve.py      the training curve (loss and screening success)
    robot.py      the kitchenette as a robot for the policy server
"""
