"""Loading a local ``openvla-7b`` directory on transformers 5 (the remote code's workarounds)."""

from __future__ import annotations

import json
import logging
import os

import torch

from byovla_jax import paths
from byovla_jax.policies.openvla.policy import OpenVLAPolicy
from byovla_jax.policies.openvla.preprocessing import Normalization

log = logging.getLogger(__name__)

KNOWN_INCOMPATIBILITIES = (
    "AutoModelForVision2Seq is gone in transformers 5 (the class is resolved from auto_map)",
    "the remote _supports_sdpa property raises during __init__ (overridden)",
    "tie_weights is now called with arguments (overridden)",
    "generate is missing: PreTrainedModel no longer inherits GenerationMixin "
    "(decoding is done by greedy_decode)",
    "an empty cache object at prefill makes the model ignore the image "
    "(never passed; self_check=True verifies)",
    "the remote code imports timm 0.9.10-0.9.16 (and its processor torchvision)",
)

_MODEL_AUTO_KEYS = ("AutoModelForVision2Seq", "AutoModelForImageTextToText", "AutoModelForCausalLM")


def _patched_class(cls: type) -> type:
    """A subclass of the remote model class that works on transformers 5."""

    def tie_weights(self, *args, **kwargs):
        lm = getattr(self, "language_model", None)
        if lm is not None:
            lm.tie_weights()

    return type(
        cls.__name__,
        (cls,),
        {"_supports_sdpa": True, "tie_weights": tie_weights, "__module__": cls.__module__},
    )


def default_device() -> torch.device:
    """CUDA when torch sees a GPU, else the CPU."""
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def _model_class_ref(root) -> str:
    """The remote model class named by ``config.json``'s ``auto_map`` ("module.Class")."""
    cfg_file = root / "config.json"
    try:
        cfg = json.loads(cfg_file.read_text())
    except ValueError as e:
        raise paths.UnreadableError(f"cannot read {cfg_file}: not valid JSON ({e})") from e
    auto_map = cfg.get("auto_map", {})
    ref = next((auto_map[k] for k in _MODEL_AUTO_KEYS if k in auto_map), None)
    if ref is None:
        raise ValueError(
            f"{cfg_file} has no auto_map entry for a model class (looked for "
            f"{', '.join(_MODEL_AUTO_KEYS)}; found {sorted(auto_map)})"
        )
    return ref


def _load_model(root, ref: str, dtype: torch.dtype, attn_implementation: str):
    """The remote model class, patched for transformers 5, with the folder's weights."""
    import transformers
    from transformers.dynamic_module_utils import get_class_from_dynamic_module

    try:
        cls = get_class_from_dynamic_module(ref, str(root), local_files_only=True)
        return _patched_class(cls).from_pretrained(
            str(root),
            dtype=dtype,
            attn_implementation=attn_implementation,
            local_files_only=True,
            trust_remote_code=True,
        )
    except Exception as e:
        raise RuntimeError(
            f"could not load the OpenVLA model in {root} with transformers "
            f"{transformers.__version__}: {type(e).__name__}: {e}\nKnown incompatibilities of the "
            "released remote code (handled here unless noted): "
            + "; ".join(KNOWN_INCOMPATIBILITIES)
        ) from e


def _load_text_side(root):
    """(processor, tokenizer, normalization): the checkpoint's processor when it loads,
    else its tokenizer alone and the ``preprocessor_config.json`` normalisation."""
    import transformers

    processor, tokenizer, normalization = None, None, None
    try:
        processor = transformers.AutoProcessor.from_pretrained(
            str(root), trust_remote_code=True, local_files_only=True
        )
    except Exception as e:  # timm / torchvision / renamed transformers modules
        log.warning("OpenVLA processor did not load (%s: %s)", type(e).__name__, e)
    if processor is not None and not hasattr(processor, "image_processor"):
        tokenizer, processor = processor, None  # AutoProcessor fell back to the tokenizer
    if processor is None:
        log.warning("using the tokenizer alone and the preprocessor_config.json normalisation")
        if tokenizer is None:
            tokenizer = transformers.AutoTokenizer.from_pretrained(str(root), local_files_only=True)
        pre = root / "preprocessor_config.json"
        if pre.is_file():
            normalization = Normalization.from_preprocessor_config(json.loads(pre.read_text()))
    else:
        tokenizer = processor.tokenizer
    # Prismatic inserts the image after position 0, which must be BOS: pad on the right.
    tokenizer.padding_side = "right"
    if getattr(tokenizer, "pad_token", None) is None:
        tokenizer.pad_token = tokenizer.unk_token or tokenizer.eos_token
    return processor, tokenizer, normalization


def _action_token_options(model_config) -> dict:
    """``action_vocab_size`` and ``n_bins`` as the model's config gives them (if it does)."""
    out = {}
    text_cfg = getattr(model_config, "text_config", None)
    pad_multiple = getattr(model_config, "pad_to_multiple_of", None)
    if text_cfg is not None and pad_multiple:
        out["action_vocab_size"] = text_cfg.vocab_size - pad_multiple
    n_bins = getattr(model_config, "n_action_bins", None)
    if n_bins:
        out["n_bins"] = int(n_bins)
    return out


def load_openvla(
    path: str | os.PathLike,
    *,
    device: str | torch.device | None = None,
    dtype: torch.dtype | str = torch.bfloat16,
    attn_implementation: str = "sdpa",
    unnorm_key: str = "bridge_orig",
    self_check: bool = False,
    **policy_kwargs,
) -> OpenVLAPolicy:
    """Load a local openvla-7b directory (remote code + safetensors) as an ``OpenVLAPolicy``.

    Args:
      path: a directory (str or Path; absolute, relative to the CWD or ``~``) with
        ``config.json`` (``auto_map`` to the remote classes), the
        remote ``*.py`` files, weights and tokenizer files.
      device: default CUDA when available, else CPU.
      dtype: weights dtype, a ``torch.dtype`` or its name ("float32"; bf16 as released,
        about 15 GB).
      unnorm_key: which dataset's statistics un-normalise actions (the checkpoint's
        ``norm_stats`` first, then the built-in ones).
      self_check: run ``OpenVLAPolicy.self_check`` after loading (two forward passes).
      **policy_kwargs: passed on to ``OpenVLAPolicy`` (``action_vocab_size`` and ``n_bins``
        default to the model config's).

    The processor is the checkpoint's own when it loads (it needs timm and torchvision);
    otherwise the tokenizer is loaded alone and frames are normalised with the means and
    standard deviations of ``preprocessor_config.json`` (see ``resize_batch``).
    """
    root = paths.checked_folder(path, "OpenVLA model folder", ("config.json",))
    if isinstance(dtype, str):
        if not isinstance(getattr(torch, dtype, None), torch.dtype):
            raise ValueError(f"dtype {dtype!r} is not a torch dtype (e.g. 'float32', 'bfloat16')")
        dtype = getattr(torch, dtype)
    ref = _model_class_ref(root)
    device = torch.device(device) if device is not None else default_device()
    model = _load_model(root, ref, dtype, attn_implementation)
    processor, tokenizer, normalization = _load_text_side(root)
    policy = OpenVLAPolicy(
        model,
        processor=processor,
        tokenizer=tokenizer,
        action_stats=unnorm_key,
        normalization=normalization,
        device=device,
        **{**_action_token_options(model.config), **policy_kwargs},
    )
    if self_check:
        policy.self_check()
    return policy
