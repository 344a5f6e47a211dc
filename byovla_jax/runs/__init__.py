"""Runners: whole jobs over the package, each called by a thin script in ``experiments/``.

    single_image.py    BYOVLA on one image file (``run_byovla.py``)
    demo.py            the smallest end-to-end run (``demo_byovla.py``)
    gradcam_figure.py  the GradCAM figure
    components.py      localizers and probe settings built from a config
    cli.py             the scripts' flag conventions (``cli.run(main)``)

Elsewhere: the kitchenette benchmark in ``byovla_jax.kitchenette``, the sweeps and the
calibration in ``byovla_jax.sweep``, the timing benchmarks in ``byovla_jax.bench``.
"""
