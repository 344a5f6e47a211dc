"""OpenVLA adapter: action de-tokenisation, batched greedy decoding, the policy contract.

The end-to-end tests build tiny random vision-language models offline (no downloads):
a Llava-style model from transformers with a 32064-token vocabulary and its processor,
and a Prismatic-style model (image patches inserted after BOS, like openvla-7b's remote
code, which refuses cached steps with batch > 1). Their output heads are restricted to
the 256 action tokens, as a trained OpenVLA's effectively are.
"""

from __future__ import annotations

import json
import os

import jax.numpy as jnp
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from openvla_utils import (  # noqa: E402
    PATCH,
    SIZE,
    TOY_STATS,
    TinyPrismatic,
    action_head_only,
    text_config,
    tokenizer,
    write_tiny_checkpoint,
)
from transformers import (  # noqa: E402
    CLIPVisionConfig,
    LlavaConfig,
    LlavaForConditionalGeneration,
    LlavaProcessor,
)
from transformers.models.clip.image_processing_pil_clip import CLIPImageProcessorPil  # noqa: E402

from byovla_jax.policies import openvla as ov  # noqa: E402


@pytest.fixture(scope="module")
def llava():
    """(model, processor) for a tiny Llava with a 32064 vocabulary."""
    torch.manual_seed(0)
    tok = tokenizer("left")
    image_token = tok.convert_tokens_to_ids("<image>")
    cfg = LlavaConfig(
        vision_config=CLIPVisionConfig(
            hidden_size=16,
            intermediate_size=24,
            num_hidden_layers=1,
            num_attention_heads=2,
            image_size=SIZE,
            patch_size=PATCH,
            initializer_range=0.3,
        ),
        text_config=text_config(),
        image_token_id=image_token,
        vision_feature_select_strategy="full",
        vision_feature_layer=-1,
    )
    model = LlavaForConditionalGeneration(cfg).eval()
    action_head_only(model.lm_head)
    image_processor = CLIPImageProcessorPil(
        size={"height": SIZE, "width": SIZE},
        do_center_crop=False,
        image_mean=[0.5] * 3,
        image_std=[0.5] * 3,
    )
    processor = LlavaProcessor(
        image_processor=image_processor,
        tokenizer=tok,
        patch_size=PATCH,
        vision_feature_select_strategy="full",
        num_additional_image_tokens=1,
    )
    return model, processor


def _llava_policy(llava, **kw) -> ov.OpenVLAPolicy:
    model, processor = llava
    return ov.OpenVLAPolicy(
        model,
        processor=processor,
        image_size=SIZE,
        prompt_template="<image>\n" + ov.PROMPT_TEMPLATE,
        **kw,
    )


@pytest.fixture(scope="module")
def prismatic_policy():
    return ov.OpenVLAPolicy(TinyPrismatic().eval(), tokenizer=tokenizer("right"), image_size=SIZE)


def _frames(n: int, seed: int = 0, shape=(37, 45)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, *shape, 3), dtype=np.uint8)


# -- de-tokenisation and un-normalisation ----------------------------------------------


def test_bin_centers_by_hand():
    c = ov.bin_centers()
    assert c.shape == (255,)
    np.testing.assert_allclose(c[[0, 127, 254]], [-1 + 1 / 255, 0.0, 1 - 1 / 255], atol=1e-12)


def test_tokens_to_normalized_by_hand():
    # 32000 - t - 1 -> bin: 31999 -> 0, 31872 -> 127, 31745 -> 254, 31744 -> 255 -> 254 (clip),
    # 32010 -> -11 -> 0 (clip), 5 -> 31994 -> 254 (clip)
    tokens = torch.tensor([31999, 31872, 31745, 31744, 32010, 5])
    got = ov.tokens_to_normalized(tokens).numpy()
    want = [-1 + 1 / 255, 0.0, 1 - 1 / 255, 1 - 1 / 255, -1 + 1 / 255, 1 - 1 / 255]
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert got.dtype == np.float32


def test_unnormalize_bridge_by_hand():
    stats = ov.BUILTIN_ACTION_STATS["bridge_orig"]
    q01, q99 = np.array(stats.q01), np.array(stats.q99)
    n = torch.tensor([[-1.0] * 7, [0.0] * 7, [1.0] * 7, [0.5] * 7])
    got = ov.unnormalize(n, stats).numpy()
    np.testing.assert_allclose(got[0, :6], q01[:6], atol=1e-7)  # n = -1 -> q01
    np.testing.assert_allclose(got[1, :6], (q01[:6] + q99[:6]) / 2, atol=1e-7)  # 0 -> midpoint
    np.testing.assert_allclose(got[2, :6], q99[:6], atol=1e-7)  # 1 -> q99
    np.testing.assert_allclose(got[3, 0], 0.75 * 0.028310 + 0.25 * -0.028727, atol=1e-7)
    np.testing.assert_allclose(got[:, 6], [-1.0, 0.0, 1.0, 0.5])  # gripper is masked off


def test_token_ids_to_bridge_actions_end_to_end(prismatic_policy):
    # token 31872 -> bin 127 -> n = 0 -> the midpoint of [q01, q99]; gripper keeps n
    tokens = torch.tensor([[31872] * 6 + [31999]])
    got = prismatic_policy.decode_actions(tokens).numpy()[0]
    s = ov.BUILTIN_ACTION_STATS["bridge_orig"]
    np.testing.assert_allclose(got[:6], (np.array(s.q01[:6]) + s.q99[:6]) / 2, atol=1e-7)
    np.testing.assert_allclose(got[6], -1 + 1 / 255, atol=1e-6)


def test_stats_from_checkpoint_take_precedence_and_unknown_key_lists_known():
    ckpt = {"my_robot": {"action": {"q01": [0.0, -1.0], "q99": [2.0, 1.0], "mask": [True, False]}}}
    stats = ov.resolve_action_stats("my_robot", ckpt)
    assert stats.action_dim == 2 and stats.mask == (True, False)
    np.testing.assert_allclose(
        ov.unnormalize(torch.tensor([0.0, 0.25]), stats).numpy(), [1.0, 0.25]
    )
    with pytest.raises(
        ValueError, match=r"unknown action statistics key 'bridge'.*bridge_orig.*my_robot"
    ):
        ov.resolve_action_stats("bridge", ckpt)


def test_policy_rejects_wrong_statistics_key(prismatic_policy):
    with pytest.raises(ValueError, match="known keys: bridge_orig"):
        ov.OpenVLAPolicy(
            prismatic_policy.model, tokenizer=tokenizer("right"), action_stats="fractal"
        )


# -- padding helpers ---------------------------------------------------------------------


def test_append_suffix_token_left_and_right():
    right_ids = torch.tensor([[1, 5, 6], [1, 7, 0]])
    right_mask = torch.tensor([[1, 1, 1], [1, 1, 0]])
    ids, mask = ov.append_token(right_ids, right_mask, 9)
    assert ids.tolist() == [[1, 5, 6, 9], [1, 7, 9, 0]]
    assert mask.tolist() == [[1, 1, 1, 1], [1, 1, 1, 0]]
    left_ids = torch.tensor([[1, 5, 6], [0, 1, 9]])  # row 1 already ends with the suffix
    left_mask = torch.tensor([[1, 1, 1], [0, 1, 1]])
    ids, mask = ov.append_token(left_ids, left_mask, 9)
    assert ids.tolist() == [[1, 5, 6, 9], [0, 0, 1, 9]]
    assert mask.tolist() == [[1, 1, 1, 1], [0, 0, 1, 1]]
    with pytest.raises(ValueError, match="neither left- nor right-padded"):
        ov.padding_side(torch.tensor([[1, 0, 1]]))


def test_resize_is_whole_frame_no_centre_crop():
    frame = np.zeros((1, 256, 320, 3), np.uint8)
    frame[:, :, :160] = 255  # left half white
    x = ov.resize_batch(torch.from_numpy(frame), 224)
    assert x.shape == (1, 3, 224, 224)
    np.testing.assert_allclose(x[0, :, :, :100].numpy(), 1.0, atol=1e-6)  # no crop: half stays half
    np.testing.assert_allclose(x[0, :, :, 124:].numpy(), 0.0, atol=1e-6)
    pix = ov.Normalization()(x)
    assert pix.shape == (1, 6, 224, 224)  # DINOv2 and SigLIP statistics, channel-stacked
    np.testing.assert_allclose(
        pix[0, :, 0, 0].numpy(),
        [(1 - 0.485) / 0.229, (1 - 0.456) / 0.224, (1 - 0.406) / 0.225, 1, 1, 1],
        rtol=1e-5,
    )


def test_arrays_cross_the_boundary_without_copies():
    frames = jnp.asarray(_frames(2))
    t = ov.to_torch(frames, torch.device("cpu"))
    assert t.data_ptr() == frames.unsafe_buffer_pointer()  # dlpack, shared memory
    host = _frames(2)
    assert ov.to_torch(host, torch.device("cpu")).data_ptr() == host.ctypes.data
    actions = torch.randn(3, 7)
    back = ov.to_jax(actions)
    assert back.unsafe_buffer_pointer() == actions.data_ptr()
    np.testing.assert_array_equal(np.asarray(back), actions.numpy())


def test_device_and_dtype_choice(key):
    policy = ov.OpenVLAPolicy(
        TinyPrismatic(),
        tokenizer=tokenizer("right"),
        image_size=SIZE,
        device="cpu",
        dtype=torch.bfloat16,
    )
    assert policy.dtype == torch.bfloat16 and policy.device.type == "cpu"
    actions = policy.sample_actions(key, _frames(2), "move left", 1)
    assert actions.dtype == jnp.float32 and actions.shape == (2, 1, 1, 7)


# -- end to end on tiny models -----------------------------------------------------------


def test_llava_batch_gives_distinct_actions_equal_to_one_by_one(llava, key):
    policy = _llava_policy(llava)
    frames = _frames(4)
    batch = np.asarray(policy.sample_actions(key, frames, "put the spoon on the towel", 3))
    assert batch.shape == (4, 3, 1, 7) and batch.dtype == np.float32
    np.testing.assert_array_equal(batch[:, 0], batch[:, 2])  # K copies of one greedy action
    rows = batch[:, 0, 0]
    assert len({tuple(r) for r in rows}) == 4, rows  # every frame gets its own action
    for i in range(4):
        alone = np.asarray(
            policy.sample_actions(key, frames[i : i + 1], "put the spoon on the towel", 1)
        )
        np.testing.assert_allclose(alone[0, 0, 0], rows[i], atol=1e-6)
    # JAX input goes through dlpack and gives the same actions
    via_jax = np.asarray(
        policy.sample_actions(key, jnp.asarray(frames), "put the spoon on the towel", 1)
    )
    np.testing.assert_array_equal(via_jax[:, 0], batch[:, 0])


@pytest.mark.parametrize("side", ["left", "right"])
def test_padded_prompts_decode_like_single_rows_llava(llava, side):
    model, processor = llava
    processor.tokenizer.padding_side = side
    try:
        policy = _llava_policy(llava)
        prompts = [
            policy.prompt(t)
            for t in ("pick up the red cup", "move left", "put the carrot in the pot")
        ]
        frames = _frames(3, seed=1)
        ids, mask, _ = policy.encode(ov.to_torch(frames, policy.device), prompts)
        assert ov.padding_side(mask) == side and not bool(mask.all())  # really padded
        batch = policy.action_tokens(frames, prompts)
        for i in range(3):
            assert (
                policy.action_tokens(frames[i : i + 1], prompts[i : i + 1]).tolist()
                == batch[i : i + 1].tolist()
            )
    finally:
        processor.tokenizer.padding_side = "left"


def test_prismatic_style_right_padding_and_batch(prismatic_policy, key):
    policy = prismatic_policy
    prompts = [
        policy.prompt(t) for t in ("pick up the red cup", "move left", "put the carrot in the pot")
    ]
    frames = _frames(3, seed=2, shape=(30, 30))
    batch = policy.action_tokens(frames, prompts)
    for i in range(3):
        assert (
            policy.action_tokens(frames[i : i + 1], prompts[i : i + 1]).tolist()
            == batch[i : i + 1].tolist()
        )
    acts = np.asarray(policy.sample_actions(key, frames, "move left", 2))
    assert acts.shape == (3, 2, 1, 7)
    assert len({tuple(r) for r in acts[:, 0, 0]}) == 3


@pytest.mark.slow
def test_self_check_passes_and_catches_an_image_blind_model(prismatic_policy, llava):
    prismatic_policy.self_check()
    _llava_policy(llava).self_check()
    blind = TinyPrismatic().eval()
    with torch.no_grad():
        blind.projector.weight.zero_()
        blind.projector.bias.zero_()
    policy = ov.OpenVLAPolicy(blind, tokenizer=tokenizer("right"), image_size=SIZE)
    with pytest.raises(RuntimeError, match="ignoring the image"):
        policy.self_check()


@pytest.mark.slow
def test_probe_runs_on_the_adapter(llava, key):
    probe = pytest.importorskip("byovla_jax.probe")
    from byovla_jax.types import Region

    policy = _llava_policy(llava)
    image = _frames(1, seed=3, shape=(40, 40))[0]
    obj = np.zeros((40, 40), bool)
    obj[5:20, 5:20] = True
    regions = [Region("cup", "object", obj), Region("table", "background", ~obj)]
    deltas = probe.sensitivity(
        policy, key, image, regions, "put the spoon on the towel", probe.ProbeConfig(num_samples=1)
    )
    assert deltas.shape == (2,) and np.all(np.isfinite(deltas)) and np.all(deltas >= 0)
    assert deltas.max() > 0  # perturbing a visible region moves this image-sensitive policy


# -- loading a local checkpoint with released-style remote code --------------------------

@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """A local directory shaped like openvla-7b: config + remote code + safetensors + tokenizer."""
    root = tmp_path_factory.mktemp("tinyvla_ckpt")
    return root, write_tiny_checkpoint(root)


@pytest.mark.slow
def test_load_local_checkpoint_with_remote_code(tiny_checkpoint, key, monkeypatch):
    root, reference = tiny_checkpoint
    policy = ov.load_openvla(
        root, device="cpu", dtype=torch.float32, unnorm_key="toy", image_size=SIZE, self_check=True
    )
    assert policy.action_vocab_size == 32000 and policy.n_bins == 256  # from the config
    assert policy.tokenizer.padding_side == "right"
    expected = ov.OpenVLAPolicy(
        reference,
        tokenizer=tokenizer("right"),
        image_size=SIZE,
        action_stats=ov.resolve_action_stats("toy", TOY_STATS),
    )
    frames = _frames(3, seed=4)
    got = np.asarray(policy.sample_actions(key, frames, "pick up the cup", 1))
    want = np.asarray(expected.sample_actions(key, frames, "pick up the cup", 1))
    np.testing.assert_allclose(got, want, atol=1e-6)
    # the checkpoint's own statistics were used: [-2, 2] range, gripper left normalised
    assert np.all(np.abs(got[..., :6]) <= 2.0) and np.all(np.abs(got[..., 6]) <= 1.0)
    monkeypatch.chdir(root.parent)  # a relative folder with a trailing slash loads too
    with pytest.raises(ValueError, match="known keys: bridge_orig, toy"):
        ov.load_openvla(f"{root.name}/", device="cpu", dtype=torch.float32, unnorm_key="bridge")


@pytest.mark.weights
def test_real_openvla_7b_when_present(key):
    path = os.environ.get("BYOVLA_OPENVLA_PATH")
    if not path or not os.path.isdir(path):
        pytest.skip("no local openvla-7b directory (set BYOVLA_OPENVLA_PATH)")
    policy = ov.load_openvla(path, self_check=True)
    frames = _frames(2, seed=5, shape=(256, 256))
    actions = np.asarray(policy.sample_actions(key, frames, "put the spoon on the towel", 1))
    assert actions.shape == (2, 1, 1, 7) and np.all(np.isfinite(actions))
    gap = np.abs(actions[..., 6, None] - ov.bin_centers()).min(-1)  # gripper stays a bin centre
    assert np.all(gap < 1e-6)


# -- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "images, match",
    [
        (np.zeros((2, 8, 8, 3), np.float32), "uint8"),
        (np.zeros((8, 8, 3), np.uint8), r"\[B, H, W, 3\]"),
        (np.zeros((2, 8, 8, 4), np.uint8), "3 \\(RGB\\) channels"),
    ],
)
def test_bad_images_are_rejected(prismatic_policy, key, images, match):
    with pytest.raises(ValueError, match=match):
        prismatic_policy.sample_actions(key, images, "move left", 1)


def test_bad_instruction_and_num_samples(prismatic_policy, key):
    with pytest.raises(ValueError, match="instruction"):
        prismatic_policy.sample_actions(key, _frames(1), "  ", 1)
    with pytest.raises(ValueError, match="num_samples"):
        prismatic_policy.sample_actions(key, _frames(1), "move left", 0)


def test_load_missing_directory_and_bad_config(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"OpenVLA model folder .*-7b does not exist"):
        ov.load_openvla(tmp_path / "openvla-7b")
    with pytest.raises(FileNotFoundError, match="no config.json"):
        ov.load_openvla(tmp_path)
    (tmp_path / "weights.safetensors").write_bytes(b"")
    with pytest.raises(NotADirectoryError, match=r"weights.safetensors is a file, expected a"):
        ov.load_openvla(tmp_path / "weights.safetensors")
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(PermissionError, match=r"cannot read .*config.json: not valid JSON"):
        ov.load_openvla(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({"model_type": "openvla"}))
    with pytest.raises(ValueError, match="AutoModelForVision2Seq"):
        ov.load_openvla(tmp_path)
