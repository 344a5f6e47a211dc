"""Dataset reading: RLDS episodes from TFDS TFRecord shards, without TensorFlow.

tfrecord.py       framing + masked CRC32C checks (crc.py)
example_proto.py  protobuf wire format of tf.train.Example / SequenceExample
features.py       the TFDS features.json spec, flattened
values.py         one feature's values decoded following its spec (images, text, tensors)
rlds.py           spec-driven decoding into Episode, streaming over shards
"""

from byovla_jax.data.crc import crc32c, masked_crc32c
from byovla_jax.data.example_proto import (
    ProtoDecodeError,
    encode_example,
    encode_sequence_example,
    parse_example,
    parse_sequence_example,
)
from byovla_jax.data.features import FeatureSpec, load_feature_spec, parse_feature_spec
from byovla_jax.data.rlds import Episode, EpisodeDecodeError, RLDSDataset, decode_episode
from byovla_jax.data.tfrecord import TFRecordError, frame_record, iter_records, write_records

__all__ = [
    "Episode",
    "EpisodeDecodeError",
    "FeatureSpec",
    "ProtoDecodeError",
    "RLDSDataset",
    "TFRecordError",
    "crc32c",
    "decode_episode",
    "encode_example",
    "encode_sequence_example",
    "frame_record",
    "iter_records",
    "load_feature_spec",
    "masked_crc32c",
    "parse_example",
    "parse_feature_spec",
    "parse_sequence_example",
    "write_records",
]
