"""One policy factory: every policy the project builds, by name, with what a server announces."""

import subprocess
import sys

import pytest
from fixture_paths import REPO

from byovla_jax import paths, registry
from byovla_jax.factory import POLICIES, POLICY_BUILTINS, TrainedPolicy, create_policy
from byovla_jax.kitchenette.policy import DATASET_NAME, SHIPPED_CHECKPOINT
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.policies.octo import OctoPolicy


def test_every_policy_is_registered_in_the_factory_only():
    assert POLICIES.names() == [
        "analytic", "kitchenette", "libero", "octo", "octo_random", "openvla", "remote"
    ]
    assert set(POLICY_BUILTINS) == set(POLICIES.names())


def test_importing_the_factory_imports_no_heavy_module():
    code = (
        "import sys, byovla_jax.factory; "
        "print(sorted(m for m in ('torch', 'transformers', 'byovla_jax.kitchenette', "
        "'byovla_jax.models.octo', 'byovla_jax.policies.openvla') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "[]"


def test_analytic_policy_with_options_from_a_config():
    trained = create_policy("analytic", box=[0.0, 0.5, 0.0, 1.0], noise_std=0.0)
    assert isinstance(trained, TrainedPolicy) and trained.metadata == {}
    assert isinstance(trained.policy, BoxStatisticPolicy) and trained.policy.deterministic


@pytest.mark.parametrize(
    "call, error, message",
    [
        (lambda: create_policy("analytik"), KeyError, "did you mean 'analytic'"),
        (lambda: create_policy("octo"), ValueError, "octo policy needs a checkpoint"),
        (lambda: create_policy("openvla"), ValueError, "openvla policy needs a checkpoint"),
        (lambda: create_policy("analytic", "/w"), ValueError, "no weights to load; got the path"),
        (lambda: create_policy("octo", "~/no-octo"), paths.PathError, "no-octo"),
        (lambda: create_policy("kitchenette", "/no/ckpt"), paths.PathError, "no kitchenette"),
        (
            lambda: create_policy("analytic", gian=2.0),
            ValueError,
            r"unknown option\(s\) 'gian' of the analytic policy; did you mean 'gain'",
        ),
        (lambda: create_policy("octo_random", "/w"), ValueError, "loads no weights"),
        (
            lambda: create_policy("octo_random", config="octo-tiny", tokenizer="t5"),
            ValueError,
            "tokenizer must be one of",
        ),
        (
            lambda: create_policy("octo_random", config="octo-tiny", windw=2),
            ValueError,
            r"unknown option\(s\) 'windw' of the Octo policy",
        ),
    ],
)
def test_clear_errors(call, error, message):
    with pytest.raises(error, match=message):
        call()


@pytest.mark.slow
def test_kitchenette_and_octo_load_the_shipped_checkpoint_and_say_so():
    kitchen = create_policy("kitchenette")
    assert isinstance(kitchen.policy, OctoPolicy) and kitchen.policy.dataset == DATASET_NAME
    assert kitchen.metadata == {"checkpoint": str(SHIPPED_CHECKPOINT), "dataset": DATASET_NAME}
    octo = create_policy("octo", SHIPPED_CHECKPOINT, dataset=DATASET_NAME, warm_filter=True)
    assert octo.policy.warm_filter and octo.policy.model.directory == SHIPPED_CHECKPOINT
    assert octo.metadata == {"checkpoint": str(SHIPPED_CHECKPOINT), "dataset": DATASET_NAME}
    assert create_policy("kitchenette", warm_filter=True).policy.warm_filter


def test_a_registry_takes_its_builtins_as_a_table():
    table = registry.Registry("thing", {"analytic": "byovla_jax.factory:analytic"})
    assert table.names() == ["analytic"] and table.get("analytic") is POLICIES.get("analytic")
    assert registry.Registry("thing").names() == []


def test_a_child_registry_answers_its_parent_names_and_its_own():
    parent = registry.Registry("thing", {"analytic": "byovla_jax.factory:analytic"})
    child = registry.Registry("thing", {"octo": "byovla_jax.factory:octo"}, parent=parent)
    assert child.names() == ["analytic", "octo"] and "analytic" in child and "octo" not in parent
    assert child.get("analytic") is parent.get("analytic")
    parent.register("late")(dict)  # added to the parent later: the child sees it too
    assert child.get("late") is dict
    with pytest.raises(ValueError, match="registered twice"):
        child.register("analytic")(dict)
    with pytest.raises(KeyError, match="did you mean 'octo'"):
        child.get("octa")
    with pytest.raises(ValueError, match="already in the parent"):
        registry.Registry("thing", {"analytic": "x:y"}, parent=parent)


def test_a_random_octo_of_a_named_size_comes_from_the_factory():
    import jax
    import numpy as np

    options = {"config": "octo-tiny", "image_size": 64, "seed": 3, "tokenizer": "words"}
    trained = create_policy("octo_random", primary_only=True, window=2, **options)
    policy = trained.policy
    assert isinstance(policy, OctoPolicy) and policy.window == 2 and policy.dataset == "random"
    assert policy.image_size == (64, 64) and not policy.use_wrist
    assert trained.metadata == {"checkpoint": "random:octo-tiny", "seed": 3, "dataset": "random"}
    assert not bool(np.asarray(policy.stats["mask"])[-1])  # the gripper stays normalised
    images = np.zeros((2, 64, 64, 3), np.uint8)
    actions = policy.sample_actions(jax.random.key(0), images, "pick up the cup", 3)
    head = policy.model.octo_config.head
    assert actions.shape == (2, 3, head.action_horizon, head.action_dim)
    again = create_policy("octo_random", primary_only=True, window=2, **options).policy
    same = jax.tree.map(np.array_equal, policy.model.params, again.model.params)
    assert all(jax.tree.leaves(same))  # the seed fixes the weights
