"""The LIBERO benchmark in a checkout (``byovla_jax.libero.main_job``).

A thin caller of the package's entry point (also ``python -m byovla_jax.libero`` and the
console script ``byovla-libero``): the same flags; ``--help`` prints that module's
documentation and the flags.
"""

from byovla_jax.libero import main_job

if __name__ == "__main__":
    __doc__ = main_job.__doc__  # what absl's --help prints
    main_job.run()
