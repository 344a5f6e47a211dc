"""The Flax T5 encoder against transformers' torch T5EncoderModel, and the bucket formula."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from byovla_jax.models.octo.configs import T5Config, resolve_t5_config
from byovla_jax.models.octo.t5 import (
    T5Encoder,
    load_hf_t5_params,
    params_from_hf_state_dict,
    relative_position_bucket,
)


def test_relative_position_buckets_hand_cases():
    # 32 buckets, max distance 128: 16 per direction, exact below 8, log-spaced above.
    r = jnp.array([0, 1, 7, -1, -7, 8, 16, 127, 500, -500])
    got = relative_position_bucket(r, 32, 128)
    # keys after the query (r > 0) get +16; |r|=8 -> 8; 16 -> 8 + int(log(2)/log(16)*8) = 10;
    # 127 -> 8 + int(7.98) = 15; beyond max distance clipped to 15.
    np.testing.assert_array_equal(got, [0, 17, 23, 1, 7, 24, 26, 31, 31, 15])


def test_t5_config_from_hf_dict_rejects_gated():
    with pytest.raises(ValueError, match="gated"):
        T5Config.from_hf_dict({"feed_forward_proj": "gated-gelu", "model_type": "t5"})
    assert resolve_t5_config("t5-base").d_model == 768


def test_flax_t5_matches_torch_after_conversion(tmp_path):
    torch = pytest.importorskip("torch")
    transformers = pytest.importorskip("transformers")
    hf_cfg = transformers.T5Config(
        vocab_size=53,
        d_model=20,
        d_kv=6,
        d_ff=37,
        num_layers=3,
        num_heads=3,
        relative_attention_num_buckets=32,
        relative_attention_max_distance=128,
        feed_forward_proj="relu",
        dropout_rate=0.0,
    )
    torch.manual_seed(0)
    ref = transformers.T5EncoderModel(hf_cfg).eval()
    with torch.no_grad():  # non-trivial norms (init sets them to 1)
        for n, p in ref.named_parameters():
            if "layer_norm" in n:
                p.add_(0.3 * torch.randn_like(p))
    rs = np.random.RandomState(0)
    ids = rs.randint(2, 53, (3, 16))
    mask = np.ones((3, 16), np.int64)
    mask[1, 9:], mask[2, 4:] = 0, 0
    ids = np.where(mask > 0, ids, 0)
    with torch.no_grad():
        want = ref(
            input_ids=torch.from_numpy(ids), attention_mask=torch.from_numpy(mask)
        ).last_hidden_state.numpy()
    cfg = T5Config.from_hf_dict(hf_cfg.to_dict())
    params = params_from_hf_state_dict(ref.state_dict(), cfg)
    with jax.default_matmul_precision("highest"):
        got = jax.jit(lambda p: T5Encoder(cfg).apply({"params": p}, ids, mask))(params)
    # Padded positions too: Octo keeps them as tokens.
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    # The safetensors route (no torch needed) gives the same tree.
    ref.save_pretrained(tmp_path / "t5", safe_serialization=True)
    cfg2, params2 = load_hf_t5_params(tmp_path / "t5")
    assert cfg2 == cfg
    jax.tree.map(np.testing.assert_array_equal, params2, params)
    with pytest.raises(KeyError, match="final_layer_norm"):
        sd = dict(ref.state_dict())
        del sd["encoder.final_layer_norm.weight"]
        params_from_hf_state_dict(sd, cfg)
