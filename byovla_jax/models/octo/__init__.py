"""Octo (v1.0 and v1.5) in Flax linen: loads the released checkpoints as-is.

Public API: ``load_octo(path)``, ``save_octo(model, dir)``, ``abstract_params(name)``,
``OctoModel`` (``.params``, ``.config``, ``.dataset_statistics``, ``.run_transformer``,
``.sample_actions``, ``.diffusion_loss``, ``.attention_weights``), the configs and the noise
helpers. See ``model.py`` for the data flow (``noise.py``, ``normalization.py``,
``inputs.py``, ``attention.py`` and ``load.py`` hold its parts) and ``transformer.py``
for the attention hook.
"""

from byovla_jax.models.octo.configs import CONFIGS, OctoConfig, T5Config, get_config
from byovla_jax.models.octo.inputs import make_example_batch
from byovla_jax.models.octo.load import load_octo
from byovla_jax.models.octo.model import OctoModel, abstract_params
from byovla_jax.models.octo.noise import octo_noise, shared_noise
from byovla_jax.models.octo.normalization import action_statistics, unnormalize
from byovla_jax.models.octo.octo_module import OctoModule, OctoTransformer
from byovla_jax.models.octo.save import save_octo
from byovla_jax.models.octo.text import make_text_processor
from byovla_jax.models.octo.tokenizers import TokenGroup

__all__ = [
    "CONFIGS",
    "OctoConfig",
    "T5Config",
    "get_config",
    "OctoModel",
    "OctoModule",
    "OctoTransformer",
    "TokenGroup",
    "abstract_params",
    "action_statistics",
    "load_octo",
    "make_example_batch",
    "make_text_processor",
    "octo_noise",
    "save_octo",
    "shared_noise",
    "unnormalize",
]
