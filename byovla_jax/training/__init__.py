"""The project's policy trainer: one behaviour-cloning loop over any demonstration set.

    model.py   the dataset contract (``Demos``), action statistics and normalisation, a
               word-level tokenizer over a task vocabulary, the small Octo's config and build
    loop.py    the optimiser, the jitted update, the batches, resumable orbax state
               (``train``), milestones and ``save``

A dataset is a ``Demos`` mapping built by a simulator's own module: the kitchenette's
expert rollouts (``kitchenette.training.collect_demos``) or LIBERO's RLDS demonstrations
(``libero.training.load_demos``). Nothing here knows either simulator.
"""
