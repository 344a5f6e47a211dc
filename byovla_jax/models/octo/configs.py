"""Octo model configurations: parsing Octo's ``config.json`` and the named released sizes.

An Octo checkpoint stores its training config as JSON; only ``config["model"]`` (a tree of
ModuleSpecs, see the spec §1.3) and ``config["text_processor"]`` matter for inference.
``OctoConfig.from_model_dict`` turns that tree into a small frozen, hashable dataclass that
the linen modules take as their only attribute, and ``to_model_dict`` writes it back in the
same ModuleSpec form, so a checkpoint saved here reads in the original code too.

Named configs (``get_config(name)``): ``octo-small-1.5``, ``octo-base-1.5``, ``octo-base``
(v1.0: no repeated language tokens and the off-by-one attention assignment) and small test
sizes (``octo-tiny``, the fixture's tiny size). T5 encoder configs are resolved by name:
``t5-base`` is built from its known values, any other name is a folder holding an HF
``config.json`` (relative names are resolved against the checkpoint directory).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import json
import pathlib
from typing import Any

# --------------------------------------------------------------------------------------
# T5 encoder config


@dataclasses.dataclass(frozen=True)
class T5Config:
    """The fields of an HF ``T5Config`` that the encoder needs (non-gated ReLU FFN only)."""

    vocab_size: int = 32128
    d_model: int = 768
    d_kv: int = 64
    d_ff: int = 3072
    num_layers: int = 12
    num_heads: int = 12
    relative_attention_num_buckets: int = 32
    relative_attention_max_distance: int = 128
    layer_norm_epsilon: float = 1e-6

    @classmethod
    def from_hf_dict(cls, d: dict[str, Any]) -> T5Config:
        """Builds from an HF T5 ``config.json`` dict; raises on unsupported variants."""
        ff = d.get("feed_forward_proj", "relu")
        if ff != "relu" or d.get("is_gated_act", False):
            raise ValueError(
                f"only the non-gated ReLU T5 feed-forward (t5-base style) is supported, "
                f"got feed_forward_proj={ff!r}, is_gated_act={d.get('is_gated_act')!r}"
            )
        mt = d.get("model_type", "t5")
        if mt != "t5":
            raise ValueError(f"expected a T5 config (model_type 't5'), got {mt!r}")
        kw = {f.name: d[f.name] for f in dataclasses.fields(cls) if f.name in d}
        return cls(**kw)

    def to_hf_dict(self) -> dict[str, Any]:
        """An HF T5 ``config.json`` dict of this encoder (ReLU FFN, pad 0, eos 1).

        ``from_hf_dict`` reads it back to an equal config.
        """
        d = dataclasses.asdict(self)
        d.update(
            model_type="t5",
            feed_forward_proj="relu",
            is_gated_act=False,
            dense_act_fn="relu",
            pad_token_id=0,
            eos_token_id=1,
        )
        return d


T5_BASE = T5Config()
#: Small T5 sizes for tests and toy models (resolvable by name like "t5-base").
TINY_T5 = T5Config(vocab_size=100, d_model=32, d_kv=16, d_ff=64, num_layers=2, num_heads=2)
#: T5 configs known by name (no config.json needed).
T5_CONFIGS = {"t5-base": T5_BASE, "google-t5/t5-base": T5_BASE, "octo-tiny-t5": TINY_T5}


def resolve_t5_config(name: str, base_dir: str | pathlib.Path | None = None) -> T5Config:
    """Resolves Octo's ``LanguageTokenizer.encoder`` name to a ``T5Config``.

    ``"t5-base"`` (and the other names in ``T5_CONFIGS``) is built from its known values (no
    hub access needed). Otherwise ``name``
    is a directory with an HF ``config.json`` (or that file itself); a relative name is
    looked up relative to ``base_dir`` (the checkpoint directory) first, then its parent
    (the fixture layout), then the working directory.
    """
    if name in T5_CONFIGS:
        return T5_CONFIGS[name]
    cand = pathlib.Path(name)
    tries = [cand] if cand.is_absolute() else []
    if not cand.is_absolute():
        if base_dir is not None:
            base = pathlib.Path(base_dir)
            tries += [base / cand, base.parent / cand]
        tries.append(pathlib.Path.cwd() / cand)
    for t in tries:
        f = t / "config.json" if t.is_dir() else t
        if f.is_file():
            return T5Config.from_hf_dict(json.loads(f.read_text()))
    raise FileNotFoundError(
        f"cannot resolve the T5 encoder config {name!r}: looked for a config.json in "
        f"{[str(t) for t in tries]}. Use 't5-base' or a folder holding an HF T5 config.json."
    )


# --------------------------------------------------------------------------------------
# Octo model config


@dataclasses.dataclass(frozen=True)
class ImageTokenizerConfig:
    """One ``ImageTokenizer`` (an entry of Octo's ``observation_tokenizers``).

    Attributes:
      name: "primary" -> group "obs_primary", params "observation_tokenizers_primary".
      obs_stack_keys: regexes of the observation images stacked on the channel axis.
      task_stack_keys: regexes of the observation keys whose goal images (``tasks``, zeros
        when absent) are stacked after them.
      encoder: the stem; only "SmallStem16".
      patch_size: the stem's patch size in pixels.
      img_norm_type: "default" (uint8 -> [-1, 1]) or "imagenet".
    """

    name: str
    obs_stack_keys: tuple[str, ...]
    task_stack_keys: tuple[str, ...]
    encoder: str = "SmallStem16"
    patch_size: int = 16
    img_norm_type: str = "default"


@dataclasses.dataclass(frozen=True)
class LanguageTokenizerConfig:
    """The ``LanguageTokenizer`` (an entry of Octo's ``task_tokenizers``).

    Attributes:
      name: "language" -> group "task_language", params "task_tokenizers_language".
      encoder: the T5 config name as written in config.json.
      t5: that name resolved (``resolve_t5_config``).
      finetune_encoder: let gradients reach the T5 weights (else they are stopped).
    """

    name: str
    encoder: str
    t5: T5Config
    finetune_encoder: bool = False


@dataclasses.dataclass(frozen=True)
class DiffusionHeadConfig:
    """The ``DiffusionActionHead`` (Octo's ``heads.action`` kwargs).

    Attributes:
      readout_key: the token group it reads.
      action_dim, action_horizon: A and H of an action chunk [H, A].
      max_action: normalised actions are clipped to [-max_action, max_action].
      time_dim: width of the Fourier time features.
      num_blocks, hidden_dim, use_layer_norm, dropout_rate: the ``MLPResNet`` score network.
      diffusion_steps: DDPM steps of the cosine schedule.
      n_diffusion_samples: noise draws per example in the loss.
      loss_type: as the config says; the loss is always the eps MSE.
    """

    readout_key: str = "readout_action"
    action_dim: int = 7
    action_horizon: int = 4
    max_action: float = 5.0
    time_dim: int = 32
    num_blocks: int = 3
    hidden_dim: int = 256
    use_layer_norm: bool = True
    diffusion_steps: int = 20
    n_diffusion_samples: int = 1
    dropout_rate: float = 0.0
    loss_type: str = "mse"


@dataclasses.dataclass(frozen=True)
class OctoConfig:
    """Everything that fixes the module tree (hashable: linen attribute)."""

    observation_tokenizers: tuple[ImageTokenizerConfig, ...]
    task_tokenizers: tuple[LanguageTokenizerConfig, ...]
    readouts: tuple[tuple[str, int], ...]
    token_embedding_size: int
    num_layers: int
    mlp_dim: int
    num_attention_heads: int
    dropout_rate: float = 0.0
    attention_dropout_rate: float = 0.0
    add_position_embedding: bool = False
    max_horizon: int = 10
    repeat_task_tokens: bool = False
    use_correct_attention: bool = False
    head: DiffusionHeadConfig = DiffusionHeadConfig()

    # ---- parsing -------------------------------------------------------------------
    @classmethod
    def from_model_dict(cls, model: dict[str, Any], base_dir=None) -> OctoConfig:
        """Parses ``config["model"]`` (Octo's ModuleSpec tree); raises on anything unknown."""
        model = copy.deepcopy(model)
        obs = [
            _image_tokenizer_config(name, spec)
            for name, spec in model.get("observation_tokenizers", {}).items()
        ]
        tasks = [
            _language_tokenizer_config(name, spec, base_dir)
            for name, spec in model.get("task_tokenizers", {}).items()
        ]
        head = _head_config(model.get("heads", {}))
        tk = dict(model.get("transformer_kwargs", {}))
        if tk.get("add_position_embedding", False):
            raise ValueError("transformer add_position_embedding=True is not supported")
        return cls(
            observation_tokenizers=tuple(obs),
            task_tokenizers=tuple(tasks),
            readouts=tuple((k, int(v)) for k, v in model.get("readouts", {}).items()),
            token_embedding_size=int(model["token_embedding_size"]),
            num_layers=int(tk["num_layers"]),
            mlp_dim=int(tk["mlp_dim"]),
            num_attention_heads=int(tk["num_attention_heads"]),
            dropout_rate=float(tk.get("dropout_rate", 0.0)),
            attention_dropout_rate=float(tk.get("attention_dropout_rate", 0.0)),
            max_horizon=int(model.get("max_horizon", 10)),
            repeat_task_tokens=bool(model.get("repeat_task_tokens", False)),
            use_correct_attention=bool(model.get("use_correct_attention", False)),
            head=head,
        )

    def to_model_dict(self) -> dict[str, Any]:
        """The ``config["model"]`` ModuleSpec tree (Octo's JSON layout)."""

        def spec(module, name, **kwargs):
            return {"args": [], "kwargs": kwargs, "module": module, "name": name}

        comp = "octo.model.components"
        obs = {}
        for t in self.observation_tokenizers:
            ekw = {}
            if t.patch_size != 16:
                ekw["patch_size"] = t.patch_size
            if t.img_norm_type != "default":
                ekw["img_norm_type"] = t.img_norm_type
            obs[t.name] = spec(
                f"{comp}.tokenizers",
                "ImageTokenizer",
                encoder=spec(f"{comp}.vit_encoders", t.encoder, **ekw),
                obs_stack_keys=list(t.obs_stack_keys),
                task_stack_keys=list(t.task_stack_keys),
            )
        tasks = {
            t.name: spec(
                f"{comp}.tokenizers",
                "LanguageTokenizer",
                encoder=t.encoder,
                finetune_encoder=t.finetune_encoder,
            )
            for t in self.task_tokenizers
        }
        h = dataclasses.asdict(self.head)
        return {
            "heads": {
                "action": spec(f"{comp}.action_heads", "DiffusionActionHead", use_map=False, **h)
            },
            "max_horizon": self.max_horizon,
            "observation_tokenizers": obs,
            "readouts": dict(self.readouts),
            "repeat_task_tokens": self.repeat_task_tokens,
            "task_tokenizers": tasks,
            "token_embedding_size": self.token_embedding_size,
            "transformer_kwargs": {
                "num_layers": self.num_layers,
                "mlp_dim": self.mlp_dim,
                "num_attention_heads": self.num_attention_heads,
                "dropout_rate": self.dropout_rate,
                "attention_dropout_rate": self.attention_dropout_rate,
                "add_position_embedding": False,
            },
            "use_correct_attention": self.use_correct_attention,
        }


def _image_tokenizer_config(name: str, spec: dict[str, Any]) -> ImageTokenizerConfig:
    """An ``ImageTokenizer`` ModuleSpec with a SmallStem16 encoder; raises on other options."""
    if spec.get("name") != "ImageTokenizer":
        raise ValueError(f"observation tokenizer {name!r}: unsupported {spec.get('name')!r}")
    kw = spec.get("kwargs", {})
    enc = kw.get("encoder", {})
    enc_name = enc.get("name") if isinstance(enc, dict) else enc
    if enc_name not in ("SmallStem16",):
        raise ValueError(f"observation tokenizer {name!r}: unsupported encoder {enc_name!r}")
    ekw = enc.get("kwargs", {}) if isinstance(enc, dict) else {}
    if ekw.get("use_film"):
        raise ValueError("SmallStem16 option use_film=True is not supported")
    unsupported = {
        "use_token_learner": bool(kw.get("use_token_learner", False)),
        "conditioning_type": kw.get("conditioning_type", "none") != "none",
        "task_film_keys": bool(kw.get("task_film_keys", ())),
    }
    for opt, used in unsupported.items():
        if used:
            raise ValueError(f"ImageTokenizer option {opt}={kw[opt]!r} is not supported")
    return ImageTokenizerConfig(
        name=name,
        obs_stack_keys=tuple(kw.get("obs_stack_keys", ())),
        task_stack_keys=tuple(kw.get("task_stack_keys", ())),
        encoder=enc_name,
        patch_size=int(ekw.get("patch_size", 16)),
        img_norm_type=ekw.get("img_norm_type", "default"),
    )


def _language_tokenizer_config(
    name: str, spec: dict[str, Any], base_dir
) -> LanguageTokenizerConfig:
    """A ``LanguageTokenizer`` ModuleSpec; its T5 config resolved (``resolve_t5_config``)."""
    if spec.get("name") != "LanguageTokenizer":
        raise ValueError(f"task tokenizer {name!r}: unsupported {spec.get('name')!r}")
    kw = spec.get("kwargs", {})
    enc = kw.get("encoder", "t5-base")
    return LanguageTokenizerConfig(
        name=name,
        encoder=enc,
        t5=resolve_t5_config(enc, base_dir),
        finetune_encoder=bool(kw.get("finetune_encoder", False)),
    )


def _head_config(heads: dict[str, Any]) -> DiffusionHeadConfig:
    """The one ``DiffusionActionHead`` named "action" (v1.0's ``pred_horizon`` accepted)."""
    if set(heads) != {"action"} or heads["action"].get("name") != "DiffusionActionHead":
        raise ValueError(
            f"only a single DiffusionActionHead named 'action' is supported, got "
            f"{ {k: v.get('name') for k, v in heads.items()} }"
        )
    hkw = dict(heads["action"].get("kwargs", {}))
    if "pred_horizon" in hkw:  # v1.0 name
        hkw["action_horizon"] = hkw.pop("pred_horizon")
    if hkw.pop("use_map", False):
        raise ValueError("DiffusionActionHead with use_map=True is not supported")
    known = {f.name for f in dataclasses.fields(DiffusionHeadConfig)}
    unknown = set(hkw) - known
    if unknown:
        raise ValueError(f"unknown DiffusionActionHead kwargs {sorted(unknown)}")
    return DiffusionHeadConfig(**hkw)


# --------------------------------------------------------------------------------------
# Named configs

_VIT_SIZES = {  # Octo's common_transformer_sizes (the ones used here)
    "vit_s": dict(token_embedding_size=384, num_layers=12, mlp_dim=1536, num_attention_heads=6),
    "vit_b": dict(token_embedding_size=768, num_layers=12, mlp_dim=3072, num_attention_heads=12),
}

_PRIMARY = ImageTokenizerConfig("primary", ("image_primary",), ("image_primary",))
_WRIST = ImageTokenizerConfig("wrist", ("image_wrist",), ("image_wrist",))
_LANG = LanguageTokenizerConfig("language", "t5-base", T5_BASE)


def _released(size: str, v15: bool) -> OctoConfig:
    return OctoConfig(
        observation_tokenizers=(_PRIMARY, _WRIST),
        task_tokenizers=(_LANG,),
        readouts=(("action", 1),),
        max_horizon=10,
        repeat_task_tokens=v15,
        use_correct_attention=v15,
        head=DiffusionHeadConfig(dropout_rate=0.0 if v15 else 0.1),
        **_VIT_SIZES[size],
    )


CONFIGS: dict[str, OctoConfig] = {
    "octo-small-1.5": _released("vit_s", True),
    "octo-base-1.5": _released("vit_b", True),
    "octo-base": _released("vit_b", False),
    "octo-small": _released("vit_s", False),
    # Test sizes: odd sizes so shape bugs surface.
    "octo-tiny": OctoConfig(
        observation_tokenizers=(_PRIMARY, _WRIST),
        task_tokenizers=(LanguageTokenizerConfig("language", "octo-tiny-t5", TINY_T5),),
        readouts=(("action", 1),),
        token_embedding_size=24,
        num_layers=2,
        mlp_dim=40,
        num_attention_heads=3,
        repeat_task_tokens=True,
        use_correct_attention=True,
        head=DiffusionHeadConfig(hidden_dim=20, num_blocks=2, time_dim=8),
    ),
}
# The tiny v1.0 variant: no repeated language tokens, v1.0's attention rule.
CONFIGS["octo-tiny-v1"] = dataclasses.replace(
    CONFIGS["octo-tiny"], repeat_task_tokens=False, use_correct_attention=False
)

#: Image sizes and window of the released models' example batch.
RELEASED_IMAGE_SIZES = {"image_primary": 256, "image_wrist": 128}


def get_config(name: str) -> OctoConfig:
    """A named config; unknown names raise with the closest known names."""
    if name not in CONFIGS:
        close = difflib.get_close_matches(name, list(CONFIGS), n=3, cutoff=0.3)
        raise KeyError(
            f"unknown Octo config {name!r}; known: {sorted(CONFIGS)}"
            + (f"; did you mean {close}?" if close else "")
        )
    return CONFIGS[name]
