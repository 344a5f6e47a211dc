"""byovla-jax: BYOVLA (Bring Your Own VLA) in JAX.

Data flow (Algorithm 1 of the paper):

    localize/   names + masks of task-irrelevant regions      -> list[Region]
    probe.py    perturb each region, sample actions, Eq. 1    -> Delta per region
    editors/    inpaint sensitive objects, recolour backgrounds
    byovla.py   the wrapper policy that ties the three together

Below them: ``types``, ``validate`` and ``registry``; above them: ``gradcam``, the
simulator (``sim``), ``training`` and the runners (``runs``). See docs/architecture.md.
"""

__version__ = "0.1.0"
