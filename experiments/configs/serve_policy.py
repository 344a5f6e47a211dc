r"""Policy server settings (``experiments/serve_policy.py``): BYOVLA, its localizer, the policy.

    python experiments/serve_policy.py --policy=kitchenette --byovla \
        --config.byovla.tau_object=0.004 --config.byovla.probe.num_samples=3
    python experiments/serve_policy.py --policy=octo --byovla \
        --checkpoint=hf://rail-berkeley/octo-small-1.5 --config.localizer.name=vlm_grounded
    python experiments/serve_policy.py --policy=libero --byovla \
        --config=experiments/configs/serve_policy.py:libero    # LIBERO's thresholds

    byovla     ``ByovlaConfig()``'s fields (the library's defaults): thresholds, the probe,
               ``selector``, ``object_editor`` and ``background_editor`` as {name, options}
    localizer  {name, options}: a name in ``LOCALIZERS``, built once per connection;
               ``client_regions`` (the default) reads the regions the robot sends
    policy     ``options``: more keyword arguments of the policy's builder
               (``byovla_jax.factory``; e.g. ``window`` for Octo), set in a copy of this file

The policy itself, its checkpoint and the server's address are flags of the script.
"""

import ml_collections

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.localize.client_regions import ClientRegionsLocalizer
from byovla_jax.runs.components import settings_config


def get_config(arg: str | None = None) -> ml_collections.ConfigDict:
    """The library's BYOVLA defaults, or with ``"libero"`` the LIBERO protocol's thresholds
    (``byovla_jax.libero.protocol.TAU``, calibrated for the shipped LIBERO policy)."""
    if arg not in (None, "", "libero"):
        raise ValueError(f"the serve_policy config takes no argument or 'libero', got {arg!r}")
    c = ml_collections.ConfigDict()
    c.byovla = settings_config(ByovlaConfig())
    if arg == "libero":
        from byovla_jax.libero import protocol

        if protocol.TAU is None:
            raise ValueError("LIBERO's thresholds are not calibrated yet (protocol.TAU is None)")
        c.byovla.tau_object = protocol.TAU["object"]
        c.byovla.tau_background = protocol.TAU["background"]
    c.localizer = ml_collections.ConfigDict(
        {"name": ClientRegionsLocalizer.name, "options": ml_collections.ConfigDict()}
    )
    c.policy = ml_collections.ConfigDict({"options": ml_collections.ConfigDict()})
    return c
