"""``python -m byovla_jax.libero``: the LIBERO benchmark's main job, with the flags of
``byovla_jax.libero.main_job``."""

from byovla_jax.libero import main_job

if __name__ == "__main__":
    __doc__ = main_job.__doc__  # what absl's --help prints
    main_job.run()
