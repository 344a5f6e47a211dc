"""The main job in a checkout: the kitchenette benchmark (``kitchenette_eval.py``).

A thin caller of the package's entry point, ``byovla_jax.kitchenette.main_job`` (also
``python -m byovla_jax.kitchenette`` and the console script ``byovla-kitchenette``): the
same flags; ``--help`` prints that module's documentation and the flags.
"""

from byovla_jax.kitchenette import main_job

if __name__ == "__main__":
    __doc__ = main_job.__doc__  # what absl's --help prints
    main_job.run()
