"""Policies: anything that samples action chunks for a batch of images (see base.py)."""

from byovla_jax.policies.base import JaxPolicy, Policy, PureSampler, check_images

__all__ = ["JaxPolicy", "Policy", "PureSampler", "check_images"]
