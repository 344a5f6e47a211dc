"""Every policy the project can build, by name: ``create_policy(name, path, **options)``.

    analytic     ``BoxStatisticPolicy(**options)`` (no weights: demos and tests)
    octo         an Octo checkpoint: a folder (absolute, relative to the current directory,
                 ``~``) or ``hf://owner/name``; ``dataset`` picks the action statistics;
                 the other options go to ``OctoPolicy``
    kitchenette  the kitchenette's small Octo (``path`` default: the shipped checkpoint)
    libero       a LIBERO Octo trained here (``experiments/train_libero_policy.py``); its
                 metadata lists the instructions it knows
    openvla      a local openvla-7b folder (torch); ``unnorm_key`` picks the action
                 statistics; the other options go to ``load_openvla``
    octo_random  an Octo of a released size (``config``) with random weights (timings and
                 tests: no checkpoint); see ``octo_random``
    remote       the policy an openpi-protocol server serves (``path``: ``ws://host:port``),
                 through openpi-client; the options go to ``RemotePolicy`` (``keys``, ...)

    trained = create_policy("octo", "hf://rail-berkeley/octo-small-1.5", dataset="bridge_dataset")
    trained.policy      # a Policy
    trained.metadata    # what a server announces about it: {"checkpoint", "dataset", ...}

Every policy the package builds is built here: no other module constructs an ``OctoPolicy``
or a ``BoxStatisticPolicy`` (``tests/test_layers.py`` checks), and loading a checkpoint
(paths, Hugging Face repositories, training steps) happens here, not in the adapters.
``LOCALIZERS`` and ``create_localizer`` do the same for localizers: the library's and the
ones a simulator provides (the kitchenette's oracle).

The builders import what they load (the Octo model, torch and transformers, the kitchenette
package) when they are called, so importing this module imports none of them. ``POLICIES``
resolves its built-in names from ``POLICY_BUILTINS`` (see ``byovla_jax.registry``); code
outside the package adds a policy with ``POLICIES.register(name)``: a builder ``(path="",
**options) -> TrainedPolicy``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from byovla_jax.localize.base import LOCALIZERS as LIBRARY_LOCALIZERS
from byovla_jax.localize.base import Localizer
from byovla_jax.policies.base import Policy
from byovla_jax.registry import Registry
from byovla_jax.settings import check_options, keyword_names


@dataclasses.dataclass(frozen=True)
class TrainedPolicy:
    """A built policy and what a server announces about it (checkpoint, dataset, ...)."""

    policy: Policy
    metadata: Mapping[str, Any] = dataclasses.field(default_factory=dict)


def analytic(path: str = "", **options: Any) -> TrainedPolicy:
    """``BoxStatisticPolicy(**options)`` (a ``box`` given as a list becomes a tuple)."""
    if path:
        raise ValueError(f"the analytic policy has no weights to load; got the path {path!r}")
    from byovla_jax.policies.analytic import BoxStatisticPolicy

    check_options(options, keyword_names(BoxStatisticPolicy), "the analytic policy")
    if "box" in options and not isinstance(options["box"], str):
        options["box"] = tuple(float(x) for x in options["box"])
    return TrainedPolicy(BoxStatisticPolicy(**options))


def _octo_policy(model: Any, **options: Any) -> Policy:
    """``OctoPolicy(model, **options)``; an option it does not take is a ValueError."""
    from byovla_jax.policies.octo import OctoPolicy

    check_options(options, keyword_names(OctoPolicy), "the Octo policy")
    return OctoPolicy(model, **options)


def octo(
    path: str = "",
    *,
    dataset: str = "",
    step: int | None = None,
    tokenizer: Any = None,
    **options: Any,
) -> TrainedPolicy:
    """An Octo checkpoint: ``OctoPolicy(load_octo(path, step), dataset=dataset, **options)``.

    Args:
      path: a checkpoint folder (absolute, relative to the current directory, ``~``) or
        ``hf://owner/name`` (a Hugging Face repository, downloaded once into its cache).
      dataset: the action statistics (a name in the checkpoint's ``dataset_statistics``);
        "" takes the adapter's default.
      step: the ``<step>/default`` folder of a training run (None: the largest).
      tokenizer: for the language instruction (see ``OctoPolicy``); None: the checkpoint's.
      options: the other ``OctoPolicy`` settings (``window``, ``warm_filter``, ...).
    """
    if not path:
        raise ValueError("the octo policy needs a checkpoint: a folder or an hf://owner/name path")
    from byovla_jax.models.octo import load_octo

    model = load_octo(path, step, tokenizer=tokenizer)
    policy = _octo_policy(
        model, tokenizer=tokenizer, **({"dataset": dataset} if dataset else {}), **options
    )
    return TrainedPolicy(policy, {"checkpoint": str(path), "dataset": policy.dataset})


def kitchenette(path: str = "", *, dataset: str = "", **options: Any) -> TrainedPolicy:
    """The kitchenette Octo of checkpoint ``path`` (default: the shipped one) with the
    action statistics ``dataset`` ("": the kitchenette's); ``options`` go to ``OctoPolicy``
    (``window``, ...)."""
    from byovla_jax.kitchenette import policy as kitchenette_policy

    checkpoint = str(path or kitchenette_policy.SHIPPED_CHECKPOINT)
    model = kitchenette_policy.load_model(checkpoint)
    policy = _octo_policy(model, dataset=dataset or kitchenette_policy.DATASET_NAME, **options)
    return TrainedPolicy(policy, {"checkpoint": checkpoint, "dataset": policy.dataset})


def _fixed_tokens(text: str, length: int = 16) -> tuple[Any, Any]:
    """A toy tokenizer for random weights: every text becomes the same 16 ids (int32)."""
    import numpy as np

    return np.ones(length, np.int32), np.ones(length, np.int32)


def _word_tokens(text: str) -> tuple[list[int], list[int]]:
    """A toy tokenizer for random weights: one id per word (within the tiny T5's vocabulary)
    and the end token, so different texts give different ids."""
    from byovla_jax.models.octo.configs import TINY_T5

    ids = [2 + sum(map(ord, w)) % (TINY_T5.vocab_size - 2) for w in text.split()] + [1]
    return ids, [1] * len(ids)


# ``octo_random``'s tokenizers by name (random weights have no vocabulary of their own).
TOY_TOKENIZERS: Mapping[str, Any] = {"fixed": _fixed_tokens, "words": _word_tokens}


def _random_octo_model(
    config: str,
    image_size: int | None,
    window: int,
    seed: int,
    dataset: str,
    gripper: bool,
    primary_only: bool,
    tiny_language: bool,
):
    """A freshly initialised ``OctoModel`` of the named config (weights on the device) with
    unit action statistics (mean 0, std 1) under ``dataset``; see ``octo_random``."""
    import jax
    import jax.numpy as jnp

    from byovla_jax.models.octo import OctoModel, get_config, make_example_batch
    from byovla_jax.models.octo.configs import TINY_T5, LanguageTokenizerConfig

    octo_config = get_config(config)
    if primary_only:
        cameras = tuple(t for t in octo_config.observation_tokenizers if t.name == "primary")
        octo_config = dataclasses.replace(octo_config, observation_tokenizers=cameras)
    if tiny_language:
        language = (LanguageTokenizerConfig("language", "tiny", TINY_T5),)
        octo_config = dataclasses.replace(octo_config, task_tokenizers=language)
    sizes = None if image_size is None else {"image_primary": int(image_size)}
    example = make_example_batch(octo_config, sizes, window=window)
    a = octo_config.head.action_dim
    action = {"mean": [0.0] * a, "std": [1.0] * a, "mask": [True] * (a - 1) + [not gripper]}
    stats = {dataset: {"action": action}}
    model = OctoModel.from_config(
        octo_config, example, jax.random.key(seed), dataset_statistics=stats
    )
    # Device arrays once: on an accelerator numpy weights would be transferred on every call.
    model.params = jax.tree.map(jnp.asarray, model.params)
    return model


def octo_random(
    path: str = "",
    *,
    config: str = "octo-small-1.5",
    image_size: int | None = None,
    window: int = 1,
    seed: int = 0,
    dataset: str = "random",
    gripper: bool = True,
    primary_only: bool = False,
    tiny_language: bool = False,
    tokenizer: str = "fixed",
    **options: Any,
) -> TrainedPolicy:
    """An Octo of a released size with random weights (timings, tests; no checkpoint).

    Args:
      path: must be empty (nothing is loaded).
      config: a name of ``models.octo.configs`` ("octo-small-1.5", "octo-base-1.5", ...).
      image_size: the primary camera's side in pixels (None: the release's 256).
      window: the observation window of the example batch and of the policy.
      seed: the key of the initialisation (``jax.random.key(seed)``).
      dataset: the name of the unit action statistics (mean 0, std 1).
      gripper: the last action dimension is a gripper command, left normalised (mask False).
      primary_only: keep only the primary camera's tokenizer.
      tiny_language: a tiny T5 encoder in place of the config's (cheap; GradCAM's timing).
      tokenizer: a name in ``TOY_TOKENIZERS``: "fixed" (the same ids for every text) or
        "words" (one id per word).
      options: the other ``OctoPolicy`` settings (``use_wrist``, ...).
    """
    if path:
        raise ValueError(f"the octo_random policy loads no weights; got the path {path!r}")
    if tokenizer not in TOY_TOKENIZERS:
        raise ValueError(f"tokenizer must be one of {sorted(TOY_TOKENIZERS)}, got {tokenizer!r}")
    model = _random_octo_model(
        config, image_size, window, seed, dataset, gripper, primary_only, tiny_language
    )
    policy = _octo_policy(
        model, tokenizer=TOY_TOKENIZERS[tokenizer], dataset=dataset, window=window, **options
    )
    metadata = {"checkpoint": f"random:{config}", "seed": seed, "dataset": dataset}
    return TrainedPolicy(policy, metadata)


def openvla(path: str = "", *, unnorm_key: str = "bridge_orig", **options: Any) -> TrainedPolicy:
    """``load_openvla(path, unnorm_key=unnorm_key, **options)``: a local openvla-7b folder."""
    if not path:
        raise ValueError("the openvla policy needs a checkpoint: a local openvla-7b folder")
    from byovla_jax.policies.openvla import load_openvla

    policy = load_openvla(path, unnorm_key=unnorm_key, **options)
    return TrainedPolicy(policy, {"checkpoint": str(path), "unnorm_key": unnorm_key})


def libero(path: str = "", *, dataset: str = "", **options: Any) -> TrainedPolicy:
    """The LIBERO Octo of checkpoint ``path`` ("": the shipped one,
    ``libero.policy.SHIPPED_CHECKPOINT``; ``experiments/train_libero_policy.py`` writes
    others) with the action statistics ``dataset`` ("": the LIBERO suite's); its
    metadata carries the instructions it was trained on (``instructions.json``);
    ``options`` go to ``OctoPolicy``."""
    import json
    import pathlib

    from byovla_jax.libero.policy import SHIPPED_CHECKPOINT
    from byovla_jax.models.octo import load_octo

    path = path or str(SHIPPED_CHECKPOINT)
    model = load_octo(path)
    dataset = dataset or next(iter(model.dataset_statistics))
    options.setdefault("resize_method", "area")  # the training frames' (OpenCV INTER_AREA)
    policy = _octo_policy(model, dataset=dataset, **options)
    texts = pathlib.Path(path).expanduser() / "instructions.json"
    instructions = json.loads(texts.read_text()) if texts.is_file() else []
    return TrainedPolicy(
        policy, {"checkpoint": str(path), "dataset": policy.dataset, "instructions": instructions}
    )


def remote(path: str = "", **options: Any) -> TrainedPolicy:
    """``RemotePolicy(path, **options)``: the policy served at ``ws://host:port``; its
    metadata is the server's (``upstream``) and the address."""
    if not path:
        raise ValueError("the remote policy needs the server's address: ws://host:port")
    from byovla_jax.policies.remote import RemotePolicy

    check_options(options, keyword_names(RemotePolicy), "the remote policy")
    policy = RemotePolicy(path, **options)
    upstream = policy.metadata.get("policy")
    return TrainedPolicy(
        policy, {"remote": policy.uri, "dataset": policy.dataset, "upstream": upstream}
    )


# policy name -> its builder, as "module:attribute" (resolved on first use).
POLICY_BUILTINS: Mapping[str, str] = {
    "analytic": "byovla_jax.factory:analytic",
    "octo": "byovla_jax.factory:octo",
    "kitchenette": "byovla_jax.factory:kitchenette",
    "libero": "byovla_jax.factory:libero",
    "openvla": "byovla_jax.factory:openvla",
    "octo_random": "byovla_jax.factory:octo_random",
    "remote": "byovla_jax.factory:remote",
}
POLICIES: Registry[TrainedPolicy] = Registry("policy", POLICY_BUILTINS)


def create_policy(name: str, path: str = "", **options: Any) -> TrainedPolicy:
    """The policy ``name`` (a name in ``POLICIES``) loaded from ``path`` with ``options``.

    Raises:
      KeyError: an unknown name (the message lists the close and the known names).
      ValueError: a policy that needs a path got none, or an option it does not take (the
        message names it and the known ones).
      byovla_jax.paths.PathError: the checkpoint is missing or incomplete (names the path).
    """
    return POLICIES.create(name, str(path or ""), **options)


# Every localizer by name: the library's (``byovla_jax.localize.LOCALIZERS``, whose "oracle"
# reads the truth a simulator's frames carry: ``byovla_jax.benchmark.oracle``), and none more.
LOCALIZER_BUILTINS: Mapping[str, str] = {}
LOCALIZERS: Registry[Localizer] = Registry(
    "localizer", LOCALIZER_BUILTINS, parent=LIBRARY_LOCALIZERS
)


def create_localizer(name: str, **options: Any) -> Localizer:
    """The localizer ``name`` (a name in ``LOCALIZERS``) built with ``options``.

    Raises:
      KeyError: an unknown name (the message lists the close and the known names).
      ValueError: an option the localizer does not take (names it and the known ones), or a
        localizer whose module cannot be imported.
    """
    factory = LOCALIZERS.get(name)
    check_options(options, keyword_names(factory), f"the localizer {name!r}")
    return factory(**options)
