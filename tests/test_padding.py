"""The padding rules (``byovla_jax.padding``): each rule's sizes by hand, and what uses which."""

import pytest

from byovla_jax import padding, probe


def test_bucket_rule_sizes():
    b = padding.DEFAULT_BUCKETS
    sizes = [padding.bucket_size(n, b) for n in range(1, 34)]
    assert sizes[:6] == [1, 2, 3, 4, 5, 6]  # small scenes run unpadded
    assert sizes[6:12] == [8, 8, 10, 10, 12, 12]  # 7..12
    assert sizes[12:16] == [16] * 4 and sizes[16:24] == [24] * 8 and sizes[24:32] == [32] * 8
    assert sizes[32] == 48  # 33: beyond the last bucket, multiples of 16
    assert padding.bucket_size(48, b) == 48 and padding.bucket_size(49, b) == 64
    assert padding.bucket_size(5, None) == 5 and padding.bucket_size(7, (8,)) == 8
    assert padding.bucket_size(9, (8,)) == 16
    assert probe.bucket_size is padding.bucket_size  # the probe's rule is this one
    assert probe.ProbeConfig().buckets == padding.DEFAULT_BUCKETS


def test_power_of_two_sizes():
    assert [padding.power_of_two(n) for n in range(1, 10)] == [1, 2, 4, 4, 8, 8, 8, 8, 16]
    assert padding.power_of_two(16) == 16 and padding.power_of_two(17) == 32


def test_device_multiple_sizes():
    assert [padding.device_multiple(n, 4) for n in range(1, 10)] == [4] * 4 + [8] * 4 + [12]
    assert padding.device_multiple(3, 1) == 3  # one device: no padding
    assert padding.device_multiple(3, 2, at_least=8) == 8  # a fixed batch size wins
    assert padding.device_multiple(9, 2, at_least=8) == 10


def test_exact_and_as_rule():
    assert padding.exact(7) == 7 and padding.as_rule(None)(7) == 7
    assert padding.as_rule((2, 4))(3) == 4 and padding.as_rule((2, 4))(5) == 16
    assert padding.as_rule(padding.power_of_two) is padding.power_of_two


def test_pad_order_repeats_the_last_row():
    assert padding.pad_order(3, 3) == [0, 1, 2]
    assert padding.pad_order(3, 5) == [0, 1, 2, 2, 2]
    assert padding.pad_order(1, 4) == [0, 0, 0, 0]
    with pytest.raises(ValueError, match="cannot pad"):
        padding.pad_order(5, 4)
    with pytest.raises(ValueError, match="cannot pad"):
        padding.pad_order(0, 4)


def test_coarse_buckets_are_powers_of_two_and_checked_buckets_are_tuples():
    sizes = [padding.bucket_size(n, padding.COARSE_BUCKETS) for n in range(1, 130)]
    assert sizes == [padding.power_of_two(n) for n in range(1, 129)] + [144]  # then 16s
    assert padding.check_buckets([2, 4], "x") == (2, 4)
    for bad in ((), (0, 2), (4, 2), (2, 2)):
        with pytest.raises(ValueError, match="x must be increasing positive ints"):
            padding.check_buckets(bad, "x")
    assert probe.ProbeConfig(buckets=[1, 4]).buckets == (1, 4)
    with pytest.raises(ValueError, match="buckets must be increasing"):
        probe.ProbeConfig(buckets=(4, 1))
