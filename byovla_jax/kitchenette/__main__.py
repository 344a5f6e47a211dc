"""``python -m byovla_jax.kitchenette``: the main job (the kitchenette benchmark), with the
flags of ``byovla_jax.kitchenette.main_job``."""

from byovla_jax.kitchenette import main_job

if __name__ == "__main__":
    __doc__ = main_job.__doc__  # what absl's --help prints
    main_job.run()
