"""The main job in a checkout: the kitchenette benchmark, closed-loop success of the raw policy
and the BYOVLA variants (``python experiments/kitchenette_eval.py [--smoke] ...``).

A thin caller of the package's entry point, ``byovla_jax.kitchenette.main_job`` (also
``python -m byovla_jax.kitchenette`` and the console script ``byovla-kitchenette``): the
same flags, documented there and by ``--help``.
"""

from byovla_jax.kitchenette import main_job

if __name__ == "__main__":
    main_job.run()
