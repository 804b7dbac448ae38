"""Stamp sources (header / receipt / auto) and the naming of zero or frozen stamps."""

from __future__ import annotations

import pytest

from skillformer_core.errors import ConfigError
from skillformer_core.sync.stamps import StampFault, StreamStamps, stamp_quality


def test_header_source_keeps_header_stamps_even_when_zero() -> None:
    stamps = StreamStamps("tactile_left", "header")
    assert [stamps.choose(0, r) for r in (10, 20, 30)] == [0, 0, 0]
    assert stamps.using == "header" and stamps.fault is StampFault.ZERO and stamps.broken
    assert stamps.zero_stamps == 3 and not stamps.fallback
    assert "zero stamps" in stamps.note and "stamp source 'header'" in stamps.note


def test_receipt_source_always_takes_the_arrival_time() -> None:
    stamps = StreamStamps("rgb", "receipt")
    assert [stamps.choose(h, r) for h, r in ((5, 10), (6, 20), (0, 30))] == [10, 20, 30]
    assert stamps.using == "receipt" and not stamps.broken and not stamps.fallback


def test_auto_falls_back_to_receipt_on_the_first_zero_stamp() -> None:
    stamps = StreamStamps("tactile_right", "auto")
    assert stamps.choose(0, 1_000) == 1_000  # the very first message already uses receipt time
    assert stamps.choose(0, 2_000) == 2_000
    assert stamps.fallback and stamps.fell_back_at == 0 and stamps.fault is StampFault.ZERO
    assert stamps.note == "tactile_right: zero stamps in the header, using receipt time (stamp source auto)"


def test_auto_keeps_good_header_stamps() -> None:
    stamps = StreamStamps("rgb", "auto")
    assert [stamps.choose(h, h + 3) for h in (100, 200, 300, 400)] == [100, 200, 300, 400]
    assert stamps.using == "header" and stamps.fault is None and stamps.note == ""


def test_auto_detects_frozen_stamps_after_three_repeats() -> None:
    stamps = StreamStamps("tactile_left", "auto", frozen_after=3)
    chosen = [stamps.choose(h, r) for h, r in ((500, 1), (500, 2), (500, 3), (500, 4), (500, 5))]
    # 500 repeated a 1st, 2nd, 3rd time: the third repeat (message 3) switches to receipt time.
    assert chosen == [500, 500, 500, 4, 5]
    assert stamps.fault is StampFault.FROZEN and stamps.fell_back_at == 3 and stamps.repeated_stamps == 4


def test_bad_source_is_refused() -> None:
    with pytest.raises(ConfigError, match="rgb stamp source must be one of"):
        StreamStamps("rgb", "capture")


@pytest.mark.parametrize("stamps, fault, label", [
    ([0] * 40, StampFault.ZERO, "zero stamps (all of 40 are 0)"),
    ([7] * 10, StampFault.FROZEN, "frozen stamps (9 of 10 repeat the previous one)"),
    ([1, 2, 3, 2, 5], None, "out of order (1 step(s) back)"),
    ([1, 2, 3, 4], None, "ok"),
    ([0, 5, 6, 7], None, "1 zero stamp(s)"),
])
def test_stamp_quality_names_the_fault(stamps, fault, label) -> None:
    quality = stamp_quality(stamps)
    assert quality.fault is fault and quality.label == label
